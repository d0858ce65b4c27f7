#ifndef PANOLOC_CORE_ENGINE_INTERNAL_H_
#define PANOLOC_CORE_ENGINE_INTERNAL_H_

#include <span>

#include <Eigen/Core>

#include "core/engine.h"

// Helpers shared by the engine's files (engine.cc, engine_chained.cc); not a public API.
namespace panoloc::core::engine_internal {

PoseStatus ToPoseStatus(LocalizationStatus s);

// The covariance the errors common to all points of each scan add to a displacement between
// them (EngineOptions::scan_*_sigma_*).
Eigen::Matrix3d ScanNoise(const EngineOptions& o, const SegmentScan& test, const SegmentScan& ref,
                          std::span<const SegmentPair> pairs);

// Squared Mahalanobis distance of `pose` from the prediction, the angle wrapped.
double MahalanobisSquared(const Pose2& pose, const PoseWithCovariance& predicted);

// The information-weighted combination of two independent estimates of one pose or
// displacement, the angle difference wrapped; `laser` unchanged when either covariance cannot
// be inverted.
PoseWithCovariance FuseStep(const PoseWithCovariance& laser, const PoseWithCovariance& odometry);

}  // namespace panoloc::core::engine_internal

#endif  // PANOLOC_CORE_ENGINE_INTERNAL_H_

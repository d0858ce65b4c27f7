// kChained (6.3): each scan is localized against the previous one and the displacements are
// concatenated (6.28)-(6.30). The DP's hypotheses and the motion prior's prediction are refined
// and verified at point level (core/verified_match.h); the odometry, when given, gates the
// hypotheses, decides between near-equal ones and bridges a scan the laser cannot localize.

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/LU>

#include "core/engine.h"
#include "core/engine_internal.h"

namespace panoloc::core {

using engine_internal::FuseStep;
using engine_internal::MahalanobisSquared;
using engine_internal::ScanNoise;
using engine_internal::ToPoseStatus;

namespace {

// The prior of one chained step: the odometry's displacement with its error model and gate; or,
// without odometry, the last verified displacement (a constant velocity) as a seed and tie
// breaker only, with the engine's unknown-motion sigmas.
std::optional<MotionPrior> StepPrior(const EngineOptions& o,
                                     const std::optional<PoseWithCovariance>& odometry,
                                     const std::optional<Pose2>& last_motion) {
  if (odometry.has_value()) {
    return MotionPrior{odometry->pose, odometry->covariance, o.odometry_gate_chi2};
  }
  if (!last_motion.has_value()) return std::nullopt;
  const double s_t = o.motion_sigma_m, s_r = o.motion_sigma_rad;
  return MotionPrior{*last_motion, Eigen::Vector3d(s_t * s_t, s_t * s_t, s_r * s_r).asDiagonal(),
                     0.0};
}

}  // namespace

namespace engine_internal {

PoseWithCovariance FuseStep(const PoseWithCovariance& laser, const PoseWithCovariance& odometry) {
  const Eigen::Matrix3d laser_info = laser.covariance.inverse();
  const Eigen::Matrix3d odometry_info = odometry.covariance.inverse();
  if (!laser_info.allFinite() || !odometry_info.allFinite()) return laser;
  const Eigen::Matrix3d covariance = (laser_info + odometry_info).inverse();
  const Eigen::Vector3d d(odometry.pose.x() - laser.pose.x(), odometry.pose.y() - laser.pose.y(),
                          NormalizeAngle(odometry.pose.phi() - laser.pose.phi()));
  const Eigen::Vector3d x = covariance * odometry_info * d;
  if (!x.allFinite() || !covariance.allFinite()) return laser;
  return {Pose2(laser.pose.x() + x(0), laser.pose.y() + x(1), laser.pose.phi() + x(2)),
          0.5 * (covariance + covariance.transpose())};
}

}  // namespace engine_internal

MatcherOptions Engine::VerifiedMatcherOptions() const {
  MatcherOptions mo = options_.matcher;
  mo.max_hypotheses = std::max(mo.max_hypotheses, options_.verification.dp_hypotheses);
  mo.min_hypothesis_ratio =
      std::min(mo.min_hypothesis_ratio, options_.verification.dp_hypothesis_ratio);
  return mo;
}

PoseEstimate Engine::ChainedByDp(const SegmentScan& scan, const SegmentScan& reference,
                                 const std::optional<PoseWithCovariance>& predicted) {
  const MatcherOptions& mo = options_.matcher;
  PoseEstimate estimate;
  estimate.frame = frame_;
  const MatchResult match = MatchScans(scan, reference, mo);
  if (match.empty() || match.hypotheses.front().relative.status == LocalizationStatus::kFailed) {
    estimate.status = PoseStatus::kLost;
    return estimate;
  }
  const MatchHypothesis* chosen = &match.hypotheses.front();
  if (predicted.has_value() && match.ambiguous) {
    // The odometry resolves the ambiguity (5.1.2): the near-equal hypothesis closest to it.
    double best_d2 = std::numeric_limits<double>::infinity();
    for (const MatchHypothesis& h : match.hypotheses) {
      if (h.q < mo.ambiguity_ratio * match.q_max()) break;
      if (h.relative.status == LocalizationStatus::kFailed) continue;
      const PoseWithCovariance x = Concatenate(pose_, {h.relative.T_ref_test, h.relative.covariance});
      const double d2 = MahalanobisSquared(x.pose, *predicted);
      if (d2 < best_d2) {
        best_d2 = d2;
        chosen = &h;
      }
    }
  }
  const MatchHypothesis& best = *chosen;
  estimate.status = ToPoseStatus(best.relative.status);
  estimate.pose = best.relative.T_ref_test;  // relative, composed by the caller
  estimate.covariance =
      best.relative.covariance + ScanNoise(options_, scan, reference, best.pairs);
  estimate.q = best.q;
  estimate.ambiguous = match.ambiguous;
  if (estimate.status == PoseStatus::kPartial) {
    const Eigen::Vector2d v2 = best.relative.well_determined_direction;
    estimate.degenerate_direction = Eigen::Vector2d(-v2.y(), v2.x());
  }
  return estimate;
}

PoseEstimate Engine::VerifiedStep(const SegmentScan& scan, const SegmentScan& reference,
                                  const PointIndex& test_index, const PointIndex& reference_index,
                                  const std::optional<PoseWithCovariance>& odometry) const {
  PoseEstimate step;
  const MatchResult match = MatchScans(scan, reference, VerifiedMatcherOptions());
  const std::optional<MotionPrior> prior = StepPrior(options_, odometry, last_motion_);
  // Without odometry the robot may also have stood still (or the last motion is unknown).
  std::vector<Pose2> standing;
  if (!odometry.has_value()) standing.push_back(Pose2());
  VerifiedMatch verified =
      VerifyMatch(scan, reference, test_index, reference_index, match, prior,
                  options_.verification, options_.matcher.localization, standing);
  if ((verified.best() == nullptr || verified.ambiguous) &&
      options_.verification.correlative_search) {
    // The DP's translations may be the wrong ones along a weakly bound direction: seeds from
    // a correlative search at its rotations.
    const CorrelationGrid grid(reference.points, options_.verification.search);
    const std::vector<double> rotations = CandidateRotations(match, prior);
    const Eigen::Vector2d center =
        prior.has_value() ? prior->T_ref_test.translation() : Eigen::Vector2d::Zero();
    std::vector<Pose2> seeds = CorrelativeSeeds(scan.points, grid, rotations, center,
                                                options_.verification.search);
    seeds.insert(seeds.end(), standing.begin(), standing.end());
    verified = VerifyMatch(scan, reference, test_index, reference_index, match, prior,
                           options_.verification, options_.matcher.localization, seeds);
  }
  if (verified.best() == nullptr && prior.has_value() && prior->gate_chi2 > 0.0 &&
      options_.odometry_slip_chi2 > prior->gate_chi2) {
    // Nothing verified near the odometry: perhaps the wheels slipped. A verified,
    // unambiguous laser match farther away, but within the slip gate, is taken over the
    // odometry.
    MotionPrior ungated = *prior;
    ungated.gate_chi2 = options_.odometry_slip_chi2;
    VerifiedMatch retry =
        VerifyMatch(scan, reference, test_index, reference_index, match, ungated,
                    options_.verification, options_.matcher.localization);
    if (retry.best() != nullptr && !retry.ambiguous) verified = std::move(retry);
  }
  const VerifiedHypothesis* best = verified.best();
  if (best == nullptr) {
    step.status = PoseStatus::kLost;
    return step;
  }
  step.status = ToPoseStatus(best->relative.status);
  step.pose = best->relative.T_ref_test;
  step.covariance = best->relative.covariance + ScanNoise(options_, scan, reference, best->pairs);
  if (odometry.has_value() && options_.fuse_odometry) {
    // The odometry is an independent measurement of the same step: where the laser binds the
    // pose weakly (along a corridor) it keeps it (5.1.2 as a prior, fused by information).
    const PoseWithCovariance fused = FuseStep({step.pose, step.covariance}, *odometry);
    step.pose = fused.pose;
    step.covariance = fused.covariance;
  }
  step.q = best->q;
  step.ambiguous = verified.ambiguous;
  if (step.status == PoseStatus::kPartial) {
    const Eigen::Vector2d v2 = best->relative.well_determined_direction;
    step.degenerate_direction = Eigen::Vector2d(-v2.y(), v2.x());
  }
  return step;
}

absl::StatusOr<PoseEstimate> Engine::ProcessChained(
    const SegmentScan& scan, const std::optional<PoseWithCovariance>& odometry) {
  const bool use_points = options_.verify && !scan.points.empty();
  PointIndex index = use_points ? PointIndex(scan.points, options_.verification.points)
                                : PointIndex();
  PoseEstimate estimate;
  if (!previous_scan_.has_value()) {
    previous_scan_ = scan;
    previous_index_ = std::move(index);
    have_pose_ = true;
    frame_ = 0;
    pose_ = PoseWithCovariance{};
    estimate.status = PoseStatus::kComplete;
    estimate.frame = frame_;
    return estimate;
  }
  const SegmentScan reference = *std::move(previous_scan_);
  const PointIndex reference_index = std::move(previous_index_);
  previous_scan_ = scan;
  previous_index_ = std::move(index);
  const PointIndex& test_index = previous_index_;

  // The step relative to the previous scan: pose, covariance, status (6.2.2).
  PoseEstimate step;
  if (use_points && !reference_index.empty()) {
    step = VerifiedStep(scan, reference, test_index, reference_index, odometry);
  } else {
    std::optional<PoseWithCovariance> predicted;
    if (odometry.has_value()) predicted = Concatenate(pose_, *odometry);
    step = ChainedByDp(scan, reference, predicted);
  }

  estimate.frame = frame_;
  if (step.status == PoseStatus::kLost) {
    last_motion_.reset();
    if (odometry.has_value()) {
      // The laser gives nothing: the odometry bridges the step, its error model grows the
      // covariance (6.28)-(6.30).
      pose_ = Concatenate(pose_, *odometry);
      estimate.status = PoseStatus::kPredicted;
    } else {
      // The chain is broken (6.3): the pose is kept but no longer maintained.
      estimate.status = PoseStatus::kLost;
    }
    estimate.pose = pose_.pose;
    estimate.covariance = pose_.covariance;
    last_status_ = estimate.status;
    return estimate;
  }
  last_motion_ = step.pose;
  pose_ = Concatenate(pose_, {step.pose, step.covariance});
  estimate.status = step.status;
  estimate.pose = pose_.pose;
  estimate.covariance = pose_.covariance;
  estimate.q = step.q;
  estimate.ambiguous = step.ambiguous;
  if (estimate.status == PoseStatus::kPartial) {
    estimate.degenerate_direction = pose_.pose.rotation() * step.degenerate_direction;
  }
  last_status_ = estimate.status;
  return estimate;
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_SCAN_H_
#define PANOLOC_CORE_SCAN_H_

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace panoloc::core {

// Scans larger than this are refused as absurd: the densest configuration of figure 3.2 has 2344
// samples per revolution and a 0.25 degree 360 degree scanner has 1440.
inline constexpr int kMaxScanSamples = 100000;

// What the scanner that took a scan is and can do.
struct SensorInfo {
  // Angular width covered by the scan, radians, in (0, 2*pi]. The PLRF of chapter 3 covers about
  // 350 degrees; a SICK LMS covers 180.
  double field_of_view_rad = 6.1086523819801535;  // 350 degrees
  // Nominal angle between consecutive samples, radians, >= 0 (0 when unknown).
  double angular_resolution_rad = 0.0;
  // Readings at or below this range are invalid, metres, >= 0.
  double min_range_m = 0.0;
  // Readings at or beyond this range are invalid ("no return"), metres, > min_range_m.
  double max_range_m = 15.0;

  // A panoramic scan is treated as cyclic: its last sample neighbours its first (4.2). True when
  // the field of view is at least kPanoramicMinFovRad (324 degrees), which covers the PLRF with
  // its two rail shadows.
  bool IsPanoramic() const;
};

inline constexpr double kPanoramicMinFovRad = 5.654866776461628;  // 324 degrees

// Bounds of a valid SensorInfo, far beyond any real scanner. They bound the work of every loop
// over the beams a sensor implies (the engine's per-segment noise model iterates over up to
// 2 pi / angular_resolution_rad beams) and keep squared lengths far from overflow.
inline constexpr double kMinAngularResolutionRad = 1e-5;  // 0.00057 degrees
inline constexpr double kMaxSensorRangeM = 1e5;            // 100 km

// InvalidArgument naming the field unless: field_of_view_rad is in [kMinAngularResolutionRad,
// 2*pi]; angular_resolution_rad is 0 (unknown) or in [kMinAngularResolutionRad,
// field_of_view_rad] with at most kMaxScanSamples beams (field_of_view_rad /
// angular_resolution_rad); 0 <= min_range_m < max_range_m <= kMaxSensorRangeM; all finite.
absl::Status Validate(const SensorInfo& sensor);

// One laser scan: the ordered polar samples s_u = [r_u, rho_u] of (4.1) with strictly ascending
// angles, in the sensor frame (x forward, y left, angles counter-clockwise from x). Every sample
// keeps its raw range; samples whose range is not finite, not positive, at or below the minimum or
// at or beyond the maximum range are flagged invalid and ignored by every algorithm. Immutable
// value type; thread-compatible.
class Scan {
 public:
  // Builds a scan from parallel arrays. `amplitudes` is either empty or one 8-bit amplitude per
  // sample. Refuses (InvalidArgument, naming the problem): an empty scan, more than
  // kMaxScanSamples samples, arrays of different lengths, non-finite or non-ascending angles, an
  // angular span of 2*pi or more, a non-finite stamp and an invalid SensorInfo.
  static absl::StatusOr<Scan> Create(const SensorInfo& sensor, std::vector<double> ranges_m,
                                     std::vector<double> angles_rad,
                                     std::vector<uint8_t> amplitudes = {}, double stamp_s = 0.0);

  // Same, for a scanner with equally spaced beams: angle_u = start_angle_rad + u * increment_rad.
  static absl::StatusOr<Scan> CreateUniform(const SensorInfo& sensor, std::vector<double> ranges_m,
                                            double start_angle_rad, double increment_rad,
                                            std::vector<uint8_t> amplitudes = {},
                                            double stamp_s = 0.0);

  Scan() = default;

  int size() const { return static_cast<int>(ranges_m_.size()); }
  bool empty() const { return ranges_m_.empty(); }
  int num_valid() const { return num_valid_; }

  double range_m(int u) const { return ranges_m_[u]; }
  double angle_rad(int u) const { return angles_rad_[u]; }
  bool valid(int u) const { return valid_[u] != 0; }
  bool has_amplitudes() const { return !amplitudes_.empty(); }
  uint8_t amplitude(int u) const { return amplitudes_[u]; }

  const std::vector<double>& ranges_m() const { return ranges_m_; }
  const std::vector<double>& angles_rad() const { return angles_rad_; }
  const std::vector<uint8_t>& amplitudes() const { return amplitudes_; }

  double stamp_s() const { return stamp_s_; }
  const SensorInfo& sensor() const { return sensor_; }
  bool IsPanoramic() const { return sensor_.IsPanoramic(); }

  // Cartesian position of sample u in the sensor frame. Meaningful only for valid samples.
  Eigen::Vector2d Point(int u) const;
  // The valid samples in order, in Cartesian coordinates; `indices`, if given, receives the
  // sample index of each.
  std::vector<Eigen::Vector2d> ValidPoints(std::vector<int>* indices = nullptr) const;
  // Same, into `points` (cleared first), reusing its capacity.
  void ValidPoints(std::vector<Eigen::Vector2d>& points, std::vector<int>* indices) const;

  std::string DebugString() const;

 private:
  SensorInfo sensor_;
  std::vector<double> ranges_m_;
  std::vector<double> angles_rad_;
  std::vector<uint8_t> amplitudes_;
  std::vector<uint8_t> valid_;
  int num_valid_ = 0;
  double stamp_s_ = 0.0;
};

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SCAN_H_

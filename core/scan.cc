#include "core/scan.h"

#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_format.h"

namespace panoloc::core {

bool SensorInfo::IsPanoramic() const { return field_of_view_rad >= kPanoramicMinFovRad; }

absl::Status Validate(const SensorInfo& sensor) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  if (!std::isfinite(sensor.field_of_view_rad) ||
      sensor.field_of_view_rad < kMinAngularResolutionRad ||
      sensor.field_of_view_rad > kTwoPi + 1e-9) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "sensor.field_of_view_rad must be in [%g, 2*pi], got %g", kMinAngularResolutionRad,
        sensor.field_of_view_rad));
  }
  const double step = sensor.angular_resolution_rad;
  if (!std::isfinite(step) || step < 0.0 || (step > 0.0 && step < kMinAngularResolutionRad) ||
      step > sensor.field_of_view_rad) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "sensor.angular_resolution_rad must be 0 (unknown) or in [%g, field_of_view_rad (%g)], "
        "got %g",
        kMinAngularResolutionRad, sensor.field_of_view_rad, step));
  }
  // One beam of tolerance for the rounding of fov / n.
  if (step > 0.0 && sensor.field_of_view_rad / step > kMaxScanSamples + 1.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "sensor.angular_resolution_rad %g implies %.0f beams over the field of view, more than "
        "the limit of %d",
        step, sensor.field_of_view_rad / step, kMaxScanSamples));
  }
  if (!std::isfinite(sensor.min_range_m) || sensor.min_range_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "sensor.min_range_m must be finite and >= 0, got %g", sensor.min_range_m));
  }
  if (!std::isfinite(sensor.max_range_m) || sensor.max_range_m <= sensor.min_range_m ||
      sensor.max_range_m > kMaxSensorRangeM) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "sensor.max_range_m must be finite, > min_range_m (%g) and <= %g, got %g",
        sensor.min_range_m, kMaxSensorRangeM, sensor.max_range_m));
  }
  return absl::OkStatus();
}

absl::StatusOr<Scan> Scan::Create(const SensorInfo& sensor, std::vector<double> ranges_m,
                                  std::vector<double> angles_rad, std::vector<uint8_t> amplitudes,
                                  double stamp_s) {
  if (absl::Status status = Validate(sensor); !status.ok()) return status;
  if (ranges_m.empty()) return absl::InvalidArgumentError("scan has no samples");
  if (ranges_m.size() > static_cast<size_t>(kMaxScanSamples)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scan has %d samples, more than the limit of %d", ranges_m.size(), kMaxScanSamples));
  }
  if (angles_rad.size() != ranges_m.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("scan has %d ranges but %d angles; they must have the same length",
                        ranges_m.size(), angles_rad.size()));
  }
  if (!amplitudes.empty() && amplitudes.size() != ranges_m.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scan has %d ranges but %d amplitudes; amplitudes must be empty or one per sample",
        ranges_m.size(), amplitudes.size()));
  }
  if (!std::isfinite(stamp_s)) {
    return absl::InvalidArgumentError("scan stamp is not finite");
  }
  for (size_t u = 0; u < angles_rad.size(); ++u) {
    if (!std::isfinite(angles_rad[u])) {
      return absl::InvalidArgumentError(absl::StrFormat("scan angle[%d] is not finite", u));
    }
    if (u > 0 && !(angles_rad[u] > angles_rad[u - 1])) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "scan angles must be strictly ascending (4.1): angle[%d]=%g follows angle[%d]=%g", u,
          angles_rad[u], u - 1, angles_rad[u - 1]));
    }
  }
  const double span = angles_rad.back() - angles_rad.front();
  if (span >= 2.0 * std::numbers::pi) {
    return absl::InvalidArgumentError(
        absl::StrFormat("scan angles span %g rad, which is not less than 2*pi", span));
  }

  Scan scan;
  scan.sensor_ = sensor;
  scan.ranges_m_ = std::move(ranges_m);
  scan.angles_rad_ = std::move(angles_rad);
  scan.amplitudes_ = std::move(amplitudes);
  scan.stamp_s_ = stamp_s;
  scan.valid_.resize(scan.ranges_m_.size());
  for (size_t u = 0; u < scan.ranges_m_.size(); ++u) {
    const double r = scan.ranges_m_[u];
    const bool ok = std::isfinite(r) && r > 0.0 && r > sensor.min_range_m && r < sensor.max_range_m;
    scan.valid_[u] = ok ? 1 : 0;
    scan.num_valid_ += ok ? 1 : 0;
  }
  return scan;
}

absl::StatusOr<Scan> Scan::CreateUniform(const SensorInfo& sensor, std::vector<double> ranges_m,
                                         double start_angle_rad, double increment_rad,
                                         std::vector<uint8_t> amplitudes, double stamp_s) {
  if (!std::isfinite(start_angle_rad) || !std::isfinite(increment_rad) || increment_rad <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("uniform scan needs a finite start angle and a positive finite "
                        "increment, got start=%g increment=%g",
                        start_angle_rad, increment_rad));
  }
  if (ranges_m.size() > static_cast<size_t>(kMaxScanSamples)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scan has %d samples, more than the limit of %d", ranges_m.size(), kMaxScanSamples));
  }
  std::vector<double> angles(ranges_m.size());
  for (size_t u = 0; u < angles.size(); ++u) {
    angles[u] = start_angle_rad + static_cast<double>(u) * increment_rad;
  }
  return Create(sensor, std::move(ranges_m), std::move(angles), std::move(amplitudes), stamp_s);
}

Eigen::Vector2d Scan::Point(int u) const {
  return ranges_m_[u] * Eigen::Vector2d(std::cos(angles_rad_[u]), std::sin(angles_rad_[u]));
}

std::vector<Eigen::Vector2d> Scan::ValidPoints(std::vector<int>* indices) const {
  std::vector<Eigen::Vector2d> points;
  ValidPoints(points, indices);
  return points;
}

void Scan::ValidPoints(std::vector<Eigen::Vector2d>& points, std::vector<int>* indices) const {
  points.clear();
  points.reserve(num_valid_);
  if (indices != nullptr) {
    indices->clear();
    indices->reserve(num_valid_);
  }
  // Equally spaced beams (the usual case) get their directions by rotating the previous one,
  // re-anchored with an exact cos/sin every kAnchorEvery samples; this keeps the error near 1e-15
  // and saves most of the trigonometry, which otherwise dominates segment extraction.
  constexpr int kAnchorEvery = 32;
  const int n = size();
  const double step = n > 1 ? (angles_rad_[n - 1] - angles_rad_[0]) / (n - 1) : 0.0;
  bool uniform = n > 2;
  for (int u = 1; u < n && uniform; ++u) {
    uniform = std::abs(angles_rad_[u] - angles_rad_[u - 1] - step) <= 1e-9 * std::abs(step);
  }
  const double cos_step = std::cos(step);
  const double sin_step = std::sin(step);
  double c = 0.0;
  double s = 0.0;
  for (int u = 0; u < n; ++u) {
    if (!uniform || u % kAnchorEvery == 0) {
      c = std::cos(angles_rad_[u]);
      s = std::sin(angles_rad_[u]);
    } else {
      const double next_c = c * cos_step - s * sin_step;
      s = s * cos_step + c * sin_step;
      c = next_c;
    }
    if (!valid(u)) continue;
    points.emplace_back(ranges_m_[u] * c, ranges_m_[u] * s);
    if (indices != nullptr) indices->push_back(u);
  }
}

std::string Scan::DebugString() const {
  return absl::StrFormat("Scan{%d samples, %d valid, fov=%.1f deg, max_range=%.2f m, stamp=%.6f}",
                         size(), num_valid_, sensor_.field_of_view_rad * 180.0 / std::numbers::pi,
                         sensor_.max_range_m, stamp_s_);
}

}  // namespace panoloc::core

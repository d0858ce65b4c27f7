#include "hw/sensor_models.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "hw/carmen_log.h"

namespace panoloc::hw {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kDeg = kPi / 180.0;

// A scanner with num_samples beams spread over fov_deg (a full turn: 360 / resolution beams).
SensorModel LineScanner(const char* name, const char* description, double fov_deg,
                        double resolution_deg) {
  SensorModel m;
  m.name = name;
  m.description = description;
  m.is_plrf = false;
  m.field_of_view_rad = fov_deg * kDeg;
  m.angular_resolution_rad = resolution_deg * kDeg;
  const bool full_turn = fov_deg >= 360.0;
  m.num_samples = static_cast<int>(std::lround(fov_deg / resolution_deg)) + (full_turn ? 0 : 1);
  m.start_angle_rad = -0.5 * fov_deg * kDeg;
  return m;
}

std::vector<SensorModel> Registry() {
  std::vector<SensorModel> models;
  models.push_back(SensorModel{});  // plrf

  // SICK LMS291-S05 (LMS200 family) in cm mode, the laser of the Radish logs: 180 deg, 75 Hz
  // mirror (one scan per turn at 1 deg, two interlaced turns at 0.5 deg), 80 m maximum range,
  // 30 m on 10 % reflectivity, 10 mm range resolution, statistical error (1 sigma) about 10 mm.
  // The mirror turns a full circle for the 180 deg window: the beams take half the period.
  SensorModel sick1 = LineScanner(
      "sick-lms-1deg",
      "SICK LMS291/LMS200, 180 deg at 1 deg, 75 Hz, 80 m (30 m at 10 %), sigma 10 mm, 1 cm steps",
      180.0, 1.0);
  sick1.max_range_m = 80.0;
  sick1.reference_range_m = 30.0;
  sick1.reference_reflectivity = 0.1;
  sick1.range_sigma_m = 0.01;
  sick1.range_resolution_m = 0.01;
  sick1.scan_rate_hz = 75.0;
  sick1.sweep_fraction = 0.5;
  sick1.mixed_pixel_probability = 0.5;
  sick1.carmen_laser_type = kCarmenSickLms;
  models.push_back(sick1);

  SensorModel sick05 = sick1;
  sick05.name = "sick-lms-0.5deg";
  sick05.description =
      "SICK LMS291/LMS200, 180 deg at 0.5 deg (two interlaced turns), 37.5 Hz, 80 m, sigma 10 mm";
  sick05.angular_resolution_rad = 0.5 * kDeg;
  sick05.num_samples = 361;
  sick05.scan_rate_hz = 37.5;
  // Two mirror turns of which the beams take the first half of each: from the start of the first
  // to the end of the second window is 3/4 of the period (the interlacing is not modelled).
  sick05.sweep_fraction = 0.75;
  models.push_back(sick05);

  // Hokuyo UST-20LX / UTM-30LX class: 270 deg at 0.25 deg (1081 steps), 40 Hz (25 ms), 0.06 m to
  // 30 m on white paper; accuracy spec +-40 mm, repeatability sigma about 15 mm in practice.
  SensorModel hokuyo = LineScanner(
      "hokuyo-ust",
      "Hokuyo UST/UTM class, 270 deg at 0.25 deg, 40 Hz, 0.06-30 m, sigma 15 mm, 1 mm steps", 270.0,
      0.25);
  hokuyo.min_range_m = 0.06;
  hokuyo.max_range_m = 30.0;
  hokuyo.reference_range_m = 30.0;
  hokuyo.reference_reflectivity = 0.85;
  hokuyo.range_sigma_m = 0.015;
  hokuyo.range_resolution_m = 0.001;
  hokuyo.scan_rate_hz = 40.0;
  hokuyo.sweep_fraction = 0.75;
  hokuyo.mixed_pixel_probability = 0.5;
  hokuyo.dropout_probability = 0.001;
  hokuyo.carmen_laser_type = kCarmenHokuyoUrg;
  models.push_back(hokuyo);

  // Slamtec RPLIDAR A2M8: 360 deg at 0.9 deg (400 samples at 10 Hz), 0.15 m to 12 m on 70 %
  // white targets, accuracy about 1 % of the range.
  SensorModel rplidar = LineScanner(
      "rplidar", "Slamtec RPLIDAR A2, 360 deg at 0.9 deg, 10 Hz, 0.15-12 m, sigma 1 % of range",
      360.0, 0.9);
  rplidar.min_range_m = 0.15;
  rplidar.max_range_m = 12.0;
  rplidar.reference_range_m = 12.0;
  rplidar.reference_reflectivity = 0.7;
  rplidar.range_sigma_m = 0.0005;
  rplidar.range_sigma_fraction = 0.01;
  rplidar.range_resolution_m = 0.00025;
  rplidar.scan_rate_hz = 10.0;
  rplidar.sweep_fraction = 1.0;
  rplidar.mixed_pixel_probability = 0.3;
  rplidar.dropout_probability = 0.01;
  rplidar.carmen_laser_type = kCarmenSimulatedLaser;
  models.push_back(rplidar);
  return models;
}

}  // namespace

core::SensorInfo SensorModel::sensor_info() const {
  core::SensorInfo info;
  info.field_of_view_rad = std::min(field_of_view_rad, kTwoPi);
  info.angular_resolution_rad = angular_resolution_rad;
  info.min_range_m = min_range_m;
  info.max_range_m = max_range_m;
  return info;
}

double SensorModel::RangeSigma(double range_m) const {
  return std::hypot(range_sigma_m, range_sigma_fraction * range_m);
}

double SensorModel::EffectiveRangeSigma(double range_m) const {
  const double s = RangeSigma(range_m);
  return std::sqrt(s * s + range_resolution_m * range_resolution_m / 12.0);
}

double SensorModel::Reach(double reflectivity, double cos_incidence) const {
  const double rho = std::max(0.0, reflectivity * cos_incidence);
  return std::min(max_range_m, reference_range_m * std::sqrt(rho / reference_reflectivity));
}

absl::Status Validate(const SensorModel& m) {
  auto bad = [&](const std::string& what) {
    return absl::InvalidArgumentError(absl::StrCat("SensorModel '", m.name, "': ", what));
  };
  if (m.name.empty() || m.name.find_first_of(" \t\r\n") != std::string::npos) {
    return bad("name must be one non-empty token");
  }
  if (!(m.field_of_view_rad > 0.0 && m.field_of_view_rad <= kTwoPi + 1e-9)) {
    return bad("field_of_view_rad must be in (0, 2 pi]");
  }
  if (!(m.angular_resolution_rad > 0.0) || !std::isfinite(m.angular_resolution_rad)) {
    return bad("angular_resolution_rad must be > 0");
  }
  if (m.num_samples < 2 || m.num_samples > core::kMaxScanSamples) {
    return bad(absl::StrFormat("num_samples must be in [2, %d]", core::kMaxScanSamples));
  }
  const bool full_turn = m.field_of_view_rad >= kTwoPi - 1e-9;
  const double covered = m.angular_resolution_rad * (full_turn ? m.num_samples : m.num_samples - 1);
  // The PLRF's N_nu varies from revolution to revolution; its nominal figures need not agree.
  if (!m.is_plrf && std::abs(covered - m.field_of_view_rad) > 1e-6) {
    return bad(absl::StrFormat("%d beams %g rad apart do not cover the field of view %g rad",
                               m.num_samples, m.angular_resolution_rad, m.field_of_view_rad));
  }
  if (!std::isfinite(m.start_angle_rad)) return bad("start_angle_rad must be finite");
  if (!(m.min_range_m >= 0.0)) return bad("min_range_m must be >= 0");
  if (!(m.max_range_m > m.min_range_m) || !std::isfinite(m.max_range_m)) {
    return bad("max_range_m must be finite and > min_range_m");
  }
  if (!(m.reference_range_m > 0.0)) return bad("reference_range_m must be > 0");
  if (!(m.reference_reflectivity > 0.0 && m.reference_reflectivity <= 1.0)) {
    return bad("reference_reflectivity must be in (0, 1]");
  }
  if (!(m.range_sigma_m >= 0.0 && m.range_sigma_fraction >= 0.0 && m.range_resolution_m >= 0.0)) {
    return bad("range_sigma_m, range_sigma_fraction and range_resolution_m must be >= 0");
  }
  if (!(m.scan_rate_hz > 0.0) || !std::isfinite(m.scan_rate_hz)) {
    return bad("scan_rate_hz must be > 0");
  }
  if (!(m.sweep_fraction > 0.0 && m.sweep_fraction <= 1.0)) {
    return bad("sweep_fraction must be in (0, 1]");
  }
  if (!(m.mixed_pixel_probability >= 0.0 && m.mixed_pixel_probability <= 1.0) ||
      !(m.dropout_probability >= 0.0 && m.dropout_probability <= 1.0)) {
    return bad("mixed_pixel_probability and dropout_probability must be in [0, 1]");
  }
  return absl::OkStatus();
}

std::vector<std::string> SensorModelNames() {
  std::vector<std::string> names;
  for (const SensorModel& m : Registry()) names.push_back(m.name);
  return names;
}

absl::StatusOr<SensorModel> FindSensorModel(std::string_view name) {
  for (SensorModel& m : Registry()) {
    if (m.name == name) return std::move(m);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown sensor model '", std::string(name),
                   "'; known: ", absl::StrJoin(SensorModelNames(), ", ")));
}

}  // namespace panoloc::hw

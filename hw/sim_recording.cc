#include "hw/sim_recording.h"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace panoloc::hw {
namespace {

ParamRecord Param(const std::string& name, const std::string& value, const std::string& host) {
  ParamRecord p;
  p.name = name;
  p.value = value;
  p.layout = ParamRecord::Layout::kHostOnly;
  p.host = host;
  return p;
}

}  // namespace

std::string FormatTumLine(double stamp_s, const core::Pose2& pose) {
  return absl::StrFormat("%.6f %.9f %.9f 0 0 0 %.9f %.9f", stamp_s, pose.x(), pose.y(),
                         std::sin(0.5 * pose.phi()), std::cos(0.5 * pose.phi()));
}

absl::StatusOr<Recording> RecordScenario(const Scene& scene, const Path& path,
                                         const RecordingOptions& options) {
  if (!(options.odometry_rate_hz >= 0.0 && options.odometry_rate_hz <= 1000.0)) {
    return absl::InvalidArgumentError("RecordingOptions.odometry_rate_hz must be in [0, 1000]");
  }
  if (options.host.empty() || options.host.find_first_of(" \t\r\n") != std::string::npos) {
    return absl::InvalidArgumentError("RecordingOptions.host must be one non-empty token");
  }
  absl::StatusOr<Drive> drive = SimulateDrive(path, options.drive);
  if (!drive.ok()) return drive.status();
  if (drive->scan_times_s().empty()) {
    return absl::InvalidArgumentError(
        "the path takes no scans: add 'scan' or 'scan_interval' commands");
  }
  SimScannerOptions scanner_options = options.scanner;
  scanner_options.real_time = false;
  SimScanner scanner(scene, *drive, scanner_options);
  if (absl::Status s = scanner.Open(); !s.ok()) return s;
  if (absl::Status s = scanner.Start(); !s.ok()) return s;

  Recording rec;
  const PlrfOptions& plrf = scanner_options.plrf;
  const SensorModel& sensor = scanner_options.sensor;
  const std::string& host = options.host;
  std::vector<CarmenRecord>& out = rec.log.records;
  if (!sensor.is_plrf) out.push_back(Param("panoloc_sim_sensor", sensor.name, host));
  out.push_back(Param("panoloc_sim_sampling_rate_hz", absl::StrCat(plrf.sampling_rate_hz), host));
  out.push_back(Param("panoloc_sim_mirror_speed_rpm", absl::StrCat(plrf.mirror_speed_rpm), host));
  out.push_back(Param("panoloc_sim_max_range_m",
                      absl::StrCat(sensor.is_plrf ? plrf.max_range_m : sensor.max_range_m), host));
  out.push_back(Param("panoloc_sim_sensor_seed", absl::StrCat(plrf.seed), host));
  out.push_back(Param("panoloc_sim_odometry_seed", absl::StrCat(options.drive.seed), host));
  out.push_back(Param("robot_wheel_base", absl::StrCat(options.drive.wheel_base_m), host));

  const double odom_period = options.odometry_rate_hz > 0.0 ? 1.0 / options.odometry_rate_hz : 0.0;
  double next_odom = 0.0;
  auto emit_odom_until = [&](double t_end) {
    if (odom_period <= 0.0) return;
    while (next_odom < t_end - 1e-9) {
      const PlatformState s = drive->StateAt(next_odom);
      OdometryRecord o;
      o.pose = s.odometry_pose;
      o.tv_mps = s.tv_mps;
      o.rv_radps = s.rv_radps;
      o.timestamp_s = next_odom;
      o.host = host;
      o.logger_timestamp_s = next_odom;
      out.push_back(o);
      next_odom += odom_period;
    }
  };
  for (;;) {
    absl::StatusOr<ScanReading> reading = scanner.NextScan(absl::InfiniteDuration());
    if (absl::IsOutOfRange(reading.status())) break;
    if (!reading.ok()) return reading.status();
    const double t = reading->scan.stamp_s();
    emit_odom_until(t);
    LaserRecord laser;
    laser.kind = LaserKind::kRobotLaser1;
    const core::Scan& scan = reading->scan;
    laser.config.laser_type = sensor.is_plrf ? kCarmenSimulatedLaser : sensor.carmen_laser_type;
    laser.config.start_angle_rad = scan.angle_rad(0);
    laser.config.field_of_view_rad =
        sensor.is_plrf ? 2.0 * std::numbers::pi : scan.sensor().field_of_view_rad;
    laser.config.angular_resolution_rad = scan.sensor().angular_resolution_rad;
    laser.config.maximum_range_m = scan.sensor().max_range_m;
    laser.config.accuracy_m = sensor.is_plrf ? RangeNoiseSigma(plrf, 1.0) : sensor.range_sigma_m;
    laser.config.remission_mode = kCarmenRemissionDirect;
    laser.remissions.assign(scan.amplitudes().begin(), scan.amplitudes().end());
    laser.scan = scan;
    laser.laser_pose = *reading->odometry_pose;
    laser.odom_pose = *reading->odometry_pose;
    laser.tv_mps = reading->tv_mps;
    laser.rv_radps = reading->rv_radps;
    laser.timestamp_s = t;
    laser.host = host;
    laser.logger_timestamp_s = t;
    out.push_back(std::move(laser));
    TruePoseRecord truth;
    truth.true_pose = *reading->true_pose;
    truth.odom_pose = *reading->odometry_pose;
    truth.timestamp_s = t;
    truth.host = host;
    truth.logger_timestamp_s = t;
    out.push_back(truth);
    absl::StrAppend(&rec.tum_ground_truth, FormatTumLine(t, *reading->true_pose), "\n");
    absl::StrAppend(&rec.tum_odometry, FormatTumLine(t, *reading->odometry_pose), "\n");
    ++rec.num_scans;
  }
  emit_odom_until(drive->duration_s() + 1e-6);
  rec.drive = *std::move(drive);
  return rec;
}

}  // namespace panoloc::hw

#include "hw/replay_scanner.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "hw/odometry_interpolation.h"

namespace panoloc::hw {

absl::Status Validate(const ReplayScannerOptions& options) {
  if (!(options.speed >= 0.0 && options.speed <= 1000.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("ReplayScannerOptions.speed must be in [0, 1000], got %g", options.speed));
  }
  return Validate(options.read);
}

ReplayScanner::ReplayScanner(ReplayScannerOptions options, ScannerClock clock)
    : options_(std::move(options)), clock_(std::move(clock)), config_(options_.recorded_config) {}

ReplayScanner::ReplayScanner(CarmenLog log, ReplayScannerOptions options, ScannerClock clock)
    : options_(std::move(options)),
      clock_(std::move(clock)),
      given_log_(std::move(log)),
      config_(options_.recorded_config) {}

absl::Status ReplayScanner::Open() {
  absl::MutexLock lock(&mu_);
  if (state_ != State::kClosed) return absl::FailedPreconditionError("replay is already open");
  if (absl::Status s = Validate(options_); !s.ok()) return s;
  absl::StatusOr<CarmenLog> read;
  const CarmenLog* log = nullptr;
  if (given_log_) {
    log = &*given_log_;
  } else {
    read = ReadCarmenLog(options_.path, options_.read);
    if (!read.ok()) {
      error_ = std::string(read.status().message());
      // A log that cannot be opened is a device that is not there.
      if (absl::IsNotFound(read.status()) || absl::IsUnavailable(read.status()) ||
          absl::IsPermissionDenied(read.status())) {
        return absl::UnavailableError(*error_);
      }
      return read.status();
    }
    log = &*read;
  }
  lasers_.clear();
  true_poses_.clear();
  for (const CarmenRecord& record : log->records) {
    if (const auto* laser = std::get_if<LaserRecord>(&record)) {
      if (!options_.kind || laser->kind == *options_.kind) lasers_.push_back(*laser);
    } else if (const auto* truth = std::get_if<TruePoseRecord>(&record)) {
      true_poses_[truth->timestamp_s] = truth->true_pose;
    }
  }
  if (lasers_.empty()) {
    error_ = "the log has no laser scans";
    return absl::FailedPreconditionError(*error_);
  }
  const std::vector<OdometryRecord> odometry = TimeOrderedOdometry(*log);
  odometry_.clear();
  odometry_.reserve(lasers_.size());
  for (const LaserRecord& laser : lasers_) odometry_.push_back(LaserOdometry(laser, odometry));
  error_.reset();
  config_ = options_.recorded_config;
  next_ = 0;
  sequence_ = 0;
  state_ = State::kOpen;
  return absl::OkStatus();
}

absl::Status ReplayScanner::Close() {
  absl::MutexLock lock(&mu_);
  state_ = State::kClosed;
  lasers_.clear();
  odometry_.clear();
  return absl::OkStatus();
}

absl::Status ReplayScanner::Start() {
  absl::MutexLock lock(&mu_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("replay is not open");
  state_ = State::kStarted;
  wall_origin_.reset();
  return absl::OkStatus();
}

absl::Status ReplayScanner::Stop() {
  absl::MutexLock lock(&mu_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("replay is not open");
  state_ = State::kOpen;
  return absl::OkStatus();
}

absl::Status ReplayScanner::Configure(const ScannerConfig& config) {
  absl::MutexLock lock(&mu_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("replay is not open");
  if (!(config.max_range_m > 0.0) || !std::isfinite(config.max_range_m)) {
    return absl::InvalidArgumentError("maximum range must be positive and finite");
  }
  if (config.sampling_rate_hz != config_.sampling_rate_hz ||
      config.mirror_speed_rpm != config_.mirror_speed_rpm) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "a recorded log cannot change its sampling rate (%g samples/s) or mirror speed (%g rpm)",
        config_.sampling_rate_hz, config_.mirror_speed_rpm));
  }
  config_.max_range_m = config.max_range_m;
  config_.laser_on = config.laser_on;
  return absl::OkStatus();
}

ScannerConfig ReplayScanner::config() const {
  absl::MutexLock lock(&mu_);
  return config_;
}

DeviceInfo ReplayScanner::device_info() const {
  absl::MutexLock lock(&mu_);
  DeviceInfo info;
  info.model = "CARMEN log replay";
  info.source = options_.path.empty() ? "in-memory log" : options_.path;
  if (!lasers_.empty()) {
    info.field_of_view_rad = lasers_.front().scan.sensor().field_of_view_rad;
    info.samples_per_revolution = lasers_.front().scan.size();
    info.max_range_m = std::min(config_.max_range_m, lasers_.front().scan.sensor().max_range_m);
  }
  return info;
}

Health ReplayScanner::health() const {
  absl::MutexLock lock(&mu_);
  if (error_) return Health{HealthState::kDown, *error_};
  if (state_ == State::kClosed) return Health{HealthState::kDown, "not open"};
  if (!options_.loop && next_ >= lasers_.size()) {
    return Health{HealthState::kDegraded, "end of log"};
  }
  if (!config_.laser_on) return Health{HealthState::kDegraded, "laser is off"};
  return Health{HealthState::kOk, ""};
}

int ReplayScanner::num_scans() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(lasers_.size());
}

absl::StatusOr<ScanReading> ReplayScanner::NextScan(absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  if (error_) return absl::UnavailableError(*error_);
  if (state_ != State::kStarted) return absl::FailedPreconditionError("replay is not started");
  if (next_ >= lasers_.size()) {
    if (!options_.loop) {
      return absl::OutOfRangeError(
          absl::StrFormat("end of log after %d scans", static_cast<int64_t>(lasers_.size())));
    }
    next_ = 0;
    wall_origin_.reset();
  }
  const LaserRecord& laser = lasers_[next_];
  if (options_.speed > 0.0) {
    const absl::Time now = clock_.now();
    if (!wall_origin_) {
      wall_origin_ = now;
      stamp_origin_s_ = laser.timestamp_s;
    }
    const absl::Time due =
        *wall_origin_ + absl::Seconds((laser.timestamp_s - stamp_origin_s_) / options_.speed);
    if (due - now > timeout) {
      clock_.sleep(timeout);
      return absl::DeadlineExceededError("no scan within the timeout");
    }
    if (due > now) clock_.sleep(due - now);
  }
  ScanReading reading;
  const core::Scan& scan = laser.scan;
  if (!config_.laser_on || config_.max_range_m < scan.sensor().max_range_m) {
    core::SensorInfo sensor = scan.sensor();
    const double max_range = std::min(sensor.max_range_m, config_.max_range_m);
    sensor.max_range_m = std::max(max_range, sensor.min_range_m + 1e-9);
    std::vector<double> ranges = scan.ranges_m();
    if (!config_.laser_on) ranges.assign(ranges.size(), sensor.max_range_m);
    absl::StatusOr<core::Scan> clipped = core::Scan::Create(
        sensor, std::move(ranges), scan.angles_rad(), scan.amplitudes(), scan.stamp_s());
    if (!clipped.ok()) return clipped.status();
    reading.scan = *std::move(clipped);
  } else {
    reading.scan = scan;
  }
  reading.sequence = sequence_++;
  reading.odometry_pose = odometry_[next_];
  if (const auto it = true_poses_.find(laser.timestamp_s); it != true_poses_.end()) {
    reading.true_pose = it->second;
  }
  reading.tv_mps = laser.tv_mps;
  reading.rv_radps = laser.rv_radps;
  ++next_;
  return reading;
}

}  // namespace panoloc::hw

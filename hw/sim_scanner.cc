#include "hw/sim_scanner.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

#include "absl/strings/str_format.h"
#include "hw/sensor_render.h"

namespace panoloc::hw {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
// Spacing of the static surface texture along a wall (roughness), metres.
constexpr double kTextureCellM = 0.01;
// Fraction of the light a specular surface passes on when it bounces the beam.
constexpr double kMirrorEfficiency = 0.9;

uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// A standard normal value that depends only on (wall, cell): the static texture of a rough wall.
double TextureNormal(int wall, int64_t cell) {
  const uint64_t h1 = SplitMix64((static_cast<uint64_t>(wall) << 40) ^ static_cast<uint64_t>(cell));
  const uint64_t h2 = SplitMix64(h1);
  const double u1 = (static_cast<double>(h1 >> 11) + 0.5) / 9007199254740992.0;
  const double u2 = static_cast<double>(h2 >> 11) / 9007199254740992.0;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(kTwoPi * u2);
}

bool InSector(double angle, double center, double width) {
  return std::abs(core::NormalizeAngle(angle - center)) <= 0.5 * width;
}

Eigen::Vector2d WallNormal(const Wall& wall) {
  const Eigen::Vector2d e = (wall.end - wall.start).normalized();
  return Eigen::Vector2d(-e.y(), e.x());
}

struct Sample {
  double range_m = 0.0;
  uint8_t amplitude = 0;
  SampleOutcome outcome = SampleOutcome::kNoTarget;
};

// One range sample of 3.2: the beam leaves `origin` along world angle `angle` and integrates over
// [angle - step/2, angle + step/2] while the mirror turns.
Sample SampleBeam(const PolygonWorld& world, const PlrfOptions& o, const Eigen::Vector2d& origin,
                  double angle, double step, double drift_m, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Sample out;
  const Eigen::Vector2d dir(std::cos(angle), std::sin(angle));
  const RayHit hit = world.Intersect(origin, dir, o.max_range_m);
  if (!hit.hit()) return out;
  const Wall& wall = world.walls()[hit.wall];

  double range = hit.range_m;
  double signal = 0.0;
  double roughness =
      wall.surface.roughness_m *
      TextureNormal(hit.wall, static_cast<int64_t>(std::floor(hit.along_m / kTextureCellM)));
  SampleOutcome outcome = SampleOutcome::kReturn;
  bool bounced = false;
  if (wall.surface.kind == SurfaceKind::kSpecular &&
      hit.cos_incidence < std::cos(o.specular_normal_cone_rad)) {
    if (uniform(rng) < o.specular_bounce_probability) {
      // Specular outlier (3.2.6): the mirror image of the beam hits another surface and the
      // sensor reads the total path, too far.
      bounced = true;
      const Eigen::Vector2d n = WallNormal(wall);
      const Eigen::Vector2d reflected = dir - 2.0 * dir.dot(n) * n;
      const RayHit second =
          world.Intersect(hit.point, reflected, o.max_range_m - hit.range_m, hit.wall);
      if (!second.hit()) return out;  // the beam is lost
      const Wall& far = world.walls()[second.wall];
      range = hit.range_m + second.range_m;
      signal = kMirrorEfficiency *
               SignalStrength(o, far.surface.reflectivity, second.cos_incidence, range);
      roughness = 0.0;
      outcome = SampleOutcome::kSpecular;
    } else {
      signal = SignalStrength(o, wall.surface.reflectivity, hit.cos_incidence, range);
    }
  } else if (wall.surface.kind == SurfaceKind::kSpecular) {
    signal = 1.0;  // the mirror reflection goes straight back: strong, saturated
  } else {
    signal = SignalStrength(o, wall.surface.reflectivity, hit.cos_incidence, range);
  }

  if (!bounced && o.mixed_pixel_probability > 0.0) {
    // Mixed pixel (3.2.6): the footprint straddles a range jump.
    const double a0 = angle - 0.5 * step;
    const double a1 = angle + 0.5 * step;
    const RayHit h0 = world.Intersect(origin, {std::cos(a0), std::sin(a0)}, o.max_range_m);
    const RayHit h1 = world.Intersect(origin, {std::cos(a1), std::sin(a1)}, o.max_range_m);
    if (h0.hit() && h1.hit() && std::abs(h0.range_m - h1.range_m) > o.mixed_pixel_min_jump_m &&
        uniform(rng) < o.mixed_pixel_probability) {
      const double w = uniform(rng);
      range = w * h0.range_m + (1.0 - w) * h1.range_m;
      const Surface& s0 = world.walls()[h0.wall].surface;
      const Surface& s1 = world.walls()[h1.wall].surface;
      signal = w * SignalStrength(o, s0.reflectivity, h0.cos_incidence, h0.range_m) +
               (1.0 - w) * SignalStrength(o, s1.reflectivity, h1.cos_incidence, h1.range_m);
      roughness = 0.0;
      outcome = SampleOutcome::kMixed;
    }
  }

  // Weak returns (3.2.6): the 8-bit amplitude tells whether a sample is too weak.
  const uint8_t amplitude = AmplitudeOf(signal);
  if (amplitude < o.min_valid_amplitude) {
    out.outcome = SampleOutcome::kTooWeak;
    return out;
  }
  if (uniform(rng) < DropoutProbability(o, signal)) {
    out.outcome = SampleOutcome::kDropout;
    return out;
  }
  // Noise (3.2.1 - 3.2.4), drift (3.2.2), reflectivity bias and its host correction (3.2.6).
  double measured = range + roughness + drift_m + RangeNoiseSigma(o, signal) * normal(rng) +
                    o.reflectivity_bias_max_m * (1.0 - std::clamp(signal, 0.0, 1.0));
  if (o.correct_reflectivity) measured -= ReflectivityBias(o, amplitude);
  if (!(measured > 0.0) || measured >= o.max_range_m) return out;
  out.range_m = measured;
  out.amplitude = amplitude;
  out.outcome = outcome;
  return out;
}

}  // namespace

absl::Status Validate(const SimScannerOptions& options) {
  if (absl::Status s = Validate(options.plrf); !s.ok()) return s;
  return Validate(options.sensor);
}

SimScanner::SimScanner(Scene scene, Drive drive, SimScannerOptions options, ScannerClock clock)
    : scene_(std::move(scene)),
      drive_(std::move(drive)),
      options_(std::move(options)),
      clock_(std::move(clock)),
      plrf_(options_.plrf) {}

absl::Status SimScanner::Open() {
  absl::MutexLock lock(&mu_);
  if (fault_) return absl::UnavailableError("scanner is down: " + *fault_);
  if (state_ != State::kClosed) return absl::FailedPreconditionError("scanner is already open");
  if (absl::Status s = Validate(options_); !s.ok()) return s;
  for (const Person& p : scene_.people) {
    if (absl::Status s = Validate(p); !s.ok()) return s;
  }
  plrf_ = options_.plrf;
  model_max_range_m_ = options_.sensor.max_range_m;
  rng_.seed(plrf_.seed);
  sequence_ = 0;
  next_scheduled_ = 0;
  next_continuous_s_ = 0.0;
  drift_m_ = 0.0;
  drift_time_s_ = 0.0;
  outcomes_.clear();
  state_ = State::kOpen;
  return absl::OkStatus();
}

absl::Status SimScanner::Close() {
  absl::MutexLock lock(&mu_);
  state_ = State::kClosed;
  return absl::OkStatus();
}

absl::Status SimScanner::Start() {
  absl::MutexLock lock(&mu_);
  if (fault_) return absl::UnavailableError("scanner is down: " + *fault_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("scanner is not open");
  state_ = State::kStarted;
  wall_origin_.reset();
  return absl::OkStatus();
}

absl::Status SimScanner::Stop() {
  absl::MutexLock lock(&mu_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("scanner is not open");
  state_ = State::kOpen;
  return absl::OkStatus();
}

absl::Status SimScanner::Configure(const ScannerConfig& config) {
  absl::MutexLock lock(&mu_);
  if (fault_) return absl::UnavailableError("scanner is down: " + *fault_);
  if (state_ == State::kClosed) return absl::FailedPreconditionError("scanner is not open");
  if (!options_.sensor.is_plrf) {
    if (!(config.max_range_m > options_.sensor.min_range_m &&
          config.max_range_m <= options_.sensor.max_range_m)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("max_range_m must be in (%g, %g] for the %s", options_.sensor.min_range_m,
                          options_.sensor.max_range_m, options_.sensor.name));
    }
    model_max_range_m_ = config.max_range_m;
    plrf_.laser_on = config.laser_on;
    return absl::OkStatus();
  }
  if (absl::Status s = Validate(config); !s.ok()) return s;
  plrf_.sampling_rate_hz = config.sampling_rate_hz;
  plrf_.mirror_speed_rpm = config.mirror_speed_rpm;
  plrf_.max_range_m = config.max_range_m;
  plrf_.laser_on = config.laser_on;
  return absl::OkStatus();
}

ScannerConfig SimScanner::config() const {
  absl::MutexLock lock(&mu_);
  if (!options_.sensor.is_plrf) {
    const SensorModel& m = options_.sensor;
    return ScannerConfig{m.num_samples * m.scan_rate_hz, 60.0 * m.scan_rate_hz, model_max_range_m_,
                         plrf_.laser_on};
  }
  return ScannerConfig{plrf_.sampling_rate_hz, plrf_.mirror_speed_rpm, plrf_.max_range_m,
                       plrf_.laser_on};
}

DeviceInfo SimScanner::device_info() const {
  absl::MutexLock lock(&mu_);
  if (!options_.sensor.is_plrf) {
    const SensorModel& m = options_.sensor;
    return DeviceInfo{"simulated " + m.description, options_.source, m.field_of_view_rad,
                      static_cast<double>(m.num_samples), model_max_range_m_};
  }
  return DeviceInfo{"simulated PLRF (AccuRange 4000-LV, chapter 3)", options_.source,
                    kTwoPi - 2.0 * plrf_.rail_shadow_width_rad,
                    NominalSamplesPerRevolution(plrf_.sampling_rate_hz, plrf_.mirror_speed_rpm),
                    plrf_.max_range_m};
}

Health SimScanner::health() const {
  absl::MutexLock lock(&mu_);
  if (fault_) return Health{HealthState::kDown, *fault_};
  if (state_ == State::kClosed) return Health{HealthState::kDown, "not open"};
  if (!plrf_.laser_on) return Health{HealthState::kDegraded, "laser is off"};
  return Health{HealthState::kOk, ""};
}

void SimScanner::InjectFault(const std::string& reason) {
  absl::MutexLock lock(&mu_);
  fault_ = reason;
}

void SimScanner::ClearFault() {
  absl::MutexLock lock(&mu_);
  fault_.reset();
}

std::vector<SampleOutcome> SimScanner::last_outcomes() const {
  absl::MutexLock lock(&mu_);
  return outcomes_;
}

absl::StatusOr<ScanReading> SimScanner::NextScan(absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  if (fault_) return absl::UnavailableError("scanner is down: " + *fault_);
  if (state_ != State::kStarted) return absl::FailedPreconditionError("scanner is not started");
  if (options_.fault_after_scans >= 0 && sequence_ >= options_.fault_after_scans) {
    fault_ = absl::StrFormat("simulated fault after %d scans: interface board not responding",
                             sequence_);
    return absl::UnavailableError("scanner is down: " + *fault_);
  }
  const bool scheduled = !drive_.scan_times_s().empty();
  if (scheduled && next_scheduled_ >= drive_.scan_times_s().size()) {
    return absl::OutOfRangeError(absl::StrFormat("the drive has no more scans (%d taken)",
                                                 static_cast<int64_t>(next_scheduled_)));
  }
  const double t0 = scheduled ? drive_.scan_times_s()[next_scheduled_] : next_continuous_s_;
  if (options_.real_time) {
    const double nominal_end = t0 + NominalPeriod();
    const absl::Time now = clock_.now();
    if (!wall_origin_) {
      wall_origin_ = now;
      sim_origin_s_ = t0;
    }
    const absl::Time due = *wall_origin_ + absl::Seconds(nominal_end - sim_origin_s_);
    if (due - now > timeout) {
      clock_.sleep(timeout);
      return absl::DeadlineExceededError("no scan within the timeout");
    }
    if (due > now) clock_.sleep(due - now);
  }
  double period = 0.0;
  absl::StatusOr<ScanReading> reading =
      options_.sensor.is_plrf ? Render(t0, &period) : RenderModel(t0, &period);
  if (!reading.ok()) return reading.status();
  if (scheduled) {
    ++next_scheduled_;
  } else {
    next_continuous_s_ = t0 + period;
  }
  reading->sequence = sequence_++;
  return reading;
}

absl::StatusOr<ScanReading> SimScanner::Render(double t0, double* period_s) {
  const PlrfOptions& o = plrf_;
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);

  // Mirror period of this revolution and the phase of the free-running sampling clock: the
  // number of samples N_nu between two index pulses (3.2.5) is the floor or ceiling of
  // rate * 60 / rpm.
  const double jitter = std::clamp(o.mirror_speed_jitter * normal(rng_), -0.2, 0.2);
  const double period = RevolutionPeriod(o.mirror_speed_rpm) * (1.0 + jitter);
  const double dt = 1.0 / o.sampling_rate_hz;
  const double delta = dt * uniform(rng_);
  const int n =
      std::clamp(static_cast<int>(std::ceil((period - delta) / dt)), 1, core::kMaxScanSamples);
  *period_s = period;

  // Laser diode drift (3.2.2): independent increments with variance matching DriftSigma(t).
  if (t0 > drift_time_s_) {
    const double var = std::pow(DriftSigma(o, t0), 2) - std::pow(DriftSigma(o, drift_time_s_), 2);
    drift_m_ += std::sqrt(std::max(0.0, var)) * normal(rng_);
    drift_time_s_ = t0;
  }

  const PolygonWorld people_world = options_.simulate_people && !scene_.people.empty()
                                        ? scene_.At(t0 + 0.5 * period)
                                        : PolygonWorld();
  const PolygonWorld& world =
      options_.simulate_people && !scene_.people.empty() ? people_world : scene_.world;

  const PlatformState start = drive_.StateAt(t0);
  const double step_true = kTwoPi * dt / period;
  const double encoder_step = kTwoPi / kPlrfEncoderCounts;
  const double phase0 = kTwoPi * delta / period;
  const double start_angle = o.index_angle_rad + std::floor(phase0 / encoder_step) * encoder_step;
  const double step_nominal = kTwoPi / n;  // (3.1)

  std::vector<double> ranges(n, o.max_range_m);
  std::vector<uint8_t> amplitudes(n, 0);
  outcomes_.assign(n, SampleOutcome::kNoTarget);
  for (int u = 0; u < n; ++u) {
    const double beam = o.index_angle_rad + phase0 + u * step_true;  // sensor frame, true
    if (!o.laser_on) {
      outcomes_[u] = SampleOutcome::kLaserOff;
      continue;
    }
    if (InSector(beam, o.rail_shadow_1_center_rad, o.rail_shadow_width_rad) ||
        InSector(beam, o.rail_shadow_2_center_rad, o.rail_shadow_width_rad)) {
      outcomes_[u] = SampleOutcome::kRailShadow;
      continue;
    }
    const core::Pose2 pose =
        o.motion_distortion ? drive_.StateAt(t0 + delta + u * dt).true_pose : start.true_pose;
    const Sample s =
        SampleBeam(world, o, pose.translation(), pose.phi() + beam, step_true, drift_m_, rng_);
    outcomes_[u] = s.outcome;
    if (s.amplitude > 0) {
      ranges[u] = s.range_m;
      amplitudes[u] = s.amplitude;
    }
  }

  core::SensorInfo sensor;
  sensor.field_of_view_rad = kTwoPi;
  sensor.angular_resolution_rad = step_nominal;
  sensor.max_range_m = o.max_range_m;
  absl::StatusOr<core::Scan> scan = core::Scan::CreateUniform(
      sensor, std::move(ranges), start_angle, step_nominal, std::move(amplitudes), t0);
  if (!scan.ok()) return scan.status();
  ScanReading reading;
  reading.scan = *std::move(scan);
  reading.odometry_pose = start.odometry_pose;
  reading.true_pose = start.true_pose;
  reading.tv_mps = start.tv_mps;
  reading.rv_radps = start.rv_radps;
  return reading;
}

double SimScanner::NominalPeriod() const {
  return options_.sensor.is_plrf ? RevolutionPeriod(plrf_.mirror_speed_rpm)
                                 : 1.0 / options_.sensor.scan_rate_hz;
}

absl::StatusOr<ScanReading> SimScanner::RenderModel(double t0, double* period_s) {
  *period_s = NominalPeriod();
  const bool people = options_.simulate_people && !scene_.people.empty();
  const PolygonWorld people_world = people ? scene_.At(t0 + 0.5 * *period_s) : PolygonWorld();
  absl::StatusOr<core::Scan> scan = RenderSensorScan(
      options_.sensor, people ? people_world : scene_.world, drive_, t0, model_max_range_m_,
      plrf_.laser_on, plrf_.motion_distortion, rng_, &outcomes_);
  if (!scan.ok()) return scan.status();
  const PlatformState start = drive_.StateAt(t0);
  ScanReading reading;
  reading.scan = *std::move(scan);
  reading.odometry_pose = start.odometry_pose;
  reading.true_pose = start.true_pose;
  reading.tv_mps = start.tv_mps;
  reading.rv_radps = start.rv_radps;
  return reading;
}

}  // namespace panoloc::hw

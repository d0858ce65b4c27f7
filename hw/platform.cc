#include "hw/platform.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <utility>

#include "absl/strings/str_format.h"

namespace panoloc::hw {
namespace {

constexpr double kMaxDriveDurationS = 3600.0;

// Integrates a motion of constant velocities over dt exactly (a circular arc).
void Integrate(double v, double w, double dt, double* x, double* y, double* theta) {
  if (std::abs(w) < 1e-12) {
    *x += v * dt * std::cos(*theta);
    *y += v * dt * std::sin(*theta);
  } else {
    *x += v / w * (std::sin(*theta + w * dt) - std::sin(*theta));
    *y -= v / w * (std::cos(*theta + w * dt) - std::cos(*theta));
  }
  *theta += w * dt;
}

class Simulator {
 public:
  Simulator(const Path& path, const DifferentialDriveOptions& options)
      : options_(options), rng_(options.seed) {
    x_ = ox_ = path.start.x();
    y_ = oy_ = path.start.y();
    theta_ = otheta_ = path.start.phi();
    Record(0.0, 0.0);
  }

  // Moves with constant (v, w) for `duration` seconds.
  absl::Status Advance(double v, double w, double duration, int line) {
    if (!(duration >= 0.0) || t_ + duration > kMaxDriveDurationS) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "line %d: the drive would last longer than %g s", line, kMaxDriveDurationS));
    }
    const int n = static_cast<int>(std::ceil(duration / options_.control_period_s - 1e-9));
    if (n <= 0) return absl::OkStatus();
    const double dt = duration / n;
    const double half_base = options_.wheel_base_m / 2.0;
    std::normal_distribution<double> normal(0.0, 1.0);
    for (int i = 0; i < n; ++i) {
      const double t_end = t_ + dt;
      Periodic(t_end);
      Integrate(v, w, dt, &x_, &y_, &theta_);
      // Odometry (7.1): wheel encoder distances with systematic and random error.
      const double dl = (v - w * half_base) * dt;
      const double dr = (v + w * half_base) * dt;
      const double k = options_.wheel_slip_sigma_m_per_sqrt_m;
      const double dl_m =
          dl * (1.0 + options_.left_wheel_scale_error) + k * std::sqrt(std::abs(dl)) * normal(rng_);
      const double dr_m = dr * (1.0 + options_.right_wheel_scale_error) +
                          k * std::sqrt(std::abs(dr)) * normal(rng_);
      const double dtheta =
          (dr_m - dl_m) / (options_.wheel_base_m * (1.0 + options_.wheel_base_error)) +
          options_.turn_slip_sigma_rad_per_sqrt_rad * std::sqrt(std::abs(w * dt)) * normal(rng_);
      const double ds = 0.5 * (dl_m + dr_m);
      ox_ += ds * std::cos(otheta_ + 0.5 * dtheta);
      oy_ += ds * std::sin(otheta_ + 0.5 * dtheta);
      otheta_ += dtheta;
      t_ = t_end;
      Record(v, w);
    }
    return absl::OkStatus();
  }

  void SetScanInterval(double interval) {
    interval_ = interval;
    next_periodic_ = t_;
    Periodic(t_);
  }
  void AddScan(double t) { scans_.push_back(t); }
  double t() const { return t_; }

  Drive Finish() {
    Periodic(t_);
    std::sort(scans_.begin(), scans_.end());
    scans_.erase(std::unique(scans_.begin(), scans_.end(),
                             [](double a, double b) { return std::abs(a - b) < 1e-9; }),
                 scans_.end());
    return Drive(std::move(states_), std::move(scans_), options_.control_period_s);
  }

 private:
  void Periodic(double t_end) {
    if (interval_ <= 0.0) return;
    while (next_periodic_ <= t_end + 1e-9) {
      scans_.push_back(next_periodic_);
      next_periodic_ += interval_;
    }
  }
  void Record(double v, double w) {
    states_.push_back(
        PlatformState{t_, core::Pose2(x_, y_, theta_), core::Pose2(ox_, oy_, otheta_), v, w});
  }

  const DifferentialDriveOptions options_;
  std::mt19937_64 rng_;
  double t_ = 0.0;
  double x_, y_, theta_;
  double ox_, oy_, otheta_;
  double interval_ = 0.0;
  double next_periodic_ = 0.0;
  std::vector<PlatformState> states_;
  std::vector<double> scans_;
};

absl::Status Bad(const PathCommand& c, const char* what, double value) {
  return absl::InvalidArgumentError(absl::StrFormat("line %d: %s, got %g", c.line, what, value));
}

}  // namespace

absl::Status Validate(const DifferentialDriveOptions& o) {
  if (!(o.wheel_base_m > 0.0 && o.wheel_base_m < 10.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "DifferentialDriveOptions.wheel_base_m must be in (0, 10), got %g", o.wheel_base_m));
  }
  if (!(o.control_period_s >= 1e-4 && o.control_period_s <= 0.1)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("DifferentialDriveOptions.control_period_s must be in [1e-4, 0.1], got %g",
                        o.control_period_s));
  }
  for (const auto& [name, value] : {std::pair{"left_wheel_scale_error", o.left_wheel_scale_error},
                                    std::pair{"right_wheel_scale_error", o.right_wheel_scale_error},
                                    std::pair{"wheel_base_error", o.wheel_base_error}}) {
    if (!(std::abs(value) <= 0.1)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "DifferentialDriveOptions.%s must be in [-0.1, 0.1], got %g", name, value));
    }
  }
  if (!(o.wheel_slip_sigma_m_per_sqrt_m >= 0.0 && o.wheel_slip_sigma_m_per_sqrt_m <= 1.0) ||
      !(o.turn_slip_sigma_rad_per_sqrt_rad >= 0.0 && o.turn_slip_sigma_rad_per_sqrt_rad <= 1.0)) {
    return absl::InvalidArgumentError("DifferentialDriveOptions slip sigmas must be in [0, 1]");
  }
  return absl::OkStatus();
}

Drive::Drive(std::vector<PlatformState> states, std::vector<double> scan_times_s, double period_s)
    : states_(std::move(states)), scan_times_s_(std::move(scan_times_s)), period_s_(period_s) {}

Drive Drive::Standing(const core::Pose2& pose, double duration_s, double scan_interval_s) {
  std::vector<PlatformState> states = {PlatformState{0.0, pose, pose, 0.0, 0.0},
                                       PlatformState{duration_s, pose, pose, 0.0, 0.0}};
  std::vector<double> scans;
  if (scan_interval_s > 0.0) {
    for (double t = 0.0; t <= duration_s + 1e-9; t += scan_interval_s) scans.push_back(t);
  }
  return Drive(std::move(states), std::move(scans), duration_s);
}

double Drive::path_length_m() const {
  double length = 0.0;
  for (size_t i = 1; i < states_.size(); ++i) {
    length += (states_[i].true_pose.translation() - states_[i - 1].true_pose.translation()).norm();
  }
  return length;
}

PlatformState Drive::StateAt(double t_s) const {
  if (states_.empty()) return PlatformState{t_s, {}, {}, 0.0, 0.0};
  if (t_s <= states_.front().stamp_s) return states_.front();
  if (t_s >= states_.back().stamp_s) {
    PlatformState last = states_.back();
    last.stamp_s = t_s;
    last.tv_mps = last.rv_radps = 0.0;
    return last;
  }
  const auto it = std::upper_bound(states_.begin(), states_.end(), t_s,
                                   [](double t, const PlatformState& s) { return t < s.stamp_s; });
  const PlatformState& b = *it;
  const PlatformState& a = *(it - 1);
  const double span = b.stamp_s - a.stamp_s;
  const double f = span > 0.0 ? (t_s - a.stamp_s) / span : 0.0;
  auto lerp = [f](const core::Pose2& p, const core::Pose2& q) {
    const double dphi = core::NormalizeAngle(q.phi() - p.phi());
    return core::Pose2(p.translation() + f * (q.translation() - p.translation()),
                       p.phi() + f * dphi);
  };
  // The velocities of a step are recorded at its end.
  return PlatformState{t_s, lerp(a.true_pose, b.true_pose), lerp(a.odometry_pose, b.odometry_pose),
                       b.tv_mps, b.rv_radps};
}

absl::StatusOr<Drive> SimulateDrive(const Path& path, const DifferentialDriveOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  Simulator sim(path, options);
  double v_max = 0.4;                              // m/s
  double w_max = 45.0 * std::numbers::pi / 180.0;  // rad/s
  double dwell = 0.5;
  for (const PathCommand& c : path.commands) {
    if (!std::isfinite(c.a) || !std::isfinite(c.b)) return Bad(c, "parameters must be finite", c.a);
    absl::Status status;
    switch (c.type) {
      case PathCommand::Type::kSpeed:
        if (!(c.a > 0.0 && c.a <= 5.0)) return Bad(c, "speed must be in (0, 5] m/s", c.a);
        if (!(c.b > 0.0 && c.b <= 2.0 * std::numbers::pi)) {
          return Bad(c, "rotational speed must be in (0, 360] deg/s",
                     c.b * 180.0 / std::numbers::pi);
        }
        v_max = c.a;
        w_max = c.b;
        break;
      case PathCommand::Type::kScanInterval:
        if (!(c.a >= 0.0)) return Bad(c, "scan interval must be >= 0 s", c.a);
        sim.SetScanInterval(c.a);
        break;
      case PathCommand::Type::kScanDwell:
        if (!(c.a > 0.0)) return Bad(c, "scan dwell must be > 0 s", c.a);
        dwell = c.a;
        break;
      case PathCommand::Type::kForward:
        status = sim.Advance(c.a >= 0.0 ? v_max : -v_max, 0.0, std::abs(c.a) / v_max, c.line);
        break;
      case PathCommand::Type::kTurn:
        status = sim.Advance(0.0, c.a >= 0.0 ? w_max : -w_max, std::abs(c.a) / w_max, c.line);
        break;
      case PathCommand::Type::kArc: {
        if (!(c.a > 0.0)) return Bad(c, "arc radius must be > 0 m", c.a);
        const double v = std::min(v_max, w_max * c.a);
        const double w = (c.b >= 0.0 ? 1.0 : -1.0) * v / c.a;
        status = sim.Advance(v, w, std::abs(c.b) / std::abs(w), c.line);
        break;
      }
      case PathCommand::Type::kWait:
        if (!(c.a >= 0.0)) return Bad(c, "wait must be >= 0 s", c.a);
        status = sim.Advance(0.0, 0.0, c.a, c.line);
        break;
      case PathCommand::Type::kScan: {
        if (!(c.a >= 1.0 && c.a <= 100000.0)) return Bad(c, "scan count must be >= 1", c.a);
        const int count = static_cast<int>(c.a);
        for (int i = 0; i < count && status.ok(); ++i) {
          sim.AddScan(sim.t());
          status = sim.Advance(0.0, 0.0, dwell, c.line);
        }
        break;
      }
    }
    if (!status.ok()) return status;
  }
  return sim.Finish();
}

}  // namespace panoloc::hw

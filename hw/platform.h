#ifndef PANOLOC_HW_PLATFORM_H_
#define PANOLOC_HW_PLATFORM_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose2.h"

// A differential-drive platform like MARVIN's LABMATE base (7.1) that follows a scripted path,
// with its true pose and an odometry that integrates wheel encoders with systematic and random
// error.

namespace panoloc::hw {

// One step of a scripted path. The parameters are those of the path text format (scenario.h).
struct PathCommand {
  enum class Type : int {
    kSpeed = 0,         // a = translational speed m/s (> 0), b = rotational speed rad/s (> 0)
    kScanInterval = 1,  // a = seconds between periodic scans while driving (0 = none)
    kScanDwell = 2,     // a = seconds the platform stands per explicit scan (> 0)
    kForward = 3,       // a = metres (negative: backwards)
    kTurn = 4,          // a = radians, counter-clockwise positive, on the spot
    kArc = 5,           // a = radius m (> 0), b = radians turned (positive: to the left)
    kWait = 6,          // a = seconds standing
    kScan = 7,          // a = number of scans taken standing, one per dwell
  };
  Type type = Type::kWait;
  double a = 0.0;
  double b = 0.0;
  int line = 0;  // line in the path file, 0 when built in code
};

struct Path {
  core::Pose2 start;  // T_world_robot at t = 0
  std::vector<PathCommand> commands;
};

struct DifferentialDriveOptions {
  // Distance between the driven wheels, metres, > 0. LABMATE is about 0.4 m.
  double wheel_base_m = 0.40;
  // Integration step of the platform and odometry, seconds, in [1e-4, 0.1].
  double control_period_s = 0.01;
  // Systematic odometry errors (7.1): relative error of each wheel's believed circumference
  // (dimensionless, in [-0.1, 0.1]) and of the believed wheel base. Defaults give a few decimetres
  // and about 10 degrees after the 26 m C-shaped drive, as MARVIN's odometry (7.8, 7.12).
  double left_wheel_scale_error = 0.0005;
  double right_wheel_scale_error = -0.0005;
  double wheel_base_error = 0.01;
  // Random wheel slip: each wheel's distance gets noise of this standard deviation per sqrt(metre)
  // travelled by the wheel, m / sqrt(m), >= 0.
  double wheel_slip_sigma_m_per_sqrt_m = 0.002;
  // Extra heading slip on curved paths and turns, rad per sqrt(rad) turned, >= 0.
  double turn_slip_sigma_rad_per_sqrt_rad = 0.01;
  // Seed of the odometry noise.
  uint64_t seed = 1;
};

absl::Status Validate(const DifferentialDriveOptions& options);

// The platform at one instant.
struct PlatformState {
  double stamp_s = 0.0;
  core::Pose2 true_pose;      // T_world_robot
  core::Pose2 odometry_pose;  // odometry's estimate, starting at the true start pose
  double tv_mps = 0.0;        // commanded = true velocities
  double rv_radps = 0.0;
};

// A simulated drive: the platform state every control period, and when scans are taken.
class Drive {
 public:
  Drive() = default;
  Drive(std::vector<PlatformState> states, std::vector<double> scan_times_s, double period_s);

  // A platform standing at `pose` for `duration_s`, with scans every `scan_interval_s`.
  static Drive Standing(const core::Pose2& pose, double duration_s, double scan_interval_s);

  const std::vector<PlatformState>& states() const { return states_; }
  const std::vector<double>& scan_times_s() const { return scan_times_s_; }
  double duration_s() const { return states_.empty() ? 0.0 : states_.back().stamp_s; }
  // Distance driven by the true platform, metres.
  double path_length_m() const;

  // Interpolated state at time t (held at the ends).
  PlatformState StateAt(double t_s) const;

 private:
  std::vector<PlatformState> states_;
  std::vector<double> scan_times_s_;
  double period_s_ = 0.01;
};

// Drives `path`: the true platform executes every command exactly at the commanded speeds; the
// odometry integrates wheel encoder distances with the options' errors (seeded). InvalidArgument
// for bad options or a command with bad parameters (naming its line), or a drive longer than a day.
absl::StatusOr<Drive> SimulateDrive(const Path& path, const DifferentialDriveOptions& options);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_PLATFORM_H_

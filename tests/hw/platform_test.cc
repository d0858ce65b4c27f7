#include "hw/platform.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "hw/scenario.h"

namespace panoloc::hw {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

DifferentialDriveOptions PerfectOdometry() {
  DifferentialDriveOptions o;
  o.left_wheel_scale_error = o.right_wheel_scale_error = o.wheel_base_error = 0.0;
  o.wheel_slip_sigma_m_per_sqrt_m = o.turn_slip_sigma_rad_per_sqrt_rad = 0.0;
  return o;
}

TEST(PlatformTest, DefaultsPinned) {
  const DifferentialDriveOptions o;
  EXPECT_EQ(o.wheel_base_m, 0.40);
  EXPECT_EQ(o.control_period_s, 0.01);
  EXPECT_TRUE(Validate(o).ok());
  DifferentialDriveOptions bad;
  bad.wheel_base_error = 0.5;
  EXPECT_FALSE(Validate(bad).ok());
}

TEST(PlatformTest, SquareReturnsToStartAndPerfectOdometryIsTruth) {
  absl::StatusOr<Path> path = ParsePath(
      "start 1 2 30\nspeed 0.5 90\nscan_interval 1\n"
      "forward 2\nturn 90\nforward 2\nturn 90\nforward 2\nturn 90\nforward 2\nturn 90\n");
  ASSERT_TRUE(path.ok()) << path.status();
  absl::StatusOr<Drive> drive = SimulateDrive(*path, PerfectOdometry());
  ASSERT_TRUE(drive.ok()) << drive.status();
  const PlatformState end = drive->states().back();
  EXPECT_NEAR(end.true_pose.x(), 1.0, 1e-9);
  EXPECT_NEAR(end.true_pose.y(), 2.0, 1e-9);
  EXPECT_NEAR(core::NormalizeAngle(end.true_pose.phi() - 30.0 * kDeg), 0.0, 1e-9);
  EXPECT_NEAR(drive->path_length_m(), 8.0, 1e-6);
  EXPECT_NEAR(drive->duration_s(), 16.0 + 4.0, 1e-6);
  EXPECT_EQ(drive->scan_times_s().size(), 21u);  // t = 0 .. 20
  for (const PlatformState& s : drive->states()) {
    EXPECT_NEAR((s.odometry_pose.translation() - s.true_pose.translation()).norm(), 0.0, 1e-9);
  }
  // Interpolation halfway along the first leg.
  const PlatformState mid = drive->StateAt(2.0);
  EXPECT_NEAR(mid.true_pose.x(), 1.0 + std::cos(30.0 * kDeg), 1e-9);
  EXPECT_NEAR(mid.tv_mps, 0.5, 1e-12);
}

TEST(PlatformTest, OdometryDriftsLikeLabmateOnTheCDrive) {
  absl::StatusOr<ScenarioSpec> spec = BuiltinScenario("lab_c_drive");
  ASSERT_TRUE(spec.ok());
  absl::StatusOr<Path> path = ParsePath(spec->path_text);
  ASSERT_TRUE(path.ok());
  absl::StatusOr<Drive> drive = SimulateDrive(*path, DifferentialDriveOptions{});
  ASSERT_TRUE(drive.ok());
  const PlatformState end = drive->states().back();
  // The true platform returns to the zero position (7.2.2) after about 26 m ...
  EXPECT_NEAR(drive->path_length_m(), 26.0, 0.1);
  EXPECT_NEAR(end.true_pose.x(), 2.0, 1e-6);
  EXPECT_NEAR(end.true_pose.y(), 5.0, 1e-6);
  EXPECT_NEAR(core::NormalizeAngle(end.true_pose.phi() - 90.0 * kDeg), 0.0, 1e-6);
  // ... while odometry is off by decimetres and degrees (7.8: 0.33 m, 8.6 deg).
  const core::Pose2 error = core::Pose2::Between(end.true_pose, end.odometry_pose);
  EXPECT_GT(error.translation().norm(), 0.05) << error;
  EXPECT_LT(error.translation().norm(), 1.0) << error;
  EXPECT_GT(std::abs(error.phi()), 2.0 * kDeg) << error;
  EXPECT_LT(std::abs(error.phi()), 20.0 * kDeg) << error;
  // Seeded.
  DifferentialDriveOptions other;
  other.seed = 2;
  absl::StatusOr<Drive> again = SimulateDrive(*path, DifferentialDriveOptions{});
  absl::StatusOr<Drive> different = SimulateDrive(*path, other);
  EXPECT_EQ(again->states().back().odometry_pose.x(), end.odometry_pose.x());
  EXPECT_NE(different->states().back().odometry_pose.x(), end.odometry_pose.x());
}

TEST(PlatformTest, BadCommandNamesItsLine) {
  Path path;
  path.commands.push_back({PathCommand::Type::kArc, -1.0, 1.0, 7});
  absl::StatusOr<Drive> drive = SimulateDrive(path, DifferentialDriveOptions{});
  EXPECT_TRUE(absl::IsInvalidArgument(drive.status()));
  EXPECT_NE(drive.status().message().find("line 7"), absl::string_view::npos);
}

}  // namespace
}  // namespace panoloc::hw

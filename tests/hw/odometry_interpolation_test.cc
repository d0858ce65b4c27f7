#include "hw/odometry_interpolation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "hw/carmen_log.h"
#include "hw/replay_scanner.h"

namespace panoloc::hw {
namespace {

constexpr double kTol = 1e-12;
constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;

OdometryRecord Odom(double stamp_s, double x, double y, double theta) {
  OdometryRecord r;
  r.pose = core::Pose2(x, y, theta);
  r.timestamp_s = stamp_s;
  r.logger_timestamp_s = stamp_s;
  return r;
}

void ExpectPose(const std::optional<core::Pose2>& actual, double x, double y, double theta) {
  ASSERT_TRUE(actual.has_value());
  EXPECT_NEAR(actual->x(), x, kTol) << actual->DebugString();
  EXPECT_NEAR(actual->y(), y, kTol) << actual->DebugString();
  EXPECT_NEAR(core::NormalizeAngle(actual->phi() - theta), 0.0, kTol) << actual->DebugString();
}

// ODOM at 10 Hz from t = 100 s: driving along x at 1 m/s while turning at 0.5 rad/s.
std::vector<OdometryRecord> Track() {
  std::vector<OdometryRecord> track;
  for (int i = 0; i <= 10; ++i) {
    track.push_back(Odom(100.0 + 0.1 * i, 0.1 * i, -0.02 * i, 0.05 * i));
  }
  return track;
}

TEST(OdometryInterpolationTest, InterpolatesLinearlyBetweenTheTwoRecordsAroundTheStamp) {
  const std::vector<OdometryRecord> track = Track();
  ASSERT_TRUE(IsTimeOrdered(track));
  // 100.43 s: 30 % of the way from the record at 100.4 s to the one at 100.5 s.
  ExpectPose(InterpolateOdometry(track, 100.43), 0.43, -0.086, 0.215);
  ExpectPose(InterpolateOdometry(track, 100.05), 0.05, -0.01, 0.025);
  // A stamp on a record gives that record's pose exactly.
  const std::optional<core::Pose2> on = InterpolateOdometry(track, track[4].timestamp_s);
  ASSERT_TRUE(on.has_value());
  EXPECT_EQ(on->x(), track[4].pose.x());
  EXPECT_EQ(on->phi(), track[4].pose.phi());
}

TEST(OdometryInterpolationTest, TheEndsAreIncludedAndNothingIsExtrapolated) {
  const std::vector<OdometryRecord> track = Track();
  ExpectPose(InterpolateOdometry(track, track.front().timestamp_s), 0.0, 0.0, 0.0);
  ExpectPose(InterpolateOdometry(track, track.back().timestamp_s), 1.0, -0.2, 0.5);
  EXPECT_FALSE(InterpolateOdometry(track, 99.999).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, 101.001).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, 50.0).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, 1e9).has_value());
  EXPECT_FALSE(InterpolateOdometry({}, 100.0).has_value());
  // One record: only its own stamp.
  const std::vector<OdometryRecord> one = {Odom(5.0, 1.0, 2.0, 0.5)};
  ExpectPose(InterpolateOdometry(one, 5.0), 1.0, 2.0, 0.5);
  EXPECT_FALSE(InterpolateOdometry(one, 5.01).has_value());
}

TEST(OdometryInterpolationTest, NothingAcrossAGapInTheOdometry) {
  // 0.1 s apart, then a 0.8 s dropout.
  const std::vector<OdometryRecord> track = {Odom(10.0, 0, 0, 0), Odom(10.1, 0.1, 0, 0),
                                             Odom(10.9, 0.9, 0, 0), Odom(11.0, 1.0, 0, 0)};
  ExpectPose(InterpolateOdometry(track, 10.05), 0.05, 0.0, 0.0);
  EXPECT_FALSE(InterpolateOdometry(track, 10.5).has_value());
  ExpectPose(InterpolateOdometry(track, 10.5, 1.0), 0.5, 0.0, 0.0);
  ExpectPose(InterpolateOdometry(track, 10.95), 0.95, 0.0, 0.0);
  // The records themselves are still known exactly.
  ExpectPose(InterpolateOdometry(track, 10.9), 0.9, 0.0, 0.0);
  // A maximum gap that is not positive allows nothing.
  EXPECT_FALSE(InterpolateOdometry(track, 10.05, 0.0).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, 10.05, std::nan("")).has_value());
}

TEST(OdometryInterpolationTest, TheHeadingFollowsTheShorterArcAcrossPlusMinusPi) {
  const std::vector<OdometryRecord> left = {Odom(1.0, 0, 0, 179.0 * kDeg),
                                            Odom(1.2, 0, 0, -179.0 * kDeg)};
  ExpectPose(InterpolateOdometry(left, 1.1), 0.0, 0.0, kPi);  // 180 degrees, not 0
  ExpectPose(InterpolateOdometry(left, 1.05), 0.0, 0.0, 179.5 * kDeg);
  ExpectPose(InterpolateOdometry(left, 1.15), 0.0, 0.0, -179.5 * kDeg);
  const std::optional<core::Pose2> wrapped = InterpolateOdometry(left, 1.15);
  ASSERT_TRUE(wrapped.has_value());
  EXPECT_GE(wrapped->phi(), -kPi);
  EXPECT_LT(wrapped->phi(), kPi);
  // The other way round, and across 0 (no wrap).
  const std::vector<OdometryRecord> right = {Odom(1.0, 0, 0, -170.0 * kDeg),
                                             Odom(1.2, 0, 0, 170.0 * kDeg)};
  ExpectPose(InterpolateOdometry(right, 1.05), 0.0, 0.0, -175.0 * kDeg);
  const std::vector<OdometryRecord> zero = {Odom(1.0, 0, 0, -10.0 * kDeg),
                                            Odom(1.2, 0, 0, 10.0 * kDeg)};
  ExpectPose(InterpolateOdometry(zero, 1.15), 0.0, 0.0, 5.0 * kDeg);
}

TEST(OdometryInterpolationTest, AJumpBetweenTwoRecordsIsInterpolatedLikeAnyMotion) {
  // Wheel slip: 1 m within one 0.1 s step.
  const std::vector<OdometryRecord> track = {Odom(20.0, 0.0, 0.0, 0.0), Odom(20.1, 0.01, 0.0, 0.0),
                                             Odom(20.2, 1.01, 0.0, 0.3), Odom(20.3, 1.02, 0, 0.3)};
  ExpectPose(InterpolateOdometry(track, 20.15), 0.51, 0.0, 0.15);
  ExpectPose(InterpolateOdometry(track, 20.25), 1.015, 0.0, 0.3);
  for (double t = 20.0; t <= 20.3; t += 0.007) {
    const std::optional<core::Pose2> p = InterpolateOdometry(track, t);
    ASSERT_TRUE(p.has_value()) << t;
    EXPECT_TRUE(std::isfinite(p->x()) && std::isfinite(p->phi())) << t;
    EXPECT_GE(p->x(), 0.0);
    EXPECT_LE(p->x(), 1.02);
  }
}

TEST(OdometryInterpolationTest, MissingOrNonMonotonicStampsGiveNoOdometry) {
  const std::vector<OdometryRecord> track = Track();
  // A laser line without a stamp.
  EXPECT_FALSE(InterpolateOdometry(track, 0.0).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, -1.0).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, std::nan("")).has_value());
  EXPECT_FALSE(InterpolateOdometry(track, INFINITY).has_value());
  // ODOM lines without stamps, or going backwards, are no track to search.
  std::vector<OdometryRecord> unstamped = track;
  unstamped[5].timestamp_s = 0.0;
  EXPECT_FALSE(IsTimeOrdered(unstamped));
  EXPECT_FALSE(InterpolateOdometry(unstamped, 100.45).has_value());
  EXPECT_FALSE(InterpolateOdometry(unstamped, 100.55).has_value());
  std::vector<OdometryRecord> backwards = track;
  backwards[6].timestamp_s = 100.35;  // between records 3 and 4
  EXPECT_FALSE(IsTimeOrdered(backwards));
  // Where the search meets the inversion there is no answer rather than a made-up one.
  EXPECT_FALSE(InterpolateOdometry(backwards, 100.55).has_value());
  // Equal stamps are in order; the stamp itself gives the later record.
  std::vector<OdometryRecord> repeated = track;
  repeated[3].timestamp_s = repeated[2].timestamp_s;
  EXPECT_TRUE(IsTimeOrdered(repeated));
  ExpectPose(InterpolateOdometry(repeated, repeated[2].timestamp_s), 0.3, -0.06, 0.15);
  EXPECT_TRUE(IsTimeOrdered({}));
}

// A RAWLASER1 line (no odometry fields) of 3 beams at `stamp`.
std::string RawLaserLine(double stamp) {
  return absl::StrCat("RAWLASER1 0 -1.5708 3.14159 1.5708 20 0.01 0 3 1.5 2.5 3.5 0 ", stamp,
                      " h ", stamp);
}

std::string OdomLine(double stamp, double x, double y, double theta) {
  return absl::StrCat("ODOM ", x, " ", y, " ", theta, " 0 0 0 ", stamp, " h ", stamp);
}

constexpr char kFlaserAt1025[] =
    "FLASER 3 1.5 2.5 3.5 7.0 8.0 0.5 7.0 8.0 0.5 1002.5 h 1002.5";

std::string RawLog() {
  return absl::StrCat(OdomLine(1000.0, 0.0, 0.0, 0.0), "\n",  //
                      RawLaserLine(999.5), "\n",              // before the odometry
                      RawLaserLine(1000.25), "\n",            //
                      OdomLine(1000.5, 1.0, 0.5, 1.0), "\n",  //
                      RawLaserLine(1000.5), "\n",             // on an ODOM line
                      OdomLine(1001.0, 2.0, 1.0, 1.5), "\n",  //
                      RawLaserLine(1000.75), "\n",            // logged late, still bracketed
                      RawLaserLine(1002.0), "\n");            // after the odometry
}

TEST(OdometryInterpolationTest, RawLaserLinesGetOdometryFromTheOdomLinesOfTheirLog) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(RawLog());
  ASSERT_TRUE(log.ok()) << log.status();
  const std::vector<OdometryRecord> odometry = TimeOrderedOdometry(*log);
  ASSERT_EQ(odometry.size(), 3u);
  const std::vector<const LaserRecord*> lasers = log->RecordsOf<LaserRecord>();
  ASSERT_EQ(lasers.size(), 5u);
  ASSERT_FALSE(LogsOdometry(lasers[0]->kind));
  EXPECT_FALSE(LaserOdometry(*lasers[0], odometry).has_value());
  ExpectPose(LaserOdometry(*lasers[1], odometry), 0.5, 0.25, 0.5);
  ExpectPose(LaserOdometry(*lasers[2], odometry), 1.0, 0.5, 1.0);
  ExpectPose(LaserOdometry(*lasers[3], odometry), 1.5, 0.75, 1.25);
  EXPECT_FALSE(LaserOdometry(*lasers[4], odometry).has_value());
  // Without ODOM lines there is none.
  EXPECT_FALSE(LaserOdometry(*lasers[1], {}).has_value());
}

TEST(OdometryInterpolationTest, LaserLinesWithTheirOwnOdometryKeepIt) {
  // The Radish "corrected" FLASER lines log the (corrected) pose themselves; ODOM lines around
  // them change nothing.
  absl::StatusOr<CarmenLog> log =
      ParseCarmenLog(absl::StrCat(OdomLine(1002.0, 0, 0, 0), "\n", kFlaserAt1025, "\n",
                                  OdomLine(1003.0, 1, 1, 1), "\n"));
  ASSERT_TRUE(log.ok()) << log.status();
  const LaserRecord& laser = *log->RecordsOf<LaserRecord>().front();
  ASSERT_TRUE(LogsOdometry(laser.kind));
  ExpectPose(LaserOdometry(laser, TimeOrderedOdometry(*log)), 7.0, 8.0, 0.5);
  for (LaserKind kind : {LaserKind::kFlaser, LaserKind::kRlaser, LaserKind::kRobotLaser1,
                         LaserKind::kRobotLaser2}) {
    EXPECT_TRUE(LogsOdometry(kind)) << LaserKindName(kind);
  }
  for (LaserKind kind : {LaserKind::kRawLaser1, LaserKind::kRawLaser2, LaserKind::kRawLaser3,
                         LaserKind::kRawLaser4}) {
    EXPECT_FALSE(LogsOdometry(kind)) << LaserKindName(kind);
  }
}

TEST(OdometryInterpolationTest, ALogWhoseOdomStampsGoBackwardsGivesNoOdometry) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(
      absl::StrCat(OdomLine(1000.0, 0, 0, 0), "\n", OdomLine(1001.0, 1, 0, 0), "\n",
                   OdomLine(1000.5, 5, 5, 0), "\n", RawLaserLine(1000.25), "\n",
                   OdomLine(1002.0, 2, 0, 0), "\n"));
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_TRUE(TimeOrderedOdometry(*log).empty());
  EXPECT_FALSE(
      LaserOdometry(*log->RecordsOf<LaserRecord>().front(), TimeOrderedOdometry(*log)).has_value());
}

TEST(OdometryInterpolationTest, ReplayScannerReportsTheInterpolatedOdometry) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(RawLog());
  ASSERT_TRUE(log.ok()) << log.status();
  ReplayScannerOptions options;
  options.speed = 0.0;
  ReplayScanner replay(*log, options);
  ASSERT_TRUE(replay.Open().ok());
  ASSERT_TRUE(replay.Start().ok());
  std::vector<std::optional<core::Pose2>> odometry;
  for (int i = 0; i < 5; ++i) {
    absl::StatusOr<ScanReading> r = replay.NextScan(absl::ZeroDuration());
    ASSERT_TRUE(r.ok()) << r.status();
    odometry.push_back(r->odometry_pose);
  }
  EXPECT_FALSE(odometry[0].has_value());
  ExpectPose(odometry[1], 0.5, 0.25, 0.5);
  ExpectPose(odometry[2], 1.0, 0.5, 1.0);
  ExpectPose(odometry[3], 1.5, 0.75, 1.25);
  EXPECT_FALSE(odometry[4].has_value());

  // A FLASER log plays the lines' own odometry, as before.
  absl::StatusOr<CarmenLog> flaser = ParseCarmenLog(
      absl::StrCat(OdomLine(1002.0, 0, 0, 0), "\n", kFlaserAt1025, "\n"));
  ASSERT_TRUE(flaser.ok()) << flaser.status();
  ReplayScanner old(*flaser, options);
  ASSERT_TRUE(old.Open().ok());
  ASSERT_TRUE(old.Start().ok());
  absl::StatusOr<ScanReading> r = old.NextScan(absl::ZeroDuration());
  ASSERT_TRUE(r.ok()) << r.status();
  ExpectPose(r->odometry_pose, 7.0, 8.0, 0.5);
}

}  // namespace
}  // namespace panoloc::hw

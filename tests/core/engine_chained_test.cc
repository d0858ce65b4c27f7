// kChained with point-level verification (core/engine_chained.cc) on a simulated 180 degree
// scanner in the furnished room: drives with known truth, with and without odometry, and the bad
// inputs a real robot produces (a scan of no returns, a wheel slip, timestamps out of order).

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <random>
#include <vector>

#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"
#include "tests/core/render_testing.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr uint64_t kSeed = 11;
// Accumulated over a drive of about 3 m; 1 cm range noise.
constexpr double kDriveToleranceM = 0.04;
constexpr double kDriveToleranceRad = 0.6 * kDeg;

hw::RenderOptions Sick180() { return testing::Sick180().render; }

class ChainedEngineTest : public ::testing::Test {
 protected:
  ChainedEngineTest() : world_(hw::MakeFurnishedRoom()), rng_(kSeed) {}

  SegmentScan Shoot(const Pose2& T_world_sensor, double stamp_s = 0.0) {
    absl::StatusOr<Scan> scan = hw::RenderScan(world_, T_world_sensor, Sick180(), rng_);
    EXPECT_TRUE(scan.ok()) << scan.status();
    absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
    EXPECT_TRUE(segments.ok()) << segments.status();
    segments->stamp_s = stamp_s;
    return *segments;
  }

  // A scan in which no beam returned: every range at the maximum.
  static SegmentScan NoReturns() {
    const hw::RenderOptions o = Sick180();
    SensorInfo sensor;
    sensor.field_of_view_rad = o.field_of_view_rad;
    sensor.angular_resolution_rad = o.field_of_view_rad / (o.num_samples - 1);
    sensor.max_range_m = o.max_range_m;
    absl::StatusOr<Scan> scan =
        Scan::CreateUniform(sensor, std::vector<double>(o.num_samples, o.max_range_m),
                            o.start_angle_rad, sensor.angular_resolution_rad);
    EXPECT_TRUE(scan.ok()) << scan.status();
    absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
    EXPECT_TRUE(segments.ok()) << segments.status();
    EXPECT_TRUE(segments->segments.empty());
    EXPECT_TRUE(segments->points.empty());
    return *segments;
  }

  static EngineOptions Options(bool use_odometry) {
    SensorInfo sick;
    sick.field_of_view_rad = std::numbers::pi;
    sick.angular_resolution_rad = 1.0 * kDeg;
    EngineOptions o = EngineOptionsForSensor(sick, EngineMode::kChained);
    o.use_odometry = use_odometry;
    return o;
  }

  // The true pose of step k in the world: a gentle curve through the free part of the room.
  Pose2 TruthWorld(int k) const { return start_ * Pose2(0.25 * k, 0.03 * k, 3.0 * k * kDeg); }
  Pose2 Truth(int k) const { return TruthWorld(0).inverse() * TruthWorld(k); }

  static void ExpectNear(const Pose2& a, const Pose2& b, double tol_m, double tol_rad) {
    EXPECT_LT((a.translation() - b.translation()).norm(), tol_m) << a << " vs " << b;
    EXPECT_LT(std::abs(NormalizeAngle(a.phi() - b.phi())), tol_rad) << a << " vs " << b;
  }

  hw::PolygonWorld world_;
  std::mt19937_64 rng_;
  const Pose2 start_ = Pose2(2.2, 3.0, 0.0);
};

TEST_F(ChainedEngineTest, FollowsA180DegreeDriveWithoutAnyGuess) {
  absl::StatusOr<Engine> engine = Engine::Create(Options(false));
  ASSERT_TRUE(engine.ok()) << engine.status();
  for (int k = 0; k <= 10; ++k) {
    absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(TruthWorld(k)));
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << k << ": " << e->DebugString();
    EXPECT_FALSE(e->ambiguous) << k << ": " << e->DebugString();
    ExpectNear(e->pose, Truth(k), kDriveToleranceM, kDriveToleranceRad);
  }
}

TEST_F(ChainedEngineTest, OdometryBridgesAScanOfNoReturnsAsPredicted) {
  absl::StatusOr<Engine> engine = Engine::Create(Options(true));
  ASSERT_TRUE(engine.ok()) << engine.status();
  // Odometry in its own frame, 2 % long.
  auto odometry = [&](int k) { return Pose2(5.0, -1.0, 0.3) * Pose2(0.255 * k, 0.03 * k, 3.0 * k * kDeg); };
  double trace_before = 0.0;
  for (int k = 0; k <= 8; ++k) {
    const SegmentScan scan = k == 4 ? NoReturns() : Shoot(TruthWorld(k));
    absl::StatusOr<PoseEstimate> e = engine->Process(scan, std::nullopt, odometry(k));
    ASSERT_TRUE(e.ok()) << e.status();
    if (k == 3) trace_before = e->covariance.trace();
    if (k == 4) {
      // Nothing to match: the odometry carries the pose, and its uncertainty grows.
      EXPECT_EQ(e->status, PoseStatus::kPredicted) << e->DebugString();
      EXPECT_GT(e->covariance.trace(), trace_before);
      ExpectNear(e->pose, Truth(k), 0.05, 1.0 * kDeg);
    } else if (k == 5) {
      // Against the scan of no returns nothing is verified either.
      EXPECT_EQ(e->status, PoseStatus::kPredicted) << e->DebugString();
    } else {
      EXPECT_EQ(e->status, PoseStatus::kComplete) << k << ": " << e->DebugString();
    }
  }
  // The laser takes over again; the bridged steps carry only the odometry's small error.
  absl::StatusOr<PoseEstimate> last = engine->Process(Shoot(TruthWorld(9)), std::nullopt, odometry(9));
  ASSERT_TRUE(last.ok());
  EXPECT_EQ(last->status, PoseStatus::kComplete);
  ExpectNear(last->pose, Truth(9), 0.06, 1.0 * kDeg);
}

TEST_F(ChainedEngineTest, WithoutOdometryAScanOfNoReturnsIsLostAndTheChainResumes) {
  absl::StatusOr<Engine> engine = Engine::Create(Options(false));
  ASSERT_TRUE(engine.ok());
  std::vector<PoseStatus> statuses;
  for (int k = 0; k <= 6; ++k) {
    const SegmentScan scan = k == 3 ? NoReturns() : Shoot(TruthWorld(k));
    absl::StatusOr<PoseEstimate> e = engine->Process(scan);
    ASSERT_TRUE(e.ok()) << e.status();
    statuses.push_back(e->status);
  }
  using S = PoseStatus;
  EXPECT_THAT(statuses, ::testing::ElementsAre(S::kComplete, S::kComplete, S::kComplete, S::kLost,
                                               S::kLost, S::kComplete, S::kComplete));
}

TEST_F(ChainedEngineTest, AMetreOfWheelSlipDoesNotWreckTheTrack) {
  absl::StatusOr<Engine> engine = Engine::Create(Options(true));
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k <= 8; ++k) {
    // From step 5 on the wheels have slipped: the odometry is a metre ahead of the truth.
    Pose2 odometry = Pose2(0.25 * k, 0.03 * k, 3.0 * k * kDeg);
    if (k >= 5) odometry = Pose2(1.0, 0.0, 0.0) * odometry;
    absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(TruthWorld(k)), std::nullopt, odometry);
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << k << ": " << e->DebugString();
    ExpectNear(e->pose, Truth(k), kDriveToleranceM, kDriveToleranceRad);
  }
}

TEST_F(ChainedEngineTest, TimestampsOutOfOrderOrMissingDoNotMatter) {
  absl::StatusOr<Engine> engine = Engine::Create(Options(false));
  ASSERT_TRUE(engine.ok());
  const double stamps[] = {10.0, 9.0, 0.0, 0.0, 11.0, -5.0};
  for (int k = 0; k < 6; ++k) {
    absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(TruthWorld(k), stamps[k]));
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << k;
    ExpectNear(e->pose, Truth(k), kDriveToleranceM, kDriveToleranceRad);
  }
}

TEST_F(ChainedEngineTest, WithoutPointsTheDpAloneTracks) {
  // Scans known by their segments only (a client that sends segments) take the DP path.
  absl::StatusOr<Engine> engine = Engine::Create(Options(false));
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k <= 4; ++k) {
    SegmentScan scan = Shoot(TruthWorld(k));
    scan.points = {};
    absl::StatusOr<PoseEstimate> e = engine->Process(scan);
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_NE(e->status, PoseStatus::kLost) << k;
  }
}

TEST(ChainedEngineOptionsTest, VerificationAndOdometryGateAreValidated) {
  EngineOptions o;
  EXPECT_TRUE(o.verify);
  EXPECT_EQ(o.odometry_gate_chi2, 11.344866730144373);
  EXPECT_EQ(o.verification.dp_hypotheses, 8);
  EXPECT_EQ(o.verification.dp_hypothesis_ratio, 0.5);
  EXPECT_EQ(o.verification.ambiguity_ratio, 0.8);
  EXPECT_EQ(o.verification.min_inlier_fraction, 0.5);
  EXPECT_EQ(o.verification.max_violation_fraction, 0.25);
  EXPECT_TRUE(Validate(o).ok());
  EngineOptions bad = o;
  bad.odometry_gate_chi2 = -1.0;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.verification.min_inlier_fraction = 1.5;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.verification.points.final_gate_m = 10.0;  // above the initial gate
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.verification.search.resolution_m = 0.0;
  EXPECT_FALSE(Validate(bad).ok());
}

}  // namespace
}  // namespace panoloc::core

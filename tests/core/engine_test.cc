#include "core/engine.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/engine_internal.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;
constexpr uint64_t kSeed = 7;

class EngineTest : public ::testing::Test {
 protected:
  EngineTest() : world_(hw::MakeFurnishedRoom()), rng_(kSeed) {}

  SegmentScan Shoot(const Pose2& T_world_sensor) {
    absl::StatusOr<Scan> scan = hw::RenderScan(world_, T_world_sensor, {}, rng_);
    EXPECT_TRUE(scan.ok()) << scan.status();
    absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
    EXPECT_TRUE(segments.ok()) << segments.status();
    return *segments;
  }

  // Truth in the frame of the first scan.
  static Pose2 Truth(const Pose2& T_world_first, const Pose2& T_world_k) {
    return T_world_first.inverse() * T_world_k;
  }

  static void ExpectNear(const Pose2& a, const Pose2& b, double tol_m, double tol_rad) {
    EXPECT_LT((a.translation() - b.translation()).norm(), tol_m) << a << " vs " << b;
    EXPECT_LT(std::abs(NormalizeAngle(a.phi() - b.phi())), tol_rad) << a << " vs " << b;
  }

  hw::PolygonWorld world_;
  std::mt19937_64 rng_;
  const Pose2 start_ = Pose2(3.0, 3.0, 0.2);
};

TEST(EngineOptionsTest, DefaultsArePinnedAndValid) {
  EngineOptions o;
  EXPECT_EQ(o.mode, EngineMode::kBestMatch);
  EXPECT_EQ(o.max_references, 15);
  EXPECT_EQ(o.min_similarity, 0.4);
  EXPECT_EQ(o.new_node_shared_fraction, 0.8);
  EXPECT_EQ(o.new_node_similarity, 0.0);
  EXPECT_EQ(o.new_node_distance_m, 3.0);
  EXPECT_EQ(o.max_frame_sigma_m, 0.5);
  EXPECT_EQ(o.recognition_similarity, 0.7);
  EXPECT_EQ(o.rejoin_similarity, 0.7);
  EXPECT_EQ(o.rejoin_candidates, 50);
  EXPECT_EQ(o.equal_match_ratio, 0.9);
  EXPECT_NEAR(o.scan_angle_offset_sigma_steps, 1.0 / std::sqrt(12.0), 1e-12);
  EXPECT_EQ(o.scan_range_drift_sigma_m, 0.0005);
  EXPECT_EQ(o.motion_sigma_m, 1.0);
  EXPECT_FALSE(o.use_odometry);
  EXPECT_TRUE(Validate(o).ok());
  {
    EngineOptions bad = o;
    bad.odometry_min_sigma_m = 0.0;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.equal_match_ratio = 0.0;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.scan_range_drift_sigma_m = -1.0;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.rejoin_similarity = 0.0;
    EXPECT_FALSE(Validate(bad).ok());
    bad.rejoin_similarity = 1.5;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.rejoin_candidates = -1;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.new_node_shared_fraction = 1.5;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.new_node_similarity = -0.1;
    EXPECT_FALSE(Validate(bad).ok());
    bad = o;
    bad.new_node_distance_m = 0.0;
    EXPECT_FALSE(Validate(bad).ok());
  }
  o.max_references = 0;
  EXPECT_FALSE(Validate(o).ok());
  EXPECT_FALSE(Engine::Create(o).ok());
}

TEST(EngineOptionsTest, SensorPresetsArePinnedAndValid) {
  SensorInfo sick;
  sick.field_of_view_rad = 180.0 * kDeg;
  sick.angular_resolution_rad = 1.0 * kDeg;
  const EngineOptions o = EngineOptionsForSensor(sick, EngineMode::kMapping);
  EXPECT_EQ(o.mode, EngineMode::kMapping);
  EXPECT_EQ(o.min_similarity, 0.2);
  EXPECT_EQ(o.recognition_similarity, 0.3);
  EXPECT_EQ(o.new_node_shared_fraction, 0.0);
  EXPECT_EQ(o.new_node_similarity, 0.4);
  EXPECT_EQ(o.new_node_distance_m, 1.5);
  EXPECT_TRUE(Validate(o).ok());
}

TEST(RelocalizationOptionsTest, DefaultsArePinnedAndValid) {
  RelocalizationOptions o;
  EXPECT_EQ(o.max_hypotheses, 5);
  EXPECT_EQ(o.min_similarity, 0.4);
  EXPECT_EQ(o.ambiguity_ratio, 0.9);
  EXPECT_NEAR(o.scan_angle_offset_sigma_steps, 1.0 / std::sqrt(12.0), 1e-12);
  EXPECT_EQ(o.scan_range_drift_sigma_m, 0.0005);
  EXPECT_TRUE(o.order_by_signature);
  EXPECT_EQ(o.max_candidates, 50);
  EXPECT_TRUE(Validate(o).ok());
  RelocalizationOptions bad = o;
  bad.max_candidates = -1;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.signature.num_separation_bins = 0;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.max_hypotheses = 0;
  EXPECT_FALSE(Validate(bad).ok());
  o.max_candidates = 0;  // every node: the exact search
  EXPECT_TRUE(Validate(o).ok());
}

TEST_F(EngineTest, BestMatchStandingStillStaysAtTheOrigin) {
  absl::StatusOr<Engine> engine = Engine::Create({});
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k < 8; ++k) {
    absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(start_));
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << e->DebugString();
    EXPECT_EQ(e->frame, 0);
    ExpectNear(e->pose, Pose2(), 0.01, 0.5 * kDeg);
  }
  EXPECT_EQ(engine->map().num_nodes(), 8);
}

// The scene does not change while standing still: MAPPING keeps the first node (6.4.2, case 1),
// however the normalised similarity of the scans to it varies with their noise.
TEST_F(EngineTest, MappingStandingStillKeepsOneNode) {
  EngineOptions options;
  options.mode = EngineMode::kMapping;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k < 8; ++k) {
    absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(start_));
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << e->DebugString();
    ExpectNear(e->pose, Pose2(), 0.01, 0.5 * kDeg);
  }
  EXPECT_EQ(engine->map().num_nodes(), 1);
  EXPECT_EQ(engine->map().num_frames(), 1);
}

TEST_F(EngineTest, ModesFollowAShortDriveAgainstGroundTruth) {
  for (EngineMode mode : {EngineMode::kChained, EngineMode::kBestMatch, EngineMode::kMapping}) {
    SCOPED_TRACE(static_cast<int>(mode));
    EngineOptions options;
    options.mode = mode;
    absl::StatusOr<Engine> engine = Engine::Create(options);
    ASSERT_TRUE(engine.ok());
    for (int k = 0; k <= 10; ++k) {
      const Pose2 truth_world = start_ * Pose2(0.2 * k, 0.05 * k, 2.0 * k * kDeg);
      absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(truth_world));
      ASSERT_TRUE(e.ok()) << e.status();
      ASSERT_EQ(e->status, PoseStatus::kComplete) << k << ": " << e->DebugString();
      ExpectNear(e->pose, Truth(start_, truth_world), 0.05, 1.0 * kDeg);
    }
  }
}

TEST_F(EngineTest, MappingAddsSparseNodesAndLocalizeOnlyNeverChangesTheMap) {
  EngineOptions options;
  options.mode = EngineMode::kMapping;
  // Within the furnished room the scene hardly changes over the 2.4 m (every scan shares more
  // than new_node_shared_fraction with the first), so only the distance adds nodes here.
  options.new_node_distance_m = 1.5;
  absl::StatusOr<Engine> mapper = Engine::Create(options);
  ASSERT_TRUE(mapper.ok());
  for (int k = 0; k <= 12; ++k) {
    ASSERT_TRUE(mapper->Process(Shoot(start_ * Pose2(0.2 * k, 0.0, 0.0))).ok());
  }
  const GraphMap& map = mapper->map();
  EXPECT_EQ(map.num_frames(), 1);
  EXPECT_LT(map.num_nodes(), 13);  // not every scan becomes a node
  EXPECT_GE(map.num_nodes(), 2);   // 2.4 m exceed new_node_distance_m
  // Connected; with the shortest chain preferred (7.2.2) the robot may be localized against an
  // older node again, which adds the edge back to it (6.4.2, case 1).
  EXPECT_GE(map.num_edges(), map.num_nodes() - 1);
  ASSERT_TRUE(map.ShortestRoute(0, map.LastNode()).ok());

  options.mode = EngineMode::kLocalizeOnly;
  absl::StatusOr<Engine> localizer = Engine::Create(options, map);
  ASSERT_TRUE(localizer.ok());
  const Pose2 here = start_ * Pose2(1.1, 0.1, 5 * kDeg);
  absl::StatusOr<PoseEstimate> e = localizer->Process(Shoot(here));
  ASSERT_TRUE(e.ok());
  ASSERT_EQ(e->status, PoseStatus::kComplete) << e->DebugString();
  ExpectNear(e->pose, Truth(start_, here), 0.05, 1.0 * kDeg);
  EXPECT_FALSE(e->new_node.has_value());
  EXPECT_EQ(localizer->map().num_nodes(), map.num_nodes());
}

TEST_F(EngineTest, LocalizeOnlyWithAnEmptyMapIsLost) {
  EngineOptions options;
  options.mode = EngineMode::kLocalizeOnly;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  ASSERT_TRUE(engine.ok());
  absl::StatusOr<PoseEstimate> e = engine->Process(Shoot(start_));
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->status, PoseStatus::kLost);
  EXPECT_TRUE(engine->map().empty());
}

TEST_F(EngineTest, RelocalizesGloballyWithoutPrior) {
  GraphMap map;
  Node first;
  first.scan = Shoot(start_);
  ASSERT_TRUE(map.AddInitialNode(first).ok());
  Node second;
  second.frame = 0;
  second.pose = Pose2(1.5, 0.0, 0.0);
  second.scan = Shoot(start_ * second.pose);
  ASSERT_TRUE(map.AddNode(second).ok());
  const Pose2 here = start_ * Pose2(1.2, -0.2, -20 * kDeg);
  const RelocalizationResult result = Relocalize(Shoot(here), map, {});
  ASSERT_FALSE(result.hypotheses.empty());
  const PoseHypothesis& best = result.hypotheses.front();
  EXPECT_EQ(best.node, 1);  // the nearer node matches better
  EXPECT_EQ(best.status, LocalizationStatus::kComplete);
  ExpectNear(best.pose, Truth(start_, here), 0.05, 1.0 * kDeg);
  EXPECT_FALSE(result.ambiguous);
}

// Odometry is only a prior (5.1.2): with consistent odometry the drive is followed as without
// it, and a scan without odometry is processed as if it were off.
TEST_F(EngineTest, OdometryIsAnOptionalPriorOnly) {
  EngineOptions options;
  options.use_odometry = true;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  ASSERT_TRUE(engine.ok());
  for (int k = 0; k <= 8; ++k) {
    const Pose2 truth_world = start_ * Pose2(0.2 * k, 0.05 * k, 2.0 * k * kDeg);
    // Odometry in its own frame, a little off.
    const Pose2 odometry = Pose2(10.0, -3.0, 1.0) * Pose2(0.21 * k, 0.04 * k, 2.2 * k * kDeg);
    absl::StatusOr<PoseEstimate> e =
        engine->Process(Shoot(truth_world), std::nullopt,
                        k == 4 ? std::optional<Pose2>() : std::optional<Pose2>(odometry));
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->status, PoseStatus::kComplete) << e->DebugString();
    ExpectNear(e->pose, Truth(start_, truth_world), 0.02, 0.5 * kDeg);
  }
}

}  // namespace
}  // namespace panoloc::core

namespace panoloc::core {
namespace {

// The per-scan noise model stays bounded whatever a scan that bypassed the entry points' checks
// says: a step of 1e-9 rad (6e9 samples a turn, beyond int) and a segment over 2^30 samples give
// a finite covariance after at most a few thousand samples, not an overflow or a 2^30-step loop.
TEST(ScanNoiseTest, StaysBoundedForAbsurdSensorSteps) {
  SegmentScan scan;
  scan.sensor.field_of_view_rad = 2.0 * 3.141592653589793;
  scan.sensor.angular_resolution_rad = 1e-9;
  LineSegment l;
  l.a_m = 2.0;
  l.alpha_rad = 0.3;
  l.mean = Eigen::Vector2d(2.0 * std::cos(0.3), 2.0 * std::sin(0.3));
  l.v2 = Eigen::Vector2d(std::cos(0.3), std::sin(0.3));
  l.rho_s_rad = 0.1;
  l.rho_e_rad = 0.5;
  l.num_points = 100;
  l.first_index = 0;
  l.last_index = 1 << 30;
  scan.segments = {l, l};
  scan.segments[1].alpha_rad = 1.9;
  scan.segments[1].v2 = Eigen::Vector2d(std::cos(1.9), std::sin(1.9));
  const std::vector<SegmentPair> pairs = {{0, 0}, {1, 1}};
  EngineOptions options;
  const Eigen::Matrix3d c = engine_internal::ScanNoise(options, scan, scan, pairs);
  EXPECT_TRUE(c.allFinite());
  EXPECT_GT(c(2, 2), 0.0);
}

}  // namespace
}  // namespace panoloc::core

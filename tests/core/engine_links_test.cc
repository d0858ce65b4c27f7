// The map-based modes between the laser's localizations (core/engine.cc, engine_links.cc): the
// odometry bridges a scan the laser cannot place (PREDICTED, in the same frame), and an edge
// into a new frame records the displacement measured on the way (EdgeAttributes::measured),
// which the loop-closure pass joins the frames by. On the real intel excerpt (a 180 degree
// SICK), with the corrected poses as both the truth and, where a test gives odometry, the
// odometry.

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "core/engine.h"
#include "core/loop_closure.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::vector<hw::LaserRecord> IntelExcerpt() {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  EXPECT_TRUE(log.ok()) << log.status();
  std::vector<hw::LaserRecord> lasers;
  if (!log.ok()) return lasers;
  for (const hw::CarmenRecord& r : log->records) {
    if (const auto* laser = std::get_if<hw::LaserRecord>(&r)) lasers.push_back(*laser);
  }
  EXPECT_GE(lasers.size(), 50u);
  return lasers;
}

// A scan the laser cannot place: two of its segments (fewer than the pairs a hypothesis needs)
// and no points (nothing for the tracker to verify).
SegmentScan Unplaceable(SegmentScan scan) {
  scan.segments.resize(std::min<size_t>(scan.segments.size(), 2));
  scan.points = {};
  return scan;
}

TEST(EngineLinksTest, OdometryBridgesAScanTheLaserCannotPlaceInTheSameFrame) {
  const std::vector<hw::LaserRecord> lasers = IntelExcerpt();
  ASSERT_GE(lasers.size(), 30u);
  for (const EngineMode mode : {EngineMode::kMapping, EngineMode::kBestMatch}) {
    SCOPED_TRACE(static_cast<int>(mode));
    for (const bool with_odometry : {true, false}) {
      SCOPED_TRACE(with_odometry ? "odometry" : "no odometry");
      EngineOptions options = EngineOptionsForSensor(lasers.front().scan.sensor(), mode);
      options.use_odometry = with_odometry;
      absl::StatusOr<Engine> engine = Engine::Create(options);
      ASSERT_TRUE(engine.ok()) << engine.status();
      // Scans are processed until one is located after the tenth; the next one is made
      // unplaceable.
      std::optional<PoseEstimate> before;
      size_t k = 0;
      for (; k < lasers.size(); ++k) {
        absl::StatusOr<SegmentScan> segments = ExtractSegments(lasers[k].scan);
        ASSERT_TRUE(segments.ok());
        const bool spoil = before.has_value() && k > 10 && before->status != PoseStatus::kLost;
        const SegmentScan scan = spoil ? Unplaceable(*segments) : *segments;
        absl::StatusOr<PoseEstimate> e = engine->Process(scan, std::nullopt, lasers[k].laser_pose);
        ASSERT_TRUE(e.ok()) << e.status();
        if (!spoil) {
          before = *e;
          continue;
        }
        if (!with_odometry) {
          // Nothing to bridge with: lost, as before this change.
          EXPECT_EQ(e->status, PoseStatus::kLost);
          break;
        }
        EXPECT_EQ(e->status, PoseStatus::kPredicted);
        EXPECT_EQ(e->frame, before->frame);
        EXPECT_FALSE(e->new_frame.has_value());
        EXPECT_FALSE(e->new_node.has_value());
        // The odometry here is exact: the bridged step is the reference's.
        const Pose2 d_ref = Pose2::Between(lasers[k - 1].laser_pose, lasers[k].laser_pose);
        const Pose2 err = d_ref.inverse() * Pose2::Between(before->pose, e->pose);
        EXPECT_LT(err.translation().norm(), 1e-6);
        EXPECT_LT(std::abs(err.phi()), 1e-6);
        // ... and its covariance has grown by the odometry's error model.
        EXPECT_GT(e->covariance.trace(), before->covariance.trace());
        break;
      }
      EXPECT_LT(k, lasers.size()) << "no scan was located after the tenth";
    }
  }
}

// MAPPING with odometry and frames kept small (max_frame_sigma_m), so that many frames open
// while the pose is known: every edge into a new frame records the displacement on the way.
struct LinkedRun {
  GraphMap map;
  std::map<NodeId, Pose2> truth;  // the corrected pose of each node's scan
};

LinkedRun MapWithSmallFrames() {
  const std::vector<hw::LaserRecord> lasers = IntelExcerpt();
  EngineOptions options =
      EngineOptionsForSensor(lasers.front().scan.sensor(), EngineMode::kMapping);
  options.max_frame_sigma_m = 0.05;
  options.use_odometry = true;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  LinkedRun run;
  for (const hw::LaserRecord& laser : lasers) {
    absl::StatusOr<SegmentScan> segments = ExtractSegments(laser.scan);
    EXPECT_TRUE(segments.ok());
    absl::StatusOr<PoseEstimate> e = engine->Process(*segments, std::nullopt, laser.laser_pose);
    EXPECT_TRUE(e.ok()) << e.status();
    if (e->new_node.has_value()) run.truth[*e->new_node] = laser.laser_pose;
  }
  run.map = std::move(*engine).ReleaseMap();
  return run;
}

TEST(EngineLinksTest, EdgesIntoNewFramesRecordTheWayAndItMatchesTheTruth) {
  const LinkedRun run = MapWithSmallFrames();
  ASSERT_GE(run.map.num_frames(), 4);
  int across = 0, measured = 0, right = 0;
  for (const Edge& e : run.map.Edges()) {
    const Node& a = *run.map.FindNode(e.from);
    const Node& b = *run.map.FindNode(e.to);
    if (a.frame == b.frame) continue;
    ++across;
    if (!e.attributes.measured.has_value()) continue;
    ++measured;
    EXPECT_EQ(e.attributes.kind, EdgeKind::kTopological);
    const Pose2 d_ref = Pose2::Between(run.truth.at(e.from), run.truth.at(e.to));
    const Pose2 err = d_ref.inverse() * e.attributes.measured->T_from_to;
    if (err.translation().norm() <= 0.10 && std::abs(err.phi()) <= 3.0 * kDeg) ++right;
  }
  SCOPED_TRACE(testing::Message() << run.map.num_frames() << " frames, " << across
                                  << " edges across frames, " << measured << " measured, "
                                  << right << " right");
  // Measured: 7 frames, all 6 edges between them measured (by the odometry where the laser
  // placed nothing, by the laser where a complete match left the catchment area), 5 within
  // 10 cm / 3 degrees of the truth.
  EXPECT_GE(measured, across - 1);
  EXPECT_GE(10 * right, 8 * measured);
}

TEST(EngineLinksTest, TheLoopClosurePassJoinsTheFramesByTheMeasuredWay) {
  const LinkedRun run = MapWithSmallFrames();
  ASSERT_GE(run.map.num_frames(), 4);
  const EngineOptions engine =
      EngineOptionsForSensor(IntelExcerpt().front().scan.sensor(), EngineMode::kMapping);
  LoopClosureOptions options;
  options.matcher = engine.matcher;
  options.verification = engine.verification;
  options.cross_frame_candidates = 0;  // only the measured links may join frames
  options.max_candidates_per_node = 0;
  absl::StatusOr<LoopClosureResult> closed = CloseLoops(run.map, options);
  ASSERT_TRUE(closed.ok()) << closed.status();
  SCOPED_TRACE(testing::Message() << run.map.num_frames() << " frames, "
                                  << closed->stats.frame_links << " links, "
                                  << closed->num_components << " components");
  // Measured: 7 frames, 6 links, one component; 24 of its 26 consecutive node pairs right.
  EXPECT_GE(closed->stats.frame_links, run.map.num_frames() - 2);
  EXPECT_LE(closed->num_components, 2);
  // Within the largest component, consecutive nodes are related as the truth says.
  int pairs = 0, right = 0;
  NodeId previous = kNoNode;
  for (const auto& [id, pose] : closed->global_poses) {
    if (previous != kNoNode && closed->component.at(id) == closed->component.at(previous)) {
      ++pairs;
      const Pose2 d_ref = Pose2::Between(run.truth.at(previous), run.truth.at(id));
      const Pose2 err = d_ref.inverse() * Pose2::Between(closed->global_poses.at(previous), pose);
      if (err.translation().norm() <= 0.10 && std::abs(err.phi()) <= 3.0 * kDeg) ++right;
    }
    previous = id;
  }
  EXPECT_GE(pairs, run.map.num_nodes() - 3);
  EXPECT_GE(10 * right, 85 * pairs / 10);
}

}  // namespace
}  // namespace panoloc::core

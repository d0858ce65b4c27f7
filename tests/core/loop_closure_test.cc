#include "core/loop_closure.h"

#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/engine.h"
#include "core/relative_localization.h"
#include "core/segment_extractor.h"
#include "hw/sim_scenario.h"

namespace panoloc::core {
namespace {

constexpr double kDegToRad = 3.141592653589793 / 180.0;

// A map made by MAPPING over a simulated drive, with the true pose of every node's scan.
struct MappedDrive {
  GraphMap map;
  std::map<NodeId, Pose2> truth;
  SensorInfo sensor;
};

MappedDrive MapScenario(const std::string& name) {
  MappedDrive out;
  absl::StatusOr<hw::SimulatedScenario> scenario = hw::LoadSimulatedScenario(name, {});
  EXPECT_TRUE(scenario.ok()) << scenario.status();
  if (!scenario.ok()) return out;
  absl::StatusOr<std::vector<hw::ScanReading>> readings = hw::RenderAllScans(*scenario);
  EXPECT_TRUE(readings.ok()) << readings.status();
  if (!readings.ok() || readings->empty()) return out;
  out.sensor = readings->front().scan.sensor();
  absl::StatusOr<Engine> engine =
      Engine::Create(EngineOptionsForSensor(out.sensor, EngineMode::kMapping));
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (!engine.ok()) return out;
  for (const hw::ScanReading& reading : *readings) {
    absl::StatusOr<SegmentScan> segments = ExtractSegments(reading.scan, SegmentExtractorOptions{});
    EXPECT_TRUE(segments.ok()) << segments.status();
    if (!segments.ok()) return out;
    absl::StatusOr<PoseEstimate> estimate = engine->Process(*segments, reading.scan, std::nullopt);
    EXPECT_TRUE(estimate.ok()) << estimate.status();
    if (!estimate.ok()) return out;
    if (estimate->new_node.has_value() && reading.true_pose.has_value()) {
      out.truth[*estimate->new_node] = *reading.true_pose;
    }
  }
  out.map = std::move(*engine).ReleaseMap();
  return out;
}

LoopClosureOptions OptionsFor(const SensorInfo& sensor) {
  const EngineOptions engine = EngineOptionsForSensor(sensor, EngineMode::kMapping);
  LoopClosureOptions options;
  options.matcher = engine.matcher;
  options.verification = engine.verification;
  return options;
}

struct PairErrors {
  int pairs = 0;
  double mean_m = 0.0, max_m = 0.0, mean_rad = 0.0, max_rad = 0.0;
};

// Every pair of nodes of one component, global poses against the truth.
PairErrors AllPairErrors(const LoopClosureResult& result, const std::map<NodeId, Pose2>& truth) {
  PairErrors e;
  std::vector<NodeId> ids;
  for (const auto& [id, pose] : result.global_poses) {
    if (truth.count(id) > 0) ids.push_back(id);
  }
  for (size_t i = 0; i < ids.size(); ++i) {
    for (size_t j = i + 1; j < ids.size(); ++j) {
      if (result.component.at(ids[i]) != result.component.at(ids[j])) continue;
      const Pose2 d_ref = Pose2::Between(truth.at(ids[i]), truth.at(ids[j]));
      const Pose2 d_est =
          Pose2::Between(result.global_poses.at(ids[i]), result.global_poses.at(ids[j]));
      const Pose2 err = d_ref.inverse() * d_est;
      const double t = err.translation().norm();
      const double r = std::abs(NormalizeAngle(err.phi()));
      ++e.pairs;
      e.mean_m += t;
      e.mean_rad += r;
      e.max_m = std::max(e.max_m, t);
      e.max_rad = std::max(e.max_rad, r);
    }
  }
  if (e.pairs > 0) {
    e.mean_m /= e.pairs;
    e.mean_rad /= e.pairs;
  }
  return e;
}

// The same drive's map with the nodes from `split` on (by id) moved into a second frame whose
// origin is the node `split`: a map as MAPPING leaves it after losing the frame.
GraphMap SplitIntoTwoFrames(const GraphMap& map, NodeId split) {
  GraphMap out;
  const Pose2 origin = map.FindNode(split)->pose;
  FrameId first = kNoFrame, second = kNoFrame;
  for (NodeId id : map.NodeIds()) {
    Node node = *map.FindNode(id);
    if (id < split) {
      if (first == kNoFrame) {
        first = out.FindNode(*out.AddInitialNode(node))->frame;
      } else {
        node.frame = first;
        EXPECT_TRUE(out.AddNode(node).ok());
      }
    } else if (id == split) {
      second = out.FindNode(*out.AddInitialNode(node))->frame;
    } else {
      node.frame = second;
      node.pose = Pose2::Between(origin, node.pose);
      EXPECT_TRUE(out.AddNode(node).ok());
    }
  }
  for (const Edge& e : map.Edges()) {
    if ((e.from < split) != (e.to < split)) continue;  // the link between the frames is lost
    const absl::Status added = out.AddEdge(e);
    EXPECT_TRUE(added.ok()) << added << " " << e.DebugString();
  }
  return out;
}

TEST(SequentialCovarianceTest, RecoversTheIncrementOfAConcatenation) {
  // X_b = X_a * dX by (6.28)-(6.30): the covariance of dX comes back, plus the floor.
  PoseWithCovariance X_a{Pose2(2.0, -1.0, 0.7), Eigen::Matrix3d::Zero()};
  X_a.covariance << 4e-4, 1e-5, 2e-6,  //
      1e-5, 3e-4, -1e-6,                //
      2e-6, -1e-6, 1e-5;
  PoseWithCovariance dX{Pose2(0.8, 0.3, -0.2), Eigen::Matrix3d::Zero()};
  dX.covariance << 1e-4, 2e-5, 0.0,  //
      2e-5, 2e-4, 3e-6,              //
      0.0, 3e-6, 4e-6;
  const PoseWithCovariance X_b = Concatenate(X_a, dX);
  const double floor_m = 1e-3, floor_rad = 1e-4;
  const Eigen::Matrix3d c =
      SequentialCovariance(X_a.pose, X_b.pose, X_a.covariance, X_b.covariance, floor_m, floor_rad);
  const Eigen::Matrix3d expected = FloorCovariance(dX.covariance, floor_m, floor_rad);
  EXPECT_LT((c - expected).cwiseAbs().maxCoeff(), 1e-10) << c << "\nexpected\n" << expected;
}

TEST(SequentialCovarianceTest, IsPositiveDefiniteWhenTheLaterNodeIsTheMoreCertain) {
  // b was localized against a node nearer the origin than a: C_b < C_a.
  const Eigen::Matrix3d C_a = Eigen::Vector3d(1e-2, 2e-2, 1e-3).asDiagonal();
  const Eigen::Matrix3d C_b = Eigen::Vector3d(1e-4, 1e-4, 1e-5).asDiagonal();
  const Eigen::Matrix3d c =
      SequentialCovariance(Pose2(1.0, 0.0, 0.3), Pose2(2.0, 0.5, 0.1), C_a, C_b, 0.01, 0.003);
  EXPECT_TRUE(ValidateConstraintCovariance(c).ok()) << c;
  EXPECT_GT(c(0, 0), 0.5e-2);  // the magnitude of the difference, not the floor alone
}

TEST(LoopClosureTest, RejectsBadInputWithAClearStatus) {
  const LoopClosureOptions options;
  absl::StatusOr<LoopClosureResult> empty = CloseLoops(GraphMap(), options);
  EXPECT_EQ(empty.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(empty.status().message()), testing::HasSubstr("no nodes"));

  GraphMap without_points;
  SegmentScan scan;
  scan.segments.resize(3);
  Node node;
  node.scan = scan;
  ASSERT_TRUE(without_points.AddInitialNode(node).ok());
  absl::StatusOr<LoopClosureResult> no_points = CloseLoops(without_points, options);
  EXPECT_EQ(no_points.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(no_points.status().message()), testing::HasSubstr("points"));

  LoopClosureOptions bad = options;
  bad.loop_radius_m = -1.0;
  EXPECT_EQ(CloseLoops(without_points, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = options;
  bad.remeasure_max_change_rad = std::nan("");
  EXPECT_EQ(CloseLoops(without_points, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(LoopClosureTest, RejectsExternalCandidatesWithUnknownNodesOrSingularCovariance) {
  const MappedDrive drive = MapScenario("hall_o_drive");
  ASSERT_GE(drive.map.num_nodes(), 3);
  const LoopClosureOptions options = OptionsFor(drive.sensor);
  ExternalLoopCandidate unknown;
  unknown.from = 0;
  unknown.to = 9999;
  EXPECT_EQ(CloseLoops(drive.map, options, {&unknown, 1}).status().code(),
            absl::StatusCode::kInvalidArgument);
  ExternalLoopCandidate singular;
  singular.from = 0;
  singular.to = 2;
  singular.covariance = Eigen::Matrix3d::Zero();
  EXPECT_EQ(CloseLoops(drive.map, options, {&singular, 1}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// The C drive of 7.2.2 returns to its start; MAPPING already links its end to the first node,
// so the pass finds no new loop there and must leave the map as right as it was.
TEST(LoopClosureTest, KeepsTheCDriveWithinTheTruth) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_GE(drive.map.num_nodes(), 5);
  absl::StatusOr<LoopClosureResult> result = CloseLoops(drive.map, OptionsFor(drive.sensor));
  ASSERT_TRUE(result.ok()) << result.status();
  const LoopClosureStats& s = result->stats;
  EXPECT_EQ(s.switched_off, 0) << "candidates " << s.candidates_within << ", matched " << s.matched;
  EXPECT_EQ(s.rejected_by_cycle_check, 0);
  EXPECT_EQ(result->num_components, drive.map.num_frames());
  ASSERT_EQ(result->global_poses.size(), static_cast<size_t>(drive.map.num_nodes()));
  const PairErrors e = AllPairErrors(*result, drive.truth);
  ASSERT_GT(e.pairs, 0);
  // Chapter 7's accuracy is about 1-2 cm per pose; all pairs of the 26 m drive within 4 / 10 cm
  // on average / at most, rotation 1 / 2.5 degrees (measured 0.72 / 1.62 degrees).
  EXPECT_LT(e.mean_m, 0.04) << "max " << e.max_m;
  EXPECT_LT(e.max_m, 0.10);
  EXPECT_LT(e.mean_rad, 1.0 * kDegToRad);
  EXPECT_LT(e.max_rad, 2.5 * kDegToRad);
}

// A map split into two frames halfway round the drive is joined again by the place signatures
// and verified matches between the frames, and the joined map agrees with the truth.
TEST(LoopClosureTest, JoinsTwoFramesOfOneDrive) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_EQ(drive.map.num_frames(), 1);
  ASSERT_GE(drive.map.num_nodes(), 6);
  const std::vector<NodeId> ids = drive.map.NodeIds();
  const GraphMap split = SplitIntoTwoFrames(drive.map, ids[ids.size() / 2]);
  ASSERT_EQ(split.num_frames(), 2);
  // Seven nodes split 3 / 4 cannot give the default three-sided support; two agreeing matches
  // between distinct nodes are asked for here.
  LoopClosureOptions options = OptionsFor(drive.sensor);
  options.min_cross_frame_support = 2;
  absl::StatusOr<LoopClosureResult> result = CloseLoops(split, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_components, 1);
  int across = 0;
  for (const LoopConstraint& loop : result->loops) across += loop.across_frames ? 1 : 0;
  EXPECT_GE(across, 1);
  const PairErrors e = AllPairErrors(*result, drive.truth);
  EXPECT_EQ(e.pairs, static_cast<int>(ids.size() * (ids.size() - 1) / 2));
  EXPECT_LT(e.mean_m, 0.05) << "max " << e.max_m;
  EXPECT_LT(e.max_m, 0.15);
  EXPECT_LT(e.mean_rad, 1.0 * kDegToRad);
}

// The same split, but the frames related by a measured link (EdgeAttributes::measured) that is
// 0.5 m and 5 degrees off, with a covariance that says so, and no candidates across frames by
// signature: the link joins the frames, and the loops that the proximity pass (step 5) finds in
// the optimised poses correct them.
TEST(LoopClosureTest, ProximityLoopsCorrectFramesJoinedByAPoorLink) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_EQ(drive.map.num_frames(), 1);
  ASSERT_GE(drive.map.num_nodes(), 6);
  const std::vector<NodeId> ids = drive.map.NodeIds();
  const NodeId at = ids[ids.size() / 2];
  GraphMap split = SplitIntoTwoFrames(drive.map, at);
  const NodeId before = ids[ids.size() / 2 - 1];
  EdgeAttributes link;
  link.kind = EdgeKind::kTopological;
  const Pose2 way = Pose2::Between(drive.map.FindNode(before)->pose, drive.map.FindNode(at)->pose);
  link.measured = MeasuredDisplacement{
      way * Pose2(0.4, -0.3, 5.0 * kDegToRad),
      Eigen::Vector3d(0.25, 0.25, std::pow(5.0 * kDegToRad, 2)).asDiagonal()};
  ASSERT_TRUE(split.AddEdge({before, at, link}).ok());
  LoopClosureOptions options = OptionsFor(drive.sensor);
  options.cross_frame_candidates = 0;
  const auto run = [&](int passes) {
    options.proximity_passes = passes;
    absl::StatusOr<LoopClosureResult> result = CloseLoops(split, options);
    EXPECT_TRUE(result.ok()) << result.status();
    return *result;
  };
  const LoopClosureResult linked_only = run(0);
  EXPECT_EQ(linked_only.stats.frame_links, 1);
  EXPECT_EQ(linked_only.num_components, 1);
  const LoopClosureResult corrected = run(2);
  EXPECT_EQ(corrected.num_components, 1);
  EXPECT_GT(corrected.stats.candidates_proximity, 0);
  int across = 0;
  for (const LoopConstraint& loop : corrected.loops) {
    across += loop.across_frames && !loop.switched_off ? 1 : 0;
  }
  EXPECT_GE(across, 1);
  const PairErrors poor = AllPairErrors(linked_only, drive.truth);
  const PairErrors e = AllPairErrors(corrected, drive.truth);
  SCOPED_TRACE(testing::Message() << "link only: mean " << poor.mean_m << " m; with proximity "
                                  << e.mean_m << " m, " << across << " loops across");
  EXPECT_GT(poor.max_m, 0.2);
  EXPECT_LT(e.mean_m, 0.05) << "max " << e.max_m;
  EXPECT_LT(e.max_m, 0.15);
  EXPECT_LT(e.mean_rad, 1.0 * kDegToRad);
}

// A false loop (1.5 m and 20 degrees off the truth, with a confident covariance) between the
// first node and the last is turned away by the cycle check; with the check disabled, the
// switchable constraint switches it off and the map stays right.
TEST(LoopClosureTest, RejectsAWrongLoopByTheCycleCheckOrTheSwitch) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_EQ(drive.map.num_frames(), 1);
  const std::vector<NodeId> ids = drive.map.NodeIds();
  ASSERT_GE(ids.size(), 6u);
  const NodeId a = ids.front();
  const NodeId b = ids[ids.size() / 2];
  const Pose2 truth = Pose2::Between(drive.truth.at(a), drive.truth.at(b));
  ExternalLoopCandidate wrong;
  wrong.from = a;
  wrong.to = b;
  wrong.T_from_to = truth * Pose2(1.5, -0.5, 20.0 * kDegToRad);
  wrong.covariance = Eigen::Vector3d(1e-4, 1e-4, 1e-5).asDiagonal();

  LoopClosureOptions options = OptionsFor(drive.sensor);
  absl::StatusOr<LoopClosureResult> checked = CloseLoops(drive.map, options, {&wrong, 1});
  ASSERT_TRUE(checked.ok()) << checked.status();
  EXPECT_GE(checked->stats.rejected_by_cycle_check, 1);
  for (const LoopConstraint& loop : checked->loops) EXPECT_FALSE(loop.external);

  options.cycle_check.max_chi2 = 1e15;  // let everything through to the optimiser
  absl::StatusOr<LoopClosureResult> switched = CloseLoops(drive.map, options, {&wrong, 1});
  ASSERT_TRUE(switched.ok()) << switched.status();
  bool found = false;
  for (const LoopConstraint& loop : switched->loops) {
    if (!loop.external) continue;
    found = true;
    EXPECT_TRUE(loop.switched_off) << loop.DebugString();
  }
  EXPECT_TRUE(found);
  EXPECT_GE(switched->stats.switched_off, 1);
  const PairErrors e = AllPairErrors(*switched, drive.truth);
  EXPECT_LT(e.mean_m, 0.05) << "max " << e.max_m;
  EXPECT_LT(e.max_m, 0.15);
}

// The C drive's map with one node's local pose moved by `delta` (in its own frame), as a
// relative localization that went a little wrong leaves it.
GraphMap WithNodeMoved(const GraphMap& map, NodeId moved, const Pose2& delta) {
  GraphMap out;
  bool first = true;
  for (NodeId id : map.NodeIds()) {
    Node node = *map.FindNode(id);
    if (id == moved) node.pose = node.pose * delta;
    if (first) {
      EXPECT_TRUE(out.AddInitialNode(node).ok());
      first = false;
    } else {
      EXPECT_TRUE(out.AddNode(node).ok());
    }
  }
  for (const Edge& e : map.Edges()) EXPECT_TRUE(out.AddEdge(e).ok()) << e.DebugString();
  return out;
}

// Step 1b: a node placed 8 cm and 2 degrees off makes every sequential constraint to it wrong
// by as much; measured again at point level the node comes much closer to the truth.
TEST(LoopClosureTest, RemeasuresTheSequentialConstraintsAtPointLevel) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_EQ(drive.map.num_frames(), 1);
  ASSERT_GE(drive.map.num_nodes(), 5);
  const std::vector<NodeId> ids = drive.map.NodeIds();
  const NodeId moved = ids[ids.size() / 2];
  const GraphMap map = WithNodeMoved(drive.map, moved, Pose2(0.06, -0.05, 2.0 * kDegToRad));
  // The worst error of the moved node against any other node, global poses against the truth.
  const auto worst_of_moved = [&](const LoopClosureResult& result) {
    double worst_m = 0.0, worst_rad = 0.0;
    for (NodeId id : ids) {
      if (id == moved) continue;
      const Pose2 err = Pose2::Between(drive.truth.at(id), drive.truth.at(moved)).inverse() *
                        Pose2::Between(result.global_poses.at(id), result.global_poses.at(moved));
      worst_m = std::max(worst_m, err.translation().norm());
      worst_rad = std::max(worst_rad, std::abs(NormalizeAngle(err.phi())));
    }
    return std::make_pair(worst_m, worst_rad);
  };
  LoopClosureOptions options = OptionsFor(drive.sensor);
  options.remeasure_sequential = false;
  absl::StatusOr<LoopClosureResult> kept = CloseLoops(map, options);
  ASSERT_TRUE(kept.ok()) << kept.status();
  EXPECT_EQ(kept->stats.sequential_remeasured, 0);
  options.remeasure_sequential = true;
  absl::StatusOr<LoopClosureResult> remeasured = CloseLoops(map, options);
  ASSERT_TRUE(remeasured.ok()) << remeasured.status();
  EXPECT_GE(remeasured->stats.sequential_remeasured, 2);
  const auto [kept_m, kept_rad] = worst_of_moved(*kept);
  const auto [remeasured_m, remeasured_rad] = worst_of_moved(*remeasured);
  SCOPED_TRACE(testing::Message() << "worst error of the moved node: kept " << kept_m << " m, "
                                  << kept_rad / kDegToRad << " deg; remeasured " << remeasured_m
                                  << " m, " << remeasured_rad / kDegToRad << " deg");
  // Measured: kept 15.2 cm / 3.41 deg, remeasured 7.7 cm / 1.39 deg (the constraints the
  // verification leaves ambiguous or partial keep the moved pose).
  EXPECT_GT(kept_rad, 1.0 * kDegToRad);
  EXPECT_LT(remeasured_m, 0.6 * kept_m);
  EXPECT_LT(remeasured_rad, 0.6 * kept_rad);
}

// The spread rule for frames that no link relates (min_unlinked_support_spread_m): three
// agreeing matches between nodes along the drive's straightest stretches do not join two
// frames, three between nodes spread across the drive do. The matches are given as external candidates from the
// truth, so only the acceptance is tested.
TEST(LoopClosureTest, UnlinkedFramesNeedSupportSpreadAcrossALine) {
  const MappedDrive drive = MapScenario("lab_c_drive");
  ASSERT_EQ(drive.map.num_frames(), 1);
  const std::vector<NodeId> ids = drive.map.NodeIds();
  ASSERT_GE(ids.size(), 6u);
  const size_t half = ids.size() / 2;
  const GraphMap split = SplitIntoTwoFrames(drive.map, ids[half]);
  // The lateral spread of three nodes' true positions (as the pass computes it).
  const auto spread = [&](NodeId a, NodeId b, NodeId c) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (NodeId id : {a, b, c}) mean += drive.truth.at(id).translation();
    mean /= 3.0;
    Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
    for (NodeId id : {a, b, c}) {
      const Eigen::Vector2d d = drive.truth.at(id).translation() - mean;
      cov += d * d.transpose() / 3.0;
    }
    return std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(cov)
                                       .eigenvalues()(0)));
  };
  // Three matches, node i of the first frame with node j of the second, from the truth.
  const auto matches = [&](const std::vector<std::pair<NodeId, NodeId>>& pairs) {
    std::vector<ExternalLoopCandidate> out;
    for (const auto& [from, to] : pairs) {
      out.push_back(ExternalLoopCandidate{
          from, to, Pose2::Between(drive.truth.at(from), drive.truth.at(to)),
          Eigen::Vector3d(1e-4, 1e-4, 1e-5).asDiagonal()});
    }
    return out;
  };
  LoopClosureOptions options = OptionsFor(drive.sensor);
  options.cross_frame_candidates = 0;
  options.max_candidates_per_node = 0;
  options.proximity_passes = 0;
  options.min_cross_frame_support = 3;
  // Nodes strung along a line on both sides: the same first-frame node triple, matched with
  // the triple of the second frame with the smallest spread.
  size_t line_low = 0, line_high = half;
  double best_low = 1e9, best_high = 1e9;
  for (size_t i = 0; i + 2 < half; ++i) {
    const double d = spread(ids[i], ids[i + 1], ids[i + 2]);
    if (d < best_low) best_low = d, line_low = i;
  }
  for (size_t i = half; i + 2 < ids.size(); ++i) {
    const double d = spread(ids[i], ids[i + 1], ids[i + 2]);
    if (d < best_high) best_high = d, line_high = i;
  }
  // The drive's nodes are sparse: its straightest triples spread 0.4 m; the rule is set just
  // above that.
  const double threshold = std::max(best_low, best_high) + 0.05;
  ASSERT_LT(threshold, 1.0) << "the drive has no straight stretch";
  options.min_unlinked_support_spread_m = threshold;
  const std::vector<ExternalLoopCandidate> along = matches(
      {{ids[line_low], ids[line_high]}, {ids[line_low + 1], ids[line_high + 1]},
       {ids[line_low + 2], ids[line_high + 2]}});
  absl::StatusOr<LoopClosureResult> kept_apart = CloseLoops(split, options, along);
  ASSERT_TRUE(kept_apart.ok()) << kept_apart.status();
  EXPECT_EQ(kept_apart->num_components, 2);
  EXPECT_EQ(kept_apart->stats.rejected_by_spread, 3);
  // Without the rule the same three join the frames.
  options.min_unlinked_support_spread_m = 0.0;
  absl::StatusOr<LoopClosureResult> joined_anyway = CloseLoops(split, options, along);
  ASSERT_TRUE(joined_anyway.ok()) << joined_anyway.status();
  EXPECT_EQ(joined_anyway->num_components, 1);
  // Spread nodes: the first, middle and last of each frame.
  options.min_unlinked_support_spread_m = threshold;
  const NodeId l0 = ids[0], l1 = ids[half / 2], l2 = ids[half - 1];
  const NodeId h0 = ids[half], h1 = ids[(half + ids.size()) / 2], h2 = ids.back();
  ASSERT_GE(std::max(spread(l0, l1, l2), spread(h0, h1, h2)), threshold);
  absl::StatusOr<LoopClosureResult> joined =
      CloseLoops(split, options, matches({{l0, h0}, {l1, h1}, {l2, h2}}));
  ASSERT_TRUE(joined.ok()) << joined.status();
  EXPECT_EQ(joined->num_components, 1);
  EXPECT_EQ(joined->stats.rejected_by_spread, 0);
}

TEST(LoopClosureTest, DefaultsArePinned) {
  const LoopClosureOptions o;
  EXPECT_TRUE(Validate(o).ok());
  EXPECT_DOUBLE_EQ(o.loop_radius_m, 4.0);
  EXPECT_EQ(o.min_hops, 3);
  EXPECT_EQ(o.max_candidates_per_node, 4);
  EXPECT_EQ(o.cross_frame_candidates, 4);
  EXPECT_EQ(o.min_cross_frame_support, 3);
  EXPECT_DOUBLE_EQ(o.single_match_inlier_fraction, 1.5);
  EXPECT_DOUBLE_EQ(o.min_cross_frame_inlier_fraction, 0.8);
  EXPECT_DOUBLE_EQ(o.min_sigma_m, 0.01);
  EXPECT_EQ(o.max_rounds, 3);
  EXPECT_EQ(o.proximity_passes, 2);
  EXPECT_FALSE(o.remeasure_sequential);
  EXPECT_DOUBLE_EQ(o.remeasure_max_change_m, 0.3);
  EXPECT_DOUBLE_EQ(o.remeasure_max_change_rad, 0.1);
  EXPECT_DOUBLE_EQ(o.min_unlinked_support_spread_m, 0.0);
}

}  // namespace
}  // namespace panoloc::core

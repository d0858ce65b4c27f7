#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/pose2.h"
#include "core/pose_graph.h"
#include "core/pose_graph_consistency.h"
#include "core/pose_graph_optimizer.h"
#include "core/relative_localization.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/core/pose_graph_testing.h"

namespace panoloc::core {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::AddFalseLoops;
using testing::ErrorAgainstTruth;
using testing::InitialErrorAgainstTruth;
using testing::ManhattanWalk;
using testing::NoiseModel;
using testing::PositionError;
using testing::SimulatedGraph;
using testing::SquareLoop;

constexpr double kDegree = std::numbers::pi / 180.0;

// Odometry between consecutive nodes 1 m (or 0.5 m) apart: 2 cm per axis, 0.5 degrees. Loop
// closures (scan matches): 3 cm, 0.5 degrees.
const NoiseModel kOdometry{.sigma_xy_m = 0.02, .sigma_phi_rad = 0.5 * kDegree};
const NoiseModel kLoop{.sigma_xy_m = 0.03, .sigma_phi_rad = 0.5 * kDegree};

// The grid world of most tests: 400 nodes 1 m apart on the streets of 4 x 4 blocks of 4 m.
SimulatedGraph Manhattan400() {
  return ManhattanWalk(/*num_nodes=*/400, /*block_m=*/4.0, /*step_m=*/1.0, /*num_blocks=*/4,
                       kOdometry, kLoop, /*seed=*/7);
}

// Bounds on the position error of the optimised Manhattan400 graph against the truth, metres.
constexpr double kGridRmsBoundM = 0.15;
constexpr double kGridMaxBoundM = 0.30;

std::string Describe(const PoseGraphResult& result) { return result.summary.DebugString(); }

TEST(PoseGraphOptionsTest, DefaultsArePinned) {
  const PoseGraphOptions options;
  EXPECT_TRUE(options.switchable_loops);
  EXPECT_DOUBLE_EQ(options.switch_prior_sigma, 0.25);
  EXPECT_DOUBLE_EQ(options.switch_rejection_threshold, 0.5);
  EXPECT_EQ(options.loop_loss, LoopLoss::kNone);
  EXPECT_DOUBLE_EQ(options.loop_loss_scale, 3.0);
  EXPECT_EQ(options.max_iterations, 100);
  EXPECT_EQ(options.num_threads, 1);
  EXPECT_TRUE(options.warm_start);
  EXPECT_EQ(options.sparse_backend, SparseBackend::kEigenSparse);
  EXPECT_TRUE(Validate(options).ok());
  EXPECT_NEAR(CycleCheckOptions().max_chi2, 11.345, 1e-3);  // chi2(3 dof), 99 %
  EXPECT_TRUE(Validate(CycleCheckOptions()).ok());
}

TEST(PoseGraphOptionsTest, RejectsBadOptions) {
  PoseGraphOptions options;
  options.switch_prior_sigma = 0.0;
  EXPECT_EQ(Validate(options).code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.max_iterations = 0;
  EXPECT_EQ(Validate(options).code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.switch_rejection_threshold = 1.0;
  EXPECT_EQ(Validate(options).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(OptimizePoseGraph(Manhattan400().graph, options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(PoseGraphTest, SqrtInformationWhitensTheCovariance) {
  Eigen::Matrix3d c;
  c << 0.04, 0.01, 0.002,  //
      0.01, 0.09, -0.003,  //
      0.002, -0.003, 0.01;
  const absl::StatusOr<Eigen::Matrix3d> u = SqrtInformation(c);
  ASSERT_TRUE(u.ok()) << u.status();
  EXPECT_TRUE(((u->transpose() * *u) * c).isIdentity(1e-9));
  EXPECT_TRUE(u->isUpperTriangular(1e-12));
  // A partial localization: a corridor direction with the unknown variance stays usable.
  const Eigen::Matrix3d partial =
      Eigen::Vector3d(kUnknownTranslationVariance, 1e-6, 1e-8).asDiagonal();
  EXPECT_TRUE(SqrtInformation(partial).ok());
}

// --- Square loop and Manhattan world: accuracy against the truth ---

TEST(PoseGraphTest, SquareLoopClosureRemovesMostOfTheDrift) {
  // 10 m square, a node every 0.5 m, two laps: 161 nodes, the 81 of the second lap (the last
  // back at the start) closing a loop each.
  const SimulatedGraph sim = SquareLoop(10.0, 0.5, /*laps=*/2, kOdometry, kLoop, /*seed=*/3);
  ASSERT_EQ(sim.num_loops, 81);
  const PositionError before = InitialErrorAgainstTruth(sim);
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(sim.graph, {});
  ASSERT_TRUE(result.ok()) << result.status();
  const PositionError after = ErrorAgainstTruth(sim.truth, 0, result->poses);
  RecordProperty("rms_before_m", std::to_string(before.rms_m));
  RecordProperty("rms_after_m", std::to_string(after.rms_m));
  // The odometry alone drifts by decimetres; the closed loops bring it to centimetres.
  EXPECT_GT(before.rms_m, 0.3) << "the test needs visible drift";
  EXPECT_LT(after.rms_m, 0.25 * before.rms_m) << Describe(*result);
  EXPECT_LT(after.max_m, 0.20) << Describe(*result);
  EXPECT_THAT(result->gauge_nodes, ElementsAre(0));
  EXPECT_EQ(result->poses.at(0).x(), 0.0);  // the gauge did not move
  for (const PoseGraphEdgeResult& edge : result->edges) {
    EXPECT_FALSE(edge.rejected);
    EXPECT_TRUE(edge.optimized);
  }
}

TEST(PoseGraphTest, ManhattanWorldIsRecoveredFromDriftingOdometry) {
  const SimulatedGraph sim = Manhattan400();
  ASSERT_GT(sim.num_loops, 50);
  const PositionError before = InitialErrorAgainstTruth(sim);
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(sim.graph, {});
  ASSERT_TRUE(result.ok()) << result.status();
  const PositionError after = ErrorAgainstTruth(sim.truth, 0, result->poses);
  RecordProperty("rms_before_m", std::to_string(before.rms_m));
  RecordProperty("rms_after_m", std::to_string(after.rms_m));
  // Metres of drift become about a decimetre at worst (0.11 m RMS, 0.20 m max when written):
  // at least five times closer to the truth, and within kGridRmsBoundM / kGridMaxBoundM.
  EXPECT_GT(before.rms_m, 1.0) << "the test needs metres of drift";
  EXPECT_LT(after.rms_m, 0.2 * before.rms_m) << Describe(*result);
  EXPECT_LT(after.rms_m, kGridRmsBoundM) << Describe(*result);
  EXPECT_LT(after.max_m, kGridMaxBoundM) << Describe(*result);
  int rejected = 0;
  double chi2_sum = 0.0;
  for (const PoseGraphEdgeResult& edge : result->edges) {
    rejected += edge.rejected ? 1 : 0;
    chi2_sum += edge.chi2;
  }
  EXPECT_EQ(rejected, 0) << "a correct loop was switched off";
  // At the optimum of a consistent graph the total chi2 is about the redundancy, 3 (edges -
  // nodes + 1); far more would mean a wrong residual or information.
  const double redundancy = 3.0 * (sim.graph.edges.size() - sim.graph.nodes.size() + 1);
  EXPECT_LT(chi2_sum, 1.5 * redundancy);
  EXPECT_GT(chi2_sum, 0.5 * redundancy);
  EXPECT_GT(result->summary.iterations, 0);
  EXPECT_LT(result->summary.final_cost, result->summary.initial_cost);
}

TEST(PoseGraphTest, SuiteSparseBackendGivesTheSameSolution) {
  const SimulatedGraph sim = Manhattan400();
  PoseGraphOptions suite_sparse;
  suite_sparse.sparse_backend = SparseBackend::kSuiteSparse;
  const absl::StatusOr<PoseGraphResult> a = OptimizePoseGraph(sim.graph, {});
  const absl::StatusOr<PoseGraphResult> b = OptimizePoseGraph(sim.graph, suite_sparse);
  ASSERT_TRUE(a.ok() && b.ok());
  for (const auto& [id, pose] : a->poses) {
    EXPECT_NEAR(pose.x(), b->poses.at(id).x(), 1e-4) << id;
    EXPECT_NEAR(pose.y(), b->poses.at(id).y(), 1e-4) << id;
  }
}

// --- False loop closures ---

struct RobustCase {
  std::string name;
  bool switchable = true;
  LoopLoss loss = LoopLoss::kNone;
  bool warm_start = true;
};

class FalseLoopTest : public ::testing::TestWithParam<RobustCase> {};

TEST_P(FalseLoopTest, FalseLoopsDoNotWreckTheMap) {
  SimulatedGraph sim = Manhattan400();
  const int true_edges = static_cast<int>(sim.graph.edges.size());
  const absl::StatusOr<PoseGraphResult> clean = OptimizePoseGraph(sim.graph, {});
  ASSERT_TRUE(clean.ok()) << clean.status();
  const PositionError clean_error = ErrorAgainstTruth(sim.truth, 0, clean->poses);
  const std::vector<int> false_loops =
      AddFalseLoops(sim, /*count=*/4, /*min_distance_m=*/3.0, kLoop, /*seed=*/11);
  PoseGraphOptions options;
  options.switchable_loops = GetParam().switchable;
  options.loop_loss = GetParam().loss;
  options.warm_start = GetParam().warm_start;
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(sim.graph, options);
  ASSERT_TRUE(result.ok()) << result.status();
  const PositionError after = ErrorAgainstTruth(sim.truth, 0, result->poses);
  RecordProperty("rms_after_m", std::to_string(after.rms_m));
  // As good as the map without the false loops: within 1 cm RMS of it, and in its bounds.
  EXPECT_LT(after.rms_m, clean_error.rms_m + 0.01) << Describe(*result);
  EXPECT_LT(after.rms_m, kGridRmsBoundM) << Describe(*result);
  EXPECT_LT(after.max_m, kGridMaxBoundM) << Describe(*result);
  if (GetParam().switchable) {
    for (const int e : false_loops) {
      EXPECT_TRUE(result->edges[e].rejected) << sim.graph.edges[e].DebugString() << " switch "
                                             << result->edges[e].switch_value;
      EXPECT_LT(result->edges[e].switch_value, 0.1);
    }
    for (int e = 0; e < true_edges; ++e) {
      EXPECT_FALSE(result->edges[e].rejected) << sim.graph.edges[e].DebugString();
    }
  }
  for (const int e : false_loops) {
    EXPECT_GT(result->edges[e].chi2, 1000.0) << "the false loop was bent into the map";
  }
}

INSTANTIATE_TEST_SUITE_P(Robust, FalseLoopTest,
                         ::testing::Values(RobustCase{"Switchable", true, LoopLoss::kNone},
                                           RobustCase{"SwitchableColdStart", true, LoopLoss::kNone,
                                                      false},
                                           RobustCase{"SwitchableCauchy", true, LoopLoss::kCauchy},
                                           RobustCase{"Cauchy", false, LoopLoss::kCauchy}),
                         [](const auto& info) { return info.param.name; });

TEST(PoseGraphTest, WithoutRobustnessFalseLoopsBendTheMap) {
  // The control for FalseLoopTest: the same graph with plain loop constraints is wrecked.
  SimulatedGraph sim = Manhattan400();
  AddFalseLoops(sim, 4, 3.0, kLoop, 11);
  PoseGraphOptions options;
  options.switchable_loops = false;
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(sim.graph, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(ErrorAgainstTruth(sim.truth, 0, result->poses).rms_m, 3.0 * kGridRmsBoundM);
}

// --- Cycle consistency of loop candidates ---

TEST(CycleConsistencyTest, AcceptsTrueAndRejectsFalseCandidates) {
  SimulatedGraph sim = Manhattan400();
  // The candidates are checked against the odometry chain and the loops before them.
  PoseGraph graph = sim.graph;
  std::vector<PoseGraphEdge> true_candidates;
  while (graph.edges.back().kind == ConstraintKind::kLoopClosure &&
         true_candidates.size() < 10) {
    true_candidates.push_back(graph.edges.back());
    graph.edges.pop_back();
  }
  ASSERT_EQ(true_candidates.size(), 10u);
  for (const PoseGraphEdge& candidate : true_candidates) {
    const absl::StatusOr<CycleCheckResult> check = CheckCycleConsistency(graph, candidate, {});
    ASSERT_TRUE(check.ok()) << check.status();
    EXPECT_TRUE(check->accepted()) << candidate.DebugString() << " " << check->DebugString();
    EXPECT_EQ(check->path.front(), candidate.from);
    EXPECT_EQ(check->path.back(), candidate.to);
  }
  // Wrong by 2 m along the street, or by 90 degrees.
  for (const Pose2& error : {Pose2(2.0, 0.0, 0.0), Pose2(0.0, 0.0, 90.0 * kDegree)}) {
    PoseGraphEdge candidate = true_candidates.front();
    candidate.T_from_to = candidate.T_from_to * error;
    const absl::StatusOr<CycleCheckResult> check = CheckCycleConsistency(graph, candidate, {});
    ASSERT_TRUE(check.ok()) << check.status();
    EXPECT_EQ(check->verdict, CycleVerdict::kInconsistent) << check->DebugString();
  }
}

TEST(CycleConsistencyTest, ComposesThePathWithItsCovariance) {
  // A chain 0 -> 1 <- 2: the second edge is travelled backwards.
  PoseGraph graph;
  for (NodeId id = 0; id < 3; ++id) graph.nodes.push_back({.id = id, .pose = Pose2(), .fixed = false});
  const Eigen::Matrix3d c = NoiseModel{0.05, 0.02}.Covariance();
  graph.edges.push_back({.from = 0, .to = 1, .T_from_to = Pose2(1.0, 0.0, 0.5), .covariance = c});
  graph.edges.push_back({.from = 2, .to = 1, .T_from_to = Pose2(0.0, 1.0, 0.0), .covariance = c});
  PoseGraphEdge candidate{.from = 0, .to = 2, .T_from_to = Pose2(), .covariance = c};
  candidate.T_from_to = Pose2(1.0, 0.0, 0.5) * Pose2(0.0, 1.0, 0.0).inverse();
  const absl::StatusOr<CycleCheckResult> check = CheckCycleConsistency(graph, candidate, {});
  ASSERT_TRUE(check.ok()) << check.status();
  EXPECT_THAT(check->path, ElementsAre(0, 1, 2));
  EXPECT_NEAR(check->chi2, 0.0, 1e-12);
  const PoseWithCovariance expected =
      Concatenate({Pose2(1.0, 0.0, 0.5), c}, InvertRelativePose({Pose2(0.0, 1.0, 0.0), c}));
  EXPECT_TRUE(check->T_from_to_path.covariance.isApprox(expected.covariance, 1e-12));
  // Unconnected ends: nothing to check.
  graph.nodes.push_back({.id = 7, .pose = Pose2(), .fixed = false});
  candidate.to = 7;
  const absl::StatusOr<CycleCheckResult> apart = CheckCycleConsistency(graph, candidate, {});
  ASSERT_TRUE(apart.ok());
  EXPECT_EQ(apart->verdict, CycleVerdict::kNoCycle);
  EXPECT_FALSE(apart->accepted());
}

TEST(CycleConsistencyTest, InverseCovarianceMatchesNumericalJacobian) {
  const PoseWithCovariance t{Pose2(1.5, -0.7, 0.9), Eigen::Matrix3d::Identity()};
  Eigen::Matrix3d j;
  constexpr double kStep = 1e-6;
  for (int k = 0; k < 3; ++k) {
    Eigen::Vector3d d = Eigen::Vector3d::Zero();
    d(k) = kStep;
    const Pose2 plus = Pose2(t.pose.x() + d(0), t.pose.y() + d(1), t.pose.phi() + d(2)).inverse();
    const Pose2 minus = Pose2(t.pose.x() - d(0), t.pose.y() - d(1), t.pose.phi() - d(2)).inverse();
    j.col(k) << (plus.x() - minus.x()) / (2 * kStep), (plus.y() - minus.y()) / (2 * kStep),
        NormalizeAngle(plus.phi() - minus.phi()) / (2 * kStep);
  }
  const PoseWithCovariance inverse = InvertRelativePose(t);
  EXPECT_TRUE(inverse.covariance.isApprox(j * j.transpose(), 1e-6)) << inverse.covariance;
  EXPECT_NEAR((t.pose * inverse.pose).translation().norm(), 0.0, 1e-12);
}

// --- Bad input ---

PoseGraph SmallGraph() {
  PoseGraph graph;
  for (NodeId id = 0; id < 3; ++id) graph.nodes.push_back({.id = id, .pose = Pose2(id, 0.0, 0.0)});
  const Eigen::Matrix3d c = kOdometry.Covariance();
  graph.edges.push_back({.from = 0, .to = 1, .T_from_to = Pose2(1.0, 0.0, 0.0), .covariance = c});
  graph.edges.push_back({.from = 1, .to = 2, .T_from_to = Pose2(1.0, 0.0, 0.0), .covariance = c});
  return graph;
}

void ExpectInvalid(const PoseGraph& graph, const std::string& message) {
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(graph, {});
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument) << result.status();
  EXPECT_THAT(std::string(result.status().message()), HasSubstr(message));
  EXPECT_EQ(OptimizePoseGraphWindow(graph, std::vector<NodeId>{0}, 1, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(PoseGraphBadInputTest, UnknownNode) {
  PoseGraph graph = SmallGraph();
  graph.edges[1].to = 99;
  ExpectInvalid(graph, "edge 1 (1 -> 99, SEQUENTIAL) references unknown node 99");
  EXPECT_EQ(ConnectedComponents(graph).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(PoseGraphBadInputTest, SingularCovariance) {
  PoseGraph graph = SmallGraph();
  graph.edges[0].covariance = Eigen::Vector3d(1e-4, 1e-4, 0.0).asDiagonal();
  ExpectInvalid(graph, "edge 0 (0 -> 1, SEQUENTIAL): covariance is not positive definite");
  graph.edges[0].covariance = Eigen::Matrix3d::Zero();
  ExpectInvalid(graph, "not positive definite");
  graph.edges[0].covariance = -Eigen::Matrix3d::Identity();
  ExpectInvalid(graph, "not positive definite");
}

TEST(PoseGraphBadInputTest, NanOrAsymmetricCovariance) {
  PoseGraph graph = SmallGraph();
  graph.edges[1].covariance(0, 0) = std::nan("");
  ExpectInvalid(graph, "edge 1 (1 -> 2, SEQUENTIAL): covariance is not finite");
  graph = SmallGraph();
  graph.edges[1].covariance(0, 1) = 1e-5;
  ExpectInvalid(graph, "covariance is not symmetric");
}

TEST(PoseGraphBadInputTest, NanPose) {
  PoseGraph graph = SmallGraph();
  graph.nodes[2].pose = Pose2(std::nan(""), 0.0, 0.0);
  ExpectInvalid(graph, "node 2 has a non-finite pose");
  graph = SmallGraph();
  graph.edges[0].T_from_to = Pose2(0.0, std::numeric_limits<double>::infinity(), 0.0);
  ExpectInvalid(graph, "edge 0 (0 -> 1, SEQUENTIAL) has a non-finite measurement");
}

TEST(PoseGraphBadInputTest, DuplicateIdSelfLoopAndSwitch) {
  PoseGraph graph = SmallGraph();
  graph.nodes[2].id = 1;
  ExpectInvalid(graph, "node id 1 is duplicated");
  graph = SmallGraph();
  graph.edges[1].from = 2;
  ExpectInvalid(graph, "joins a node to itself");
  graph = SmallGraph();
  graph.edges[1].initial_switch = 1.5;
  ExpectInvalid(graph, "initial_switch 1.5 outside [0, 1]");
}

TEST(PoseGraphBadInputTest, CycleCheckRefusesBadCandidates) {
  const PoseGraph graph = SmallGraph();
  PoseGraphEdge candidate{
      .from = 0, .to = 42, .T_from_to = Pose2(), .covariance = kLoop.Covariance()};
  EXPECT_EQ(CheckCycleConsistency(graph, candidate, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  candidate.to = 2;
  candidate.covariance = Eigen::Matrix3d::Zero();
  const absl::StatusOr<CycleCheckResult> singular = CheckCycleConsistency(graph, candidate, {});
  EXPECT_EQ(singular.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(singular.status().message()), HasSubstr("not positive definite"));
}

TEST(PoseGraphBadInputTest, NonConvergenceIsAStatusAndReturnsNoPoses) {
  const SimulatedGraph sim = Manhattan400();
  PoseGraphOptions options;
  options.max_iterations = 1;
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(sim.graph, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kDeadlineExceeded) << result.status();
  EXPECT_THAT(std::string(result.status().message()), HasSubstr("did not converge"));
}

// --- Components and gauges ---

TEST(PoseGraphTest, TwoComponentsGetTwoGauges) {
  SimulatedGraph a = SquareLoop(6.0, 0.5, 1, kOdometry, kLoop, /*seed=*/21, /*id_offset=*/0);
  SimulatedGraph b = SquareLoop(6.0, 0.5, 1, kOdometry, kLoop, /*seed=*/22, /*id_offset=*/1000);
  PoseGraph graph = a.graph;
  graph.nodes.insert(graph.nodes.end(), b.graph.nodes.begin(), b.graph.nodes.end());
  graph.edges.insert(graph.edges.end(), b.graph.edges.begin(), b.graph.edges.end());
  // Move the second component's estimate far away: only its own gauge holds it.
  const Pose2 offset(50.0, -20.0, 1.0);
  for (std::size_t i = a.graph.nodes.size(); i < graph.nodes.size(); ++i) {
    graph.nodes[i].pose = offset * graph.nodes[i].pose;
  }
  const absl::StatusOr<std::vector<std::vector<NodeId>>> components = ConnectedComponents(graph);
  ASSERT_TRUE(components.ok());
  ASSERT_EQ(components->size(), 2u);
  EXPECT_EQ(components->at(0).front(), 0);
  EXPECT_EQ(components->at(1).front(), 1000);
  EXPECT_EQ(components->at(1).size(), b.graph.nodes.size());

  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(graph, {});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_THAT(result->gauge_nodes, ElementsAre(0, 1000));
  EXPECT_EQ(result->components.size(), 2u);
  // Each component comes out as it does alone, in its own frame.
  const absl::StatusOr<PoseGraphResult> alone_a = OptimizePoseGraph(a.graph, {});
  const absl::StatusOr<PoseGraphResult> alone_b = OptimizePoseGraph(b.graph, {});
  ASSERT_TRUE(alone_a.ok() && alone_b.ok());
  for (const auto& [id, pose] : result->poses) {
    const Pose2 expected = id < 1000 ? alone_a->poses.at(id) : offset * alone_b->poses.at(id);
    EXPECT_LT((pose.translation() - expected.translation()).norm(), 1e-5) << id;
    EXPECT_LT(std::abs(NormalizeAngle(pose.phi() - expected.phi())), 1e-6) << id;
  }
  EXPECT_EQ(result->poses.at(1000).x(), graph.nodes[a.graph.nodes.size()].pose.x());

  // A constraint between them merges the two into one component with one gauge.
  graph.edges.push_back({.from = 5, .to = 1005, .T_from_to = Pose2(), .covariance =
                                                                           kLoop.Covariance()});
  const absl::StatusOr<std::vector<std::vector<NodeId>>> merged = ConnectedComponents(graph);
  ASSERT_TRUE(merged.ok());
  EXPECT_EQ(merged->size(), 1u);
  const absl::StatusOr<PoseGraphResult> joined = OptimizePoseGraph(graph, {});
  ASSERT_TRUE(joined.ok()) << joined.status();
  EXPECT_THAT(joined->gauge_nodes, ElementsAre(0));
}

TEST(PoseGraphTest, GivenFixedNodeIsTheGaugeAndAnIsolatedNodeItsOwn) {
  PoseGraph graph = SmallGraph();
  graph.nodes[1].fixed = true;
  graph.nodes[0].pose = Pose2(-0.5, 0.2, 0.1);  // inconsistent with the edge 0 -> 1
  graph.nodes.push_back({.id = 9, .pose = Pose2(3.0, 3.0, 0.0)});
  const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(graph, {});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_THAT(result->gauge_nodes, ElementsAre(1, 9));
  EXPECT_EQ(result->poses.at(1).x(), 1.0);
  EXPECT_NEAR(result->poses.at(0).x(), 0.0, 1e-6);
  EXPECT_NEAR(result->poses.at(0).phi(), 0.0, 1e-6);
  EXPECT_EQ(result->poses.at(9).x(), 3.0);
  EXPECT_EQ(result->components.size(), 2u);
}

// --- Windowed optimisation ---

TEST(PoseGraphWindowTest, AgreesWithFullOptimisationOnALocalLoop) {
  // The optimised square (one lap), then a small 2 m square driven from its last node, closed
  // by a new loop between the small square's first and last node.
  SimulatedGraph sim = SquareLoop(8.0, 0.5, 1, kOdometry, kLoop, /*seed=*/31);
  const absl::StatusOr<PoseGraphResult> before = OptimizePoseGraph(sim.graph, {});
  ASSERT_TRUE(before.ok()) << before.status();
  PoseGraph graph = sim.graph;
  for (PoseGraphNode& node : graph.nodes) node.pose = before->poses.at(node.id);
  std::mt19937 rng(5);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const NodeId start = graph.nodes.back().id;
  Pose2 truth = sim.truth.back();
  Pose2 estimate = graph.nodes.back().pose;
  const auto noisy = [&](const Pose2& p, const NoiseModel& n) {
    return Pose2(p.x() + n.sigma_xy_m * gauss(rng), p.y() + n.sigma_xy_m * gauss(rng),
                 p.phi() + n.sigma_phi_rad * gauss(rng));
  };
  NodeId id = start;
  for (int k = 0; k < 16; ++k) {
    // 0.5 m steps, a right turn every 4 steps: a 2 m square back to `start`.
    const Pose2 step(0.5, 0.0, (k % 4 == 3) ? -90.0 * kDegree : 0.0);
    const Pose2 measured = noisy(step, kOdometry);
    truth = truth * step;
    estimate = estimate * measured;
    graph.nodes.push_back({.id = id + 1, .pose = estimate});
    graph.edges.push_back({.from = id, .to = id + 1, .T_from_to = measured,
                           .covariance = kOdometry.Covariance()});
    ++id;
  }
  const NodeId newest = id;
  graph.edges.push_back({.from = start, .to = newest, .T_from_to = noisy(Pose2(), kLoop),
                         .covariance = kLoop.Covariance(), .kind = ConstraintKind::kLoopClosure});

  const absl::StatusOr<PoseGraphResult> full = OptimizePoseGraph(graph, {});
  ASSERT_TRUE(full.ok()) << full.status();
  const std::vector<NodeId> seeds = {start, newest};
  const absl::StatusOr<PoseGraphResult> window = OptimizePoseGraphWindow(graph, seeds, 10, {});
  ASSERT_TRUE(window.ok()) << window.status();
  EXPECT_GT(window->summary.num_constant_nodes, 0);
  EXPECT_LT(window->summary.num_free_nodes, static_cast<int>(graph.nodes.size()) / 2);
  constexpr double kAgreementM = 0.005;
  constexpr double kAgreementRad = 0.05 * kDegree;
  for (const auto& [node, pose] : full->poses) {
    const Pose2 d = Pose2::Between(pose, window->poses.at(node));
    EXPECT_LT(d.translation().norm(), kAgreementM) << node;
    EXPECT_LT(std::abs(d.phi()), kAgreementRad) << node;
  }
  // The window closed the small loop: the newest node moved back near its start.
  EXPECT_LT(Pose2::Between(window->poses.at(start), window->poses.at(newest)).translation().norm(),
            0.1);
  // Nodes beyond the window were held exactly.
  const absl::StatusOr<std::vector<NodeId>> inside = NodesWithinHops(graph, seeds, 10);
  ASSERT_TRUE(inside.ok());
  int held = 0;
  for (const PoseGraphNode& node : graph.nodes) {
    if (std::find(inside->begin(), inside->end(), node.id) != inside->end()) continue;
    EXPECT_EQ(window->poses.at(node.id).x(), node.pose.x());
    EXPECT_EQ(window->poses.at(node.id).phi(), node.pose.phi());
    ++held;
  }
  EXPECT_GT(held, 20);
}

TEST(PoseGraphWindowTest, HopsSelectTheNeighbourhood) {
  const PoseGraph graph = SmallGraph();
  const std::vector<NodeId> seed = {0};
  EXPECT_THAT(*NodesWithinHops(graph, seed, 0), ElementsAre(0));
  EXPECT_THAT(*NodesWithinHops(graph, seed, 1), ElementsAre(0, 1));
  EXPECT_THAT(*NodesWithinHops(graph, seed, 5), ElementsAre(0, 1, 2));
  EXPECT_EQ(NodesWithinHops(graph, std::vector<NodeId>{8}, 1).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(NodesWithinHops(graph, seed, -1).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace panoloc::core

// Global relocalization verified at point level (core/verified_relocalization.h): contradicted
// hypotheses are dropped, the right one ranks first, the ambiguity flag and the confidence
// follow the verified scores; degenerate input gives no answer. The scores against the
// reference poses of real logs are in tests/tools/eval_relocalize_test.cc.
#include "core/verified_relocalization.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <string>
#include <vector>

#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;

EngineOptions SickMappingOptions() {
  SensorInfo sick;
  sick.field_of_view_rad = 180.0 * kDeg;
  sick.angular_resolution_rad = 1.0 * kDeg;
  return EngineOptionsForSensor(sick, EngineMode::kMapping);
}

VerifiedRelocalizationOptions OptionsFor(const EngineOptions& engine) {
  VerifiedRelocalizationOptions options;
  options.relocalization = testing::RelocalizationOptionsFor(engine);
  options.verification = engine.verification;
  return options;
}

const testing::RelocalizationCase& IntelExcerpt() {
  static const testing::RelocalizationCase* c = new testing::RelocalizationCase(testing::MakeCase(
      testing::LogScans(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz"),
      SickMappingOptions()));
  return *c;
}

// A node whose scan has points and at least a few segments.
const Node* SomeNode(const GraphMap& map) {
  for (NodeId id : map.NodeIds()) {
    const Node* node = map.FindNode(id);
    if (node->scan.points.size() > 100 && node->scan.size() >= 5) return node;
  }
  return nullptr;
}

TEST(VerifiedRelocalizationTest, ValidateRejectsBadOptions) {
  EXPECT_TRUE(Validate(VerifiedRelocalizationOptions{}).ok());
  VerifiedRelocalizationOptions o;
  o.max_hypotheses = 0;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.ambiguity_ratio = 0.0;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.max_verified = -1;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.min_confident_score = -1.0;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.min_confidence = 1.5;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.confidence_weights[2] = std::nan("");
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.verification.min_inlier_fraction = 2.0;
  EXPECT_FALSE(Validate(o).ok());
}

TEST(VerifiedRelocalizationTest, EmptyMapOrScanGivesNoAnswer) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  ASSERT_FALSE(c.queries.empty());
  const VerifiedRelocalizationOptions options = OptionsFor(SickMappingOptions());
  VerifiedRelocalizationResult r = RelocalizeVerified(c.queries.front(), GraphMap(), options);
  EXPECT_TRUE(r.hypotheses.empty());
  EXPECT_FALSE(r.ambiguous);
  EXPECT_EQ(r.confidence, 0.0);
  r = RelocalizeVerified(SegmentScan(), c.map, options);
  EXPECT_TRUE(r.hypotheses.empty());
  EXPECT_EQ(r.map_nodes, c.map.num_nodes());
  EXPECT_TRUE(VerifyRelocalization(SegmentScan(), c.map, RelocalizationResult{}, options)
                  .hypotheses.empty());
}

// A node's own scan as the query: the hypothesis at the node's pose is right, one 3 m and
// 90 degrees away is contradicted by the points and dropped, whatever their order.
TEST(VerifiedRelocalizationTest, DropsAContradictedHypothesisAndRanksTheRightOneFirst) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  PoseHypothesis right;
  right.node = node->id;
  right.frame = node->frame;
  right.pose = node->pose;
  right.status = LocalizationStatus::kComplete;
  PoseHypothesis wrong = right;
  wrong.pose = node->pose * Pose2(3.0, 0.0, 90.0 * kDeg);
  RelocalizationResult dp;
  dp.hypotheses = {wrong, right};  // the DP ranked the wrong one first
  const VerifiedRelocalizationResult r =
      VerifyRelocalization(node->scan, c.map, dp, OptionsFor(SickMappingOptions()));
  EXPECT_EQ(r.verified, 2);
  EXPECT_EQ(r.rejected, 1);
  ASSERT_EQ(r.hypotheses.size(), 1u);
  const VerifiedRelocalizationHypothesis& best = r.hypotheses.front();
  EXPECT_EQ(best.hypothesis.node, node->id);
  EXPECT_EQ(best.dp_rank, 1);
  const Pose2 error = node->pose.inverse() * best.hypothesis.pose;
  EXPECT_LT(error.translation().norm(), 0.02) << error.DebugString();
  EXPECT_LT(std::abs(error.phi()), 0.5 * kDeg);
  EXPECT_GT(best.evidence.InlierFraction(), 0.9);
  // Alone and strong: not ambiguous, confident.
  EXPECT_FALSE(r.ambiguous);
  EXPECT_GE(r.confidence, 0.985);
  EXPECT_LE(r.confidence, 1.0);
  EXPECT_TRUE(r.confident);
  EXPECT_EQ(r.runner_up_score, 0.0);
  EXPECT_DOUBLE_EQ(r.best_score, best.evidence.score);
}

// Two DP hypotheses that refine to the same place are one answer, not an ambiguity; a best whose
// verified score is below min_confident_score is no confident answer.
TEST(VerifiedRelocalizationTest, SamePlaceIsOneAnswerAndAWeakBestIsNotConfident) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  PoseHypothesis right;
  right.node = node->id;
  right.frame = node->frame;
  right.pose = node->pose;
  RelocalizationResult dp;
  dp.hypotheses = {right, right};
  VerifiedRelocalizationOptions options = OptionsFor(SickMappingOptions());
  // Two hypotheses refined to the same place are one: not ambiguous.
  VerifiedRelocalizationResult r = VerifyRelocalization(node->scan, c.map, dp, options);
  ASSERT_EQ(r.hypotheses.size(), 1u);
  EXPECT_FALSE(r.ambiguous);
  // A weak best is no confident answer: above every possible score.
  options.min_confident_score = 1e9;
  r = VerifyRelocalization(node->scan, c.map, dp, options);
  ASSERT_EQ(r.hypotheses.size(), 1u);
  EXPECT_TRUE(r.ambiguous);
  EXPECT_FALSE(r.confident);
}

// RelocalizeVerified with a node's own scan finds that place first, in the node's frame.
TEST(VerifiedRelocalizationTest, FindsTheNodeOfItsOwnScan) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  const VerifiedRelocalizationResult r =
      RelocalizeVerified(node->scan, c.map, OptionsFor(SickMappingOptions()));
  EXPECT_EQ(r.nodes_matched, std::min(c.map.num_nodes(), 100));
  ASSERT_FALSE(r.hypotheses.empty());
  EXPECT_LE(static_cast<int>(r.hypotheses.size()), 5);
  const PoseHypothesis& best = r.hypotheses.front().hypothesis;
  const Node* found = c.map.FindNode(best.node);
  ASSERT_NE(found, nullptr);
  EXPECT_EQ(best.frame, node->frame);
  EXPECT_LT((best.pose.translation() - node->pose.translation()).norm(), 0.05)
      << best.pose.DebugString() << " vs " << node->pose.DebugString();
  EXPECT_LT(std::abs(NormalizeAngle(best.pose.phi() - node->pose.phi())), 1.0 * kDeg);
  for (size_t i = 1; i < r.hypotheses.size(); ++i) {
    EXPECT_LE(r.hypotheses[i].evidence.score, r.hypotheses[i - 1].evidence.score);
  }
}

// The same scene stored in two frames (a twin the map cannot tell apart): both hypotheses verify
// equally, at different places, so the answer is ambiguous with no confidence, and both are
// returned.
TEST(VerifiedRelocalizationTest, EqualScoresInTwoFramesAreAmbiguous) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  GraphMap twins;
  Node copy;
  copy.scan = node->scan;
  absl::StatusOr<NodeId> a = twins.AddInitialNode(copy);
  absl::StatusOr<NodeId> b = twins.AddInitialNode(copy);
  ASSERT_TRUE(a.ok() && b.ok());
  RelocalizationResult dp;
  for (NodeId id : {*a, *b}) {
    PoseHypothesis h;
    h.node = id;
    h.frame = twins.FindNode(id)->frame;
    dp.hypotheses.push_back(h);
  }
  const VerifiedRelocalizationResult r =
      VerifyRelocalization(node->scan, twins, dp, OptionsFor(SickMappingOptions()));
  ASSERT_EQ(r.hypotheses.size(), 2u);
  EXPECT_NE(r.hypotheses[0].hypothesis.frame, r.hypotheses[1].hypothesis.frame);
  EXPECT_TRUE(r.ambiguous);
  EXPECT_FALSE(r.confident);
  EXPECT_DOUBLE_EQ(r.runner_up_score, r.best_score);
  // Equal scores: a margin of 0, so at most a middling confidence.
  EXPECT_LT(r.confidence, 0.985);
}

// The search is stopped by its check (a client's deadline) within one candidate's work, and
// says why; a check that always passes changes nothing.
TEST(VerifiedRelocalizationTest, ACheckThatFailsStopsTheSearch) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  VerifiedRelocalizationOptions options = OptionsFor(SickMappingOptions());
  for (int threads : {1, 2}) {
    options.relocalization.matcher.num_threads = threads;
    std::atomic<int> calls{0};
    const int allowed = 5;
    absl::StatusOr<VerifiedRelocalizationResult> stopped =
        RelocalizeVerified(node->scan, c.map, options, [&]() -> absl::Status {
          if (++calls > allowed) return absl::DeadlineExceededError("past the deadline");
          return absl::OkStatus();
        });
    EXPECT_EQ(stopped.status().code(), absl::StatusCode::kDeadlineExceeded) << threads;
    // Each worker asks once more at most after the first failure.
    EXPECT_LE(calls.load(), allowed + 1 + threads) << threads;
    absl::StatusOr<VerifiedRelocalizationResult> full =
        RelocalizeVerified(node->scan, c.map, options, [] { return absl::OkStatus(); });
    ASSERT_TRUE(full.ok()) << full.status();
    EXPECT_FALSE(full->hypotheses.empty());
  }
  // Cancelled before it starts: nothing is matched.
  EXPECT_EQ(
      RelocalizeVerified(node->scan, c.map, options, [] { return absl::CancelledError("gone"); })
          .status()
          .code(),
      absl::StatusCode::kCancelled);
}

// Threads share the candidates out, and an index built beforehand replaces the per-query
// signatures and point indices, without changing the answer.
TEST(VerifiedRelocalizationTest, TheAnswerDoesNotDependOnTheThreadsOrTheIndex) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  VerifiedRelocalizationOptions one = OptionsFor(SickMappingOptions());
  VerifiedRelocalizationOptions two = one;
  two.relocalization.matcher.num_threads = 2;
  const RelocalizationIndex index(c.map, one);
  EXPECT_EQ(index.size(), c.map.num_nodes());
  for (size_t k = 0; k < c.queries.size(); k += 5) {
    const VerifiedRelocalizationResult a = RelocalizeVerified(c.queries[k], c.map, one);
    absl::StatusOr<VerifiedRelocalizationResult> indexed =
        RelocalizeVerified(c.queries[k], c.map, two, RelocalizationCheck(), &index);
    ASSERT_TRUE(indexed.ok()) << indexed.status();
    const VerifiedRelocalizationResult& b = *indexed;
    ASSERT_EQ(a.hypotheses.size(), b.hypotheses.size()) << k;
    for (size_t i = 0; i < a.hypotheses.size(); ++i) {
      EXPECT_EQ(a.hypotheses[i].hypothesis.node, b.hypotheses[i].hypothesis.node);
      EXPECT_EQ(a.hypotheses[i].evidence.score, b.hypotheses[i].evidence.score);
      EXPECT_EQ(a.hypotheses[i].hypothesis.pose.x(), b.hypotheses[i].hypothesis.pose.x());
    }
    EXPECT_EQ(a.confidence, b.confidence);
    EXPECT_EQ(a.ambiguous, b.ambiguous);
    EXPECT_EQ(a.verified, b.verified);
  }
}

// A region prior keeps the hypotheses near it: at the node's own pose the node is found; in a
// frame the map does not have, nothing is.
TEST(VerifiedRelocalizationTest, ARegionPriorKeepsOnlyTheHypothesesNearIt) {
  const testing::RelocalizationCase& c = IntelExcerpt();
  const Node* node = SomeNode(c.map);
  ASSERT_NE(node, nullptr);
  VerifiedRelocalizationOptions options = OptionsFor(SickMappingOptions());
  PoseHypothesis prior;
  prior.frame = node->frame;
  prior.pose = node->pose;
  prior.covariance = Eigen::Vector3d(0.25, 0.25, 0.1).asDiagonal();
  options.prior = prior;
  VerifiedRelocalizationResult r = RelocalizeVerified(node->scan, c.map, options);
  ASSERT_FALSE(r.hypotheses.empty());
  for (const VerifiedRelocalizationHypothesis& h : r.hypotheses) {
    EXPECT_EQ(h.hypothesis.frame, node->frame);
    EXPECT_LT((h.hypothesis.pose.translation() - node->pose.translation()).norm(), 1.6);
  }
  EXPECT_LT((r.hypotheses.front().hypothesis.pose.translation() - node->pose.translation()).norm(),
            0.05);
  options.prior->frame = 1000;
  r = RelocalizeVerified(node->scan, c.map, options);
  EXPECT_TRUE(r.hypotheses.empty());
  EXPECT_EQ(r.nodes_matched, 0);
}

// A stored map keeps the raw samples of its nodes, not their points: they are made from the raw
// scans, with the same answer as from the points.
TEST(VerifiedRelocalizationTest, NodesWithRawScansOnlyAreVerifiedFromThem) {
  absl::StatusOr<hw::CarmenLog> log =
      hw::ReadCarmenLog(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz");
  ASSERT_TRUE(log.ok()) << log.status();
  const std::vector<const hw::LaserRecord*> lasers = log->RecordsOf<hw::LaserRecord>();
  ASSERT_GE(lasers.size(), 3u);
  GraphMap with_points, raw_only;
  for (int k : {0, 2}) {
    absl::StatusOr<SegmentScan> segments = ExtractSegments(lasers[k]->scan);
    ASSERT_TRUE(segments.ok()) << segments.status();
    Node node;
    node.scan = *segments;
    ASSERT_TRUE(with_points.AddInitialNode(node).ok());
    node.scan.points = ScanPoints();
    node.raw_scan = lasers[k]->scan;
    ASSERT_TRUE(raw_only.AddInitialNode(node).ok());
  }
  absl::StatusOr<SegmentScan> query = ExtractSegments(lasers[1]->scan);
  ASSERT_TRUE(query.ok()) << query.status();
  const VerifiedRelocalizationOptions options = OptionsFor(SickMappingOptions());
  const VerifiedRelocalizationResult a = RelocalizeVerified(*query, with_points, options);
  const VerifiedRelocalizationResult b = RelocalizeVerified(*query, raw_only, options);
  ASSERT_FALSE(a.hypotheses.empty());
  ASSERT_EQ(a.hypotheses.size(), b.hypotheses.size());
  for (size_t i = 0; i < a.hypotheses.size(); ++i) {
    EXPECT_EQ(a.hypotheses[i].hypothesis.node, b.hypotheses[i].hypothesis.node);
    EXPECT_EQ(a.hypotheses[i].evidence.score, b.hypotheses[i].evidence.score);
  }
  EXPECT_EQ(a.confidence, b.confidence);
  // Without points or raw scans nothing can be verified: no answer.
  GraphMap segments_only;
  Node bare;
  bare.scan = *query;
  bare.scan.points = ScanPoints();
  ASSERT_TRUE(segments_only.AddInitialNode(bare).ok());
  EXPECT_TRUE(RelocalizeVerified(*query, segments_only, options).hypotheses.empty());
}

}  // namespace
}  // namespace panoloc::core

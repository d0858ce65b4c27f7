// Global relocalization verified at point level (core/verified_relocalization.h): contradicted
// hypotheses are dropped, the right one ranks first, the ambiguity flag and the confidence
// follow the verified scores; degenerate input gives no answer. The scores against the
// reference poses of real logs are in tests/tools/eval_relocalize_test.cc.
#include "core/verified_relocalization.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/engine.h"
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
  o.confidence_full_margin = 1.5;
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
  // Alone and strong: not ambiguous, full confidence.
  EXPECT_FALSE(r.ambiguous);
  EXPECT_DOUBLE_EQ(r.confidence, 1.0);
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
  EXPECT_EQ(r.confidence, 0.0);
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
  EXPECT_EQ(r.confidence, 0.0);
}

}  // namespace
}  // namespace panoloc::core

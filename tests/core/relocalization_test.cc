// Global relocalization (6.4.1) with the place signature: the order of the exact search does not
// change its result, and the pre-selection of max_candidates nodes finds the node the exhaustive
// search ranks best, on a simulated drive and on the Intel excerpt.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include "core/engine.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

using testing::MakeCase;
using testing::MeasureRecall;
using testing::RecallTable;
using testing::RelocalizationCase;
using testing::RelocalizationOptionsFor;

constexpr double kDeg = 3.141592653589793 / 180.0;

EngineOptions SickMappingOptions() {
  SensorInfo sick;
  sick.field_of_view_rad = 180.0 * kDeg;
  sick.angular_resolution_rad = 1.0 * kDeg;
  return EngineOptionsForSensor(sick, EngineMode::kMapping);
}

EngineOptions PanoramicMappingOptions() {
  EngineOptions options;
  options.mode = EngineMode::kMapping;
  return options;
}

// One map of four simulated buildings (chapter 7: the laboratory, the elevator hall with its
// doorway, the corridor), mapped in one run: each building starts its own coordinate system.
const RelocalizationCase& SimulatedDrives() {
  static const RelocalizationCase* c = [] {
    std::vector<SegmentScan> scans;
    for (const char* name : {"lab_c_drive", "hall_o_drive", "hall_doorway", "corridor_drive"}) {
      std::vector<SegmentScan> drive = testing::SimulatedScans(name);
      scans.insert(scans.end(), drive.begin(), drive.end());
    }
    // Every third odd scan as a query (33): a panoramic match costs about 4 ms.
    return new RelocalizationCase(MakeCase(scans, PanoramicMappingOptions(), 3));
  }();
  return *c;
}

const RelocalizationCase& IntelExcerpt() {
  static const RelocalizationCase* c = new RelocalizationCase(MakeCase(
      testing::LogScans(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz"),
      SickMappingOptions()));
  return *c;
}

bool SameHypothesis(const PoseHypothesis& a, const PoseHypothesis& b) {
  return a.node == b.node && a.frame == b.frame && a.q == b.q && a.similarity == b.similarity &&
         a.status == b.status && a.pose.x() == b.pose.x() && a.pose.y() == b.pose.y() &&
         a.pose.phi() == b.pose.phi() && a.covariance == b.covariance;
}

void ExpectSameResult(const RelocalizationResult& a, const RelocalizationResult& b) {
  EXPECT_EQ(a.ambiguous, b.ambiguous);
  ASSERT_EQ(a.hypotheses.size(), b.hypotheses.size());
  for (size_t i = 0; i < a.hypotheses.size(); ++i) {
    EXPECT_TRUE(SameHypothesis(a.hypotheses[i], b.hypotheses[i]))
        << i << ": node " << a.hypotheses[i].node << " Q " << a.hypotheses[i].q << " vs node "
        << b.hypotheses[i].node << " Q " << b.hypotheses[i].q;
  }
}

// max_candidates = 0 matches every node; searching them best signature first gives exactly the
// hypotheses of the search in node order.
void ExpectOrderDoesNotMatter(const RelocalizationCase& c, const RelocalizationOptions& base,
                              size_t query_stride) {
  ASSERT_GE(c.map.num_nodes(), 3);
  ASSERT_FALSE(c.queries.empty());
  RelocalizationOptions node_order = base;
  node_order.max_candidates = 0;
  node_order.order_by_signature = false;
  RelocalizationOptions signature_order = node_order;
  signature_order.order_by_signature = true;
  int answered = 0;
  int queries = 0;
  for (size_t k = 0; k < c.queries.size(); k += query_stride) {
    SCOPED_TRACE(k);
    ++queries;
    const RelocalizationResult a = Relocalize(c.queries[k], c.map, node_order);
    const RelocalizationResult b = Relocalize(c.queries[k], c.map, signature_order);
    EXPECT_EQ(a.nodes_matched, c.map.num_nodes());
    EXPECT_EQ(b.nodes_matched, c.map.num_nodes());
    EXPECT_EQ(b.map_nodes, c.map.num_nodes());
    ExpectSameResult(a, b);
    answered += a.hypotheses.empty() ? 0 : 1;
  }
  // Not vacuous: most queries are relocalized.
  EXPECT_GT(answered, queries / 2);
}

TEST(RelocalizationTest, SignatureOrderGivesTheNodeOrderResultOnASimulatedDrive) {
  ExpectOrderDoesNotMatter(SimulatedDrives(), {}, 3);
}

TEST(RelocalizationTest, SignatureOrderGivesTheNodeOrderResultOnTheIntelExcerpt) {
  ExpectOrderDoesNotMatter(IntelExcerpt(), RelocalizationOptionsFor(SickMappingOptions()), 1);
}

TEST(RelocalizationTest, PreselectionReportsHowManyNodesWereMatched) {
  const RelocalizationCase& c = SimulatedDrives();
  ASSERT_GT(c.map.num_nodes(), 3);
  RelocalizationOptions options;
  options.max_candidates = 3;
  const RelocalizationResult r = Relocalize(c.queries.front(), c.map, options);
  EXPECT_EQ(r.nodes_matched, 3);
  EXPECT_EQ(r.map_nodes, c.map.num_nodes());
  for (const PoseHypothesis& h : r.hypotheses) EXPECT_NE(h.node, kNoNode);
  options.max_candidates = c.map.num_nodes() + 10;  // more than the map has: every node
  EXPECT_EQ(Relocalize(c.queries.front(), c.map, options).nodes_matched, c.map.num_nodes());
  const RelocalizationResult none = Relocalize(c.queries.front(), GraphMap(), options);
  EXPECT_TRUE(none.hypotheses.empty());
  EXPECT_EQ(none.nodes_matched, 0);
  EXPECT_EQ(none.map_nodes, 0);
  EXPECT_TRUE(Relocalize(SegmentScan(), c.map, options).hypotheses.empty());
}

// The recall of the pre-selection: how often the top K nodes by signature contain the node the
// exhaustive search ranks best, so that both give the same best hypothesis. Bounds slightly
// below what was measured (printed): simulated drives (65 nodes, 33 queries) 0.94 / 0.94 / 1 / 1
// for K = 5 / 10 / 25 / 50; the Intel excerpt (23 nodes, 24 answered queries) 0.92 / 0.92 /
// 0.96 for K = 3 / 5 / 10. The full logs: relocalization_real_logs_test.cc.
struct RecallBound {
  int k;
  double min_recall;
};

void ExpectRecall(const std::string& name, const RelocalizationCase& c,
                  const RelocalizationOptions& options, const std::vector<RecallBound>& bounds) {
  std::vector<int> ks;
  for (const RecallBound& b : bounds) ks.push_back(b.k);
  const RecallTable table = MeasureRecall(c, options, ks);
  std::printf("%s (%d nodes)\n", table.ToString(name).c_str(), c.map.num_nodes());
  ASSERT_GT(table.answered, table.queries / 2) << table.ToString(name);
  for (size_t i = 0; i < bounds.size(); ++i) {
    EXPECT_GE(table.recall(i), bounds[i].min_recall) << table.ToString(name);
  }
}

TEST(RelocalizationTest, PreselectionFindsTheExhaustiveBestOnASimulatedDrive) {
  ExpectRecall("simulated drives", SimulatedDrives(), {},
               {{5, 0.9}, {10, 0.9}, {25, 0.96}, {50, 0.96}});
}

TEST(RelocalizationTest, PreselectionFindsTheExhaustiveBestOnTheIntelExcerpt) {
  ExpectRecall("intel excerpt", IntelExcerpt(), RelocalizationOptionsFor(SickMappingOptions()),
               {{3, 0.85}, {5, 0.85}, {10, 0.9}});
}

}  // namespace
}  // namespace panoloc::core

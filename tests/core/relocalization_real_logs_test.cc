// The recall of the signature pre-selection of Relocalize (RelocalizationOptions::max_candidates)
// on the full Radish logs, when the data directory holds them (see engine_real_logs_test.cc):
// MAPPING builds a map from the even scans of a log with the 180 degree preset; each odd scan
// (every query_stride-th, or every PANOLOC_RECALL_QUERY_STRIDE-th) is relocalized without a
// prior, exhaustively and with the top K nodes by signature. A hit is the same best node, Q and
// pose. The bounds are slightly below what was measured (printed by the test).
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "core/engine.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;

struct RecallBound {
  int k;
  double min_recall;
};

struct RecallCase {
  std::string file;
  int query_stride;  // every query_stride-th odd scan is a query
  // Runs only when PANOLOC_RECALL_SLOW is set (minutes: exhaustive searches of a big map).
  bool slow;
  std::vector<RecallBound> bounds;
};

std::ostream& operator<<(std::ostream& os, const RecallCase& c) { return os << c.file; }

class FullLogRecallTest : public ::testing::TestWithParam<RecallCase> {};

TEST_P(FullLogRecallTest, PreselectionContainsTheExhaustiveBest) {
  const std::filesystem::path path = std::filesystem::path(testing::DataDir()) / "radish" / GetParam().file;
  if (!std::filesystem::exists(path)) {
    GTEST_SKIP() << path << " is absent; set PANOLOC_DATA_DIR to the directory holding radish/";
  }
  if (GetParam().slow && std::getenv("PANOLOC_RECALL_SLOW") == nullptr) {
    GTEST_SKIP() << GetParam().file << " takes minutes; set PANOLOC_RECALL_SLOW to run it";
  }
  int stride = GetParam().query_stride;
  if (const char* env = std::getenv("PANOLOC_RECALL_QUERY_STRIDE"); env != nullptr) {
    stride = std::max(1, std::atoi(env));
  }
  SensorInfo sick;
  sick.field_of_view_rad = 180.0 * kDeg;
  sick.angular_resolution_rad = 1.0 * kDeg;
  const EngineOptions mapping = EngineOptionsForSensor(sick, EngineMode::kMapping);
  const testing::RelocalizationCase c =
      testing::MakeCase(testing::LogScans(path.string()), mapping, stride);
  ASSERT_GT(c.map.num_nodes(), 100);
  std::vector<int> ks;
  for (const RecallBound& b : GetParam().bounds) ks.push_back(b.k);
  const testing::RecallTable table =
      testing::MeasureRecall(c, testing::RelocalizationOptionsFor(mapping), ks);
  std::printf("%s (%d nodes)\n", table.ToString(GetParam().file).c_str(), c.map.num_nodes());
  ASSERT_GT(table.answered, table.queries / 2) << table.ToString(GetParam().file);
  for (size_t i = 0; i < ks.size(); ++i) {
    EXPECT_GE(table.recall(i), GetParam().bounds[i].min_recall) << table.ToString(GetParam().file);
  }
}

// Measured (Release, default strides), K = 10 / 25 / 50 / 100: intel (408 nodes, 431 of 455
// queries answered) 0.759 / 0.875 / 0.923 / 0.963, 27 s; ACES (187 nodes, 197 of 220)
// 0.675 / 0.873 / 0.944 / 0.970, 8 s; Freiburg 079 (1915 nodes, 217 of 240) 0.806 / 0.885 /
// 0.922 / 0.954, 7.5 min on the shared build machine.
INSTANTIATE_TEST_SUITE_P(
    Radish, FullLogRecallTest,
    ::testing::Values(
        RecallCase{
            "intel-corrected.log.gz", 1, false, {{10, 0.73}, {25, 0.85}, {50, 0.9}, {100, 0.94}}},
        RecallCase{
            "aces-corrected.log.gz", 1, false, {{10, 0.64}, {25, 0.84}, {50, 0.92}, {100, 0.95}}},
        RecallCase{"freiburg-079-corrected.log.gz",
                   10,
                   true,
                   {{10, 0.77}, {25, 0.86}, {50, 0.9}, {100, 0.93}}}));

}  // namespace
}  // namespace panoloc::core

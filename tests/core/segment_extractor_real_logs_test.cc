// Line extraction on real SICK scans: the Radish CARMEN logs (tests/data excerpts always; the full
// logs when the data directory is present). The segments must explain the scans: the median
// perpendicular distance of the points of a segment to its line stays below 2 cm.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

constexpr double kMaxMedianResidualM = 0.02;  // the issue: below 2 cm

struct ExtractionSummary {
  int scans = 0;
  int segments = 0;
  int64_t valid_points = 0;
  std::vector<double> residuals_m;  // |perpendicular distance| of every point of every segment
};

// Extracts every FLASER scan of a log and collects the residuals of the points of each segment.
void ExtractLog(const std::string& path, ExtractionSummary& summary) {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << path << ": " << log.status();
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    const Scan& scan = laser->scan;
    absl::StatusOr<SegmentScan> segments = ExtractSegments(scan);
    ASSERT_TRUE(segments.ok()) << path << " scan " << summary.scans << ": " << segments.status();
    EXPECT_FALSE(segments->cyclic) << "a 180 degree SICK scan is not panoramic";
    ++summary.scans;
    summary.segments += segments->size();
    summary.valid_points += scan.num_valid();
    for (const LineSegment& seg : segments->segments) {
      ASSERT_LE(seg.first_index, seg.last_index) << seg.DebugString();
      int points = 0;
      for (int u = seg.first_index; u <= seg.last_index; ++u) {
        if (!scan.valid(u)) continue;
        summary.residuals_m.push_back(std::abs(seg.SignedDistance(scan.Point(u))));
        ++points;
      }
      EXPECT_EQ(points, seg.num_points) << seg.DebugString();
    }
  }
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

void ExpectSegmentsExplainScans(const ExtractionSummary& summary, const std::string& name) {
  ASSERT_GT(summary.scans, 0) << name;
  const double median = Median(summary.residuals_m);
  const double explained =
      static_cast<double>(summary.residuals_m.size()) / std::max<int64_t>(1, summary.valid_points);
  const double per_scan = static_cast<double>(summary.segments) / summary.scans;
  EXPECT_LT(median, kMaxMedianResidualM) << name;
  // Guards against passing by extracting nothing: indoor scans are mostly walls.
  EXPECT_GT(explained, 0.5) << name << ": segments hold only " << explained << " of the points";
  EXPECT_GT(per_scan, 3.0) << name;
  std::cout << name << ": " << summary.scans << " scans, " << per_scan << " segments/scan, "
            << 100.0 * explained << " % of valid points on segments, median residual "
            << 1000.0 * median << " mm\n";
}

class ExcerptTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ExcerptTest, SegmentsExplainTheRealScans) {
  ExtractionSummary summary;
  ExtractLog(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/" + GetParam(), summary);
  EXPECT_EQ(summary.scans, 60);
  ExpectSegmentsExplainScans(summary, GetParam());
}

INSTANTIATE_TEST_SUITE_P(RadishExcerpts, ExcerptTest,
                         ::testing::Values("intel-excerpt.log.gz", "aces-excerpt.log.gz",
                                           "freiburg-079-excerpt.log.gz"));

TEST(FullLogTest, ExtractionRunsOnEveryScanOfEveryLog) {
  const std::filesystem::path dir = std::filesystem::path(testing::DataDir()) / "radish";
  if (!std::filesystem::is_directory(dir)) {
    GTEST_SKIP() << dir << " is absent; set PANOLOC_DATA_DIR to the directory holding radish/";
  }
  int logs = 0;
  for (const char* name :
       {"intel-corrected.log.gz", "aces-corrected.log.gz", "freiburg-079-corrected.log.gz"}) {
    const std::filesystem::path path = dir / name;
    ASSERT_TRUE(std::filesystem::exists(path)) << path;
    ExtractionSummary summary;
    ExtractLog(path.string(), summary);
    ExpectSegmentsExplainScans(summary, name);
    ++logs;
  }
  EXPECT_EQ(logs, 3);
}

}  // namespace
}  // namespace panoloc::core

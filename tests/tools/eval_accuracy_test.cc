// Accuracy of the engine on real logs, scored by consecutive keyframe pairs (panoloc-eval pairs,
// tools/eval_pairs.h) against the logs' corrected poses: the regression bounds of issue 14. The
// tests/data excerpts always; the full Radish logs when the data directory is present (the five
// smaller ones always then, the three large ones with PANOLOC_SLOW_TESTS=1).
//
// The bounds are what was measured (Release, README's results table) less a margin of about two
// percentage points of success, and a few pairs more of confident-wrong: they catch a
// regression, not noise. Thresholds of the engine were chosen on intel and ACES only; the other
// logs were not used to tune anything.

#include <cstdlib>
#include <filesystem>
#include <ostream>
#include <string>

#include <gtest/gtest.h>

#include "hw/carmen_log.h"
#include "tools/eval_pairs.h"

namespace panoloc::tools {
namespace {

std::string DataDir() {
  if (const char* env = std::getenv("PANOLOC_DATA_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return PANOLOC_SOURCE_DIR "/../shared/data";
}

struct AccuracyCase {
  std::string path;  // relative to the source directory ("tests/data/...") or the data directory
  bool in_data_dir = false;
  bool slow = false;
  OdometrySource odometry = OdometrySource::kZero;
  double min_percent_10cm_3deg = 0.0;
  int max_confident_wrong = 0;
};

std::ostream& operator<<(std::ostream& os, const AccuracyCase& c) {
  return os << c.path << " --odometry " << OdometrySourceName(c.odometry);
}

class EvalAccuracyTest : public ::testing::TestWithParam<AccuracyCase> {};

TEST_P(EvalAccuracyTest, ConsecutiveKeyframesStayWithinTheirBounds) {
  const AccuracyCase& c = GetParam();
  const std::string path = c.in_data_dir ? DataDir() + "/radish/" + c.path
                                         : std::string(PANOLOC_SOURCE_DIR) + "/" + c.path;
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not present";
  if (c.slow && std::getenv("PANOLOC_SLOW_TESTS") == nullptr) {
    GTEST_SKIP() << "large log; set PANOLOC_SLOW_TESTS=1";
  }
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  PairsOptions options;
  options.odometry = c.odometry;
  absl::StatusOr<PairsReport> report = EvaluatePairs(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  std::cout << FormatPairsReport(*report, c.path);
  EXPECT_GE(report->engine.accuracy.LoosePercent(), c.min_percent_10cm_3deg);
  EXPECT_LE(report->engine.confident_wrong, c.max_confident_wrong);
  if (c.odometry == OdometrySource::kRaw && report->has_odometry) {
    // With the odometry given, the engine is never much worse than the odometry alone.
    EXPECT_GE(report->engine.accuracy.LoosePercent(),
              report->odometry_alone.LoosePercent() - 1.0);
  }
}

constexpr OdometrySource kZero = OdometrySource::kZero;
constexpr OdometrySource kRaw = OdometrySource::kRaw;

INSTANTIATE_TEST_SUITE_P(
    Excerpts, EvalAccuracyTest,
    ::testing::Values(AccuracyCase{"tests/data/intel-excerpt.log.gz", false, false, kZero, 85.0, 3},
                      AccuracyCase{"tests/data/intel-excerpt.log.gz", false, false, kRaw, 95.0, 1},
                      AccuracyCase{"tests/data/aces-excerpt.log.gz", false, false, kZero, 44.0, 6},
                      AccuracyCase{"tests/data/aces-excerpt.log.gz", false, false, kRaw, 88.0, 1},
                      AccuracyCase{"tests/data/freiburg-079-excerpt.log.gz", false, false, kZero,
                                   97.0, 0},
                      AccuracyCase{"tests/data/freiburg-079-excerpt.log.gz", false, false, kRaw,
                                   97.0, 0}));


// The full logs, bounds from the README's table (measured on the whole log) less about two
// points, confident-wrong pairs at most a few more than measured; the three large ones only with
// PANOLOC_SLOW_TESTS=1.
INSTANTIATE_TEST_SUITE_P(
    Radish, EvalAccuracyTest,
    ::testing::Values(
        AccuracyCase{"intel-corrected.log.gz", true, false, kZero, 91.5, 5},
        AccuracyCase{"intel-corrected.log.gz", true, false, kRaw, 97.0, 5},
        AccuracyCase{"aces-corrected.log.gz", true, false, kZero, 78.5, 4},
        AccuracyCase{"aces-corrected.log.gz", true, false, kRaw, 91.5, 2},
        AccuracyCase{"belgioioso-corrected.log.gz", true, false, kZero, 95.5, 3},
        AccuracyCase{"belgioioso-corrected.log.gz", true, false, kRaw, 97.5, 2},
        AccuracyCase{"csail-corrected.log.gz", true, false, kZero, 88.5, 17},
        AccuracyCase{"csail-corrected.log.gz", true, false, kRaw, 93.5, 8},
        AccuracyCase{"seattle-corrected.log.gz", true, false, kZero, 93.0, 2},
        AccuracyCase{"seattle-corrected.log.gz", true, false, kRaw, 98.5, 1},
        AccuracyCase{"freiburg-079-corrected.log.gz", true, true, kZero, 98.0, 3},
        AccuracyCase{"freiburg-079-corrected.log.gz", true, true, kRaw, 98.0, 3},
        AccuracyCase{"infinite-corridor-corrected.log.gz", true, true, kZero, 79.5, 26},
        AccuracyCase{"infinite-corridor-corrected.log.gz", true, true, kRaw, 94.0, 5},
        AccuracyCase{"freiburg-campus-corrected.log.gz", true, true, kZero, 63.5, 23},
        AccuracyCase{"freiburg-campus-corrected.log.gz", true, true, kRaw, 85.5, 16}));

}  // namespace
}  // namespace panoloc::tools

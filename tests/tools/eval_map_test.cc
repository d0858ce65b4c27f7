#include "tools/eval_map.h"

#include <cmath>
#include <map>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "hw/carmen_log.h"
#include "tools/eval_args.h"

namespace panoloc::tools {
namespace {

using testing::HasSubstr;

constexpr double kDegToRad = 3.141592653589793 / 180.0;

TEST(ParseMapCommandTest, DefaultsAndFlags) {
  absl::StatusOr<MapCommand> command = ParseMapCommand({"a.log"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "a.log");
  EXPECT_EQ(command->options.odometry, OdometrySource::kZero);
  EXPECT_EQ(command->options.max_scans, 0);
  EXPECT_TRUE(command->options.loops);
  EXPECT_FALSE(command->json);

  command = ParseMapCommand({"--odometry", "raw", "--max-scans=40", "--no_loops", "b", "--json"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "b");
  EXPECT_EQ(command->options.odometry, OdometrySource::kRaw);
  EXPECT_EQ(command->options.max_scans, 40);
  EXPECT_FALSE(command->options.loops);
  EXPECT_TRUE(command->json);
}

TEST(ParseMapCommandTest, ErrorsNameTheFlag) {
  EXPECT_THAT(std::string(ParseMapCommand({"a", "--odometry", "reference"}).status().message()),
              HasSubstr("--odometry"));
  EXPECT_THAT(std::string(ParseMapCommand({"a", "--max_scans", "-1"}).status().message()),
              HasSubstr("--max_scans"));
  EXPECT_THAT(std::string(ParseMapCommand({"a", "--mode", "chained"}).status().message()),
              HasSubstr("--mode"));
  EXPECT_THAT(std::string(ParseMapCommand({"a", "--no_loops=maybe"}).status().message()),
              HasSubstr("--no_loops"));
  EXPECT_THAT(std::string(ParseMapCommand({}).status().message()), HasSubstr("LOG"));
  EXPECT_THAT(std::string(ParseMapCommand({"a", "b"}).status().message()), HasSubstr("one LOG"));
  // `pairs` is unchanged: it knows no --no_loops.
  EXPECT_FALSE(ParsePairsCommand({"a", "--no_loops"}).ok());
}

TEST(ScoreAllPairsTest, ScoresEveryPairOfAGroupByDistanceBand) {
  // Three nodes in group 0, the estimate of node 2 off by 10 cm along x; node 3 alone.
  const std::map<core::NodeId, core::Pose2> reference = {
      {0, core::Pose2(0.0, 0.0, 0.0)},
      {1, core::Pose2(3.0, 0.0, 0.0)},
      {2, core::Pose2(30.0, 0.0, 0.0)},
      {3, core::Pose2(1.0, 1.0, 0.0)}};
  std::map<core::NodeId, core::Pose2> estimate = reference;
  estimate[2] = core::Pose2(30.1, 0.0, 0.0);
  const std::map<core::NodeId, int64_t> group = {{0, 0}, {1, 0}, {2, 0}, {3, 1}};
  const BandErrors e = ScoreAllPairs(estimate, group, reference);
  EXPECT_EQ(e[static_cast<int>(DistanceBand::kAll)].pairs, 3);
  EXPECT_EQ(e[static_cast<int>(DistanceBand::kNear)].pairs, 1);
  EXPECT_EQ(e[static_cast<int>(DistanceBand::kMiddle)].pairs, 0);
  EXPECT_EQ(e[static_cast<int>(DistanceBand::kFar)].pairs, 2);
  EXPECT_NEAR(e[static_cast<int>(DistanceBand::kAll)].mean_translation_m, 0.2 / 3.0, 1e-9);
  EXPECT_NEAR(e[static_cast<int>(DistanceBand::kAll)].p95_translation_m, 0.1, 1e-9);
  EXPECT_NEAR(e[static_cast<int>(DistanceBand::kNear)].mean_translation_m, 0.0, 1e-12);
  EXPECT_NEAR(e[static_cast<int>(DistanceBand::kFar)].mean_rotation_rad, 0.0, 1e-12);
}

TEST(EvaluateMapTest, RejectsBadOptions) {
  hw::CarmenLog log;
  EXPECT_EQ(EvaluateMap(log, {}).status().code(), absl::StatusCode::kInvalidArgument);
  MapOptions reference;
  reference.odometry = OdometrySource::kReference;
  EXPECT_EQ(EvaluateMap(log, reference).status().code(), absl::StatusCode::kInvalidArgument);
}

class RealExcerptTest : public testing::TestWithParam<const char*> {};

// MAPPING plus the loop pass on the real excerpts in tests/data: never more components than
// frames, no wrong loop kept, and the global poses of each component no worse than the local
// ones against the reference.
TEST_P(RealExcerptTest, LoopPassJoinsFramesAndKeepsThePairsWithinBounds) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/" + GetParam();
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  absl::StatusOr<MapReport> report = EvaluateMap(*log, {});
  ASSERT_TRUE(report.ok()) << report.status();
  const std::string text = FormatMapReport(*report, GetParam());
  SCOPED_TRACE(text);
  EXPECT_GT(report->nodes, 3);
  EXPECT_LE(report->components_after, report->frames_before);
  EXPECT_GE(report->largest_component_nodes, report->largest_frame_nodes);
  // No accepted loop that the optimiser kept is wrong against the reference.
  EXPECT_EQ(report->wrong_loops_within, 0);
  EXPECT_EQ(report->wrong_loops_across, 0);
  const PairErrorStats& after = report->after[static_cast<int>(DistanceBand::kAll)];
  const PairErrorStats& before = report->before[static_cast<int>(DistanceBand::kAll)];
  EXPECT_GE(after.pairs, before.pairs);
  // The pass must not make the map worse than the engine's frames (the intel excerpt's frames
  // are 76 cm off on average themselves, measured): 5 cm and 0.5 degrees of margin.
  EXPECT_LT(after.mean_translation_m, before.mean_translation_m + 0.05);
  EXPECT_LT(after.mean_rotation_rad, before.mean_rotation_rad + 0.5 * kDegToRad);
  const std::string json = FormatMapReportJson(*report, GetParam());
  EXPECT_THAT(json, HasSubstr("\"components_after\": "));
  EXPECT_THAT(json, HasSubstr("\"after_gt_20m_p95_translation_m\": "));
  EXPECT_EQ(json.front(), '{');
  EXPECT_EQ(json.back(), '}');
}

INSTANTIATE_TEST_SUITE_P(Excerpts, RealExcerptTest,
                         testing::Values("intel-excerpt.log.gz", "aces-excerpt.log.gz",
                                         "freiburg-079-excerpt.log.gz"));

// The ACES excerpt with its raw odometry drives 9 m down a corridor that the 180-degree scans
// localize only PARTIALly: fused with the odometry's prediction (EngineOptions::fuse_odometry)
// the pose follows the robot; unfused it stayed at one node and the link into the next frame
// measured -0.2 m for 9.3 m (measured: all pairs before / after the pass 193.8 / 699.3 cm
// unfused, 49.1 / 78.4 cm fused).
TEST(EvaluateMapTest, AcesExcerptCorridorFollowsTheOdometry) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/aces-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  MapOptions options;
  options.odometry = OdometrySource::kRaw;
  absl::StatusOr<MapReport> report = EvaluateMap(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  SCOPED_TRACE(FormatMapReport(*report, "aces-excerpt.log.gz"));
  EXPECT_EQ(report->components_after, 1);
  EXPECT_LT(report->before[static_cast<int>(DistanceBand::kAll)].mean_translation_m, 0.8);
  EXPECT_LT(report->after[static_cast<int>(DistanceBand::kAll)].mean_translation_m, 1.2);
}

TEST(EvaluateMapTest, NoLoopsScoresTheFramesOnly) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  MapOptions options;
  options.loops = false;
  absl::StatusOr<MapReport> report = EvaluateMap(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->components_after, report->frames_before);
  EXPECT_EQ(report->loops.candidates_within + report->loops.candidates_across, 0);
  EXPECT_EQ(report->after[0].pairs, report->before[0].pairs);
  EXPECT_THAT(FormatMapReport(*report, "x"), HasSubstr("--no_loops"));
}

}  // namespace
}  // namespace panoloc::tools

#include "tools/eval_relocalize.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "hw/carmen_log.h"
#include "tools/eval_args.h"

namespace panoloc::tools {
namespace {

using testing::HasSubstr;

constexpr double kDeg = 3.141592653589793 / 180.0;

TEST(ParseRelocalizeCommandTest, DefaultsAndFlags) {
  absl::StatusOr<RelocalizeCommand> command = ParseRelocalizeCommand({"a.log"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "a.log");
  EXPECT_EQ(command->options.max_scans, 0);
  EXPECT_EQ(command->options.stride, 3);
  EXPECT_TRUE(command->options.verify);
  EXPECT_FALSE(command->json);

  command =
      ParseRelocalizeCommand({"--stride=2", "b", "--max-scans", "40", "--json", "--no_verify"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "b");
  EXPECT_EQ(command->options.stride, 2);
  EXPECT_EQ(command->options.max_scans, 40);
  EXPECT_FALSE(command->options.verify);
  EXPECT_TRUE(command->json);
  EXPECT_TRUE(command->rows_out.empty());
  command = ParseRelocalizeCommand({"c", "--rows_out", "rows.tsv"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->rows_out, "rows.tsv");
}

TEST(ParseRelocalizeCommandTest, ErrorsNameTheFlag) {
  EXPECT_THAT(std::string(ParseRelocalizeCommand({"a", "--stride", "0"}).status().message()),
              HasSubstr("--stride"));
  EXPECT_THAT(std::string(ParseRelocalizeCommand({"a", "--stride=x"}).status().message()),
              HasSubstr("--stride"));
  EXPECT_THAT(std::string(ParseRelocalizeCommand({"a", "--max_scans", "-2"}).status().message()),
              HasSubstr("--max_scans"));
  EXPECT_THAT(std::string(ParseRelocalizeCommand({"a", "--odometry", "raw"}).status().message()),
              HasSubstr("--odometry"));
  EXPECT_THAT(std::string(ParseRelocalizeCommand({"a", "--stride"}).status().message()),
              HasSubstr("--stride needs a value"));
  EXPECT_THAT(std::string(ParseRelocalizeCommand({}).status().message()), HasSubstr("LOG"));
  EXPECT_FALSE(ParseMapCommand({"a", "--stride", "2"}).ok());
}

// A map of two frames: node 0 at the origin of frame 0, node 1 at (2, 0, 90 deg) in it, node 2
// the origin of frame 1. The reference poses of the nodes' keyframes are in one world frame.
class ScoreQueryTest : public testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(map_.AddInitialNode(core::Node{}).ok());
    core::Node second;
    second.frame = 0;
    second.pose = core::Pose2(2.0, 0.0, 90.0 * kDeg);
    ASSERT_TRUE(map_.AddNode(second).ok());
    ASSERT_TRUE(map_.AddInitialNode(core::Node{}).ok());
    // Frame 0 sits at (10, 5, 30 deg) in the world; frame 1 is node 2's keyframe at (-4, 1, 0).
    const core::Pose2 world_frame0(10.0, 5.0, 30.0 * kDeg);
    reference_[0] = world_frame0;
    reference_[1] = world_frame0 * core::Pose2(2.0, 0.0, 90.0 * kDeg);
    reference_[2] = core::Pose2(-4.0, 1.0, 0.0);
    // The query is 1 m ahead of node 1 (along its heading), turned by 10 degrees.
    query_ = reference_[1] * core::Pose2(1.0, 0.0, 10.0 * kDeg);
  }
  core::GraphMap map_;
  std::map<core::NodeId, core::Pose2> reference_;
  core::Pose2 query_;
};

TEST_F(ScoreQueryTest, ScoresTheRelativePoseFromTheHypothesisNode) {
  // The truth in frame 0, found through node 1 and through node 0 (both right); off by 7 cm.
  const core::Pose2 truth_in_frame0 =
      core::Pose2(2.0, 0.0, 90.0 * kDeg) * core::Pose2(1.0, 0.0, 10.0 * kDeg);
  const core::Pose2 off = truth_in_frame0 * core::Pose2(0.07, 0.0, 0.0);
  QueryRow row = ScoreQuery({{1, truth_in_frame0}}, map_, reference_, query_);
  EXPECT_EQ(row.hypotheses, 1);
  EXPECT_EQ(row.right_rank, 0);
  EXPECT_TRUE(row.right_tight);
  EXPECT_NEAR(row.error.translation_m, 0.0, 1e-9);
  row = ScoreQuery({{0, off}}, map_, reference_, query_);
  EXPECT_EQ(row.right_rank, 0);
  EXPECT_FALSE(row.right_tight);  // 7 cm: within 10 cm, not within 5 cm
  EXPECT_NEAR(row.error.translation_m, 0.07, 1e-9);
}

TEST_F(ScoreQueryTest, AWrongFirstHypothesisAndARightSecondOneIsRecallAtKOnly) {
  const core::Pose2 truth_in_frame0 =
      core::Pose2(2.0, 0.0, 90.0 * kDeg) * core::Pose2(1.0, 0.0, 10.0 * kDeg);
  // The same local pose read in frame 1 (node 2's keyframe is elsewhere): wrong.
  const QueryRow row = ScoreQuery({{2, truth_in_frame0},
                                   {1, truth_in_frame0 * core::Pose2(0.0, 0.0, 4.0 * kDeg)},
                                   {1, truth_in_frame0}},
                                  map_, reference_, query_);
  EXPECT_EQ(row.hypotheses, 3);
  EXPECT_EQ(row.right_rank, 2);  // the 4 degree one is beyond 3 degrees
  EXPECT_FALSE(row.right_tight);
  EXPECT_GT(row.error.translation_m, 1.0);
  // An unknown node counts as wrong.
  EXPECT_EQ(ScoreQuery({{7, truth_in_frame0}}, map_, reference_, query_).right_rank, -1);
  EXPECT_EQ(ScoreQuery({}, map_, reference_, query_).hypotheses, 0);
}

TEST(SummarizeTest, CountsRecallConfidenceAndPrecision) {
  std::vector<QueryRow> rows(5);
  rows[0].hypotheses = 1, rows[0].right_rank = 0, rows[0].right_tight = true;  // confident, right
  rows[1].hypotheses = 2, rows[1].right_rank = 1;                              // confident, wrong
  rows[0].confident = rows[1].confident = true;
  rows[2].hypotheses = 2, rows[2].right_rank = 0, rows[2].ambiguous = true;
  rows[3].hypotheses = 1, rows[3].right_rank = -1, rows[3].ambiguous = true;
  rows[4].hypotheses = 0;  // no answer
  for (int i = 0; i < 5; ++i) rows[i].time_s = 0.001 * (i + 1);
  const RelocalizationScore s = Summarize(rows);
  EXPECT_EQ(s.queries, 5);
  EXPECT_EQ(s.answered, 4);
  EXPECT_EQ(s.right_at_1, 2);
  EXPECT_EQ(s.right_at_1_tight, 1);
  EXPECT_EQ(s.right_at_k, 3);
  EXPECT_EQ(s.confident, 2);
  EXPECT_EQ(s.confident_right, 1);
  EXPECT_DOUBLE_EQ(s.RecallAt1Percent(), 40.0);
  EXPECT_DOUBLE_EQ(s.ConfidentPrecisionPercent(), 50.0);
  EXPECT_DOUBLE_EQ(s.median_time_s, 0.003);
  EXPECT_DOUBLE_EQ(s.p90_time_s, 0.005);
  EXPECT_EQ(Summarize({}).queries, 0);
  EXPECT_EQ(Summarize({}).ConfidentPrecisionPercent(), 0.0);
}

TEST(CalibrationBinsTest, BinsAnsweredQueriesByConfidence) {
  std::vector<QueryRow> rows(4);
  rows[0].hypotheses = 1, rows[0].confidence = 1.0, rows[0].right_rank = 0;
  rows[1].hypotheses = 1, rows[1].confidence = 0.99, rows[1].right_rank = -1;
  rows[2].hypotheses = 1, rows[2].confidence = 0.1, rows[2].right_rank = 0;
  rows[3].hypotheses = 0, rows[3].confidence = 0.0;  // no answer: not binned
  const std::vector<ConfidenceBin> bins = CalibrationBins(rows);
  ASSERT_FALSE(bins.empty());
  EXPECT_EQ(bins.front().queries, 1);
  EXPECT_EQ(bins.front().right, 1);
  EXPECT_EQ(bins.back().queries, 2);
  EXPECT_EQ(bins.back().right, 1);
  EXPECT_DOUBLE_EQ(bins.back().upper, 1.0);
}

TEST(EvaluateRelocalizationTest, RejectsBadOptionsAndEmptyLogs) {
  hw::CarmenLog empty;
  EXPECT_EQ(EvaluateRelocalization(empty, {}).status().code(), absl::StatusCode::kInvalidArgument);
  RelocalizeOptions zero_stride;
  zero_stride.stride = 0;
  EXPECT_THAT(std::string(Validate(zero_stride).message()), HasSubstr("--stride"));
  RelocalizeOptions negative;
  negative.max_scans = -1;
  EXPECT_FALSE(Validate(negative).ok());
}

struct ExcerptCase {
  const char* file;
  // Lower bounds, a few queries below what was measured with stride 1 (intel 76.7 % / 100 % of
  // 8 confident, ACES 43.3 % / 100 % of 3, Freiburg 079 100 % / 100 % of 30; before the
  // calibrated confidence, confident meant not ambiguous: 15, 6 (83.3 % right) and 30).
  double min_verified_recall_at_1_pct;
  double min_verified_confident_precision_pct;
};

class RelocalizeExcerptTest : public testing::TestWithParam<ExcerptCase> {};

// The real excerpts in tests/data: the map of the even keyframes, every odd keyframe a query.
// Verification must not lose what the DP found, must reach the measured recall with a margin,
// and the confident answers must be right.
TEST_P(RelocalizeExcerptTest, VerifiedAnswersAreRightAgainstTheReference) {
  const ExcerptCase& c = GetParam();
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/" + c.file;
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  RelocalizeOptions options;
  options.stride = 1;
  absl::StatusOr<RelocalizeReport> report = EvaluateRelocalization(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  const std::string text = FormatRelocalizeReport(*report, c.file);
  SCOPED_TRACE(text);
  EXPECT_GT(report->nodes, 3);
  EXPECT_EQ(report->map_keyframes, (report->scans + 1) / 2);
  EXPECT_EQ(report->dp.queries, report->scans / 2);
  ASSERT_EQ(report->verified.queries, report->dp.queries);
  const RelocalizationScore& v = report->verified;
  EXPECT_GE(v.RecallAt1Percent(), c.min_verified_recall_at_1_pct);
  EXPECT_GE(v.RecallAt1Percent(), report->dp.RecallAt1Percent());
  EXPECT_GE(v.ConfidentPrecisionPercent(), c.min_verified_confident_precision_pct);
  EXPECT_GT(v.confident, 0);
  EXPECT_LE(v.right_at_1, v.right_at_k);
  EXPECT_LE(v.right_at_1_tight, v.right_at_1);
  const std::string json = FormatRelocalizeReportJson(*report, c.file);
  EXPECT_THAT(json, HasSubstr("\"verified_recall_at_1_pct_10cm_3deg\": "));
  EXPECT_THAT(json, HasSubstr("\"dp_confident_precision_pct\": "));
  EXPECT_EQ(json.front(), '{');
  EXPECT_EQ(json.back(), '}');
  // One table row per verified query, with the header.
  const std::string rows = FormatVerifiedRows(*report);
  EXPECT_EQ(std::count(rows.begin(), rows.end(), '\n'),
            static_cast<long>(report->verified_rows.size()) + 1);
  EXPECT_THAT(rows, HasSubstr("confident\tconfidence\tbest_score"));
}

INSTANTIATE_TEST_SUITE_P(Excerpts, RelocalizeExcerptTest,
                         testing::Values(ExcerptCase{"intel-excerpt.log.gz", 70.0, 99.0},
                                         ExcerptCase{"aces-excerpt.log.gz", 36.0, 99.0},
                                         ExcerptCase{"freiburg-079-excerpt.log.gz", 95.0, 99.0}));

TEST(EvaluateRelocalizationTest, NoVerifyScoresTheDpOnly) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  RelocalizeOptions options;
  options.verify = false;
  absl::StatusOr<RelocalizeReport> report = EvaluateRelocalization(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_GT(report->dp.queries, 0);
  EXPECT_TRUE(report->verified_rows.empty());
  EXPECT_THAT(FormatRelocalizeReportJson(*report, "x"), testing::Not(HasSubstr("verified_")));
}

}  // namespace
}  // namespace panoloc::tools

#include "tools/eval_pairs.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/engine.h"
#include "core/pose2.h"
#include "hw/carmen_log.h"

namespace panoloc::tools {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;
constexpr double kPoseTolerance = 1e-9;

// One FLASER line of three beams at `pose` (both poses), with a zero timestamp: ChainRawOdometry
// must go by file order, not by time.
std::string Flaser(const core::Pose2& pose, const std::string& type = "FLASER") {
  return absl::StrFormat("%s 3 1.0 2.0 3.0 %.17g %.17g %.17g %.17g %.17g %.17g 0 host 0\n", type,
                         pose.x(), pose.y(), pose.phi(), pose.x(), pose.y(), pose.phi());
}

std::string Odom(const core::Pose2& pose) {
  return absl::StrFormat("ODOM %.17g %.17g %.17g 0 0 0 0 host 0\n", pose.x(), pose.y(), pose.phi());
}

void ExpectPoseNear(const core::Pose2& actual, const core::Pose2& expected) {
  EXPECT_NEAR(actual.x(), expected.x(), kPoseTolerance) << actual << " vs " << expected;
  EXPECT_NEAR(actual.y(), expected.y(), kPoseTolerance) << actual << " vs " << expected;
  EXPECT_NEAR(core::NormalizeAngle(actual.phi() - expected.phi()), 0.0, kPoseTolerance)
      << actual << " vs " << expected;
}

// A log with known raw odometry: keyframe 0, the re-anchor line and two more ODOM lines, keyframe
// 1 with no ODOM line after it, keyframe 2 with only its re-anchor line, a rear laser (ignored)
// between keyframes 3 and 4 inside their ODOM lines, and ODOM lines before the first and after
// the last keyframe (unused).
struct SyntheticOdometryLog {
  std::string text;
  std::vector<core::Pose2> expected_increments;
  std::vector<bool> expected_has_odometry;
  int expected_odometry_lines = 0;
};

SyntheticOdometryLog MakeSyntheticOdometryLog() {
  const core::Pose2 r0(1.0, 2.0, 10 * kDeg), r1(2.0, 2.5, 30 * kDeg), r2(2.5, 3.5, 60 * kDeg),
      r3(3.0, 4.0, 170 * kDeg), r4(2.0, 4.2, -170 * kDeg);
  // Raw odometry drifts: the lines after a re-anchor integrate from the corrected pose.
  const core::Pose2 step01(0.9, 0.2, 22 * kDeg), step34(-1.1, 0.1, 25 * kDeg);
  const core::Pose2 mid34(-0.5, 0.0, 10 * kDeg);
  SyntheticOdometryLog log;
  log.text = Odom(core::Pose2(-5.0, -5.0, 1.0));  // before the first keyframe
  log.text +=
      Flaser(r0) + Odom(r0) + Odom(r0 * core::Pose2(0.4, 0.1, 9 * kDeg)) + Odom(r0 * step01);
  log.text += Flaser(r1);  // no ODOM line until keyframe 2
  log.text += Flaser(r2) + Odom(r2);
  log.text += Flaser(r3) + Odom(r3) + Odom(r3 * mid34) + Flaser(core::Pose2(), "RLASER") +
              Odom(r3 * step34);
  log.text += Flaser(r4) + Odom(r4) + Odom(r4 * core::Pose2(1.0, 0.0, 0.0));  // after the last
  log.expected_increments = {step01, core::Pose2(), core::Pose2(), step34};
  log.expected_has_odometry = {true, false, true, true};
  log.expected_odometry_lines = 3 + 0 + 1 + 3;
  return log;
}

TEST(ChainRawOdometryTest, IncrementsAreReanchorInverseTimesLastLineInFileOrder) {
  const SyntheticOdometryLog synthetic = MakeSyntheticOdometryLog();
  absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(synthetic.text);
  ASSERT_TRUE(log.ok()) << log.status();
  ASSERT_EQ(Keyframes(*log).size(), 5u);

  const RawOdometry raw = ChainRawOdometry(*log);
  ASSERT_EQ(raw.increments.size(), 4u);
  ASSERT_EQ(raw.chained.size(), 5u);
  EXPECT_EQ(raw.has_odometry, synthetic.expected_has_odometry);
  EXPECT_EQ(raw.odometry_lines, synthetic.expected_odometry_lines);
  core::Pose2 chained;
  ExpectPoseNear(raw.chained[0], chained);
  for (size_t k = 0; k < raw.increments.size(); ++k) {
    SCOPED_TRACE(absl::StrCat("increment ", k));
    ExpectPoseNear(raw.increments[k], synthetic.expected_increments[k]);
    chained = chained * synthetic.expected_increments[k];
    ExpectPoseNear(raw.chained[k + 1], chained);
  }
}

TEST(ChainRawOdometryTest, MaxScansCutsTheChain) {
  absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(MakeSyntheticOdometryLog().text);
  ASSERT_TRUE(log.ok()) << log.status();
  const RawOdometry raw = ChainRawOdometry(*log, 2);
  ASSERT_EQ(raw.increments.size(), 1u);
  EXPECT_EQ(raw.chained.size(), 2u);
  EXPECT_EQ(raw.odometry_lines, 3);
}

TEST(ChainRawOdometryTest, LogWithoutOdometryGivesIdentityIncrements) {
  absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(
      Flaser(core::Pose2(0, 0, 0)) + Flaser(core::Pose2(1, 0, 0)) + Flaser(core::Pose2(2, 0, 0)));
  ASSERT_TRUE(log.ok()) << log.status();
  const RawOdometry raw = ChainRawOdometry(*log);
  ASSERT_EQ(raw.increments.size(), 2u);
  EXPECT_EQ(raw.has_odometry, (std::vector<bool>{false, false}));
  EXPECT_EQ(raw.odometry_lines, 0);
  for (const core::Pose2& increment : raw.increments) ExpectPoseNear(increment, core::Pose2());
}

TEST(ChainRawOdometryTest, EmptyAndSingleScanLogs) {
  EXPECT_TRUE(ChainRawOdometry(hw::CarmenLog{}).chained.empty());
  absl::StatusOr<hw::CarmenLog> log =
      hw::ParseCarmenLog(Flaser(core::Pose2(1, 2, 0)) + Odom(core::Pose2(1, 2, 0)));
  ASSERT_TRUE(log.ok()) << log.status();
  const RawOdometry raw = ChainRawOdometry(*log);
  EXPECT_TRUE(raw.increments.empty());
  EXPECT_EQ(raw.chained.size(), 1u);
}

TEST(DisplacementErrorTest, IsTheReferenceInverseTimesTheEstimate) {
  const core::Pose2 d_ref(1.0, 0.0, 90 * kDeg);
  // The estimate overshoots by 5 cm along the reference's end heading and turns 2 degrees more.
  const core::Pose2 d_est = d_ref * core::Pose2(0.05, 0.0, 2 * kDeg);
  const PairError e = DisplacementError(d_ref, d_est);
  EXPECT_NEAR(e.translation_m, 0.05, 1e-12);
  EXPECT_NEAR(e.rotation_rad, 2 * kDeg, 1e-12);
  const PairError flipped = DisplacementError(d_ref, d_ref * core::Pose2(0, 0, -179 * kDeg));
  EXPECT_NEAR(flipped.rotation_rad, 179 * kDeg, 1e-12);
}

std::vector<core::Pose2> ReferenceTrajectory(int n) {
  std::vector<core::Pose2> poses;
  core::Pose2 pose(3.0, -1.0, 20 * kDeg);
  for (int k = 0; k < n; ++k) {
    poses.push_back(pose);
    pose = pose * core::Pose2(0.8, 0.1 * (k % 3), (k % 2 == 0 ? 15 : -25) * kDeg);
  }
  return poses;
}

std::vector<ScanEstimate> CompleteIn(core::FrameId frame, const std::vector<core::Pose2>& poses) {
  std::vector<ScanEstimate> out;
  for (const core::Pose2& pose : poses) {
    out.push_back({.status = core::PoseStatus::kComplete, .frame = frame, .pose = pose});
  }
  return out;
}

TEST(ScorePairsTest, EstimateEqualToTheReferenceScoresEveryPair) {
  const std::vector<core::Pose2> reference = ReferenceTrajectory(10);
  // In a frame of its own: only displacements count, so a global transform changes nothing.
  const core::Pose2 T_frame_world(-7.0, 4.0, 123 * kDeg);
  std::vector<core::Pose2> estimated;
  for (const core::Pose2& r : reference) estimated.push_back(T_frame_world * r);
  const PairsScore score = ScorePairs(reference, CompleteIn(0, estimated));
  EXPECT_EQ(score.accuracy.pairs, 9);
  EXPECT_EQ(score.accuracy.scored, 9);
  EXPECT_EQ(score.accuracy.within_loose, 9);
  EXPECT_EQ(score.accuracy.within_tight, 9);
  EXPECT_DOUBLE_EQ(score.accuracy.LoosePercent(), 100.0);
  EXPECT_DOUBLE_EQ(score.accuracy.TightPercent(), 100.0);
  EXPECT_NEAR(score.accuracy.median_translation_m, 0.0, 1e-9);
  EXPECT_NEAR(score.accuracy.median_rotation_rad, 0.0, 1e-9);
  EXPECT_EQ(score.lost_pairs, 0);
  EXPECT_EQ(score.frame_change_pairs, 0);
  EXPECT_EQ(score.confident_wrong, 0);
}

TEST(ScorePairsTest, EstimateTurnedTenDegreesPerPairScoresNoneAndIsConfidentWrong) {
  const std::vector<core::Pose2> reference = ReferenceTrajectory(10);
  std::vector<core::Pose2> estimated;
  // X_k = R_k * rot(k * 10 deg): every estimated displacement is off by exactly 10 degrees.
  for (size_t k = 0; k < reference.size(); ++k) {
    estimated.push_back(reference[k] * core::Pose2(0.0, 0.0, 10.0 * kDeg * static_cast<int>(k)));
  }
  std::vector<ScanEstimate> estimates = CompleteIn(0, estimated);
  const PairsScore score = ScorePairs(reference, estimates);
  EXPECT_EQ(score.accuracy.scored, 9);
  EXPECT_EQ(score.accuracy.within_loose, 0);
  EXPECT_EQ(score.accuracy.within_tight, 0);
  EXPECT_DOUBLE_EQ(score.accuracy.LoosePercent(), 0.0);
  EXPECT_NEAR(score.accuracy.median_rotation_rad, 10.0 * kDeg, 1e-9);
  EXPECT_EQ(score.confident_wrong, 9);

  // Flagged ambiguous or not COMPLETE: wrong, but not confidently so.
  estimates[3].ambiguous = true;
  estimates[5].status = core::PoseStatus::kPartial;
  estimates[7].status = core::PoseStatus::kPredicted;
  EXPECT_EQ(ScorePairs(reference, estimates).confident_wrong, 6);
}

TEST(ScorePairsTest, LostScansAndFrameChangesAreFailures) {
  const std::vector<core::Pose2> reference = ReferenceTrajectory(10);
  std::vector<ScanEstimate> estimates = CompleteIn(0, reference);
  estimates[3].status = core::PoseStatus::kLost;                         // pairs (2, 3) and (3, 4)
  for (size_t k = 6; k < estimates.size(); ++k) estimates[k].frame = 1;  // pair (5, 6)
  estimates[9].status = core::PoseStatus::kPartial;                      // scored all the same
  const PairsScore score = ScorePairs(reference, estimates);
  EXPECT_EQ(score.accuracy.pairs, 9);
  EXPECT_EQ(score.accuracy.scored, 6);
  EXPECT_EQ(score.lost_pairs, 2);
  EXPECT_EQ(score.frame_change_pairs, 1);
  EXPECT_EQ(score.accuracy.within_loose, 6);
  EXPECT_NEAR(score.accuracy.LoosePercent(), 100.0 * 6 / 9, 1e-9);
}

TEST(ScorePairsTest, RowsGiveEveryPairInOrder) {
  const std::vector<core::Pose2> reference = ReferenceTrajectory(5);
  std::vector<ScanEstimate> estimates = CompleteIn(0, reference);
  estimates[2].status = core::PoseStatus::kLost;  // pairs 1 and 2 unscored
  estimates[4].pose = estimates[4].pose * core::Pose2(0.2, 0.0, 0.0);
  estimates[4].ambiguous = true;
  const PairsScore score = ScorePairs(reference, estimates);
  ASSERT_EQ(score.rows.size(), 4u);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(score.rows[k].k, k);
  EXPECT_TRUE(score.rows[0].scored);
  EXPECT_FALSE(score.rows[1].scored);
  EXPECT_EQ(score.rows[1].status, core::PoseStatus::kLost);
  EXPECT_FALSE(score.rows[2].scored);
  EXPECT_TRUE(score.rows[3].scored);
  EXPECT_TRUE(score.rows[3].ambiguous);
  EXPECT_NEAR(score.rows[3].error.translation_m, 0.2, 1e-9);
  EXPECT_NEAR(score.rows[0].error.translation_m, 0.0, 1e-12);
  const core::Pose2 d = core::Pose2::Between(reference[3], reference[4]);
  EXPECT_NEAR(score.rows[3].reference.x(), d.x(), 1e-12);
  EXPECT_NEAR(score.rows[3].reference.phi(), d.phi(), 1e-12);
}

TEST(ScorePairsTest, ToleranceBoundsAreInclusiveAndSeparate) {
  const std::vector<core::Pose2> reference = {core::Pose2(), core::Pose2(1.0, 0.0, 0.0)};
  // 8 cm off: within 10 cm / 3 deg, not within 5 cm / 2 deg.
  const PairsScore score =
      ScorePairs(reference, CompleteIn(0, {core::Pose2(), core::Pose2(1.08, 0.0, 0.0)}));
  EXPECT_EQ(score.accuracy.within_loose, 1);
  EXPECT_EQ(score.accuracy.within_tight, 0);
  EXPECT_NEAR(score.accuracy.median_translation_m, 0.08, 1e-12);
}

TEST(ScoreIncrementsTest, ExactIncrementsScoreEveryPair) {
  const std::vector<core::Pose2> reference = ReferenceTrajectory(6);
  std::vector<core::Pose2> increments;
  for (size_t k = 0; k + 1 < reference.size(); ++k) {
    increments.push_back(core::Pose2::Between(reference[k], reference[k + 1]));
  }
  const Accuracy exact = ScoreIncrements(reference, increments);
  EXPECT_EQ(exact.pairs, 5);
  EXPECT_DOUBLE_EQ(exact.LoosePercent(), 100.0);
  increments[2] = increments[2] * core::Pose2(0.2, 0.0, 0.0);
  EXPECT_EQ(ScoreIncrements(reference, increments).within_loose, 4);
}

TEST(EvaluatePairsTest, RefusesLogsWithoutLaserLinesAndBadOptions) {
  absl::StatusOr<hw::CarmenLog> odometry_only = hw::ParseCarmenLog(Odom(core::Pose2()));
  ASSERT_TRUE(odometry_only.ok());
  EXPECT_EQ(EvaluatePairs(*odometry_only, {}).status().code(), absl::StatusCode::kInvalidArgument);
  absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(MakeSyntheticOdometryLog().text);
  ASSERT_TRUE(log.ok());
  EXPECT_EQ(EvaluatePairs(*log, {.max_scans = -1}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EvaluatePairs(*log, {.mode = core::EngineMode::kLocalizeOnly}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(EvaluatePairsTest, ParsesTheNamesOfSourcesAndModes) {
  for (const char* name : {"zero", "raw", "reference"}) {
    absl::StatusOr<OdometrySource> source = ParseOdometrySource(name);
    ASSERT_TRUE(source.ok()) << name;
    EXPECT_STREQ(OdometrySourceName(*source), name);
  }
  for (const char* name : {"chained", "best-match", "mapping"}) {
    absl::StatusOr<core::EngineMode> mode = ParseEvalMode(name);
    ASSERT_TRUE(mode.ok()) << name;
    EXPECT_STREQ(EvalModeName(*mode), name);
  }
  EXPECT_THAT(std::string(ParseOdometrySource("wheel").status().message()),
              testing::HasSubstr("--odometry"));
  EXPECT_THAT(std::string(ParseEvalMode("localize-only").status().message()),
              testing::HasSubstr("--mode"));
}

// End to end on the intel excerpt (60 keyframes). Sanity only: accuracy bounds come later.
class EvaluatePairsExcerptTest : public testing::TestWithParam<OdometrySource> {};

TEST_P(EvaluatePairsExcerptTest, IntelExcerptGivesAConsistentReport) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  const PairsOptions options{.odometry = GetParam(), .mode = core::EngineMode::kChained};
  absl::StatusOr<PairsReport> report = EvaluatePairs(*log, options);
  ASSERT_TRUE(report.ok()) << report.status();
  const std::string text = FormatPairsReport(*report, "intel-excerpt");
  SCOPED_TRACE(text);
  EXPECT_EQ(report->scans, 60);
  EXPECT_EQ(report->pairs, report->scans - 1);
  EXPECT_EQ(report->engine.accuracy.pairs, report->pairs);
  EXPECT_EQ(report->engine.accuracy.scored + report->engine.lost_pairs +
                report->engine.frame_change_pairs,
            report->pairs);
  for (const Accuracy& a : {report->engine.accuracy, report->odometry_alone}) {
    EXPECT_GE(a.LoosePercent(), 0.0);
    EXPECT_LE(a.LoosePercent(), 100.0);
    EXPECT_GE(a.TightPercent(), 0.0);
    EXPECT_LE(a.TightPercent(), a.LoosePercent());
  }
  int statuses = 0;
  for (const int n : report->status_counts) statuses += n;
  EXPECT_EQ(statuses, report->scans);
  EXPECT_LE(report->engine.confident_wrong, report->engine.accuracy.scored);
  EXPECT_TRUE(report->has_odometry);
  EXPECT_EQ(report->odometry_alone.pairs, report->pairs);
  EXPECT_EQ(report->odometry_alone.scored, report->pairs);

  const std::string json = FormatPairsReportJson(*report, "intel-excerpt");
  EXPECT_EQ(json.front(), '{');
  EXPECT_EQ(json.back(), '}');
  EXPECT_THAT(json, testing::HasSubstr("\"pairs\": 59,"));
  EXPECT_THAT(json, testing::HasSubstr(
                        absl::StrCat("\"odometry\": \"", OdometrySourceName(GetParam()), "\"")));

  // The per-pair table: a header and one line of 16 tab-separated fields per pair.
  const std::vector<std::string> lines =
      absl::StrSplit(FormatPairsTable(*report), '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), static_cast<size_t>(report->pairs) + 1);
  EXPECT_THAT(lines[0], testing::StartsWith("k\tstatus\tambiguous\tscored\terror_m"));
  int within = 0;
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> fields = absl::StrSplit(lines[i], '\t');
    ASSERT_EQ(fields.size(), 16u) << lines[i];
    EXPECT_EQ(fields[0], absl::StrCat(i - 1));
    EXPECT_FALSE(fields[12].empty()) << "the excerpt has odometry";
    double error_m = 0.0;
    double error_deg = 0.0;
    ASSERT_TRUE(absl::SimpleAtod(fields[4], &error_m));
    ASSERT_TRUE(absl::SimpleAtod(fields[5], &error_deg));
    if (fields[3] == "1" && error_m <= 0.1 && error_deg <= 3.0) ++within;
    EXPECT_TRUE(fields[15] == "0" || fields[15] == "1") << lines[i];
  }
  // The table's errors are the ones the summary counted (to its printed precision).
  EXPECT_NEAR(within, report->engine.accuracy.within_loose, 1);
}

TEST(EvaluatePairsTest, MaxScansLimitsTheEvaluation) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  absl::StatusOr<PairsReport> report = EvaluatePairs(*log, {.max_scans = 10});
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->scans, 10);
  EXPECT_EQ(report->pairs, 9);
  EXPECT_EQ(report->odometry_alone.pairs, 9);
}

INSTANTIATE_TEST_SUITE_P(Odometry, EvaluatePairsExcerptTest,
                         testing::Values(OdometrySource::kZero, OdometrySource::kRaw,
                                         OdometrySource::kReference),
                         [](const testing::TestParamInfo<OdometrySource>& info) {
                           return std::string(OdometrySourceName(info.param));
                         });

}  // namespace
}  // namespace panoloc::tools

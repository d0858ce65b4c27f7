#include "core/verified_match.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "core/dp_matcher.h"
#include "core/engine.h"
#include "core/line_segment.h"
#include "core/point_matcher.h"
#include "core/pose2.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"
#include "tests/core/render_testing.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
constexpr double kMatchTransTolM = 0.02;        // the brief: 2 cm
constexpr double kMatchRotTolRad = 0.5 * kDeg;  // the brief: 0.5 degrees
// At the true pose at least this fraction of the smaller scan's segments pair.
constexpr double kMinPairedFractionAtTruth = 0.6;
constexpr double kOdometryGateChi2 = 11.344866730144373;  // 99 % of chi^2(3)

using testing::Plrf456;
using testing::PosePair;
using testing::RenderSegments;
using testing::SensorCase;
using testing::Sick180;


double TranslationError(const Pose2& a, const Pose2& b) {
  return (a.translation() - b.translation()).norm();
}
double RotationError(const Pose2& a, const Pose2& b) {
  return std::abs(NormalizeAngle(a.phi() - b.phi()));
}

std::string Describe(const VerifiedMatch& m) {
  std::string out = m.ambiguous ? "ambiguous;" : "unique;";
  for (const VerifiedHypothesis& h : m.hypotheses) {
    out += " [" + std::string(h.accepted ? "accepted " : "rejected ") +
           LocalizationStatusName(h.relative.status) + " q=" + std::to_string(h.q) +
           " d2=" + std::to_string(h.prior_distance2) + " " + h.evidence.DebugString() + "]";
  }
  return out;
}

// A match as the engine runs it: its options for the sensor, the DP reporting the hypotheses
// that verification asks for.
struct Matching {
  explicit Matching(const SensorInfo& sensor)
      : engine(EngineOptionsForSensor(sensor, EngineMode::kChained)) {
    matcher = engine.matcher;
    matcher.max_hypotheses = std::max(matcher.max_hypotheses, engine.verification.dp_hypotheses);
    matcher.min_hypothesis_ratio =
        std::min(matcher.min_hypothesis_ratio, engine.verification.dp_hypothesis_ratio);
  }

  VerifiedMatch Run(const SegmentScan& test, const SegmentScan& ref,
                    const std::optional<MotionPrior>& prior) const {
    const PointIndex test_index(test.points, engine.verification.points);
    const PointIndex ref_index(ref.points, engine.verification.points);
    const MatchResult dp = MatchScans(test, ref, matcher);
    return VerifyMatch(test, ref, test_index, ref_index, dp, prior, engine.verification,
                       engine.matcher.localization);
  }

  EngineOptions engine;
  MatcherOptions matcher;
};

std::vector<PosePair> FurnishedRoomPairs() {
  return {
      {Pose2(3.0, 3.0, 0.1), Pose2(3.5, 3.2, 0.25), 7},
      {Pose2(4.5, 3.5, -0.4), Pose2(4.0, 3.0, -0.15), 19},
      {Pose2(2.5, 2.8, 1.2), Pose2(3.0, 3.3, 1.0), 31},
  };
}

class VerifiedMatchSensorTest : public ::testing::TestWithParam<SensorCase> {
 protected:
  hw::PolygonWorld world_ = hw::MakeFurnishedRoom();
};

TEST_P(VerifiedMatchSensorTest, PairsAtTruePoseAreOneToOneAndFewerAtWrongPose) {
  const VerificationOptions options;
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const SegmentScan ref = RenderSegments(world_, pair.T_world_ref, GetParam().render, pair.seed);
    const SegmentScan test =
        RenderSegments(world_, pair.T_world_test, GetParam().render, pair.seed + 1000);
    const Pose2 truth = Pose2::Between(pair.T_world_ref, pair.T_world_test);
    const std::vector<SegmentPair> pairs = PairsAtPose(test, ref, truth, options);
    SCOPED_TRACE("seed " + std::to_string(pair.seed) + ": " + std::to_string(pairs.size()) +
                 " pairs of " + std::to_string(test.size()) + " test and " +
                 std::to_string(ref.size()) + " reference segments");
    ASSERT_GE(std::min(test.size(), ref.size()), 4);
    EXPECT_GE(static_cast<double>(pairs.size()),
              kMinPairedFractionAtTruth * std::min(test.size(), ref.size()));
    std::set<int> tests, refs;
    for (const SegmentPair& p : pairs) {
      ASSERT_GE(p.test, 0);
      ASSERT_LT(p.test, test.size());
      ASSERT_GE(p.ref, 0);
      ASSERT_LT(p.ref, ref.size());
      EXPECT_TRUE(tests.insert(p.test).second) << "test segment " << p.test << " twice";
      EXPECT_TRUE(refs.insert(p.ref).second) << "reference segment " << p.ref << " twice";
    }
    EXPECT_TRUE(
        std::is_sorted(pairs.begin(), pairs.end(),
                       [](const SegmentPair& a, const SegmentPair& b) { return a.test < b.test; }));
    const Pose2 off(truth.x() + 1.0, truth.y(), truth.phi());
    EXPECT_LT(PairsAtPose(test, ref, off, options).size(), pairs.size());
  }
}

TEST_P(VerifiedMatchSensorTest, VerifiesDpMatchAtTruthWithoutPrior) {
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const SegmentScan ref = RenderSegments(world_, pair.T_world_ref, GetParam().render, pair.seed);
    const SegmentScan test =
        RenderSegments(world_, pair.T_world_test, GetParam().render, pair.seed + 1000);
    const Pose2 truth = Pose2::Between(pair.T_world_ref, pair.T_world_test);
    const Matching matching(ref.sensor);
    const VerifiedMatch m = matching.Run(test, ref, std::nullopt);
    SCOPED_TRACE("seed " + std::to_string(pair.seed) + " truth " + truth.DebugString() + " " +
                 Describe(m));
    const VerifiedHypothesis* best = m.best();
    ASSERT_NE(best, nullptr);
    EXPECT_TRUE(best->accepted);
    EXPECT_EQ(best->relative.status, LocalizationStatus::kComplete);
    EXPECT_LT(TranslationError(best->relative.T_ref_test, truth), kMatchTransTolM);
    EXPECT_LT(RotationError(best->relative.T_ref_test, truth), kMatchRotTolRad);
    EXPECT_FALSE(m.ambiguous);
    EXPECT_FALSE(best->pairs.empty());
    // Accepted hypotheses come first.
    EXPECT_TRUE(std::is_partitioned(m.hypotheses.begin(), m.hypotheses.end(),
                                    [](const VerifiedHypothesis& h) { return h.accepted; }));
  }
}

INSTANTIATE_TEST_SUITE_P(VerifiedMatch, VerifiedMatchSensorTest,
                         ::testing::Values(Sick180(), Plrf456()),
                         [](const ::testing::TestParamInfo<SensorCase>& info) {
                           return info.param.name;
                         });

// ---------------------------------------------------------------------------------------------
// A truly symmetric place: an empty 10 m x 4 m rectangle, the reference sensor at its centre.
// The room is point-symmetric about the centre, so every test pose has a twin turned by 180
// degrees that a panoramic scan cannot tell from it. (A 180 degree scan has no such twin here:
// turned by 180 degrees, the test scan would look at the half of the room the reference does not
// see.)

class VerifiedMatchSymmetricRoomTest : public ::testing::Test {
 protected:
  VerifiedMatchSymmetricRoomTest() {
    world_.AddRectangle(0.0, 0.0, 10.0, 4.0);
    ref_ = RenderSegments(world_, T_world_ref_, render_, 101);
    test_ = RenderSegments(world_, T_world_test_, render_, 202);
  }

  Pose2 Truth() const { return Pose2::Between(T_world_ref_, T_world_test_); }
  // The test pose turned by 180 degrees about the room's centre.
  Pose2 Twin() const {
    const Pose2 twin_world(10.0 - T_world_test_.x(), 4.0 - T_world_test_.y(),
                           T_world_test_.phi() + kPi);
    return Pose2::Between(T_world_ref_, twin_world);
  }

  hw::PolygonWorld world_;
  hw::RenderOptions render_ = Plrf456().render;
  Pose2 T_world_ref_{5.0, 2.0, 0.0};
  Pose2 T_world_test_{5.3, 2.1, 0.1};
  SegmentScan ref_, test_;
};

TEST_F(VerifiedMatchSymmetricRoomTest,
       WithoutPriorTheTwinIsAnAcceptedAlternativeAndMatchIsAmbiguous) {
  const Matching matching(ref_.sensor);
  const VerifiedMatch m = matching.Run(test_, ref_, std::nullopt);
  SCOPED_TRACE("truth " + Truth().DebugString() + " twin " + Twin().DebugString() + " " +
               Describe(m));
  ASSERT_NE(m.best(), nullptr);
  bool truth_accepted = false, twin_accepted = false;
  for (const VerifiedHypothesis& h : m.hypotheses) {
    if (!h.accepted) continue;
    const Pose2& p = h.relative.T_ref_test;
    truth_accepted |= TranslationError(p, Truth()) < 0.1 && RotationError(p, Truth()) < 2 * kDeg;
    twin_accepted |= TranslationError(p, Twin()) < 0.1 && RotationError(p, Twin()) < 2 * kDeg;
  }
  EXPECT_TRUE(truth_accepted);
  EXPECT_TRUE(twin_accepted);
  // No confident unique answer in a truly symmetric room.
  EXPECT_TRUE(m.ambiguous);
}

TEST_F(VerifiedMatchSymmetricRoomTest, OdometryPriorPicksTheTruePoseUnambiguously) {
  const Matching matching(ref_.sensor);
  MotionPrior prior;
  prior.T_ref_test = Truth();
  prior.covariance = Eigen::Vector3d(0.1 * 0.1, 0.1 * 0.1, std::pow(5.0 * kDeg, 2)).asDiagonal();
  prior.gate_chi2 = kOdometryGateChi2;
  const VerifiedMatch m = matching.Run(test_, ref_, prior);
  SCOPED_TRACE("truth " + Truth().DebugString() + " " + Describe(m));
  const VerifiedHypothesis* best = m.best();
  ASSERT_NE(best, nullptr);
  EXPECT_LT(TranslationError(best->relative.T_ref_test, Truth()), kMatchTransTolM);
  EXPECT_LT(RotationError(best->relative.T_ref_test, Truth()), kMatchRotTolRad);
  EXPECT_FALSE(m.ambiguous);
  EXPECT_LE(best->prior_distance2, kOdometryGateChi2);
}

TEST_F(VerifiedMatchSymmetricRoomTest, WeakPriorDoesNotHideTheTwin) {
  // A prior without a gate (a motion model) breaks the tie but leaves the match ambiguous.
  const Matching matching(ref_.sensor);
  MotionPrior prior;
  prior.T_ref_test = Truth();
  prior.covariance = Eigen::Vector3d(0.4 * 0.4, 0.4 * 0.4, std::pow(10.0 * kDeg, 2)).asDiagonal();
  prior.gate_chi2 = 0.0;
  const VerifiedMatch m = matching.Run(test_, ref_, prior);
  SCOPED_TRACE("truth " + Truth().DebugString() + " " + Describe(m));
  const VerifiedHypothesis* best = m.best();
  ASSERT_NE(best, nullptr);
  EXPECT_LT(TranslationError(best->relative.T_ref_test, Truth()), kMatchTransTolM);
  EXPECT_LT(RotationError(best->relative.T_ref_test, Truth()), kMatchRotTolRad);
  EXPECT_TRUE(m.ambiguous);
}

TEST(VerifiedMatchTest, SegmentsWithoutPointsDoNotCrashAndVerifyNothing) {
  const hw::PolygonWorld world = hw::MakeFurnishedRoom();
  const hw::RenderOptions render = Plrf456().render;
  SegmentScan ref = RenderSegments(world, Pose2(3.0, 3.0, 0.1), render, 1);
  SegmentScan test = RenderSegments(world, Pose2(3.5, 3.2, 0.25), render, 2);
  ref.points = ScanPoints{};
  test.points = ScanPoints{};
  const Matching matching(ref.sensor);
  const MatchResult dp = MatchScans(test, ref, matching.matcher);
  ASSERT_FALSE(dp.empty());
  for (const bool refine : {true, false}) {
    VerificationOptions options = matching.engine.verification;
    options.refine = refine;
    const PointIndex test_index(test.points, options.points);
    const PointIndex ref_index(ref.points, options.points);
    MotionPrior prior;
    prior.T_ref_test = Pose2(0.5, 0.0, 0.1);
    for (const std::optional<MotionPrior>& p :
         {std::optional<MotionPrior>(), std::optional(prior)}) {
      const VerifiedMatch m = VerifyMatch(test, ref, test_index, ref_index, dp, p, options,
                                          matching.engine.matcher.localization);
      SCOPED_TRACE(Describe(m));
      // Without points there is no evidence, so nothing is accepted.
      EXPECT_EQ(m.best(), nullptr);
      EXPECT_FALSE(m.ambiguous);
      EXPECT_FALSE(m.hypotheses.empty());
      for (const VerifiedHypothesis& h : m.hypotheses) {
        EXPECT_EQ(h.evidence.InlierFraction(), 0.0);
        EXPECT_FALSE(h.accepted);
      }
    }
  }
  // Nothing at all: no segments, no points, no DP hypotheses.
  const VerifiedMatch none =
      VerifyMatch(SegmentScan{}, SegmentScan{}, PointIndex(), PointIndex(), MatchResult{},
                  std::nullopt, VerificationOptions{}, RelativeLocalizationOptions{});
  EXPECT_TRUE(none.hypotheses.empty());
  EXPECT_EQ(none.best(), nullptr);
}

TEST(VerifiedMatchTest, CandidateRotationsAreDistinct) {
  MatchResult dp;
  for (double phi : {0.1, 0.1 + 0.5 * kDeg, 0.1 + kPi}) {
    MatchHypothesis h;
    h.relative.status = LocalizationStatus::kComplete;
    h.relative.T_ref_test = Pose2(0.0, 0.0, phi);
    dp.hypotheses.push_back(h);
  }
  MotionPrior prior;
  prior.T_ref_test = Pose2(0.0, 0.0, -0.3);
  const std::vector<double> rotations = CandidateRotations(dp, prior);
  ASSERT_EQ(rotations.size(), 3u);
  EXPECT_DOUBLE_EQ(rotations[0], -0.3);
  EXPECT_DOUBLE_EQ(rotations[1], 0.1);
  EXPECT_NEAR(NormalizeAngle(rotations[2] - (0.1 + kPi)), 0.0, 1e-12);
}

// A featureless 60 m x 2 m corridor seen by a 180 degree scanner looking along it, 1 m of driving
// between the scans: the walls fade out at the scanner's 30 m, so nothing binds the position
// along the corridor. Whatever pose is chosen, the match must not claim to be complete; it is
// partial with the corridor's axis as the undetermined direction and its lateral offset and
// rotation right.
TEST(VerifiedMatchTest, CorridorBeyondTheScannersRangeIsPartialAlongItsAxis) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 60.0, 2.0);
  const hw::RenderOptions render = Sick180().render;
  const Pose2 T_world_ref(5.0, 1.0, 0.0);
  const Pose2 T_world_test(6.0, 1.05, 0.01);
  const Pose2 truth = Pose2::Between(T_world_ref, T_world_test);
  const SegmentScan ref = RenderSegments(world, T_world_ref, render, 41);
  const SegmentScan test = RenderSegments(world, T_world_test, render, 42);
  const Matching matching(ref.sensor);
  // Without a prior, and with the standing-still seed the chained engine adds.
  const PointIndex test_index(test.points, matching.engine.verification.points);
  const PointIndex ref_index(ref.points, matching.engine.verification.points);
  const MatchResult dp = MatchScans(test, ref, matching.matcher);
  const std::vector<Pose2> standing = {Pose2()};
  const VerifiedMatch m = VerifyMatch(test, ref, test_index, ref_index, dp, std::nullopt,
                                      matching.engine.verification,
                                      matching.engine.matcher.localization, standing);
  SCOPED_TRACE(Describe(m));
  const VerifiedHypothesis* best = m.best();
  ASSERT_NE(best, nullptr);
  EXPECT_EQ(best->relative.status, LocalizationStatus::kPartial);
  // The determined direction is across the corridor (y), the pose right in y and phi.
  EXPECT_GT(std::abs(best->relative.well_determined_direction.y()), 0.99);
  EXPECT_NEAR(best->relative.T_ref_test.y(), truth.y(), 0.03);
  EXPECT_LT(RotationError(best->relative.T_ref_test, truth), 0.01);
  // Along the corridor the standard deviation is at least that of an undetermined direction.
  EXPECT_GE(std::sqrt(best->relative.covariance(0, 0)),
            matching.engine.matcher.localization.max_translation_sigma_m - 1e-3);

  // The test off: the segments' localization claims a complete match.
  VerificationOptions off = matching.engine.verification;
  off.unbound_shift_m = 0.0;
  const VerifiedMatch claimed = VerifyMatch(test, ref, test_index, ref_index, dp, std::nullopt,
                                            off, matching.engine.matcher.localization, standing);
  ASSERT_NE(claimed.best(), nullptr);
  EXPECT_EQ(claimed.best()->relative.status, LocalizationStatus::kComplete)
      << "the corridor no longer needs the unbound test; make it harder";
}

TEST(VerificationOptionsTest, ValidateRejectsBadOptions) {
  EXPECT_TRUE(Validate(VerificationOptions{}).ok());
  const auto bad = [](auto mutate) {
    VerificationOptions o;
    mutate(o);
    return Validate(o);
  };
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.min_inlier_fraction = 1.5; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.max_violation_fraction = -0.1; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.min_inliers = -1; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.max_pair_angle_rad = 0.0; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.ambiguity_ratio = 0.0; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.dp_hypotheses = 0; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.points.max_points = 1; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.search.resolution_m = 0.0; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.unbound_shift_m = -0.1; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.unbound_keep_fraction = 0.0; }).ok());
  EXPECT_FALSE(bad([](VerificationOptions& o) { o.unbound_keep_fraction = 1.1; }).ok());
}

}  // namespace
}  // namespace panoloc::core

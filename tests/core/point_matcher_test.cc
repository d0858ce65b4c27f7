#include "core/point_matcher.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/scan_points.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"
#include "tests/core/render_testing.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
constexpr double kRefineTransTolM = 0.015;       // the brief: 1.5 cm
constexpr double kRefineRotTolRad = 0.3 * kDeg;  // the brief: 0.3 degrees
constexpr double kMinInlierFractionAtTruth = 0.8;
constexpr double kMaxViolationFractionAtTruth = 0.03;
// A wrong pose must show clearly more violations than the truth: at least this many more of the
// visible points, in absolute terms.
constexpr double kMinExtraViolationFraction = 0.05;

using testing::Plrf456;
using testing::PosePair;
using testing::RenderSegments;
using testing::SensorCase;
using testing::Sick180;


// Reference and test poses in the free space of the furnished room (x 2..6, y 2.5..4).
std::vector<PosePair> FurnishedRoomPairs() {
  return {
      {Pose2(3.0, 3.0, 0.1), Pose2(3.5, 3.2, 0.25), 11},
      {Pose2(4.5, 3.5, -0.4), Pose2(4.1, 3.1, -0.2), 23},
      {Pose2(2.5, 2.8, 1.2), Pose2(3.0, 3.3, 1.0), 37},
      {Pose2(5.2, 3.0, 0.0), Pose2(4.8, 3.4, 0.15), 41},
  };
}

double RotationError(const Pose2& a, const Pose2& b) {
  return std::abs(NormalizeAngle(a.phi() - b.phi()));
}
double TranslationError(const Pose2& a, const Pose2& b) {
  return (a.translation() - b.translation()).norm();
}

class PointMatcherSensorTest : public ::testing::TestWithParam<SensorCase> {
 protected:
  struct Scene {
    SegmentScan ref, test;
    PointIndex ref_index, test_index;
    Pose2 truth;  // T_ref_test
  };

  Scene MakeScene(const PosePair& pair) const {
    Scene s;
    s.ref = RenderSegments(world_, pair.T_world_ref, GetParam().render, pair.seed);
    s.test = RenderSegments(world_, pair.T_world_test, GetParam().render, pair.seed + 1000);
    s.ref_index = PointIndex(s.ref.points, options_);
    s.test_index = PointIndex(s.test.points, options_);
    s.truth = Pose2::Between(pair.T_world_ref, pair.T_world_test);
    return s;
  }

  hw::PolygonWorld world_ = hw::MakeFurnishedRoom();
  PointMatchOptions options_;
};

TEST_P(PointMatcherSensorTest, RefineFromPerturbedTruthConvergesToTruth) {
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const Scene s = MakeScene(pair);
    ASSERT_FALSE(s.ref_index.empty());
    ASSERT_FALSE(s.test_index.empty());
    const Pose2 initial(s.truth.x() + 0.2, s.truth.y() - 0.15, s.truth.phi() + 4.0 * kDeg);
    const PointMatchResult r = RefineAndVerify(s.test_index, s.ref_index, initial, options_);
    SCOPED_TRACE("seed " + std::to_string(pair.seed) + " truth " + s.truth.DebugString() + " " +
                 r.DebugString());
    EXPECT_LT(TranslationError(r.T_ref_test, s.truth), kRefineTransTolM);
    EXPECT_LT(RotationError(r.T_ref_test, s.truth), kRefineRotTolRad);
    EXPECT_GT(r.correspondences, 0);
    // The refinement produced information in every direction of a furnished room.
    EXPECT_GT(r.information.determinant(), 0.0);
  }
}

TEST_P(PointMatcherSensorTest, VerifyAtTruthHasHighInlierFractionAndFewViolations) {
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const Scene s = MakeScene(pair);
    const PointMatchResult r = Verify(s.test_index, s.ref_index, s.truth, options_);
    SCOPED_TRACE("seed " + std::to_string(pair.seed) + " " + r.DebugString());
    EXPECT_GT(r.InlierFraction(), kMinInlierFractionAtTruth);
    EXPECT_LT(r.ViolationFraction(), kMaxViolationFractionAtTruth);
    EXPECT_GT(r.forward.visible, 0);
    EXPECT_GT(r.backward.visible, 0);
    EXPECT_EQ(r.T_ref_test.x(), s.truth.x());  // Verify does not move the pose
    EXPECT_EQ(r.information, Eigen::Matrix3d::Zero());
  }
}

TEST_P(PointMatcherSensorTest, VerifyAtWrongPoseScoresLowerWithMoreViolations) {
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const Scene s = MakeScene(pair);
    const PointMatchResult at_truth = Verify(s.test_index, s.ref_index, s.truth, options_);
    const Pose2 shifted(s.truth.x() + 1.0, s.truth.y(), s.truth.phi());
    const Pose2 turned(s.truth.translation(), s.truth.phi() + kPi / 2.0);
    for (const Pose2& wrong : {shifted, turned}) {
      const PointMatchResult r = Verify(s.test_index, s.ref_index, wrong, options_);
      SCOPED_TRACE("seed " + std::to_string(pair.seed) + " truth " + at_truth.DebugString() +
                   " wrong " + r.DebugString());
      EXPECT_LT(r.score, at_truth.score);
      EXPECT_LT(r.InlierFraction(), at_truth.InlierFraction());
      EXPECT_GT(r.ViolationFraction(), at_truth.ViolationFraction() + kMinExtraViolationFraction);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(PointMatcher, PointMatcherSensorTest,
                         ::testing::Values(Sick180(), Plrf456()),
                         [](const ::testing::TestParamInfo<SensorCase>& info) {
                           return info.param.name;
                         });

// ---------------------------------------------------------------------------------------------
// Hand-built point sets.

// A fan of beams from `first_deg` to `last_deg` in 1 degree steps (non-cyclic), each hitting the
// line x = wall_x_m straight ahead of the sensor.
ScanPoints WallAhead(double wall_x_m, int first_deg, int last_deg) {
  ScanPoints s;
  s.max_range_m = 30.0;
  s.angular_resolution_rad = kDeg;
  for (int d = first_deg; d <= last_deg; ++d) {
    const double bearing = d * kDeg;
    const double range = wall_x_m / std::cos(bearing);
    s.bearing_rad.push_back(bearing);
    s.range_m.push_back(range);
    s.xy.push_back(range * Eigen::Vector2d(std::cos(bearing), std::sin(bearing)));
  }
  return s;
}

ScanPoints SinglePoint(const Eigen::Vector2d& p) {
  ScanPoints s;
  s.max_range_m = 30.0;
  s.angular_resolution_rad = kDeg;
  s.xy.push_back(p);
  s.bearing_rad.push_back(std::atan2(p.y(), p.x()));
  s.range_m.push_back(p.norm());
  return s;
}

TEST(PointMatchEvidenceTest, PointInFreeSpaceOfReferenceBeamIsOneViolation) {
  const PointMatchOptions options;
  const PointIndex ref(WallAhead(5.0, -10, 10), options);
  const PointIndex test(SinglePoint({2.0, 0.0}), options);
  const PointMatchResult r = Verify(test, ref, Pose2(), options);
  SCOPED_TRACE(r.DebugString());
  EXPECT_EQ(r.forward.points, 1);
  EXPECT_EQ(r.forward.visible, 1);
  EXPECT_EQ(r.forward.inliers, 0);
  EXPECT_EQ(r.forward.violations, 1);
  // The reference's wall lies behind the test's point: occluded for the test scan, no evidence.
  EXPECT_EQ(r.backward.violations, 0);
  EXPECT_EQ(r.backward.inliers, 0);
  EXPECT_DOUBLE_EQ(r.ViolationFraction(), 1.0);
  EXPECT_DOUBLE_EQ(r.score, -options.violation_weight);
}

TEST(PointMatchEvidenceTest, PointOnReferenceWallIsInlierAndPointBehindItIsNeutral) {
  const PointMatchOptions options;
  const PointIndex ref(WallAhead(5.0, -10, 10), options);
  const PointMatchResult on_wall =
      Verify(PointIndex(SinglePoint({5.0, 0.01}), options), ref, Pose2(), options);
  EXPECT_EQ(on_wall.forward.inliers, 1) << on_wall.DebugString();
  EXPECT_EQ(on_wall.forward.violations, 0) << on_wall.DebugString();
  const PointMatchResult behind =
      Verify(PointIndex(SinglePoint({8.0, 0.0}), options), ref, Pose2(), options);
  EXPECT_EQ(behind.forward.visible, 0) << behind.DebugString();
  EXPECT_EQ(behind.forward.violations, 0) << behind.DebugString();
}

TEST(PointIndexTest, BeamRangeIsMeasuredRangeInsideViewAndNegativeOutside) {
  const PointMatchOptions options;
  ScanPoints s;
  s.max_range_m = 30.0;
  s.angular_resolution_rad = kDeg;
  // 180 degrees at 1 degree, ranges 3 m + 1 cm per sample so each sample is recognizable,
  // with a gap of invalid samples between 20 and 29 degrees.
  for (int d = -90; d <= 90; ++d) {
    if (d >= 20 && d <= 29) continue;
    const double range = 3.0 + 0.01 * (d + 90);
    s.bearing_rad.push_back(d * kDeg);
    s.range_m.push_back(range);
    s.xy.push_back(range * Eigen::Vector2d(std::cos(d * kDeg), std::sin(d * kDeg)));
  }
  const PointIndex index(s, options);
  EXPECT_DOUBLE_EQ(index.BeamRange(0.0), 3.9);
  EXPECT_DOUBLE_EQ(index.BeamRange(-45.3 * kDeg), 3.0 + 0.01 * 45);
  EXPECT_DOUBLE_EQ(index.BeamRange(90.0 * kDeg), 4.8);
  EXPECT_LT(index.BeamRange(kPi), 0.0);            // behind the scanner
  EXPECT_LT(index.BeamRange(-100.0 * kDeg), 0.0);  // beyond the first beam
  EXPECT_LT(index.BeamRange(95.0 * kDeg), 0.0);    // beyond the last beam
  EXPECT_LT(index.BeamRange(24.5 * kDeg), 0.0);    // in the gap
  EXPECT_LT(index.BeamRange(std::numeric_limits<double>::quiet_NaN()), 0.0);
}

TEST(PointIndexTest, BeamRangeOfPanoramicScanWrapsAroundTheSeam) {
  const PointMatchOptions options;
  constexpr int kSamples = 456;
  const double step = 2.0 * kPi / kSamples;
  ScanPoints s;
  s.max_range_m = 15.0;
  s.angular_resolution_rad = step;
  s.cyclic = true;
  for (int u = 0; u < kSamples; ++u) {
    const double bearing = -kPi + u * step;
    const double range = 2.0 + 0.001 * u;
    s.bearing_rad.push_back(bearing);
    s.range_m.push_back(range);
    s.xy.push_back(range * Eigen::Vector2d(std::cos(bearing), std::sin(bearing)));
  }
  const PointIndex index(s, options);
  EXPECT_DOUBLE_EQ(index.BeamRange(kPi - 0.1 * step), 2.0);  // the first sample, across the seam
  EXPECT_DOUBLE_EQ(index.BeamRange(kPi - 0.9 * step), 2.0 + 0.001 * (kSamples - 1));
  EXPECT_DOUBLE_EQ(index.BeamRange(kPi + 3.0 * kPi / 2.0), s.range_m[3 * kSamples / 4]);
}

TEST(PointIndexTest, NearestFindsClosestPointWithinRadiusOnly) {
  const PointMatchOptions options;
  const PointIndex index(WallAhead(5.0, -10, 10), options);
  const int i = index.Nearest(index.points().xy[7] + Eigen::Vector2d(-0.03, 0.0), 0.1);
  EXPECT_EQ(i, 7);
  EXPECT_EQ(index.Nearest({4.0, 0.0}, 0.5), -1);  // 1 m from the wall
  EXPECT_EQ(index.Nearest({5.3, 0.0}, 0.25), -1);
  EXPECT_EQ(index.Nearest({5.0, 0.0}, 0.01), 10);  // the beam at 0 degrees
  EXPECT_EQ(PointIndex().Nearest({0.0, 0.0}, 100.0), -1);
}

TEST(PointIndexTest, NormalsOfAStraightWallAreAlongItsPerpendicular) {
  const PointMatchOptions options;
  const PointIndex index(WallAhead(5.0, -3, 3), options);
  ASSERT_EQ(index.points().size(), 7);
  for (int i = 0; i < index.points().size(); ++i) {
    ASSERT_TRUE(index.has_normal(i)) << i;
    EXPECT_NEAR(std::abs(index.normal(i).x()), 1.0, 1e-9) << i;
  }
}

TEST(PointMatchEmptyTest, EmptyPointSetsGiveInitialPoseAndNoEvidence) {
  const PointMatchOptions options;
  const Pose2 initial(0.4, -0.2, 0.3);
  const PointIndex empty;
  const PointIndex wall(WallAhead(5.0, -10, 10), options);
  const PointIndex empty_built(ScanPoints{}, options);
  EXPECT_TRUE(empty_built.empty());
  for (const auto& [test, ref] : std::vector<std::pair<const PointIndex*, const PointIndex*>>{
           {&empty, &empty}, {&empty_built, &wall}, {&wall, &empty}}) {
    const PointMatchResult r = RefineAndVerify(*test, *ref, initial, options);
    SCOPED_TRACE(r.DebugString());
    EXPECT_EQ(r.T_ref_test.x(), initial.x());
    EXPECT_EQ(r.T_ref_test.y(), initial.y());
    EXPECT_EQ(r.T_ref_test.phi(), initial.phi());
    EXPECT_EQ(r.correspondences, 0);
    EXPECT_EQ(r.forward.inliers + r.backward.inliers, 0);
    EXPECT_EQ(r.forward.violations + r.backward.violations, 0);
    EXPECT_EQ(r.InlierFraction(), 0.0);
    EXPECT_EQ(r.ViolationFraction(), 0.0);
    EXPECT_EQ(r.score, 0.0);
    EXPECT_EQ(r.information, Eigen::Matrix3d::Zero());
  }
}

TEST(PointMatchOptionsTest, DefaultsAreValid) { EXPECT_TRUE(Validate(PointMatchOptions{}).ok()); }

TEST(PointMatchOptionsTest, ValidateRejectsEachBadOption) {
  const auto bad = [](auto mutate) {
    PointMatchOptions o;
    mutate(o);
    return Validate(o);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.max_points = 9; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.max_iterations = 0; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.initial_gate_m = 0.0; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.final_gate_m = 1.0; }).ok());  // > initial
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.gate_shrink = 0.0; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.gate_shrink = 1.5; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.robust_scale_m = -0.01; }).ok());
  EXPECT_FALSE(bad([&](PointMatchOptions& o) { o.inlier_distance_m = nan; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.max_normal_eigen_ratio = 1.0; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.free_space_margin_m = 0.0; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.range_margin_fraction = -0.1; }).ok());
  EXPECT_FALSE(bad([](PointMatchOptions& o) { o.violation_weight = -1.0; }).ok());
  EXPECT_EQ(bad([](PointMatchOptions& o) { o.max_points = 9; }).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace panoloc::core

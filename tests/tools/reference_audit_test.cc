// AuditReference (tools/eval_pairs.h): a pair's reference displacement is contradicted only when
// the laser data fit elsewhere and not at the reference, in a rendered room with ground truth.
#include <gtest/gtest.h>

#include "core/point_matcher.h"
#include "core/pose2.h"
#include "core/verified_match.h"
#include "hw/polygon_world.h"
#include "tests/core/render_testing.h"
#include "tools/eval_pairs.h"

namespace panoloc::tools {
namespace {

using core::Pose2;

class ReferenceAuditTest : public ::testing::TestWithParam<core::testing::SensorCase> {
 protected:
  void SetUp() override {
    const hw::PolygonWorld world = hw::MakeFurnishedRoom();
    const Pose2 ref_pose(3.0, 3.0, 0.1);
    const Pose2 test_pose(3.5, 3.2, 0.25);
    truth_ = Pose2::Between(ref_pose, test_pose);
    const core::SegmentScan ref =
        core::testing::RenderSegments(world, ref_pose, GetParam().render, 7);
    const core::SegmentScan test =
        core::testing::RenderSegments(world, test_pose, GetParam().render, 8);
    ref_ = core::PointIndex(ref.points, options_.points);
    test_ = core::PointIndex(test.points, options_.points);
  }

  core::VerificationOptions options_;
  Pose2 truth_;
  core::PointIndex ref_;
  core::PointIndex test_;
};

TEST_P(ReferenceAuditTest, TrueReferenceIsNotContradicted) {
  const ReferenceAudit audit = AuditReference(test_, ref_, truth_, truth_, options_);
  EXPECT_FALSE(audit.contradicted);
  EXPECT_GE(audit.at_reference.InlierFraction(), options_.min_inlier_fraction);
}

TEST_P(ReferenceAuditTest, ReferenceAFewCentimetresOffIsNotContradicted) {
  // Within the scoring tolerance the laser may refine the reference but does not contradict it.
  const Pose2 off = truth_ * Pose2(0.04, -0.03, 0.01);
  EXPECT_FALSE(AuditReference(test_, ref_, off, truth_, options_).contradicted);
}

TEST_P(ReferenceAuditTest, ReferenceTurnedTwentyDegreesIsContradicted) {
  // A reference 20 degrees and 0.4 m off (as a pose stamped at the wrong instant of a turn): the
  // scans do not fit there, and they fit at the estimate.
  const Pose2 wrong = truth_ * Pose2(0.4, 0.1, 0.35);
  const ReferenceAudit audit = AuditReference(test_, ref_, wrong, truth_, options_);
  EXPECT_TRUE(audit.contradicted) << audit.at_reference.DebugString() << "\n"
                                  << audit.other.DebugString();
  EXPECT_LT(audit.at_reference.InlierFraction(), options_.min_inlier_fraction);
}

TEST_P(ReferenceAuditTest, NothingIsContradictedWhenTheEstimateDoesNotFitEither) {
  const Pose2 wrong = truth_ * Pose2(0.4, 0.1, 0.35);
  const Pose2 also_wrong = truth_ * Pose2(-1.5, 0.8, -0.6);
  EXPECT_FALSE(AuditReference(test_, ref_, wrong, also_wrong, options_).contradicted);
}

TEST(ReferenceAuditTest, EmptyScansContradictNothing) {
  const core::PointIndex empty;
  EXPECT_FALSE(AuditReference(empty, empty, Pose2(), Pose2(1.0, 0.0, 0.0), {}).contradicted);
}

INSTANTIATE_TEST_SUITE_P(Sensors, ReferenceAuditTest,
                         ::testing::Values(core::testing::Sick180(), core::testing::Plrf456()),
                         [](const ::testing::TestParamInfo<core::testing::SensorCase>& info) {
                           return info.param.name;
                         });

}  // namespace
}  // namespace panoloc::tools

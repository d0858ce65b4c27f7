#include "core/pose2.h"

#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTol = 1e-12;

TEST(NormalizeAngleTest, WrapsIntoHalfOpenInterval) {
  EXPECT_NEAR(NormalizeAngle(0.0), 0.0, kTol);
  EXPECT_NEAR(NormalizeAngle(3.0 * kPi / 2.0), -kPi / 2.0, kTol);
  EXPECT_NEAR(NormalizeAngle(-3.0 * kPi / 2.0), kPi / 2.0, kTol);
  EXPECT_NEAR(NormalizeAngle(kPi), -kPi, kTol);
  EXPECT_NEAR(NormalizeAngle(-kPi), -kPi, kTol);
  EXPECT_NEAR(NormalizeAngle(21.0 * kPi + 0.25), -kPi + 0.25, 1e-9);
  for (double a = -50.0; a < 50.0; a += 0.37) {
    const double n = NormalizeAngle(a);
    EXPECT_GE(n, -kPi);
    EXPECT_LT(n, kPi);
    EXPECT_NEAR(std::cos(n), std::cos(a), 1e-9);
    EXPECT_NEAR(std::sin(n), std::sin(a), 1e-9);
  }
}

TEST(Pose2Test, ComposeMatchesPointTransform) {
  const Pose2 t_a_b(1.0, 2.0, kPi / 2.0);
  const Pose2 t_b_c(0.5, -0.25, kPi / 4.0);
  const Eigen::Vector2d p_c(0.3, 0.7);
  const Eigen::Vector2d via_compose = (t_a_b * t_b_c) * p_c;
  const Eigen::Vector2d via_points = t_a_b * (t_b_c * p_c);
  EXPECT_NEAR((via_compose - via_points).norm(), 0.0, kTol);
  // Rotating (1, 0) by 90 degrees and shifting by (1, 2) gives (1, 3).
  const Eigen::Vector2d q = t_a_b * Eigen::Vector2d(1.0, 0.0);
  EXPECT_NEAR(q.x(), 1.0, kTol);
  EXPECT_NEAR(q.y(), 3.0, kTol);
}

TEST(Pose2Test, InverseUndoesPose) {
  const Pose2 t(3.0, -1.5, 2.5);
  const Pose2 identity = t * t.inverse();
  EXPECT_NEAR(identity.x(), 0.0, kTol) << identity;
  EXPECT_NEAR(identity.y(), 0.0, kTol) << identity;
  EXPECT_NEAR(identity.phi(), 0.0, kTol) << identity;
  const Pose2 back = t.inverse().inverse();
  EXPECT_NEAR(back.x(), t.x(), kTol);
  EXPECT_NEAR(back.y(), t.y(), kTol);
  EXPECT_NEAR(back.phi(), t.phi(), kTol);
}

TEST(Pose2Test, BetweenGivesRelativePose) {
  const Pose2 a(1.0, 1.0, 0.3);
  const Pose2 b(-2.0, 4.0, -2.9);
  const Pose2 rel = Pose2::Between(a, b);
  const Pose2 b_again = a * rel;
  EXPECT_NEAR(b_again.x(), b.x(), kTol) << b_again;
  EXPECT_NEAR(b_again.y(), b.y(), kTol) << b_again;
  EXPECT_NEAR(b_again.phi(), b.phi(), kTol) << b_again;
}

TEST(Pose2Test, ConstructorNormalizesAngle) {
  EXPECT_NEAR(Pose2(0.0, 0.0, 2.0 * kPi + 0.1).phi(), 0.1, kTol);
  EXPECT_NEAR(Pose2(0.0, 0.0, kPi - 0.1).phi(), kPi - 0.1, kTol);
}

TEST(Pose2Test, DebugStringNamesUnits) {
  EXPECT_EQ(Pose2(1.0, -2.0, kPi / 2.0).DebugString(),
            "[x=1.0000 m, y=-2.0000 m, phi=90.0000 deg]");
}

}  // namespace
}  // namespace panoloc::core

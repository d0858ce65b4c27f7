#include "core/second_shift.h"

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/similarity.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;

// Noisy points of a wall from `a` to `b`.
LineSegment NoisySegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b, int count,
                         double sigma_m, std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, sigma_m);
  const Eigen::Vector2d d = (b - a).normalized();
  const Eigen::Vector2d nrm(-d.y(), d.x());
  std::vector<Eigen::Vector2d> pts;
  for (int u = 0; u < count; ++u) {
    const double t = count == 1 ? 0.0 : static_cast<double>(u) / (count - 1);
    pts.push_back(a + t * (b - a) + noise(rng) * nrm);
  }
  return FitLineSegment(pts);
}

// (5.17) exactly as printed, in a frame whose x axis is the shift direction.
double ThesisXi(const LineSegment& k, const LineSegment& l, const Eigen::Vector2d& dir) {
  const double phi = std::atan2(dir.y(), dir.x());
  const Pose2 to_frame = Pose2(0.0, 0.0, phi).inverse();
  const LineSegment kk = TransformSegment(k, to_frame);
  const LineSegment ll = TransformSegment(l, to_frame);
  const double A = (k.num_points - 1) * (kk.covariance(0, 0) - kk.covariance(1, 1)) +
                   (l.num_points - 1) * (ll.covariance(0, 0) - ll.covariance(1, 1));
  const double B = -2.0 * ((k.num_points - 1) * kk.covariance(0, 1) +
                           (l.num_points - 1) * ll.covariance(0, 1));
  const double r = A / B;
  const double sgn = B > 0 ? 1.0 : -1.0;
  return (kk.mean.x() - ll.mean.x()) + (kk.mean.y() - ll.mean.y()) * (r + sgn * std::sqrt(1 + r * r));
}

TEST(SecondShiftTest, MatchesPrintedFormulaOnRandomSegments) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> coord(-4.0, 4.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector2d a(coord(rng), coord(rng));
    const double th = angle(rng);
    const Eigen::Vector2d b = a + 2.0 * Eigen::Vector2d(std::cos(th), std::sin(th));
    const LineSegment k = NoisySegment(a, b, 40, 0.005, rng);
    const double th2 = th + 0.05 * angle(rng) / kPi;
    const Eigen::Vector2d c(coord(rng), coord(rng));
    const LineSegment l = NoisySegment(c, c + 1.5 * Eigen::Vector2d(std::cos(th2), std::sin(th2)),
                                       30, 0.005, rng);
    const double dir_angle = th + 0.3 + 2.0 * std::abs(angle(rng)) / kPi;  // >= 17 deg away
    const Eigen::Vector2d dir(std::cos(dir_angle), std::sin(dir_angle));
    const SecondShift shift = OptimalSecondShift(k, l, dir, 5.0 * kPi / 180.0);
    ASSERT_TRUE(shift.well_conditioned);
    EXPECT_NEAR(shift.xi_m, ThesisXi(k, l, dir), 1e-7 * (1.0 + std::abs(shift.xi_m)));
  }
}

TEST(SecondShiftTest, ShiftPutsBothMeansOnOneLineAndMaximizesSimilarity) {
  std::mt19937_64 rng(11);
  // The pair (k, l) is a wall along y seen twice, the test copy displaced by 0.7 m along x; the
  // first lock's line (the shift direction) is a perpendicular wall along x.
  const LineSegment l = NoisySegment({2.0, -1.0}, {2.0, 1.5}, 50, 0.003, rng);
  const LineSegment k0 = NoisySegment({2.0, -0.5}, {2.0, 2.0}, 50, 0.003, rng);
  const Pose2 offset(0.7, 0.0, 0.0);
  const LineSegment k = TransformSegment(k0, offset);
  const Eigen::Vector2d dir = Eigen::Vector2d::UnitX();
  const SecondShift shift = OptimalSecondShift(k, l, dir, 0.1);
  ASSERT_TRUE(shift.well_conditioned);
  EXPECT_NEAR(shift.xi_m, 0.7, 0.01);
  const SimilarityOptions sim;
  const auto q_at = [&](double xi) {
    return SegmentSimilarity(TransformSegment(k, Pose2(-xi * dir, 0.0)), l, sim);
  };
  const double q_best = q_at(shift.xi_m);
  EXPECT_GT(q_best, 0.8);
  for (double delta : {-0.02, -0.005, 0.005, 0.02}) {
    EXPECT_GE(q_best + 1e-3, q_at(shift.xi_m + delta)) << delta;
  }
}

TEST(SecondShiftTest, ParallelPairIsFlaggedAndAlignsMeansAlongTheLine) {
  std::mt19937_64 rng(3);
  const LineSegment l = NoisySegment({-1.0, 2.0}, {1.0, 2.0}, 40, 0.003, rng);
  const LineSegment k = NoisySegment({0.5, 2.0}, {2.5, 2.0}, 40, 0.003, rng);
  const SecondShift shift = OptimalSecondShift(k, l, Eigen::Vector2d::UnitX(), 0.1);
  EXPECT_FALSE(shift.well_conditioned);
  EXPECT_NEAR(shift.xi_m, k.mean.x() - l.mean.x(), 1e-12);
  EXPECT_TRUE(std::isfinite(shift.xi_m));
}

TEST(SecondShiftTest, DegenerateInputStaysFinite) {
  LineSegment a, b;  // zero covariance, zero points
  const SecondShift shift = OptimalSecondShift(a, b, Eigen::Vector2d::UnitX(), 0.0);
  EXPECT_TRUE(std::isfinite(shift.xi_m));
  EXPECT_FALSE(shift.well_conditioned);
}

}  // namespace
}  // namespace panoloc::core

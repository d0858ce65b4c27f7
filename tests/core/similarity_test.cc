#include "core/similarity.h"

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "core/line_segment.h"
#include "core/pose2.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTight = 1e-12;

double DegToRad(double deg) { return deg * kPi / 180.0; }

// Points on the line with normal angle `alpha_rad` and distance `a_m`, at along-line
// coordinates from `t_begin_m` to `t_end_m`, with isotropic Gaussian noise.
std::vector<Eigen::Vector2d> LinePoints(double a_m, double alpha_rad, double t_begin_m,
                                        double t_end_m, int count, double sigma_m,
                                        std::mt19937* rng) {
  const Eigen::Vector2d n(std::cos(alpha_rad), std::sin(alpha_rad));
  const Eigen::Vector2d d(-n.y(), n.x());
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < count; ++i) {
    const double t = t_begin_m + (t_end_m - t_begin_m) * i / (count - 1.0);
    Eigen::Vector2d p = a_m * n + t * d;
    if (sigma_m > 0.0) p += sigma_m * Eigen::Vector2d(noise(*rng), noise(*rng));
    points.push_back(p);
  }
  return points;
}

LineSegment Segment(double a_m, double alpha_rad, double t_begin_m, double t_end_m, int count,
                    double sigma_m = 0.0, uint32_t seed = 1) {
  std::mt19937 rng(seed);
  return FitLineSegment(LinePoints(a_m, alpha_rad, t_begin_m, t_end_m, count, sigma_m, &rng));
}

// A segment given directly by its statistics (no point set), for hand-computed checks.
LineSegment StatSegment(int m, const Eigen::Vector2d& mean, const Eigen::Matrix2d& cov,
                        const Eigen::Vector2d& v2) {
  LineSegment s;
  s.num_points = m;
  s.mean = mean;
  s.covariance = cov;
  s.v2 = v2.normalized();
  s.v1 = Eigen::Vector2d(-s.v2.y(), s.v2.x());
  s.alpha_rad = std::atan2(s.v2.y(), s.v2.x());
  s.a_m = s.v2.dot(mean);
  return s;
}

SimilarityOptions Geometrical() {
  SimilarityOptions options;
  options.measure = SimilarityMeasure::kGeometrical;
  return options;
}

TEST(SimilarityOptionsTest, DefaultsArePinnedAndValid) {
  const SimilarityOptions options;
  EXPECT_EQ(options.measure, SimilarityMeasure::kStatistical);
  EXPECT_DOUBLE_EQ(options.r_th, 0.2);
  EXPECT_DOUBLE_EQ(options.c_a_per_m, 10.0);
  EXPECT_NEAR(options.c_alpha_per_rad * DegToRad(5.0), 1.0, kTight);
  EXPECT_DOUBLE_EQ(options.min_geometrical_similarity, 0.2);
  EXPECT_TRUE(Validate(options).ok());
}

TEST(SimilarityOptionsTest, RejectsOutOfRangeValues) {
  for (double bad : {0.0, -1.0, std::nan(""), double{INFINITY}}) {
    SimilarityOptions options;
    options.r_th = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
    options = {};
    options.c_a_per_m = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
    options = {};
    options.c_alpha_per_rad = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
  }
  SimilarityOptions options;
  options.min_geometrical_similarity = 1.0;
  EXPECT_FALSE(Validate(options).ok());
  options.min_geometrical_similarity = -0.1;
  EXPECT_FALSE(Validate(options).ok());
}

TEST(SimilarityCombineSegmentsTest, MatchesHandComputedValues) {
  // o: M = 10, along x; p: M = 30, along x, shifted. Weights 1/4 and 3/4.
  Eigen::Matrix2d c_o, c_p;
  c_o << 1.0, 0.0, 0.0, 0.01;
  c_p << 0.25, 0.0, 0.0, 0.0004;
  const LineSegment o = StatSegment(10, {0.0, 1.0}, c_o, {0.0, 1.0});
  const LineSegment p = StatSegment(30, {0.5, 1.2}, c_p, {0.0, 1.0});
  const SegmentCombination c = CombineSegments(o, p);
  EXPECT_NEAR((c.mean_op - Eigen::Vector2d(0.375, 1.15)).norm(), 0.0, kTight);  // (5.10)
  Eigen::Matrix2d c_star;
  c_star << 0.4375, 0.0, 0.0, 0.0028;
  EXPECT_NEAR((c.c_star_op - c_star).norm(), 0.0, kTight);  // (5.11)
  EXPECT_NEAR(std::abs(c.v1_star.x()), 1.0, kTight);
  EXPECT_NEAR((c.v2_star - Eigen::Vector2d(0.0, 1.0)).norm(), 0.0, kTight);
  EXPECT_NEAR(c.b_go, -0.15, kTight);  // (5.14)
  EXPECT_NEAR(c.b_gp, 0.05, kTight);
  EXPECT_NEAR(c.s_par_o, 1.0, kTight);  // (5.12)
  EXPECT_NEAR(c.s_par_p, 0.5, kTight);
  EXPECT_NEAR(c.s_perp_o, std::sqrt(0.01 + 10.0 / 9.0 * 0.0225), kTight);  // (5.13)
  EXPECT_NEAR(c.s_perp_p, std::sqrt(0.0004 + 30.0 / 29.0 * 0.0025), kTight);

  // (5.15): r_o = 0.18708, r_p = 0.10929 -> q = 1 - 0.18708 / 0.2.
  const double r_o = std::sqrt(0.035);
  EXPECT_NEAR(SegmentSimilarity(o, p, {}), 1.0 - r_o / 0.2, kTight);
  EXPECT_NEAR(SegmentSimilarity(o, p, {}), 0.0646, 1e-4);
}

TEST(SimilarityCombineSegmentsTest, IsEquivariantUnderRotation) {
  // The same pair rotated by 30 degrees about the origin: the scalars are unchanged and the
  // directions rotate, which exercises the closed-form eigenvectors off the axes.
  Eigen::Matrix2d c_o, c_p;
  c_o << 1.0, 0.0, 0.0, 0.01;
  c_p << 0.25, 0.0, 0.0, 0.0004;
  const double phi = DegToRad(30.0);
  const Eigen::Matrix2d rot = Pose2(0.0, 0.0, phi).rotation();
  const LineSegment o = StatSegment(10, rot * Eigen::Vector2d(0.0, 1.0),
                                    rot * c_o * rot.transpose(), rot * Eigen::Vector2d(0.0, 1.0));
  const LineSegment p = StatSegment(30, rot * Eigen::Vector2d(0.5, 1.2),
                                    rot * c_p * rot.transpose(), rot * Eigen::Vector2d(0.0, 1.0));
  const SegmentCombination c = CombineSegments(o, p);
  EXPECT_NEAR((c.v2_star - rot * Eigen::Vector2d(0.0, 1.0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(c.v1_star.dot(c.v2_star), 0.0, kTight);
  EXPECT_NEAR(c.b_go, -0.15, 1e-12);
  EXPECT_NEAR(c.b_gp, 0.05, 1e-12);
  EXPECT_NEAR(c.s_perp_o, std::sqrt(0.035), 1e-12);
  EXPECT_NEAR(c.s_par_p, 0.5, 1e-12);
}

TEST(SimilarityCombineSegmentsTest, NormalFollowsTheTestSegment) {
  const LineSegment o = Segment(2.0, DegToRad(40.0), -1.0, 1.0, 20, 0.01, 3);
  const LineSegment p = Segment(2.1, DegToRad(43.0), -0.5, 1.5, 30, 0.01, 4);
  const SegmentCombination c = CombineSegments(o, p);
  EXPECT_GE(c.v2_star.dot(o.v2), 0.0);
  EXPECT_NEAR(c.v2_star.norm(), 1.0, kTight);
  // The virtual segment's angle lies between those of o and p.
  const double angle = std::atan2(c.v2_star.y(), c.v2_star.x());
  EXPECT_GT(angle, std::min(o.alpha_rad, p.alpha_rad));
  EXPECT_LT(angle, std::max(o.alpha_rad, p.alpha_rad));
}

TEST(SimilarityCombineSegmentsTest, IsotropicCovarianceFallsBackToTheTestDirection) {
  const LineSegment o = StatSegment(5, {1.0, 0.0}, Eigen::Matrix2d::Zero(), {1.0, 0.0});
  const LineSegment p = StatSegment(5, {1.0, 0.1}, Eigen::Matrix2d::Zero(), {1.0, 0.0});
  const SegmentCombination c = CombineSegments(o, p);
  EXPECT_TRUE(c.v2_star.allFinite());
  EXPECT_NEAR((c.v2_star - Eigen::Vector2d(1.0, 0.0)).norm(), 0.0, kTight);
  EXPECT_EQ(SegmentSimilarity(o, p, {}), 0.0);  // no extent: cannot be paired
}

TEST(SegmentSimilarityTest, IdenticalSegmentsScoreTheMaximum) {
  const LineSegment clean = Segment(2.0, DegToRad(30.0), -1.0, 1.0, 21);
  EXPECT_NEAR(SegmentSimilarity(clean, clean, {}), 1.0, 1e-9);
  EXPECT_NEAR(SegmentSimilarity(clean, clean, Geometrical()), 1.0, kTight);

  // With noise the maximum is 1 - sqrt(lambda2 / lambda1) / r_th, the segment's own ratio, and
  // any perturbation of the partner lowers q.
  const LineSegment noisy = Segment(2.0, DegToRad(30.0), -1.0, 1.0, 41, 0.01, 5);
  const double q_self = SegmentSimilarity(noisy, noisy, {});
  EXPECT_NEAR(q_self, 1.0 - std::sqrt(noisy.lambda2 / noisy.lambda1) / 0.2, 1e-12);
  for (const Pose2& perturbation :
       {Pose2(0.02, 0.0, 0.0), Pose2(0.0, 0.0, DegToRad(1.0)), Pose2(-0.01, 0.03, -0.01)}) {
    EXPECT_LT(SegmentSimilarity(noisy, TransformSegment(noisy, perturbation), {}), q_self)
        << perturbation;
  }
}

TEST(SegmentSimilarityTest, IsSymmetric) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const SimilarityOptions statistical;
  const SimilarityOptions geometrical = Geometrical();
  int nonzero = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const double alpha = u(rng) * kPi;
    const LineSegment o =
        Segment(2.0 + 0.1 * u(rng), alpha, -1.0 + 0.3 * u(rng), 1.0, 20 + trial % 17, 0.01, trial);
    const LineSegment p = Segment(2.0 + 0.1 * u(rng), alpha + 0.1 * u(rng), 0.3 * u(rng), 1.5, 35,
                                  0.02, 1000 + trial);
    for (const SimilarityOptions& options : {statistical, geometrical}) {
      const double q_op = SegmentSimilarity(o, p, options);
      EXPECT_NEAR(q_op, SegmentSimilarity(p, o, options), 1e-12)
          << o.DebugString() << " " << p.DebugString();
      EXPECT_GE(q_op, 0.0);
      EXPECT_LE(q_op, 1.0);
      if (q_op > 0.0) ++nonzero;
    }
  }
  EXPECT_GT(nonzero, 100);  // the test exercised the non-trivial branch
}

TEST(SegmentSimilarityTest, IsInvariantToShiftingAlongTheVirtualLine) {
  // (5.14): only the distances to g count. Shifting p along g moves m_op along g and leaves
  // every b unchanged.
  const LineSegment o = Segment(2.0, DegToRad(10.0), -1.0, 1.0, 30, 0.01, 21);
  const LineSegment p = Segment(2.03, DegToRad(11.0), -0.7, 1.4, 45, 0.01, 22);
  const Eigen::Vector2d along = CombineSegments(o, p).v1_star;
  const double q = SegmentSimilarity(o, p, {});
  ASSERT_GT(q, 0.0);
  for (double shift_m : {-3.0, -0.5, 0.7, 5.0}) {
    const LineSegment shifted = TransformSegment(p, Pose2(shift_m * along, 0.0));
    EXPECT_NEAR(SegmentSimilarity(o, shifted, {}), q, 1e-12) << shift_m;
  }
}

TEST(SegmentSimilarityTest, CollinearPiecesOfAnyExtentMatchPerfectly) {
  const LineSegment whole = Segment(3.0, DegToRad(-70.0), -2.0, 2.0, 81);
  for (const auto& [begin, end] :
       {std::pair{-2.0, -1.5}, std::pair{0.5, 2.0}, std::pair{1.0, 1.2}, std::pair{-0.1, 0.1}}) {
    const LineSegment piece = Segment(3.0, DegToRad(-70.0), begin, end, 12);
    EXPECT_NEAR(SegmentSimilarity(whole, piece, {}), 1.0, 1e-6) << begin << " " << end;
    EXPECT_NEAR(SegmentSimilarity(whole, piece, Geometrical()), 1.0, 1e-9);
  }
}

TEST(SegmentSimilarityTest, GeometricalIsInvariantToShortening) {
  // Parallel lines 5 cm apart: q = 1 / (1 + (10 * 0.05)^2) whatever the extents.
  const LineSegment o = Segment(2.0, DegToRad(45.0), -1.0, 1.0, 21);
  for (double length : {2.0, 1.0, 0.2}) {
    const LineSegment p = Segment(2.05, DegToRad(45.0), 0.0, length, 15);
    EXPECT_NEAR(SegmentSimilarity(o, p, Geometrical()), 1.0 / 1.25, 1e-9) << length;
  }
}

TEST(SegmentSimilarityTest, GeometricalMatchesTheClosedForm) {
  // (5.9): A = c_a (a_o - a_p), B = c_alpha (alpha_o - alpha_p).
  const LineSegment o = Segment(2.0, DegToRad(30.0), -1.0, 1.0, 11);
  const LineSegment p = Segment(2.1, DegToRad(33.0), -1.0, 1.0, 11);
  const double a = 10.0 * -0.1;
  const double b = (1.0 / DegToRad(5.0)) * DegToRad(-3.0);
  EXPECT_NEAR(SegmentSimilarity(o, p, Geometrical()), 1.0 / (1.0 + a * a + b * b), 1e-9);
  // Across the +-pi seam the angle difference is wrapped: 179 vs -179 degrees is 2 degrees.
  const LineSegment s1 = Segment(1.0, DegToRad(179.0), -1.0, 1.0, 11);
  const LineSegment s2 = Segment(1.0, DegToRad(-179.0), -1.0, 1.0, 11);
  const double b2 = (1.0 / DegToRad(5.0)) * DegToRad(2.0);
  EXPECT_NEAR(SegmentSimilarity(s1, s2, Geometrical()), 1.0 / (1.0 + b2 * b2), 1e-9);
  // Below min_geometrical_similarity the pair is ruled out.
  const LineSegment far = Segment(2.5, DegToRad(30.0), -1.0, 1.0, 11);  // A = -5
  EXPECT_EQ(SegmentSimilarity(o, far, Geometrical()), 0.0);
}

TEST(SegmentSimilarityTest, DecreasesWithAngleAndOffsetUntilZero) {
  const LineSegment o = Segment(2.0, 0.0, -1.0, 1.0, 41, 0.005, 31);
  const LineSegment p0 = Segment(2.0, 0.0, -0.8, 1.2, 41, 0.005, 32);
  for (const SimilarityOptions& options : {SimilarityOptions{}, Geometrical()}) {
    double previous = SegmentSimilarity(o, p0, options);
    bool reached_zero = false;
    for (double deg = 1.0; deg <= 40.0; deg += 1.0) {
      // Rotate p about its own mean.
      const Pose2 about_mean =
          Pose2(p0.mean, 0.0) * Pose2(0.0, 0.0, DegToRad(deg)) * Pose2(-p0.mean, 0.0);
      const double q = SegmentSimilarity(o, TransformSegment(p0, about_mean), options);
      if (previous > 0.0) {
        EXPECT_LT(q, previous) << deg;
      } else {
        EXPECT_EQ(q, 0.0);
      }
      reached_zero |= q == 0.0;
      previous = q;
    }
    EXPECT_TRUE(reached_zero);
    previous = SegmentSimilarity(o, p0, options);
    reached_zero = false;
    for (double offset = 0.01; offset <= 0.6; offset += 0.01) {
      const double q = SegmentSimilarity(o, TransformSegment(p0, Pose2(offset, 0.0, 0.0)), options);
      if (previous > 0.0) {
        EXPECT_LT(q, previous) << offset;
      } else {
        EXPECT_EQ(q, 0.0);
      }
      reached_zero |= q == 0.0;
      previous = q;
    }
    EXPECT_TRUE(reached_zero);
  }
}

TEST(SegmentSimilarityTest, ZeroBeyondRth) {
  // Parallel segments of equal size: r = sqrt(3) d / length (see SimilarityOptions::r_th), so
  // the cut-off offset for a 1 m pair is 0.2 / sqrt(3) = 11.5 cm.
  const LineSegment o = Segment(2.0, 0.0, -0.5, 0.5, 201);
  const LineSegment inside = Segment(2.11, 0.0, -0.5, 0.5, 201);
  const LineSegment outside = Segment(2.12, 0.0, -0.5, 0.5, 201);
  EXPECT_GT(SegmentSimilarity(o, inside, {}), 0.0);
  EXPECT_EQ(SegmentSimilarity(o, outside, {}), 0.0);
}

TEST(SegmentSimilarityTest, FacingSegmentsCannotBePaired) {
  // The two faces of a 1 cm thin wall through the sensor position, x = +-0.005 m: normals +x
  // and -x (alpha 0 and pi), lines 1 cm apart. Statistically they would combine into an
  // excellent virtual segment, but they are different faces.
  std::vector<Eigen::Vector2d> right, left;
  for (int i = 0; i < 21; ++i) {
    const double y = -1.0 + 0.1 * i;
    right.emplace_back(0.005, y);
    left.emplace_back(-0.005, y);
  }
  const LineSegment o = FitLineSegment(right);
  const LineSegment p = FitLineSegment(left);
  ASSERT_LT(o.v2.dot(p.v2), -0.99) << o.DebugString() << " " << p.DebugString();
  EXPECT_EQ(SegmentSimilarity(o, p, {}), 0.0);
  EXPECT_EQ(SegmentSimilarity(p, o, {}), 0.0);
  EXPECT_EQ(SegmentSimilarity(o, p, Geometrical()), 0.0);
  // The walls of a corridor face each other across it.
  const LineSegment wall_a = Segment(1.0, DegToRad(90.0), -2.0, 2.0, 41);
  const LineSegment wall_b = Segment(1.0, DegToRad(-90.0), -2.0, 2.0, 41);
  EXPECT_EQ(SegmentSimilarity(wall_a, wall_b, {}), 0.0);
  EXPECT_EQ(SegmentSimilarity(wall_a, wall_b, Geometrical()), 0.0);
}

TEST(SegmentSimilarityTest, DegenerateSegmentsGiveZeroNotNan) {
  const LineSegment good = Segment(2.0, 0.0, -1.0, 1.0, 11);
  const LineSegment point = FitLineSegment(std::vector<Eigen::Vector2d>(4, {2.0, 0.0}));
  LineSegment empty;  // default-constructed: no points at all
  for (const SimilarityOptions& options : {SimilarityOptions{}, Geometrical()}) {
    for (const LineSegment* s : {&point, static_cast<const LineSegment*>(&empty)}) {
      const double q1 = SegmentSimilarity(good, *s, options);
      const double q2 = SegmentSimilarity(*s, good, options);
      EXPECT_TRUE(std::isfinite(q1));
      EXPECT_TRUE(std::isfinite(q2));
      EXPECT_GE(q1, 0.0);
      EXPECT_LE(q1, 1.0);
    }
  }
  EXPECT_EQ(SegmentSimilarity(good, point, {}), 0.0);
  EXPECT_EQ(SegmentSimilarity(empty, empty, {}), 0.0);
  LineSegment nan_segment = good;
  nan_segment.mean.x() = std::nan("");
  EXPECT_EQ(SegmentSimilarity(good, nan_segment, {}), 0.0);
}

}  // namespace
}  // namespace panoloc::core

#include "core/similarity.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"
#include "core/pose2.h"
#include "core/symmetric_eigen2.h"

namespace panoloc::core {
namespace {

// The squared quantities of (5.10)-(5.14); SegmentSimilarity works on these to save square
// roots in the matcher's inner loop.
struct SquaredCombination {
  Eigen::Vector2d mean_op;
  Eigen::Matrix2d c_star_op;
  Eigen::Vector2d v1_star;
  Eigen::Vector2d v2_star;
  double b_go, b_gp;
  double s2_par_o, s2_perp_o, s2_par_p, s2_perp_p;
};

// M / (M - 1) of (5.13); a guard keeps a segment without a valid point count finite.
double SteinerFactor(int num_points) {
  return num_points > 1 ? num_points / (num_points - 1.0) : 1.0;
}

SquaredCombination CombineSquared(const LineSegment& o, const LineSegment& p) {
  SquaredCombination c;
  const double m_o = std::max(o.num_points, 0);
  const double m_p = std::max(p.num_points, 0);
  const double w_o = (m_o + m_p) > 0.0 ? m_o / (m_o + m_p) : 0.5;
  const double w_p = 1.0 - w_o;
  c.mean_op = w_o * o.mean + w_p * p.mean;                // (5.10)
  c.c_star_op = w_o * o.covariance + w_p * p.covariance;  // (5.11)

  // Closed-form eigenvector of the smaller eigenvalue of the symmetric 2x2 C*_op: both rows of
  // (C - lambda2 I) v = 0 give an exact form; the longer one is the well-conditioned one.
  const SymmetricEigen2 eig = EigenSymmetric2(c.c_star_op);
  Eigen::Vector2d v2 = eig.v2_unnormalized;
  const double norm = v2.norm();
  if (!eig.anisotropic() || !(norm > 0.0)) {
    // Isotropic C*_op: g has no direction of its own; take that of o (or p).
    v2 = o.v2.squaredNorm() > 0.0 ? o.v2 : p.v2;
    if (!(v2.squaredNorm() > 0.0)) v2 = Eigen::Vector2d::UnitX();
    v2.normalize();
  } else {
    v2 /= norm;
  }
  if (v2.dot(o.v2) < 0.0) v2 = -v2;
  c.v2_star = v2;
  c.v1_star = Eigen::Vector2d(-v2.y(), v2.x());

  // (5.14).
  c.b_go = v2.dot(o.mean - c.mean_op);
  c.b_gp = v2.dot(p.mean - c.mean_op);
  // (5.12) and (5.13).
  c.s2_par_o = std::max(0.0, c.v1_star.dot(o.covariance * c.v1_star));
  c.s2_par_p = std::max(0.0, c.v1_star.dot(p.covariance * c.v1_star));
  c.s2_perp_o =
      std::max(0.0, v2.dot(o.covariance * v2)) + SteinerFactor(o.num_points) * c.b_go * c.b_go;
  c.s2_perp_p =
      std::max(0.0, v2.dot(p.covariance * v2)) + SteinerFactor(p.num_points) * c.b_gp * c.b_gp;
  return c;
}

double StatisticalSimilarity(const LineSegment& o, const LineSegment& p, double r_th) {
  const SquaredCombination c = CombineSquared(o, p);
  // r^2 >= r_th^2 <=> s_perp^2 >= r_th^2 s_par^2; written without division so that a segment
  // without extent (s_par = 0) is ruled out instead of dividing by zero.
  const double r_th2 = r_th * r_th;
  if (!(c.s2_par_o > 0.0) || !(c.s2_par_p > 0.0)) return 0.0;
  if (!(c.s2_perp_o < r_th2 * c.s2_par_o) || !(c.s2_perp_p < r_th2 * c.s2_par_p)) return 0.0;
  const double r2_max = std::max(c.s2_perp_o / c.s2_par_o, c.s2_perp_p / c.s2_par_p);
  return 1.0 - std::sqrt(r2_max) / r_th;  // (5.15)
}

double GeometricalSimilarity(const LineSegment& o, const LineSegment& p,
                             const SimilarityOptions& options) {
  const double a = options.c_a_per_m * (o.a_m - p.a_m);
  const double b = options.c_alpha_per_rad * NormalizeAngle(o.alpha_rad - p.alpha_rad);
  const double q = 1.0 / (1.0 + a * a + b * b);  // (5.9)
  return q >= options.min_geometrical_similarity ? q : 0.0;
}

}  // namespace

SegmentCombination CombineSegments(const LineSegment& o, const LineSegment& p) {
  const SquaredCombination c = CombineSquared(o, p);
  SegmentCombination out;
  out.mean_op = c.mean_op;
  out.c_star_op = c.c_star_op;
  out.v1_star = c.v1_star;
  out.v2_star = c.v2_star;
  out.b_go = c.b_go;
  out.b_gp = c.b_gp;
  out.s_par_o = std::sqrt(c.s2_par_o);
  out.s_perp_o = std::sqrt(c.s2_perp_o);
  out.s_par_p = std::sqrt(c.s2_par_p);
  out.s_perp_p = std::sqrt(c.s2_perp_p);
  return out;
}

absl::Status Validate(const SimilarityOptions& options) {
  if (options.measure != SimilarityMeasure::kStatistical &&
      options.measure != SimilarityMeasure::kGeometrical) {
    return absl::InvalidArgumentError("SimilarityOptions.measure is not a known measure");
  }
  if (!(options.r_th > 0.0) || !std::isfinite(options.r_th)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SimilarityOptions.r_th must be finite and > 0, got %g", options.r_th));
  }
  if (!(options.c_a_per_m > 0.0) || !std::isfinite(options.c_a_per_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SimilarityOptions.c_a_per_m must be finite and > 0, got %g", options.c_a_per_m));
  }
  if (!(options.c_alpha_per_rad > 0.0) || !std::isfinite(options.c_alpha_per_rad)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SimilarityOptions.c_alpha_per_rad must be finite and > 0, got %g",
                        options.c_alpha_per_rad));
  }
  if (!(options.min_geometrical_similarity >= 0.0 && options.min_geometrical_similarity < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SimilarityOptions.min_geometrical_similarity must be in [0, 1), got %g",
                        options.min_geometrical_similarity));
  }
  return absl::OkStatus();
}

double SegmentSimilarity(const LineSegment& o, const LineSegment& p,
                         const SimilarityOptions& options) {
  // Opposite normals: the faces look at each other (or away), they cannot be the same face.
  if (!(o.v2.dot(p.v2) > 0.0)) return 0.0;
  const double q = options.measure == SimilarityMeasure::kGeometrical
                       ? GeometricalSimilarity(o, p, options)
                       : StatisticalSimilarity(o, p, options.r_th);
  return q > 0.0 ? q : 0.0;  // also maps NaN from non-finite input to 0
}

}  // namespace panoloc::core

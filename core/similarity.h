#ifndef PANOLOC_CORE_SIMILARITY_H_
#define PANOLOC_CORE_SIMILARITY_H_

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/line_segment.h"

namespace panoloc::core {

// The virtual segment l_op of (5.10)-(5.14): the statistical combination of two segments o
// (test) and p (reference), both given in one common frame. Its straight line g runs through
// mean_op along v1_star. Plain value type.
struct SegmentCombination {
  Eigen::Vector2d mean_op = Eigen::Vector2d::Zero();    // m_op (5.10)
  Eigen::Matrix2d c_star_op = Eigen::Matrix2d::Zero();  // C*_op (5.11)
  Eigen::Vector2d v1_star = Eigen::Vector2d::UnitY();   // direction of g (major axis of C*_op)
  // Normal of g, sign chosen so that v2_star.dot(o.v2) >= 0.
  Eigen::Vector2d v2_star = Eigen::Vector2d::UnitX();
  double b_go = 0.0;  // signed distance of m_o from g along v2_star, metres (5.14)
  double b_gp = 0.0;  // signed distance of m_p from g along v2_star, metres (5.14)
  // Standard deviations of the points of o and p parallel and perpendicular to g, metres: the
  // parallel ones by the principal axis transformation (5.12), the perpendicular ones including
  // the parallel axis term of (5.13).
  double s_par_o = 0.0;
  double s_perp_o = 0.0;
  double s_par_p = 0.0;
  double s_perp_p = 0.0;
};

// (5.10)-(5.14). Total: when C*_op is isotropic (e.g. two zero-length segments) g takes the
// direction of o. Cheap (closed-form 2x2 eigen-decomposition, no allocation).
SegmentCombination CombineSegments(const LineSegment& o, const LineSegment& p);

enum class SimilarityMeasure {
  kStatistical,  // (5.15), the thesis's choice
  kGeometrical,  // (5.9)
};

struct SimilarityOptions {
  SimilarityMeasure measure = SimilarityMeasure::kStatistical;
  // Threshold r_th of (5.15), dimensionless, > 0. The thesis gives no value. 0.2 is chosen
  // because (a) a segment must be able to match itself: even a worst-case segment of the
  // extractor, 0.5 m long with its points spread evenly over the whole d_perp,th = 5 cm band,
  // has r = s_perp / s_par = 0.029 / 0.144 = 0.2 (real noise bands are far narrower); (b) for
  // two ideal segments of equal point count r = sin(dtheta / 2) and r = sqrt(3) d / length for
  // a parallel offset d, so mismatches up to ~23 degrees or 0.115 x length (11.5 cm for a 1 m
  // wall) still score q > 0, while a lock error of 3 degrees or 3 cm on a 1 m wall (the s_phi
  // of ch. 7 is 0.6-5 degrees) keeps q above 0.7.
  double r_th = 0.2;
  // Weight c_a of the distance difference in (5.9), 1/m, > 0. Heuristic in the thesis; 10/m
  // makes a 10 cm difference in a halve the similarity (A = 1).
  double c_a_per_m = 10.0;
  // Weight c_alpha of the angle difference in (5.9), 1/rad, > 0. Heuristic in the thesis;
  // 1/(5 deg) = 11.459/rad makes a 5 degree difference halve the similarity (B = 1).
  double c_alpha_per_rad = 11.459155902616464;
  // (5.9) only tends to 0 asymptotically; below this value it is set to 0 so that, as for
  // (5.15), q = 0 rules the pair out (section 5.5). Dimensionless, in [0, 1). The default cuts
  // at A^2 + B^2 > 4, i.e. beyond twice the unit differences above.
  double min_geometrical_similarity = 0.2;
};

absl::Status Validate(const SimilarityOptions& options);

// q(o, p) >= 0 of two segments given in one common frame: (5.15) by default, (5.9) as an
// option. 1 is the maximum, 0 means "must not be paired". Symmetric in o and p; invariant to
// shifting or shortening a segment along its line. Segments with opposite normals
// (v2_o . v2_p <= 0, e.g. two faces looking at each other) cannot be the same face and get 0,
// and so do segments without extent (s_par = 0) under (5.15). Never NaN for finite input. This
// is the matcher's inner loop: closed form, no allocation.
double SegmentSimilarity(const LineSegment& o, const LineSegment& p,
                         const SimilarityOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SIMILARITY_H_

#ifndef PANOLOC_CORE_SECOND_SHIFT_H_
#define PANOLOC_CORE_SECOND_SHIFT_H_

#include <cmath>

#include <Eigen/Core>

#include "core/line_segment.h"

namespace panoloc::core {

// The second shift of the matching method (section 5.2, step 4; section 5.4). After the first
// lock has turned and shifted the test scan so that l_i lies on l_j, one translatory degree of
// freedom is left: sliding the test scan along l_j. xi_kl is the displacement along that line
// that maximizes the similarity of the second pair (k, l) (5.16); its closed form (5.17) places
// m_k and m_l on one straight line along the major principal axis of the pooled scatter
// (M_k - 1) C_k + (M_l - 1) C_l. Equation (5.17) is written in a frame whose x axis is the shift
// direction; this implementation is the same formula in frame-free form, with the two roots of
// its quadratic taken through atan2 so that it stays finite for every input.
struct SecondShift {
  // xi_kl of (5.17), metres: the test scan is moved by -xi_m * direction. With d = m_k - m_l, in
  // the frame (x along `direction`): xi = d_x + d_y [A/B + sgn(B) sqrt(1 + (A/B)^2)].
  double xi_m = 0.0;
  // False when the pooled major axis is within min_lock_angle_rad of the shift direction, i.e.
  // (k, l) is (nearly) parallel to (i, j) and cannot bind the remaining degree of freedom: (5.17)
  // then diverges (B -> 0). xi_m is then the thesis's boundary case xi = d_x (5.4): the means
  // are aligned along the line, and the localization of such a hypothesis is at best partial.
  bool well_conditioned = false;
};

// (5.17) on raw statistics: k is the test segment after the first lock (its mean and covariance
// in the reference frame), l the reference segment, `direction` the unit direction of l_j along
// which the test scan may still slide. `min_lock_angle_rad` in [0, pi/2).
SecondShift OptimalSecondShift(const Eigen::Vector2d& mean_k, const Eigen::Matrix2d& covariance_k,
                               int num_points_k, const Eigen::Vector2d& mean_l,
                               const Eigen::Matrix2d& covariance_l, int num_points_l,
                               const Eigen::Vector2d& direction, double min_lock_angle_rad);

// The same in the frame of (5.17) (x along the shift direction, y across it): d = m_k - m_l =
// (dx, dy) and the pooled scatter (M_k - 1) C_k + (M_l - 1) C_l = [[sxx, sxy], [sxy, syy]]. The
// fast matcher projects each segment once per first lock and adds the projections per lock.
SecondShift OptimalSecondShiftInFrame(double dx, double dy, double sxx, double syy, double sxy,
                                      double min_lock_angle_rad);

// The same with sin(min_lock_angle_rad) given, inline for the matcher's inner loop (the two are
// one formula; OptimalSecondShiftInFrame calls this).
[[gnu::always_inline]] inline SecondShift OptimalSecondShiftInFrameSin(double dx, double dy, double sxx, double syy,
                                                double sxy, double min_sin) {
  const double a = sxx - syy;   // A of (5.17)
  const double b = -2.0 * sxy;  // B of (5.17)
  // A/B + sgn(B) sqrt(1 + (A/B)^2) = -cot(theta), theta the angle of the pooled major axis
  // against x (cos 2 theta = A / R, sin 2 theta = -B / R, R = sqrt(A^2 + B^2)). The half-angle
  // identities give cot(theta) = (R + A) / -B = -B / (R - A) (the two are equal as
  // R^2 - A^2 = B^2; the one without cancellation is used) and sin^2(theta) = (R - A) / 2R,
  // with R - A = B^2 / (R + A) for A >= 0. No trigonometric call, and one division.
  SecondShift out;
  const double r = std::sqrt(a * a + b * b);
  if (!(r > 0.0)) {
    out.xi_m = std::isfinite(dx) ? dx : 0.0;  // isotropic pooled scatter: no direction at all
    return out;
  }
  const bool a_pos = a >= 0.0;
  const double num = a_pos ? r + a : -b;
  const double den = a_pos ? -b : r - a;
  // sin^2(theta) >= min_sin^2 and > 0, i.e. R - A >= 2 R min_sin^2 and R - A > 0, without
  // dividing: for A >= 0 both sides are multiplied by R + A > 0.
  const double m2 = 2.0 * r * min_sin * min_sin;
  const double lhs = a_pos ? b * b : r - a;
  const double rhs = a_pos ? m2 * (r + a) : m2;
  out.well_conditioned = (lhs >= rhs) & (lhs > 0.0);
  const double cot = num / den;
  // (5.17), or its boundary case: means aligned along the line.
  out.xi_m = out.well_conditioned ? dx - dy * cot : dx;
  if (!std::isfinite(out.xi_m)) {
    out.xi_m = std::isfinite(dx) ? dx : 0.0;
    out.well_conditioned = false;
  }
  return out;
}

// The same for segments: `k_after_first_lock` is test segment k already transformed by the first
// lock, `l` the reference segment.
SecondShift OptimalSecondShift(const LineSegment& k_after_first_lock, const LineSegment& l,
                               const Eigen::Vector2d& direction, double min_lock_angle_rad);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SECOND_SHIFT_H_

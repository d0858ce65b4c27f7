#include "core/second_shift.h"

#include <algorithm>
#include <cmath>

namespace panoloc::core {

SecondShift OptimalSecondShift(const Eigen::Vector2d& mean_k, const Eigen::Matrix2d& covariance_k,
                               int num_points_k, const Eigen::Vector2d& mean_l,
                               const Eigen::Matrix2d& covariance_l, int num_points_l,
                               const Eigen::Vector2d& direction, double min_lock_angle_rad) {
  // The frame of (5.17): x along the shift direction, y across it.
  const Eigen::Vector2d ex = direction;
  const Eigen::Vector2d ey(-direction.y(), direction.x());
  const Eigen::Vector2d d = mean_k - mean_l;
  const double dx = ex.dot(d);
  const double dy = ey.dot(d);

  // Pooled scatter (M - 1) C of both segments, expressed in that frame.
  const double wk = std::max(num_points_k - 1, 0);
  const double wl = std::max(num_points_l - 1, 0);
  const Eigen::Matrix2d scatter = wk * covariance_k + wl * covariance_l;
  return OptimalSecondShiftInFrame(dx, dy, ex.dot(scatter * ex), ey.dot(scatter * ey),
                                   ex.dot(scatter * ey), min_lock_angle_rad);
}

SecondShift OptimalSecondShiftInFrame(double dx, double dy, double sxx, double syy, double sxy,
                                      double min_lock_angle_rad) {
  const double a = sxx - syy;   // A of (5.17)
  const double b = -2.0 * sxy;  // B of (5.17)

  // A/B + sgn(B) sqrt(1 + (A/B)^2) = -cot(theta), theta the angle of the pooled major axis
  // against x (cos 2 theta = A / R, sin 2 theta = -B / R, R = sqrt(A^2 + B^2)). The half-angle
  // identities give cot(theta) and sin^2(theta) without a division by B and without
  // trigonometric calls: cot = (1 + cos 2t) / sin 2t = sin 2t / (1 - cos 2t), whichever
  // denominator is the larger, and sin^2 = (1 - cos 2t) / 2.
  SecondShift out;
  const double r = std::sqrt(a * a + b * b);
  if (!(r > 0.0)) {
    out.xi_m = std::isfinite(dx) ? dx : 0.0;  // isotropic pooled scatter: no direction at all
    return out;
  }
  const double cos2 = a / r;
  const double sin2 = -b / r;
  const double sin_sq = 0.5 * (1.0 - cos2);
  // The matcher calls this with one angle for millions of locks; remember its sine.
  thread_local double cached_angle = 0.0;
  thread_local double cached_sin = 0.0;
  if (min_lock_angle_rad != cached_angle) {
    cached_angle = min_lock_angle_rad;
    cached_sin = std::sin(min_lock_angle_rad);
  }
  const double min_sin = cached_sin;
  out.well_conditioned = sin_sq >= min_sin * min_sin && sin_sq > 0.0;
  if (out.well_conditioned) {
    const double cot = cos2 >= 0.0 ? (1.0 + cos2) / sin2 : sin2 / (1.0 - cos2);
    out.xi_m = dx - dy * cot;  // (5.17)
  } else {
    out.xi_m = dx;  // the boundary case of (5.17): means aligned along the line
  }
  if (!std::isfinite(out.xi_m)) {
    out.xi_m = std::isfinite(dx) ? dx : 0.0;
    out.well_conditioned = false;
  }
  return out;
}

SecondShift OptimalSecondShift(const LineSegment& k_after_first_lock, const LineSegment& l,
                               const Eigen::Vector2d& direction, double min_lock_angle_rad) {
  return OptimalSecondShift(k_after_first_lock.mean, k_after_first_lock.covariance,
                            k_after_first_lock.num_points, l.mean, l.covariance, l.num_points,
                            direction, min_lock_angle_rad);
}

}  // namespace panoloc::core

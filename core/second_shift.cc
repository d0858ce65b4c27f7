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
  return OptimalSecondShiftInFrameSin(dx, dy, sxx, syy, sxy, std::sin(min_lock_angle_rad));
}

SecondShift OptimalSecondShift(const LineSegment& k_after_first_lock, const LineSegment& l,
                               const Eigen::Vector2d& direction, double min_lock_angle_rad) {
  return OptimalSecondShift(k_after_first_lock.mean, k_after_first_lock.covariance,
                            k_after_first_lock.num_points, l.mean, l.covariance, l.num_points,
                            direction, min_lock_angle_rad);
}

}  // namespace panoloc::core

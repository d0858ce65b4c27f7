#ifndef PANOLOC_CORE_SYMMETRIC_EIGEN2_H_
#define PANOLOC_CORE_SYMMETRIC_EIGEN2_H_

#include <cmath>

#include <Eigen/Core>

namespace panoloc::core {

// Closed-form eigen-decomposition of a symmetric 2x2 matrix [[sxx, sxy], [sxy, syy]], as used
// for the principal axes of a segment (4.6, 4.10) and of a pooled pair C*_op (5.11, 5.12).
// Header-only because it sits in the matcher's inner loop.
struct SymmetricEigen2 {
  double lambda1 = 0.0;  // larger eigenvalue (4.6); not clamped
  double lambda2 = 0.0;  // smaller eigenvalue (4.6); not clamped, may be -0 by rounding
  double trace = 0.0;    // sxx + syy
  double root = 0.0;     // lambda1 - lambda2 = sqrt((sxx - syy)^2 + 4 sxy^2) >= 0
  // An eigenvector of lambda2, NOT normalized, possibly zero (isotropic matrix). Both rows of
  // (C - lambda2 I) v = 0 give an exact form, [sxy, lambda2 - sxx] and [lambda2 - syy, sxy];
  // the longer one is the numerically well-conditioned one.
  Eigen::Vector2d v2_unnormalized = Eigen::Vector2d::Zero();

  // True when the axes are defined to working precision: root > 1e-12 |trace|.
  bool anisotropic() const { return root > 1e-12 * std::abs(trace); }
};

inline SymmetricEigen2 EigenSymmetric2(double sxx, double syy, double sxy) {
  SymmetricEigen2 e;
  e.trace = sxx + syy;
  const double trace = e.trace;
  e.root = std::sqrt((sxx - syy) * (sxx - syy) + 4.0 * sxy * sxy);
  e.lambda1 = 0.5 * (trace + e.root);
  e.lambda2 = 0.5 * (trace - e.root);
  const Eigen::Vector2d v2a(sxy, e.lambda2 - sxx);
  const Eigen::Vector2d v2b(e.lambda2 - syy, sxy);
  e.v2_unnormalized = v2a.squaredNorm() >= v2b.squaredNorm() ? v2a : v2b;
  return e;
}

// The same for an Eigen matrix; the off-diagonal is symmetrized.
inline SymmetricEigen2 EigenSymmetric2(const Eigen::Matrix2d& c) {
  return EigenSymmetric2(c(0, 0), c(1, 1), 0.5 * (c(0, 1) + c(1, 0)));
}

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SYMMETRIC_EIGEN2_H_

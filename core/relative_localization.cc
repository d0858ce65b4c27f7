#include "core/relative_localization.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include <Eigen/Dense>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_format.h"
#include "core/similarity.h"

namespace panoloc::core {
namespace {

// Eigenvalues of C_dx^-1 are floored here when C_dx is formed: variance <= 1e6 m^2.
constexpr double kMinInformation = 1.0 / kUnknownTranslationVariance;
// A_W counts as rank deficient when the information's eigenvalue ratio is below this; the
// rounding noise of A^T W^2 A is ~1e-16 of its largest eigenvalue.
constexpr double kRankTolerance = 1e-12;
// Step for the numerical derivative of one row of (6.6) with respect to delta_phi, radians.
constexpr double kPhiStep = 1e-6;

double Deg(double rad) { return rad * 180.0 / std::numbers::pi; }


// Closed-form eigen-decomposition of a symmetric 2x2 matrix: ascending eigenvalues, unit
// eigenvectors as columns in the same order.
void SymmetricEigen2(const Eigen::Matrix2d& m, Eigen::Vector2d* values, Eigen::Matrix2d* vectors) {
  const double a = m(0, 0);
  const double c = m(1, 1);
  const double b = 0.5 * (m(0, 1) + m(1, 0));
  const double root = std::sqrt((a - c) * (a - c) + 4.0 * b * b);
  const double mu_max = 0.5 * (a + c + root);
  const double mu_min = 0.5 * (a + c - root);
  // Eigenvector of mu_max from either row of (M - mu_max I) v = 0, the longer form.
  const Eigen::Vector2d va(b, mu_max - a);
  const Eigen::Vector2d vb(mu_max - c, b);
  Eigen::Vector2d v_max = va.squaredNorm() >= vb.squaredNorm() ? va : vb;
  const double norm = v_max.norm();
  if (!(norm > 0.0) || !(root > 1e-15 * (std::abs(a) + std::abs(c)))) {
    v_max = Eigen::Vector2d::UnitY();  // isotropic: any basis
  } else {
    v_max /= norm;
  }
  *values = Eigen::Vector2d(mu_min, mu_max);
  vectors->col(0) = Eigen::Vector2d(v_max.y(), -v_max.x());
  vectors->col(1) = v_max;
}

bool AllFinite(const LineSegment& s) {
  return std::isfinite(s.a_m) && std::isfinite(s.alpha_rad) && s.mean.allFinite() &&
         s.covariance.allFinite() && s.v2.allFinite() && std::isfinite(s.lambda1) &&
         std::isfinite(s.lambda2);
}

// A segment whose line is defined: at least three points (two fit any line exactly and leave
// no residual variance), some extent and finite statistics.
bool Usable(const LineSegment& s) {
  return s.num_points >= 3 && AllFinite(s) && s.lambda1 > 1e-12 && s.v2.squaredNorm() > 0.25;
}

// Variance of the points about a line, from their perpendicular spread s_perp^2 with the
// 1/(M-1) normalisation of (4.7). The residual sum (M-1) s_perp^2 has M-2 degrees of freedom
// (two line parameters are fitted); dividing it by M-4 instead of M-2 makes the reciprocal,
// the weight, unbiased (E[1/chi2_nu] = 1/(nu-2)), so that a noisy variance estimate does not
// make the reported information too large on average. Segments of 3 or 4 points divide by 1.
double PointVariance(double s2_perp, int num_points, double min_sigma_m) {
  const double v = s2_perp * (num_points - 1.0) / std::max(num_points - 4.0, 1.0);
  return std::max(v, min_sigma_m * min_sigma_m);
}

// Variance of the angle of a TLS line: sigma^2 / sum(t^2), sum(t^2) = (M - 1) lambda1.
double AngleVariance(const LineSegment& s, double min_sigma_m) {
  const double sigma2 = PointVariance(s.lambda2, s.num_points, min_sigma_m);
  return std::min(sigma2 / ((s.num_points - 1.0) * s.lambda1), kUnknownRotationVariance);
}

struct UsablePair {
  int input_index = 0;
  const LineSegment* o = nullptr;
  const LineSegment* p = nullptr;
  double delta_alpha = 0.0;  // alpha_p - alpha_o, wrapped (6.1)
  double var_alpha_o = 0.0;
  double var_alpha_p = 0.0;
};

// One line of (6.6) for the test segment rotated by phi: a = v2*_op, b = v2*_op.(m_p - R m_o).
struct Row {
  Eigen::Vector2d a = Eigen::Vector2d::Zero();
  double b = 0.0;
};

Row BuildRow(const LineSegment& o_rotated, const LineSegment& p) {
  const SegmentCombination c = CombineSegments(o_rotated, p);
  return {c.v2_star, c.b_gp - c.b_go};  // b_gp - b_go = v2*.(m_p - m_o) by (5.14)
}

LineSegment Rotated(const LineSegment& s, double phi_rad) {
  return TransformSegment(s, Pose2(0.0, 0.0, phi_rad));
}

// Variance of b_op from the combination of the rotated (and, once known, shifted) test segment
// with the reference segment. `aligned` says whether the translation has been applied, i.e.
// whether the parallel axis term of (5.13) and the separation along g mean anything yet.
double RowVariance(const UsablePair& pair, const LineSegment& o_moved, bool aligned,
                   const RelativeLocalizationOptions& options) {
  const SegmentCombination c = CombineSegments(o_moved, *pair.p);
  const LineSegment& o = o_moved;
  const LineSegment& p = *pair.p;
  double s2_perp_o = c.s_perp_o * c.s_perp_o;
  double s2_perp_p = c.s_perp_p * c.s_perp_p;
  if (!aligned) {
    s2_perp_o = std::max(0.0, c.v2_star.dot(o.covariance * c.v2_star));
    s2_perp_p = std::max(0.0, c.v2_star.dot(p.covariance * c.v2_star));
  }
  const double min_sigma = options.min_point_sigma_m;
  if (options.uncertainty == UncertaintyModel::kThesisPointSpread) {
    // (6.14): w = 1 / max(s_perp_o, s_perp_p), C_b = W^-2 (6.17).
    const double s = std::max({std::sqrt(s2_perp_o), std::sqrt(s2_perp_p), min_sigma});
    return s * s;
  }
  double var = PointVariance(s2_perp_o, o.num_points, min_sigma) / o.num_points +
               PointVariance(s2_perp_p, p.num_points, min_sigma) / p.num_points;
  if (aligned) {
    // The direction of g is uncertain; its error moves b by the separation of the two means
    // along g. g's angle is the anisotropy-weighted mean of the two segments' angles.
    const double k_o = o.num_points * std::max(o.lambda1 - o.lambda2, 0.0);
    const double k_p = p.num_points * std::max(p.lambda1 - p.lambda2, 0.0);
    const double k = k_o + k_p;
    if (k > 0.0) {
      const double var_g = (k_o * k_o * pair.var_alpha_o + k_p * k_p * pair.var_alpha_p) / (k * k);
      const double sep = c.v1_star.dot(p.mean - o.mean);
      var += sep * sep * var_g;
    }
  }
  return var;
}

Eigen::VectorXd WeightsFromVariances(const std::vector<double>& variances) {
  Eigen::VectorXd w(static_cast<Eigen::Index>(variances.size()));
  for (size_t k = 0; k < variances.size(); ++k) {
    w(static_cast<Eigen::Index>(k)) = variances[k] > 0.0 ? 1.0 / std::sqrt(variances[k]) : 0.0;
  }
  return w;
}

}  // namespace

const char* LocalizationStatusName(LocalizationStatus status) {
  switch (status) {
    case LocalizationStatus::kComplete:
      return "COMPLETE";
    case LocalizationStatus::kPartial:
      return "PARTIAL";
    case LocalizationStatus::kFailed:
      return "FAILED";
  }
  return "UNKNOWN";
}

absl::Status Validate(const RelativeLocalizationOptions& options) {
  if (options.uncertainty != UncertaintyModel::kStandardError &&
      options.uncertainty != UncertaintyModel::kThesisPointSpread) {
    return absl::InvalidArgumentError(
        "RelativeLocalizationOptions.uncertainty is not a known model");
  }
  if (options.min_pairs < 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RelativeLocalizationOptions.min_pairs must be >= 1, got %d", options.min_pairs));
  }
  const auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  if (!positive(options.max_translation_sigma_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RelativeLocalizationOptions.max_translation_sigma_m must be finite and > 0, got %g",
        options.max_translation_sigma_m));
  }
  if (!positive(options.max_rotation_sigma_rad)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RelativeLocalizationOptions.max_rotation_sigma_rad must be finite and > 0, got %g",
        options.max_rotation_sigma_rad));
  }
  if (!positive(options.min_point_sigma_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RelativeLocalizationOptions.min_point_sigma_m must be finite and > 0, got %g",
        options.min_point_sigma_m));
  }
  return absl::OkStatus();
}

WeightedDisplacement SolveWeightedDisplacement(const Eigen::MatrixX2d& A, const Eigen::VectorXd& b,
                                               const Eigen::VectorXd& w) {
  ABSL_RAW_CHECK(A.rows() == b.size() && A.rows() == w.size(),
                 "SolveWeightedDisplacement: A, b and w must have the same number of rows");
  const Eigen::Index n = A.rows();
  WeightedDisplacement out;
  // (6.13), with unusable rows weighted 0.
  Eigen::MatrixX2d a_w(n, 2);
  Eigen::VectorXd b_w(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const bool ok =
        std::isfinite(w(k)) && w(k) >= 0.0 && A.row(k).allFinite() && std::isfinite(b(k));
    const double wk = ok ? w(k) : 0.0;
    a_w.row(k) = ok ? Eigen::RowVector2d(wk * A.row(k)) : Eigen::RowVector2d::Zero();
    b_w(k) = ok ? wk * b(k) : 0.0;
  }
  out.information = a_w.transpose() * a_w;  // C_dx^-1 = A^T W^2 A (6.18)
  SymmetricEigen2(out.information, &out.info_eigenvalues, &out.info_eigenvectors);
  const double mu_min = out.info_eigenvalues(0);
  const double mu_max = out.info_eigenvalues(1);
  if (!(mu_max > 0.0) || !std::isfinite(mu_max)) {
    out.rank = 0;
  } else if (!(mu_min > kRankTolerance * mu_max)) {
    out.rank = 1;
  } else {
    out.rank = 2;
  }

  if (out.rank == 2) {
    // The augmented system (6.12): [I A_W; A_W^T 0] [r; dx] = [b_W; 0].
    Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n + 2, n + 2);
    k.topLeftCorner(n, n).setIdentity();
    k.topRightCorner(n, 2) = a_w;
    k.bottomLeftCorner(2, n) = a_w.transpose();
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n + 2);
    rhs.head(n) = b_w;
    const Eigen::VectorXd solution = k.partialPivLu().solve(rhs);
    if (solution.allFinite()) {
      out.delta_x = solution.tail<2>();
    } else {
      out.delta_x = out.information.inverse() * (a_w.transpose() * b_w);
    }
  } else if (out.rank == 1) {
    // Only the best-determined direction carries information; minimum-norm solution.
    const Eigen::Vector2d v = out.info_eigenvectors.col(1);
    out.delta_x = v * (v.dot(a_w.transpose() * b_w) / mu_max);
  }
  const Eigen::VectorXd r = b_w - a_w * out.delta_x;  // (6.9)
  out.residuals.assign(r.data(), r.data() + n);

  // C_dx from the eigen-decomposition of its inverse (section 6.2.2), floored so it is finite.
  Eigen::Vector2d variances;
  for (int i = 0; i < 2; ++i) {
    variances(i) = 1.0 / std::max(out.info_eigenvalues(i), kMinInformation);
  }
  out.covariance =
      out.info_eigenvectors * variances.asDiagonal() * out.info_eigenvectors.transpose();
  return out;
}

RelativePose LocalizeRelative(const SegmentScan& test, const SegmentScan& ref,
                              std::span<const SegmentPair> pairs,
                              const RelativeLocalizationOptions& options) {
  RelativePose out;
  out.residuals.assign(pairs.size(), 0.0);
  out.covariance = Eigen::Vector3d(kUnknownTranslationVariance, kUnknownTranslationVariance,
                                   kUnknownRotationVariance)
                       .asDiagonal();
  out.delta_phi_sigma_rad = std::sqrt(kUnknownRotationVariance);
  const double min_sigma = options.min_point_sigma_m > 0.0 ? options.min_point_sigma_m : 1e-3;

  std::vector<UsablePair> used;
  used.reserve(pairs.size());
  for (size_t k = 0; k < pairs.size(); ++k) {
    const SegmentPair& pair = pairs[k];
    if (pair.test < 0 || pair.test >= test.size() || pair.ref < 0 || pair.ref >= ref.size()) {
      continue;
    }
    const LineSegment& o = test.segments[pair.test];
    const LineSegment& p = ref.segments[pair.ref];
    if (!Usable(o) || !Usable(p)) continue;
    UsablePair u;
    u.input_index = static_cast<int>(k);
    u.o = &o;
    u.p = &p;
    u.delta_alpha = NormalizeAngle(p.alpha_rad - o.alpha_rad);  // (6.1)
    u.var_alpha_o = AngleVariance(o, min_sigma);
    u.var_alpha_p = AngleVariance(p, min_sigma);
    used.push_back(u);
  }
  const int n = static_cast<int>(used.size());
  out.num_pairs = n;
  if (n == 0 || n < options.min_pairs) return out;

  // Rotation: (6.4) as a circular mean, so that angles on either side of +-pi average
  // correctly: unwrap every delta_alpha about the resultant direction, then take the mean.
  const bool thesis = options.uncertainty == UncertaintyModel::kThesisPointSpread;
  double sum_u = 0.0, sum_sin = 0.0, sum_cos = 0.0, sum_inv_var = 0.0;
  for (const UsablePair& u : used) {
    const double var = u.var_alpha_o + u.var_alpha_p;
    const double weight = thesis ? 1.0 : 1.0 / var;
    sum_u += weight;
    sum_sin += weight * std::sin(u.delta_alpha);
    sum_cos += weight * std::cos(u.delta_alpha);
    sum_inv_var += 1.0 / var;
  }
  const bool rotation_defined = std::hypot(sum_sin, sum_cos) > 1e-9 * sum_u;
  double delta_phi = 0.0;
  double var_phi = kUnknownRotationVariance;
  if (rotation_defined) {
    const double center = std::atan2(sum_sin, sum_cos);
    double sum_dev = 0.0;
    for (const UsablePair& u : used) {
      const double weight = thesis ? 1.0 : 1.0 / (u.var_alpha_o + u.var_alpha_p);
      sum_dev += weight * NormalizeAngle(u.delta_alpha - center);
    }
    delta_phi = NormalizeAngle(center + sum_dev / sum_u);  // (6.4)
    const double model_var = 1.0 / sum_inv_var;
    if (thesis && n >= 2) {
      double sum_sq = 0.0;
      for (const UsablePair& u : used) {
        const double dev = NormalizeAngle(u.delta_alpha - delta_phi);
        sum_sq += dev * dev;
      }
      var_phi = std::max(sum_sq / (n - 1), model_var);  // (6.5)
    } else {
      var_phi = model_var;
    }
    var_phi = std::min(var_phi, kUnknownRotationVariance);
  }

  // Translation: rows of (6.6) from the test segments rotated by delta_phi.
  std::vector<LineSegment> rotated;
  rotated.reserve(n);
  Eigen::MatrixX2d a(n, 2);
  Eigen::VectorXd b(n);
  for (int k = 0; k < n; ++k) {
    rotated.push_back(Rotated(*used[k].o, delta_phi));
    const Row row = BuildRow(rotated[k], *used[k].p);
    a.row(k) = row.a.transpose();
    b(k) = row.b;
  }
  // Weights (6.14) need the variances perpendicular to g, whose parallel axis term (5.13) is
  // only meaningful once the scans are aligned: solve once without it, shift the test segments
  // by the result, and solve again with the full weights.
  std::vector<double> variances(n);
  for (int k = 0; k < n; ++k) {
    variances[k] = RowVariance(used[k], rotated[k], /*aligned=*/false, options);
  }
  WeightedDisplacement solution = SolveWeightedDisplacement(a, b, WeightsFromVariances(variances));
  const Pose2 shift(solution.delta_x, 0.0);
  for (int k = 0; k < n; ++k) {
    variances[k] =
        RowVariance(used[k], TransformSegment(rotated[k], shift), /*aligned=*/true, options);
  }
  const Eigen::VectorXd w = WeightsFromVariances(variances);
  solution = SolveWeightedDisplacement(a, b, w);
  const Eigen::Vector2d& dx = solution.delta_x;
  for (int k = 0; k < n; ++k) out.residuals[used[k].input_index] = solution.residuals[k];
  out.info_eigenvalues = solution.info_eigenvalues;

  // d(dx)/d(phi): dx depends on delta_phi through every row; differentiating the normal
  // equations sum w^2 a (a.dx - b) = 0 gives N d(dx) = sum w^2 [da (b - a.dx) + a (db - da.dx)].
  Eigen::Vector2d dx_dphi = Eigen::Vector2d::Zero();
  if (!thesis && rotation_defined && solution.rank > 0) {
    Eigen::Vector2d rhs = Eigen::Vector2d::Zero();
    for (int k = 0; k < n; ++k) {
      const Row plus = BuildRow(Rotated(*used[k].o, delta_phi + kPhiStep), *used[k].p);
      const Row minus = BuildRow(Rotated(*used[k].o, delta_phi - kPhiStep), *used[k].p);
      const Eigen::Vector2d da = (plus.a - minus.a) / (2.0 * kPhiStep);
      const double db = (plus.b - minus.b) / (2.0 * kPhiStep);
      const Eigen::Vector2d ak = a.row(k).transpose();
      rhs += w(k) * w(k) * (da * (b(k) - ak.dot(dx)) + ak * (db - da.dot(dx)));
    }
    for (int i = 0; i < 2; ++i) {
      if (i == 0 && solution.rank < 2) continue;
      const Eigen::Vector2d v = solution.info_eigenvectors.col(i);
      dx_dphi += v * (v.dot(rhs) / solution.info_eigenvalues(i));
    }
    if (!dx_dphi.allFinite()) dx_dphi.setZero();
  }

  // Section 6.2.2: classify the translatory directions by the eigenvalues of C_dx^-1.
  const double min_info = 1.0 / (options.max_translation_sigma_m * options.max_translation_sigma_m);
  Eigen::Vector2d translation = Eigen::Vector2d::Zero();
  Eigen::Vector2d dx_dphi_used = Eigen::Vector2d::Zero();
  Eigen::Matrix2d cov_t = Eigen::Matrix2d::Zero();
  bool determined[2] = {false, false};
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d v = solution.info_eigenvectors.col(i);
    const double mu = solution.info_eigenvalues(i);
    determined[i] = mu >= min_info && std::isfinite(mu) && (i == 1 || solution.rank == 2);
    if (determined[i]) {
      translation += v * v.dot(dx);
      dx_dphi_used += v * v.dot(dx_dphi);
      cov_t += v * v.transpose() * (1.0 / mu);
    } else {
      cov_t += v * v.transpose() * kUnknownTranslationVariance;
    }
  }

  out.T_ref_test = Pose2(translation, delta_phi);
  out.delta_phi_sigma_rad = std::sqrt(var_phi);
  // First-order covariance of (t, phi) with t = t_b + (dt/dphi) e_phi, e_b and e_phi
  // independent: b is measured at the segment means, whose perpendicular errors are
  // uncorrelated with the TLS angles to first order.
  out.covariance.topLeftCorner<2, 2>() = cov_t + dx_dphi_used * dx_dphi_used.transpose() * var_phi;
  out.covariance.topRightCorner<2, 1>() = dx_dphi_used * var_phi;
  out.covariance.bottomLeftCorner<1, 2>() = dx_dphi_used.transpose() * var_phi;
  out.covariance(2, 2) = var_phi;

  const bool rotation_ok =
      rotation_defined && out.delta_phi_sigma_rad <= options.max_rotation_sigma_rad;
  if (!rotation_ok || !determined[1]) {
    out.status = LocalizationStatus::kFailed;
  } else if (determined[0]) {
    out.status = LocalizationStatus::kComplete;
  } else {
    out.status = LocalizationStatus::kPartial;
  }
  if (determined[1]) {
    Eigen::Vector2d v = solution.info_eigenvectors.col(1);
    if (v.x() < 0.0 || (v.x() == 0.0 && v.y() < 0.0)) v = -v;
    out.well_determined_direction = v;
    out.well_determined_offset_m = v.dot(translation);  // (6.26)
    // Directly rather than from the covariance, whose other direction may hold
    // kUnknownTranslationVariance: v^T C v = 1 / mu_2 + (v . dt/dphi)^2 var_phi.
    const double lever = v.dot(dx_dphi_used);
    out.well_determined_sigma_m =
        std::sqrt(1.0 / solution.info_eigenvalues(1) + lever * lever * var_phi);
  }
  return out;
}

std::string RelativePose::DebugString() const {
  return absl::StrFormat(
      "RelativePose{%s, T_ref_test=%s, sigma=(%.4g m, %.4g m, %.4g deg), pairs=%d, "
      "info_eig=[%.4g, %.4g] 1/m^2, well_determined=(%.4f, %.4f) offset=%.4f m sigma=%.4g m}",
      LocalizationStatusName(status), T_ref_test.DebugString(),
      std::sqrt(std::max(0.0, covariance(0, 0))),
      std::sqrt(std::max(0.0, covariance(1, 1))), Deg(std::sqrt(std::max(0.0, covariance(2, 2)))),
      num_pairs, info_eigenvalues(0), info_eigenvalues(1), well_determined_direction.x(),
      well_determined_direction.y(), well_determined_offset_m, well_determined_sigma_m);
}

PoseWithCovariance Concatenate(const PoseWithCovariance& X, const PoseWithCovariance& dX) {
  const double phi = X.pose.phi();
  const double c = std::cos(phi);
  const double s = std::sin(phi);
  const double dx = dX.pose.x();
  const double dy = dX.pose.y();
  // (6.29).
  Eigen::Matrix3d j1;
  j1 << 1.0, 0.0, -dx * s - dy * c,  //
      0.0, 1.0, dx * c - dy * s,     //
      0.0, 0.0, 1.0;
  Eigen::Matrix3d j2;
  j2 << c, -s, 0.0,  //
      s, c, 0.0,     //
      0.0, 0.0, 1.0;
  PoseWithCovariance out;
  out.pose = X.pose * dX.pose;  // (6.28)
  out.covariance = j1 * X.covariance * j1.transpose() + j2 * dX.covariance * j2.transpose();
  out.covariance = 0.5 * (out.covariance + out.covariance.transpose());  // (6.30), symmetric
  return out;
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_RELATIVE_LOCALIZATION_H_
#define PANOLOC_CORE_RELATIVE_LOCALIZATION_H_

#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/line_segment.h"
#include "core/pose2.h"

namespace panoloc::core {

// Geometric relative self-localization from corresponding line segments (section 6.2) and the
// concatenation of displacements (section 6.3).
//
// Frames. Each pair (o, p) says that test segment o and reference segment p are the same face.
// The rotation comes first: delta_phi = alpha_p - alpha_o (6.1), averaged over the pairs (6.4).
// The test segments are then rotated by delta_phi about the test sensor, which makes them
// parallel to the reference frame, and each pair gives one line of (6.6):
//   v2*_op . t = v2*_op . (m_p - R(delta_phi) m_o) = b_op,
// with g_op the virtual segment of (5.10)-(5.14) and t the translation that moves the rotated
// test scan onto the reference scan. This is (6.2)/(6.3) with the mean difference taken as
// m_p - m_o, the sign of (6.2): (6.3) prints m_o - m_p, which contradicts (6.2) and would give
// -t. The result follows the Pose2 convention: ref_point = T_ref_test * test_point, with
// T_ref_test = [t, delta_phi], i.e. the pose of the test sensor in the reference frame.

// A correspondence (o, p) of P_opt: `test` indexes SegmentScan::segments of the test scan, `ref`
// those of the reference scan.
struct SegmentPair {
  int test = 0;
  int ref = 0;
};

// Section 6.2.2. kComplete: all three degrees of freedom are determined. kPartial: the rotation
// and one translatory direction (v_2 of C_dx) are; the other direction is not. kFailed: the
// rotation or both translatory directions are not determined; T_ref_test must not be used.
enum class LocalizationStatus { kComplete, kPartial, kFailed };

// "COMPLETE", "PARTIAL" or "FAILED".
const char* LocalizationStatusName(LocalizationStatus status);

// How the variances of b_op (the weights of (6.14)) and of delta_phi are obtained.
enum class UncertaintyModel {
  // Standard errors of the fitted lines, for a covariance that is statistically consistent
  // (NEES) under independent point noise. With sigma^2 = s_perp^2 (M - 1) / (M - 4) the
  // variance of a segment's points about g (s_perp of (5.13), floored at min_point_sigma_m;
  // M - 4 rather than the M - 2 degrees of freedom makes 1 / sigma^2 unbiased):
  //   var(b_op) = sigma_o^2 / M_o + sigma_p^2 / M_p + sep^2 var(angle of g),
  //   var(alpha) = sigma^2 / ((M - 1) lambda1) per segment,
  // where sep is the distance of the two means along g after alignment. delta_phi is the
  // inverse-variance weighted mean of the delta_alpha (the weighted least squares counterpart
  // of (6.4)), and the covariance includes the correlation of (x, y) with phi that the common
  // delta_phi induces (first order), instead of the block-diagonal assumption of (6.30).
  kStandardError,
  // The thesis verbatim: w = 1 / max(s_perp_o, s_perp_p) (6.14) and C_b = W^-2 (6.17), delta_phi
  // the plain mean (6.4) with the sample variance (6.5), (x, y) and phi uncorrelated (6.30).
  // s_perp is the spread of the points, not the uncertainty of a mean, so this overstates the
  // variances by roughly M / 2. For one pair (6.5) is undefined and the kStandardError angle
  // variance is used; (6.5) is also floored by it.
  kThesisPointSpread,
};

struct RelativeLocalizationOptions {
  UncertaintyModel uncertainty = UncertaintyModel::kStandardError;
  // Fewer usable pairs than this give kFailed, >= 1. One pair already binds phi and one
  // translatory direction (section 6.2), i.e. can give kPartial.
  int min_pairs = 1;
  // A translatory direction (an eigenvector of C_dx^-1 = A^T W^2 A) counts as determined when
  // the standard deviation along it, 1 / sqrt(eigenvalue), is at most this, metres, > 0. The
  // thesis rates 2.92 m "useless" and 9.8 mm accurate (6.25); ch. 7 accepts s = 0.17 m as a
  // complete localization (7.14) but abandons it at s_Y = 0.33 m in the corridor (7.30).
  double max_translation_sigma_m = 0.25;
  // The rotation counts as determined when s_delta_phi is at most this, radians, > 0. 5 degrees:
  // at 3 m range it moves a wall by 26 cm, the same order as max_translation_sigma_m; the
  // single-step s_Phi of ch. 7 are 0.6 to 1.8 degrees.
  double max_rotation_sigma_rad = 0.08726646259971647;  // 5 degrees
  // Lower bound on the standard deviation of a scan point perpendicular to its line, metres,
  // > 0. Keeps the weights of noiseless or two-point segments finite. 1 mm: the PLRF's thermal
  // range noise at 10 kHz is 1.27 mm (section 3.2.1).
  double min_point_sigma_m = 0.001;
};

absl::Status Validate(const RelativeLocalizationOptions& options);

// Variances given to directions without information, so that covariances stay finite: 1e6 m^2
// for translation (sigma = 1 km, far beyond any indoor scene, yet small enough that the other
// entries of a covariance holding it keep ~1e-10 m^2 of absolute precision in double); for
// rotation that of a uniform angle, pi^2 / 3 rad^2.
inline constexpr double kUnknownTranslationVariance = 1e6;
inline constexpr double kUnknownRotationVariance = 3.2898681336964524;

struct RelativePose {
  // Pose of the test scan's sensor in the reference scan's frame. For kPartial the translation
  // is the determined part only, well_determined_direction * well_determined_offset_m (no
  // displacement is assumed along the undetermined direction, which gets an unknown variance).
  Pose2 T_ref_test;
  // Covariance of (x, y, phi) of T_ref_test, m and rad. Undetermined translatory directions get
  // kUnknownTranslationVariance, an undetermined rotation kUnknownRotationVariance: huge but
  // finite, never NaN.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  LocalizationStatus status = LocalizationStatus::kFailed;
  // The best-determined translatory direction v_2 (unit, reference frame, sign chosen with a
  // non-negative x component; (6.25)), the displacement along it delta_X_2 = v_2 . t (6.26) and
  // its standard deviation (metres). Meaningful for kPartial; for kComplete the better of the
  // two directions; zero for kFailed when no direction is determined.
  Eigen::Vector2d well_determined_direction = Eigen::Vector2d::Zero();
  double well_determined_offset_m = 0.0;
  double well_determined_sigma_m = 0.0;
  // Eigenvalues of C_dx^-1 = A^T W^2 A (6.18), ascending, 1/m^2. Diagnostics.
  Eigen::Vector2d info_eigenvalues = Eigen::Vector2d::Zero();
  double delta_phi_sigma_rad = 0.0;  // s_delta_phi, radians
  int num_pairs = 0;                 // pairs actually used
  // The residual vector r of (6.12) solved with A_W, b_W, i.e. weighted (dimensionless, in
  // standard deviations of b), one per entry of the input pairs; 0 for an ignored pair.
  std::vector<double> residuals;

  std::string DebugString() const;
};

// Relative localization from the corresponding pairs (section 6.2). Total: pairs with an index
// out of range or a degenerate segment (fewer than 3 points, no extent, non-finite values) are
// ignored; no usable pairs give kFailed, one pair kPartial or kFailed, only parallel pairs
// kPartial. Never NaN. Outliers are not rejected: (6.12) is plain least squares and the pairs
// are assumed correct (section 6.2).
RelativePose LocalizeRelative(const SegmentScan& test, const SegmentScan& ref,
                              std::span<const SegmentPair> pairs,
                              const RelativeLocalizationOptions& options);

// The weighted least-squares core of 6.2-6.2.2, exposed for the worked example (6.19)-(6.27).
struct WeightedDisplacement {
  // Delta_x of (6.12) with A, b replaced by A_W = W A, b_W = W b (6.13). When A_W is rank
  // deficient the component along the null direction is 0 (minimum norm).
  Eigen::Vector2d delta_x = Eigen::Vector2d::Zero();
  Eigen::Matrix2d information = Eigen::Matrix2d::Zero();  // C_dx^-1 = A^T W^2 A, 1/m^2
  // C_dx (6.18), from the eigen-decomposition of the information with eigenvalues floored at
  // 1 / kUnknownTranslationVariance, so always finite.
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();
  // Eigenvalues of the information (ascending) and the matching unit eigenvectors as columns:
  // column 0 is v_1,dx (largest variance), column 1 is v_2,dx (best determined) of (6.25).
  Eigen::Vector2d info_eigenvalues = Eigen::Vector2d::Zero();
  Eigen::Matrix2d info_eigenvectors = Eigen::Matrix2d::Identity();
  std::vector<double> residuals;  // r of (6.12), weighted
  int rank = 0;                   // numerical rank of A_W: 0, 1 or 2
};

// Solves A dx ~ b with row weights w (6.13) through the augmented system (6.12) and returns
// C_dx (6.18) with its eigen-decomposition. A is N x 2, b and w have N entries (a CHECK); rows
// with a non-finite or negative weight are given weight 0.
WeightedDisplacement SolveWeightedDisplacement(const Eigen::MatrixX2d& A, const Eigen::VectorXd& b,
                                               const Eigen::VectorXd& w);

// A pose with the covariance of its (x, y, phi), metres and radians.
struct PoseWithCovariance {
  Pose2 pose;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
};

// Concatenation of a displacement dX, given in the frame of X, onto the pose X (6.28):
// X := X * dX. The covariance is J1 C_X J1^T + J2 C_dX J2^T with the Jacobians of (6.29),
// assuming X and dX uncorrelated (6.30). C_dX is used in full, so the block-diagonal form of
// (6.30) is the special case of a dX whose translation and rotation are uncorrelated.
PoseWithCovariance Concatenate(const PoseWithCovariance& X, const PoseWithCovariance& dX);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_RELATIVE_LOCALIZATION_H_

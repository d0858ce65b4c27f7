#include "core/engine.h"
#include "core/engine_internal.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <limits>
#include <span>
#include <utility>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/verified_relocalization.h"

namespace panoloc::core {
namespace {

// Normalised similarity: the mean q over the pairs the smaller scan allows, in [0, 1].
double Normalised(double q, int m, int n) { return q / std::max(1, std::min(m, n)); }

PoseStatus ToPoseStatus(LocalizationStatus s) {
  switch (s) {
    case LocalizationStatus::kComplete:
      return PoseStatus::kComplete;
    case LocalizationStatus::kPartial:
      return PoseStatus::kPartial;
    case LocalizationStatus::kFailed:
      break;
  }
  return PoseStatus::kLost;
}

// The estimate's status, frame, node, pose, covariance and Q from the hypothesis it takes.
void TakePose(const PoseHypothesis& h, PoseEstimate& estimate) {
  estimate.status = ToPoseStatus(h.status);
  estimate.frame = h.frame;
  estimate.node = h.node;
  estimate.pose = h.pose;
  estimate.covariance = h.covariance;
  estimate.q = h.q;
}

// The pose of the test scan in the reference node's frame: X_node * T_ref_test (6.28)-(6.30).
PoseHypothesis MakeHypothesis(const Node& node, const SegmentScan& test, const MatchHypothesis& h,
                              const Eigen::Matrix3d& scan_noise) {
  PoseHypothesis p;
  p.node = node.id;
  p.frame = node.frame;
  const PoseWithCovariance X = Concatenate({node.pose, node.covariance},
                                           {h.relative.T_ref_test, h.relative.covariance + scan_noise});
  p.pose = X.pose;
  p.covariance = X.covariance;
  p.status = h.relative.status;
  p.q = h.q;
  p.similarity = Normalised(h.q, test.size(), node.scan.size());
  return p;
}

double MaxTranslationSigma(const Eigen::Matrix3d& covariance) {
  const Eigen::Matrix2d c = covariance.topLeftCorner<2, 2>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(0.5 * (c + c.transpose()));
  return std::sqrt(std::max(0.0, solver.eigenvalues().maxCoeff()));
}

// The covariance of a displacement due to the errors common to all points of each of its two
// scans (EngineOptions::scan_angle_offset_sigma_steps, scan_range_drift_sigma_m). A
// perturbation that moves segment l of one scan along its normal by delta_l shifts the
// translation of the least squares (6.12) by (sum w v_p v_p^T)^+ sum w v_p delta_l over the
// pairs, weighted here by the number of points. A range offset delta moves each segment by
// delta times the cosine of its incidence; a warp kappa of the angles, growing linearly from
// -kappa / 2 at the first sample to kappa / 2 at the last, moves each of its points
// tangentially by r (u - 1/2) kappa, u the sample's position in the turn; the segment moves by
// the mean of their normal components (see drift_and_warp).
struct ScanNoiseSigmas {
  double angle_offset_steps;
  double heading_rad;
  double range_drift_m;
};

Eigen::Matrix3d ScanNoise(const ScanNoiseSigmas& sigmas, const SegmentScan& test,
                          const SegmentScan& ref, std::span<const SegmentPair> pairs) {
  Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
  auto step = [](const SegmentScan& s) { return s.sensor.angular_resolution_rad; };
  auto offset_sigma = [&](const SegmentScan& s) {
    return step(s) > 0.0 ? sigmas.angle_offset_steps * step(s) : 0.0;
  };
  for (const SegmentScan* s : {&test, &ref}) {
    // The mean of two independent offsets.
    const double sigma =
        step(*s) > 0.0 ? offset_sigma(*s) / std::sqrt(2.0) : sigmas.heading_rad;
    c(2, 2) += sigma * sigma;
  }
  Eigen::Matrix2d normal = Eigen::Matrix2d::Zero();
  for (const SegmentPair& pair : pairs) {
    if (pair.ref < 0 || pair.ref >= ref.size() || pair.test < 0 || pair.test >= test.size()) {
      continue;
    }
    const LineSegment& l = ref.segments[pair.ref];
    normal += l.num_points * l.v2 * l.v2.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(normal);
  const Eigen::Vector2d lambda = solver.eigenvalues();
  if (!(lambda.maxCoeff() > 0.0)) return c;
  Eigen::Matrix2d pseudo_inverse = Eigen::Matrix2d::Zero();
  for (int i = 0; i < 2; ++i) {
    if (lambda(i) > 1e-6 * lambda.maxCoeff()) {
      pseudo_inverse += solver.eigenvectors().col(i) * solver.eigenvectors().col(i).transpose() /
                        lambda(i);
    }
  }
  // Normal displacement of a segment per unit range offset and per unit warp.
  auto drift_and_warp = [](const SegmentScan& s, const LineSegment& l) -> Eigen::Vector2d {
    const double range = l.mean.norm();
    if (!(range > 0.0)) return Eigen::Vector2d::Zero();
    const Eigen::Vector2d beam = l.mean / range;
    double warp = 0.0;
    const double step = s.sensor.angular_resolution_rad;
    if (step > 0.0 && s.sensor.IsPanoramic()) {
      // A sample at position u / n in the turn is rotated by (u / n - 1/2) kappa, which moves its
      // point p normally to the line by (u / n - 1/2) kappa v2^T J p = -(u / n - 1/2) kappa a
      // tan(theta - alpha), theta its bearing. The least squares fit (4.4)-(4.11) shifts the
      // line by the mean of these over its samples. The product is not linear along the line, so
      // it is averaged over the samples rather than taken at the mean point: for a segment across
      // the seam at the index pulse (3.2.5) the warp jumps by kappa there, the samples on either
      // side move the same way and the line moves by about kappa / 2 times their mean lateral
      // distance from the beam through the seam, while at its mean point it would vanish.
      // Samples per turn, bounded so that no sensor step (the entry points refuse steps below
      // 1e-5 rad) can overflow the count; and at most kMaxWarpSamples samples of a segment are
      // averaged, evenly spread (every scanner here has fewer per turn, so none is skipped).
      constexpr double kMaxSamplesPerTurn = 1 << 22;
      constexpr int kMaxWarpSamples = 4096;
      const int n = static_cast<int>(
          std::clamp(std::round(2.0 * 3.141592653589793 / step), 1.0, kMaxSamplesPerTurn));
      const int first = std::clamp(l.first_index, 0, n - 1);
      const int count = (std::clamp(l.last_index, 0, n - 1) - first + n) % n + 1;
      const int stride = (count + kMaxWarpSamples - 1) / kMaxWarpSamples;
      const double span = l.rho_e_rad - l.rho_s_rad;
      double sum = 0.0;
      int used = 0;
      for (int i = 0; i < count; i += stride) {
        ++used;
        const int u = (first + i) % n;
        const double theta = l.rho_s_rad + (count > 1 ? span * i / (count - 1.0) : 0.0);
        const double c = std::cos(theta - l.alpha_rad);
        if (!(c > 1e-3)) continue;
        sum += (static_cast<double>(u) / n - 0.5) * -l.a_m * std::sin(theta - l.alpha_rad) / c;
      }
      warp = sum / used;
    }
    return Eigen::Vector2d(std::abs(l.v2.dot(beam)), warp);
  };
  Eigen::Matrix2d drift_test = Eigen::Matrix2d::Zero(), drift_ref = Eigen::Matrix2d::Zero();
  // Columns: shift per unit range offset, per unit warp.
  for (const SegmentPair& pair : pairs) {
    if (pair.ref < 0 || pair.ref >= ref.size() || pair.test < 0 || pair.test >= test.size()) {
      continue;
    }
    const LineSegment& lr = ref.segments[pair.ref];
    const double w = lr.num_points;
    const Eigen::Vector2d dt = drift_and_warp(test, test.segments[pair.test]);
    const Eigen::Vector2d dr = drift_and_warp(ref, lr);
    drift_test += w * lr.v2 * dt.transpose();
    drift_ref += w * lr.v2 * dr.transpose();
  }
  drift_test = pseudo_inverse * drift_test;
  drift_ref = pseudo_inverse * drift_ref;
  auto variances = [&](const SegmentScan& s) {
    const double kappa = offset_sigma(s) * std::sqrt(2.0);  // difference of two offsets
    Eigen::Matrix2d v = Eigen::Matrix2d::Zero();
    v(0, 0) = sigmas.range_drift_m * sigmas.range_drift_m;
    v(1, 1) = kappa * kappa;
    return v;
  };
  c.topLeftCorner<2, 2>() = drift_test * variances(test) * drift_test.transpose() +
                            drift_ref * variances(ref) * drift_ref.transpose();
  return c;
}

Eigen::Matrix3d ScanNoise(const EngineOptions& o, const SegmentScan& test, const SegmentScan& ref,
                          std::span<const SegmentPair> pairs) {
  return ScanNoise({o.scan_angle_offset_sigma_steps, o.scan_heading_sigma_rad,
                    o.scan_range_drift_sigma_m},
                   test, ref, pairs);
}

Eigen::Matrix3d ScanNoise(const RelocalizationOptions& o, const SegmentScan& test,
                          const SegmentScan& ref, std::span<const SegmentPair> pairs) {
  return ScanNoise({o.scan_angle_offset_sigma_steps, o.scan_heading_sigma_rad,
                    o.scan_range_drift_sigma_m},
                   test, ref, pairs);
}

// The direction the segments of a match constrain least: the eigenvector of the smallest
// eigenvalue of sum w v_p v_p^T over the reference segments of its pairs (w = number of points),
// in the frame of `node`'s frame, with the ratio of the larger to the smaller eigenvalue.
std::pair<Eigen::Vector2d, double> LeastConstrained(const Node& node, const MatchHypothesis& h) {
  Eigen::Matrix2d normal = Eigen::Matrix2d::Zero();
  for (const SegmentPair& pair : h.pairs) {
    if (pair.ref < 0 || pair.ref >= node.scan.size()) continue;
    const LineSegment& l = node.scan.segments[pair.ref];
    normal += l.num_points * l.v2 * l.v2.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(normal);
  const Eigen::Vector2d lambda = solver.eigenvalues();  // ascending
  const double ratio = lambda(0) > 0.0 ? lambda(1) / lambda(0)
                                       : std::numeric_limits<double>::infinity();
  return {node.pose.rotation() * solver.eigenvectors().col(0), ratio};
}

// When the hypotheses within ambiguity_ratio of the best Q that differ from the chosen one only
// by translation (same rotation within distinct_rotation_rad) all lie on one line through it
// (across it by at most distinct_translation_m) that runs along `weak` (the direction the
// segments constrain least, within 20 degrees), the unit direction of that line.
std::optional<Eigen::Vector2d> AliasedAlongLine(const std::vector<PoseHypothesis>& candidates,
                                                const std::vector<size_t>& order, size_t chosen,
                                                const MatcherOptions& mo,
                                                const Eigen::Vector2d& weak) {
  const PoseHypothesis& c = candidates[chosen];
  const double best_q = candidates[order.front()].q;
  std::vector<Eigen::Vector2d> offsets;
  for (size_t i : order) {
    const PoseHypothesis& h = candidates[i];
    if (h.q < mo.ambiguity_ratio * best_q) break;
    if (i == chosen || h.frame != c.frame) continue;
    if (std::abs(NormalizeAngle(h.pose.phi() - c.pose.phi())) > mo.distinct_rotation_rad) continue;
    const Eigen::Vector2d d = h.pose.translation() - c.pose.translation();
    if (d.norm() > mo.distinct_translation_m) offsets.push_back(d);
  }
  if (offsets.empty()) return std::nullopt;
  const double max_angle_cos = std::cos(20.0 * 3.141592653589793 / 180.0);
  for (const Eigen::Vector2d& d : offsets) {
    if (std::abs(weak.dot(d)) < max_angle_cos * d.norm()) return std::nullopt;
    if (std::abs(weak.x() * d.y() - weak.y() * d.x()) > mo.distinct_translation_m) {
      return std::nullopt;
    }
  }
  return weak;
}

// A scalar size of a pose covariance: the translational variance plus the rotational one
// weighted as a displacement at 1 m, m^2.
double CovarianceSize(const Eigen::Matrix3d& c) { return c(0, 0) + c(1, 1) + c(2, 2); }

// Squared Mahalanobis distance of `pose` from the prediction, the angle wrapped.
double MahalanobisSquared(const Pose2& pose, const PoseWithCovariance& predicted) {
  const Eigen::Vector3d e(pose.x() - predicted.pose.x(), pose.y() - predicted.pose.y(),
                          NormalizeAngle(pose.phi() - predicted.pose.phi()));
  const Eigen::Matrix3d c = 0.5 * (predicted.covariance + predicted.covariance.transpose());
  return e.dot(c.ldlt().solve(e));
}

bool Distinct(const PoseHypothesis& a, const PoseHypothesis& b, const MatcherOptions& m) {
  if (a.frame != b.frame) return true;
  return (a.pose.translation() - b.pose.translation()).norm() > m.distinct_translation_m ||
         std::abs(NormalizeAngle(a.pose.phi() - b.pose.phi())) > m.distinct_rotation_rad;
}

// How much of its scene a match shares (EngineOptions::new_node_shared_fraction): the fraction of
// the segment length of `test` on segments paired in P_opt (5.6), and the same for `ref`; the
// smaller of the two, in [0, 1]. New walls in view lower the first, walls of the reference no
// longer seen the second. Lengths rather than counts, so that short clutter segments weigh little.
double SharedFraction(const SegmentScan& test, const SegmentScan& ref,
                      std::span<const SegmentPair> pairs) {
  double test_total = 0.0, ref_total = 0.0, test_paired = 0.0, ref_paired = 0.0;
  for (const LineSegment& l : test.segments) test_total += l.length_m();
  for (const LineSegment& l : ref.segments) ref_total += l.length_m();
  for (const SegmentPair& pair : pairs) {
    if (pair.ref < 0 || pair.ref >= ref.size() || pair.test < 0 || pair.test >= test.size()) {
      continue;
    }
    test_paired += test.segments[pair.test].length_m();
    ref_paired += ref.segments[pair.ref].length_m();
  }
  if (!(test_total > 0.0) || !(ref_total > 0.0)) return 0.0;
  return std::min({1.0, test_paired / test_total, ref_paired / ref_total});
}

// Indices into `refs`, the best place signature score against `scan` first (ties in index
// order, so that the order is deterministic); the first `keep` of them when 0 < keep < size.
std::vector<int> RankBySignature(const SegmentScan& scan, std::span<const SegmentScan* const> refs,
                                 const PlaceSignatureOptions& options, int keep) {
  const PlaceSignature test = ComputePlaceSignature(scan, options);
  std::vector<double> score(refs.size());
  for (size_t k = 0; k < refs.size(); ++k) {
    score[k] = PlaceSignatureScore(test, ComputePlaceSignature(*refs[k], options), options);
  }
  std::vector<int> order(refs.size());
  for (size_t k = 0; k < refs.size(); ++k) order[k] = static_cast<int>(k);
  const auto better = [&score](int a, int b) {
    return score[a] > score[b] || (score[a] == score[b] && a < b);
  };
  if (keep > 0 && keep < static_cast<int>(order.size())) {
    std::partial_sort(order.begin(), order.begin() + keep, order.end(), better);
    order.resize(keep);
  } else {
    std::sort(order.begin(), order.end(), better);
  }
  return order;
}

}  // namespace

namespace engine_internal {

PoseStatus ToPoseStatus(LocalizationStatus s) { return core::ToPoseStatus(s); }

Eigen::Matrix3d ScanNoise(const EngineOptions& o, const SegmentScan& test, const SegmentScan& ref,
                          std::span<const SegmentPair> pairs) {
  return core::ScanNoise(o, test, ref, pairs);
}

double MahalanobisSquared(const Pose2& pose, const PoseWithCovariance& predicted) {
  return core::MahalanobisSquared(pose, predicted);
}

}  // namespace engine_internal

EngineOptions EngineOptionsForSensor(const SensorInfo& sensor, EngineMode mode) {
  EngineOptions options;
  options.mode = mode;
  if (sensor.IsPanoramic()) return options;
  options.min_similarity = 0.2;
  options.recognition_similarity = 0.3;
  // No rejoining of other frames: with a 180 degree view a place is recognized without an
  // estimate too unreliably. Measured on the Radish logs (engine_real_logs_test): of the frame
  // switches by global relocalization after being lost, 7 of 12 (intel) and 3 of 4 (ACES) land
  // more than 0.5 m / 5 degrees from the truth, and rejoining at 0.7 adds 21 switches on intel
  // of which 4 are wrong, while it lowers the number of frames only from 240 to 216.
  options.rejoin_similarity = 1.0;
  // New nodes by the absolute similarity and 1.5 m, not by the shared fraction: on the Radish logs
  // a shared fraction of 0.5 to 0.7 gave fewer nodes but more coordinate systems (Freiburg 079:
  // 430 to 546 frames against 405).
  options.new_node_similarity = 0.4;
  options.new_node_shared_fraction = 0.0;
  options.new_node_distance_m = 1.5;
  options.matcher.localization.min_pairs = 3;
  options.motion_gate_chi2 = 11.344866730144373;  // 99 % of chi^2(3)
  options.motion_sigma_m = 0.4;
  options.motion_sigma_rad = 10.0 * std::numbers::pi / 180.0;
  // Intel without odometry: 3 recognitions after being lost, one of them 20 m off (a corridor's
  // twin) with a single verified candidate; with the check none is adopted (none was confident)
  // and the map's pairs within frames go from 238.8 cm / 14.2 degrees mean error to 88.7 cm /
  // 1.5 degrees (panoloc-eval map, before loop closure); ACES 50.3 -> 42.9 cm.
  options.verify_recognitions = true;
  return options;
}

absl::Status Validate(const EngineOptions& o) {
  if (absl::Status s = Validate(o.matcher); !s.ok()) return s;
  if (absl::Status s = Validate(o.verification); !s.ok()) return s;
  if (!(o.odometry_gate_chi2 >= 0.0) || !std::isfinite(o.odometry_gate_chi2) ||
      !(o.odometry_slip_chi2 >= 0.0) || !std::isfinite(o.odometry_slip_chi2)) {
    return absl::InvalidArgumentError(
        "odometry_gate_chi2 and odometry_slip_chi2 must be finite and >= 0");
  }
  if (o.max_references < 1) return absl::InvalidArgumentError("max_references must be >= 1");
  if (!(o.min_similarity > 0.0 && o.min_similarity <= 1.0)) {
    return absl::InvalidArgumentError("min_similarity must be in (0, 1]");
  }
  if (!(o.new_node_similarity >= 0.0 && o.new_node_similarity <= 1.0)) {
    return absl::InvalidArgumentError("new_node_similarity must be in [0, 1]");
  }
  if (!(o.new_node_shared_fraction >= 0.0 && o.new_node_shared_fraction <= 1.0)) {
    return absl::InvalidArgumentError("new_node_shared_fraction must be in [0, 1]");
  }
  if (!(o.new_node_distance_m > 0.0) || !std::isfinite(o.new_node_distance_m)) {
    return absl::InvalidArgumentError("new_node_distance_m must be finite and > 0");
  }
  if (!(o.motion_sigma_m > 0.0) || !(o.motion_sigma_rad > 0.0) || !std::isfinite(o.motion_sigma_m) ||
      !std::isfinite(o.motion_sigma_rad)) {
    return absl::InvalidArgumentError("motion sigmas must be finite and > 0");
  }
  if (!(o.recognition_similarity > 0.0 && o.recognition_similarity <= 1.0)) {
    return absl::InvalidArgumentError("recognition_similarity must be in (0, 1]");
  }
  if (!(o.rejoin_similarity > 0.0 && o.rejoin_similarity <= 1.0)) {
    return absl::InvalidArgumentError("rejoin_similarity must be in (0, 1]");
  }
  if (o.rejoin_candidates < 0) return absl::InvalidArgumentError("rejoin_candidates must be >= 0");
  if (!(o.max_frame_sigma_m > 0.0)) {
    return absl::InvalidArgumentError("max_frame_sigma_m must be > 0");
  }
  if (o.min_segments_for_node < 2) {
    return absl::InvalidArgumentError("min_segments_for_node must be >= 2");
  }
  if (!(o.motion_gate_chi2 >= 0.0) || !std::isfinite(o.motion_gate_chi2)) {
    return absl::InvalidArgumentError("motion_gate_chi2 must be finite and >= 0");
  }
  if (!(o.max_track_turn_rad > 0.0) || std::isnan(o.max_track_turn_rad)) {
    return absl::InvalidArgumentError("max_track_turn_rad must be > 0");
  }
  if (o.num_alternatives < 0) return absl::InvalidArgumentError("num_alternatives must be >= 0");
  if (!(o.scan_angle_offset_sigma_steps >= 0.0) ||
      !std::isfinite(o.scan_angle_offset_sigma_steps) ||
      !(o.scan_heading_sigma_rad >= 0.0) || !(o.scan_range_drift_sigma_m >= 0.0) ||
      !std::isfinite(o.scan_heading_sigma_rad) || !std::isfinite(o.scan_range_drift_sigma_m)) {
    return absl::InvalidArgumentError("scan sigmas must be finite and >= 0");
  }
  if (!(o.equal_match_ratio > 0.0 && o.equal_match_ratio <= 1.0)) {
    return absl::InvalidArgumentError("equal_match_ratio must be in (0, 1]");
  }
  if (!(o.odometry_translation_error >= 0.0) || !(o.odometry_rotation_error >= 0.0) ||
      !(o.odometry_rotation_error_rad_per_m >= 0.0) || !(o.odometry_min_sigma_m > 0.0) ||
      !(o.odometry_min_sigma_rad > 0.0) || !std::isfinite(o.odometry_translation_error) ||
      !std::isfinite(o.odometry_rotation_error) ||
      !std::isfinite(o.odometry_rotation_error_rad_per_m) || !std::isfinite(o.odometry_min_sigma_m) ||
      !std::isfinite(o.odometry_min_sigma_rad)) {
    return absl::InvalidArgumentError(
        "odometry error fractions must be finite and >= 0, the minimum sigmas finite and > 0");
  }
  switch (o.mode) {
    case EngineMode::kChained:
    case EngineMode::kBestMatch:
    case EngineMode::kMapping:
    case EngineMode::kLocalizeOnly:
      return absl::OkStatus();
  }
  return absl::InvalidArgumentError("unknown engine mode");
}

absl::Status Validate(const RelocalizationOptions& o) {
  if (absl::Status s = Validate(o.matcher); !s.ok()) return s;
  if (o.max_hypotheses < 1) return absl::InvalidArgumentError("max_hypotheses must be >= 1");
  if (!(o.min_similarity >= 0.0 && o.min_similarity <= 1.0)) {
    return absl::InvalidArgumentError("min_similarity must be in [0, 1]");
  }
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError("ambiguity_ratio must be in (0, 1]");
  }
  if (!(o.scan_angle_offset_sigma_steps >= 0.0) ||
      !std::isfinite(o.scan_angle_offset_sigma_steps) || !(o.scan_heading_sigma_rad >= 0.0) ||
      !(o.scan_range_drift_sigma_m >= 0.0) || !std::isfinite(o.scan_heading_sigma_rad) ||
      !std::isfinite(o.scan_range_drift_sigma_m)) {
    return absl::InvalidArgumentError("scan sigmas must be finite and >= 0");
  }
  if (o.max_candidates < 0) return absl::InvalidArgumentError("max_candidates must be >= 0");
  if (absl::Status s = Validate(o.signature); !s.ok()) return s;
  return absl::OkStatus();
}

const char* PoseStatusName(PoseStatus status) {
  switch (status) {
    case PoseStatus::kComplete:
      return "COMPLETE";
    case PoseStatus::kPartial:
      return "PARTIAL";
    case PoseStatus::kLost:
      return "LOST";
    case PoseStatus::kPredicted:
      return "PREDICTED";
    case PoseStatus::kAmbiguous:
      return "AMBIGUOUS";
  }
  return "UNKNOWN";
}

std::string PoseEstimate::DebugString() const {
  return absl::StrFormat(
      "PoseEstimate{%s, frame=%d, node=%d, X=%s, s=[%.4f m, %.4f m, %.3f deg], Q=%.3f%s, %d alt}",
      PoseStatusName(status), frame, node, pose.DebugString(),
      std::sqrt(std::max(0.0, covariance(0, 0))), std::sqrt(std::max(0.0, covariance(1, 1))),
      std::sqrt(std::max(0.0, covariance(2, 2))) * 180.0 / 3.141592653589793, q,
      ambiguous ? ", ambiguous" : "", alternatives.size());
}

absl::StatusOr<Engine> Engine::Create(const EngineOptions& options, GraphMap map) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  Engine engine(options, std::move(map));
  engine.last_node_ = engine.map_.LastNode();
  return engine;
}

std::optional<PoseWithCovariance> Engine::OdometryDelta(const std::optional<Pose2>& odometry) const {
  if (!options_.use_odometry || !odometry.has_value() || !last_odometry_.has_value()) {
    return std::nullopt;
  }
  const Pose2 delta = last_odometry_->inverse() * *odometry;
  const double distance = delta.translation().norm();
  const double s_t = options_.odometry_min_sigma_m + options_.odometry_translation_error * distance;
  const double s_r = options_.odometry_min_sigma_rad +
                     options_.odometry_rotation_error * std::abs(delta.phi()) +
                     options_.odometry_rotation_error_rad_per_m * distance;
  return PoseWithCovariance{delta,
                            Eigen::Vector3d(s_t * s_t, s_t * s_t, s_r * s_r).asDiagonal()};
}

std::optional<PoseWithCovariance> Engine::Predict(const std::optional<Pose2>& odometry) const {
  if (!have_pose_) return std::nullopt;
  const std::optional<PoseWithCovariance> delta = OdometryDelta(odometry);
  if (!delta.has_value()) return std::nullopt;
  return Concatenate(pose_, *delta);  // (6.28)-(6.30)
}

std::vector<NodeId> Engine::SelectReferences(
    const std::optional<PoseWithCovariance>& predicted) const {
  if (have_pose_) {
    const Eigen::Vector2d at =
        predicted.has_value() ? predicted->pose.translation() : pose_.pose.translation();
    absl::StatusOr<std::vector<NodeId>> near =
        map_.NearestNodes(frame_, at, options_.max_references);
    if (near.ok() && !near->empty()) return *std::move(near);
  }
  std::vector<NodeId> ids = map_.NodeIds();
  if (options_.mode == EngineMode::kBestMatch) {
    // The T most recent recordings (7.2.1).
    const size_t t = static_cast<size_t>(options_.max_references);
    if (ids.size() > t) ids.erase(ids.begin(), ids.end() - t);
  }
  // kMapping and kLocalizeOnly without an estimate: global relocalization over all nodes.
  return ids;
}

absl::StatusOr<NodeId> Engine::AddNodeHere(const SegmentScan& scan, const std::optional<Scan>& raw,
                                           bool new_frame, PoseEstimate& estimate) {
  Node node;
  node.scan = scan;
  node.stamp_s = scan.stamp_s;
  if (options_.keep_raw_scans) node.raw_scan = raw;
  absl::StatusOr<NodeId> id;
  if (new_frame) {
    id = map_.AddInitialNode(std::move(node));
    if (!id.ok()) return id.status();
    frame_ = map_.FindNode(*id)->frame;
    estimate.new_frame = frame_;
    pose_ = PoseWithCovariance{};
  } else {
    node.frame = frame_;
    node.pose = pose_.pose;
    node.covariance = 0.5 * (pose_.covariance + pose_.covariance.transpose());
    id = map_.AddNode(std::move(node));
    if (!id.ok()) return id.status();
  }
  estimate.new_node = *id;
  return id;
}

absl::Status Engine::Link(NodeId from, NodeId to, bool topological, PoseEstimate& estimate) {
  if (from == kNoNode || to == kNoNode || from == to || map_.HasEdge(from, to)) {
    return absl::OkStatus();
  }
  Edge edge{from, to, {}};
  const Node* a = map_.FindNode(from);
  const Node* b = map_.FindNode(to);
  if (topological || a->frame != b->frame) {
    // Between frames only a bearing and a directive can be given (6.4.1): the heading the robot
    // left with, and to follow the corridor when complete localization was lost on the way.
    edge.attributes.kind = EdgeKind::kTopological;
    edge.attributes.bearing_rad = a->pose.phi();
    edge.attributes.directive =
        lost_complete_ ? TopologicalDirective::kFollowCorridor : TopologicalDirective::kGoStraight;
  }
  if (absl::Status s = map_.AddEdge(edge); !s.ok()) return s;
  estimate.new_edges.emplace_back(from, to);
  return absl::OkStatus();
}

std::optional<PoseHypothesis> Engine::Rejoin(const SegmentScan& scan, FrameId skip_frame,
                                             const std::vector<NodeId>& tried,
                                             bool older_only) const {
  if (options_.rejoin_similarity >= 1.0) return std::nullopt;  // off
  std::vector<NodeId> ids;
  std::vector<const SegmentScan*> ref_scans;
  for (NodeId id : map_.NodeIds()) {
    const Node& node = *map_.FindNode(id);
    if (node.frame == skip_frame || (older_only && node.frame >= frame_) ||
        std::find(tried.begin(), tried.end(), id) != tried.end()) {
      continue;
    }
    ids.push_back(id);
    ref_scans.push_back(&node.scan);
  }
  if (ids.empty()) return std::nullopt;
  if (options_.rejoin_candidates > 0 && static_cast<int>(ids.size()) > options_.rejoin_candidates) {
    // The likeliest places by their signature, best first.
    std::vector<NodeId> kept_ids;
    std::vector<const SegmentScan*> kept_scans;
    for (int k : RankBySignature(scan, ref_scans, {}, options_.rejoin_candidates)) {
      kept_ids.push_back(ids[k]);
      kept_scans.push_back(ref_scans[k]);
    }
    ids = std::move(kept_ids);
    ref_scans = std::move(kept_scans);
  }
  const MatcherOptions& mo = options_.matcher;
  std::vector<PoseHypothesis> found;
  for (const RankedMatch& r : MatchAgainstReferences(scan, ref_scans, mo)) {
    const Node& node = *map_.FindNode(ids[r.ref_index]);
    for (const MatchHypothesis& h : r.result.hypotheses) {
      PoseHypothesis p =
          MakeHypothesis(node, scan, h, ScanNoise(options_, scan, node.scan, h.pairs));
      if (p.status != LocalizationStatus::kFailed) found.push_back(p);
    }
  }
  if (found.empty()) return std::nullopt;
  std::stable_sort(found.begin(), found.end(),
                   [](const PoseHypothesis& a, const PoseHypothesis& b) { return a.q > b.q; });
  const PoseHypothesis& best = found.front();
  if (best.status != LocalizationStatus::kComplete ||
      best.similarity < options_.rejoin_similarity) {
    return std::nullopt;
  }
  // A near-equal match at another place (5.1.2) makes the recognition unsafe: without a common
  // frame there is no estimate to decide between them.
  for (size_t i = 1; i < found.size() && found[i].q >= mo.ambiguity_ratio * best.q; ++i) {
    if (Distinct(found[i], best, mo)) return std::nullopt;
  }
  return best;
}

absl::Status Engine::AdoptRejoined(const SegmentScan& scan, const std::optional<Scan>& raw,
                                   const PoseHypothesis& place,
                                   const std::optional<PoseWithCovariance>& here,
                                   PoseEstimate& estimate) {
  const NodeId previous = last_node_;
  const bool measured = here.has_value() && previous != kNoNode &&
                        map_.FindNode(previous)->frame == frame_ && place.frame != frame_;
  frame_ = place.frame;
  pose_ = {place.pose, place.covariance};
  have_pose_ = true;
  last_status_ = PoseStatus::kComplete;
  // The edge from the previous node crosses frames (or the stretch without complete
  // localization): topological, with the directive of Link, and the way measured when known.
  if (absl::Status s = measured ? LinkAcrossFrames(previous, *here, place.node, pose_, estimate)
                                : Link(previous, place.node, /*topological=*/true, estimate);
      !s.ok()) {
    return s;
  }
  lost_complete_ = false;
  last_node_ = place.node;
  TakePose(place, estimate);  // complete: Rejoin returns complete matches only
  estimate.ambiguous = false;
  if (place.similarity < options_.new_node_similarity) {
    // Recognized, but the view has changed enough for a node of its own.
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
    if (!id.ok()) return id.status();
    if (absl::Status s = Link(place.node, *id, false, estimate); !s.ok()) return s;
    last_node_ = *id;
  }
  return absl::OkStatus();
}

absl::StatusOr<PoseEstimate> Engine::Process(const SegmentScan& scan,
                                             const std::optional<Scan>& raw,
                                             const std::optional<Pose2>& odometry) {
  const std::optional<PoseWithCovariance> predicted = Predict(odometry);
  const std::optional<PoseWithCovariance> odometry_delta = OdometryDelta(odometry);
  if (odometry.has_value()) last_odometry_ = odometry;
  if (options_.mode == EngineMode::kChained) return ProcessChained(scan, odometry_delta);
  PointIndex index = options_.verify && !scan.points.empty()
                         ? PointIndex(scan.points, options_.verification.points)
                         : PointIndex();
  const bool had_pose = have_pose_ && last_status_ != PoseStatus::kLost;
  const FrameId previous_frame = frame_;
  const Pose2 previous_pose = pose_.pose;
  absl::StatusOr<PoseEstimate> estimate =
      ProcessWithMap(scan, raw, predicted, odometry_delta, index);
  previous_scan_ = scan;
  previous_index_ = std::move(index);
  // The motion model of the tracker (TrackFromPreviousScan): the last displacement, when the
  // scan continued the previous one's frame.
  if (estimate.ok() && had_pose && estimate->frame == previous_frame &&
      (estimate->status == PoseStatus::kComplete || estimate->status == PoseStatus::kPartial)) {
    last_motion_ = Pose2::Between(previous_pose, estimate->pose);
  } else {
    last_motion_.reset();
  }
  return estimate;
}

bool Engine::RecognitionConfirmed(const SegmentScan& scan, const PoseHypothesis& best) const {
  const VerifiedRelocalizationResult check =
      RelocalizeVerified(scan, map_, VerifiedRelocalizationOptionsForSensor(scan.sensor));
  return check.confident && !check.hypotheses.empty() &&
         !Distinct(check.hypotheses.front().hypothesis, best, options_.matcher);
}

std::optional<PoseWithCovariance> Engine::MotionGate(
    const std::optional<PoseWithCovariance>& predicted) const {
  if (!have_pose_ || !(options_.motion_gate_chi2 > 0.0)) return std::nullopt;
  if (predicted.has_value()) return predicted;
  // The last pose with an unknown motion's sigmas on top. (Centred on the last displacement, a
  // constant velocity, and applied to the tracker too, it cost more correct steps than it
  // saved on the thinned Radish keyframes: ACES MAPPING 55 % against 62 % with the tracker's
  // own turn limit, max_track_turn_rad.)
  PoseWithCovariance gate = pose_;
  const double s_t = options_.motion_sigma_m, s_r = options_.motion_sigma_rad;
  gate.covariance += Eigen::Vector3d(s_t * s_t, s_t * s_t, s_r * s_r).asDiagonal();
  return gate;
}

std::optional<PoseEstimate> Engine::StepFromPreviousScan(
    const SegmentScan& scan, const std::optional<PoseWithCovariance>& odometry,
    const PointIndex& index) const {
  if (!options_.track_between_references || options_.mode == EngineMode::kLocalizeOnly ||
      !have_pose_ || index.empty() || previous_index_.empty() || !previous_scan_.has_value()) {
    return std::nullopt;
  }
  PoseEstimate step = VerifiedStep(scan, *previous_scan_, index, previous_index_, odometry);
  if (step.ambiguous ||
      (step.status != PoseStatus::kComplete && step.status != PoseStatus::kPartial)) {
    return std::nullopt;
  }
  if (!odometry.has_value()) {
    // Without odometry nothing gated the step: a turn beyond max_track_turn_rad from the motion
    // model's (the last displacement's, or none) is the twin of a corridor seen from its other
    // end (a 180 degree view), not a motion.
    const double expected = last_motion_.has_value() ? last_motion_->phi() : 0.0;
    if (std::abs(NormalizeAngle(step.pose.phi() - expected)) > options_.max_track_turn_rad) {
      return std::nullopt;
    }
  }
  return step;
}

absl::StatusOr<bool> Engine::TrackFromPreviousScan(const SegmentScan& scan,
                                                   const std::optional<Scan>& raw,
                                                   const std::optional<PoseEstimate>& tracked,
                                                   PoseEstimate& estimate) {
  if (!tracked.has_value()) return false;
  const PoseEstimate& step = *tracked;
  const PoseWithCovariance moved = Concatenate(pose_, {step.pose, step.covariance});  // (6.28)
  if (step.status == PoseStatus::kComplete &&
      MaxTranslationSigma(moved.covariance) > options_.max_frame_sigma_m) {
    return false;  // beyond the frame's catchment area: the caller's new frame or rejoin
  }
  pose_ = moved;
  estimate.status = step.status;
  estimate.frame = frame_;
  estimate.pose = pose_.pose;
  estimate.covariance = pose_.covariance;
  estimate.q = step.q;
  last_status_ = step.status;
  if (step.status == PoseStatus::kPartial) {
    estimate.degenerate_direction = pose_.pose.rotation() * step.degenerate_direction;
    if (options_.mode == EngineMode::kMapping) lost_complete_ = true;
    return true;  // no node from a partial localization
  }
  if (scan.size() >= options_.min_segments_for_node) {
    const NodeId previous = last_node_;
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
    if (!id.ok()) return id.status();
    if (absl::Status s = Link(previous, *id, false, estimate); !s.ok()) return s;
    last_node_ = *id;
    estimate.node = *id;
  }
  if (options_.mode == EngineMode::kMapping) lost_complete_ = false;
  return true;
}

absl::StatusOr<PoseEstimate> Engine::ProcessWithMap(
    const SegmentScan& scan, const std::optional<Scan>& raw,
    const std::optional<PoseWithCovariance>& predicted,
    const std::optional<PoseWithCovariance>& odometry_delta, const PointIndex& index) {
  PoseEstimate estimate;
  const MatcherOptions& mo = options_.matcher;

  const bool can_add =
      options_.mode == EngineMode::kBestMatch || options_.mode == EngineMode::kMapping;
  const bool node_worthy = scan.size() >= options_.min_segments_for_node;
  if (map_.empty()) {
    if (!can_add || !node_worthy) return estimate;  // kLost
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
    if (!id.ok()) return id.status();
    have_pose_ = true;
    last_node_ = *id;
    estimate.status = PoseStatus::kComplete;
    estimate.frame = frame_;
    estimate.node = *id;
    return estimate;
  }

  // Match against the references (5.18, 5.28) and collect every usable hypothesis.
  const std::vector<NodeId> refs = SelectReferences(predicted);
  std::vector<const SegmentScan*> ref_scans;
  ref_scans.reserve(refs.size());
  for (NodeId id : refs) ref_scans.push_back(&map_.FindNode(id)->scan);
  const std::vector<RankedMatch> ranked = MatchAgainstReferences(scan, ref_scans, mo);
  std::vector<PoseHypothesis> candidates;
  std::vector<const MatchHypothesis*> sources;
  std::vector<bool> ambiguous;
  const std::optional<PoseWithCovariance> gate = MotionGate(predicted);
  for (const RankedMatch& r : ranked) {
    const Node& node = *map_.FindNode(refs[r.ref_index]);
    for (const MatchHypothesis& h : r.result.hypotheses) {
      PoseHypothesis p =
          MakeHypothesis(node, scan, h, ScanNoise(options_, scan, node.scan, h.pairs));
      if (p.status == LocalizationStatus::kFailed || p.similarity < options_.min_similarity) {
        continue;
      }
      if (gate.has_value() && (p.frame != frame_ || MahalanobisSquared(p.pose, *gate) >
                                                         options_.motion_gate_chi2)) {
        continue;
      }
      candidates.push_back(p);
      sources.push_back(&h);
      ambiguous.push_back(r.result.ambiguous);
    }
  }
  const bool verified = VerifyCandidates(scan, candidates, sources, ambiguous);
  std::vector<size_t> order(candidates.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return candidates[a].q > candidates[b].q; });

  if (!order.empty() && !have_pose_ && options_.mode == EngineMode::kMapping &&
      options_.verify_recognitions && !RecognitionConfirmed(scan, candidates[order.front()])) {
    order.clear();  // unrecognized
  }
  if (order.empty()) {
    absl::StatusOr<bool> carried = TrackFromPreviousScan(
        scan, raw, StepFromPreviousScan(scan, odometry_delta, index), estimate);
    if (!carried.ok()) return carried.status();
    if (*carried) return estimate;
    // The scan's pose in the current frame as the odometry has it, when it is given (the motion
    // model's guess is not a measurement: neither a bridge nor a link is made from it).
    std::optional<PoseWithCovariance> here;
    if (have_pose_ && odometry_delta.has_value()) here = Concatenate(pose_, *odometry_delta);
    if (here.has_value() && MaxTranslationSigma(here->covariance) <= options_.max_frame_sigma_m) {
      // The odometry bridges the scan (issue: a failed match neither freezes the pose nor opens
      // a frame); its error model grows the covariance.
      pose_ = *here;
      estimate.status = PoseStatus::kPredicted;
      estimate.frame = frame_;
      estimate.pose = pose_.pose;
      estimate.covariance = pose_.covariance;
      last_status_ = PoseStatus::kPredicted;
      return estimate;
    }
    estimate.status = PoseStatus::kLost;
    if (have_pose_) {
      estimate.frame = frame_;
      estimate.pose = pose_.pose;
      estimate.covariance = pose_.covariance;
    }
    if (options_.mode == EngineMode::kMapping && node_worthy) {
      // Not among the current frame's references; perhaps elsewhere in the map (6.4.2, case 1).
      // Without an estimate every node was a reference already.
      if (have_pose_) {
        if (const std::optional<PoseHypothesis> place = Rejoin(scan, kNoFrame, refs)) {
          if (absl::Status s = AdoptRejoined(scan, raw, *place, here, estimate); !s.ok()) {
            return s;
          }
          return estimate;
        }
      }
      // An unrecognized place: a new initial node and coordinate system (6.4.2, case 2), linked
      // to the previous node, with the way the odometry measured when it did.
      const NodeId previous = last_node_;
      const bool measured =
          here.has_value() && previous != kNoNode && map_.FindNode(previous)->frame == frame_;
      absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
      if (!id.ok()) return id.status();
      if (absl::Status s = measured ? LinkAcrossFrames(previous, *here, *id, {}, estimate)
                                    : Link(previous, *id, /*topological=*/true, estimate);
          !s.ok()) {
        return s;
      }
      last_node_ = *id;
      have_pose_ = true;
      lost_complete_ = false;
      estimate.status = PoseStatus::kComplete;
      estimate.frame = frame_;
      estimate.node = *id;
      estimate.pose = Pose2();
      estimate.covariance.setZero();
      return estimate;
    }
    if (options_.mode == EngineMode::kMapping) lost_complete_ = true;
    have_pose_ = false;  // the next scan searches more widely
    last_status_ = PoseStatus::kLost;
    return estimate;
  }

  // The best hypothesis. The result is ambiguous when a near-equal one (within ambiguity_ratio
  // of the best Q, from any reference) lies at a different place. With an estimate at hand the
  // ambiguity is resolved by nearness to it (5.1.2): among the near-equal ones in the current
  // frame the closest to the odometry's prediction (Mahalanobis) or, without odometry, to the
  // last pose wins.
  size_t chosen = order.front();
  // Verified candidates are ambiguous by the near-equal ones left after verification alone
  // (below): the DP's flag counted hypotheses the points have ruled out.
  bool is_ambiguous = !verified && ambiguous[chosen];
  for (size_t i : order) {
    if (candidates[i].q < mo.ambiguity_ratio * candidates[order.front()].q) break;
    if (Distinct(candidates[i], candidates[order.front()], mo)) is_ambiguous = true;
  }
  if (have_pose_ && is_ambiguous) {
    PoseWithCovariance unknown_motion = pose_;
    unknown_motion.covariance += Eigen::Vector3d(options_.motion_sigma_m * options_.motion_sigma_m,
                                                 options_.motion_sigma_m * options_.motion_sigma_m,
                                                 options_.motion_sigma_rad * options_.motion_sigma_rad)
                                     .asDiagonal();
    double best_distance = std::numeric_limits<double>::infinity();
    for (size_t i : order) {
      if (candidates[i].q < mo.ambiguity_ratio * candidates[order.front()].q) break;
      if (candidates[i].frame != frame_) continue;
      const double d = MahalanobisSquared(candidates[i].pose, predicted.value_or(unknown_motion));
      if (d < best_distance) {
        best_distance = d;
        chosen = i;
      }
    }
  }
  {
    // Among the equally good matches of the same place, the shortest chain (7.2.2).
    const PoseHypothesis& best = candidates[chosen];
    const bool best_complete = best.status == LocalizationStatus::kComplete;
    double smallest = CovarianceSize(best.covariance);
    size_t shortest = chosen;
    for (size_t i : order) {
      const PoseHypothesis& h = candidates[i];
      if (h.q < options_.equal_match_ratio * best.q) break;
      if (h.frame != best.frame || Distinct(h, best, mo)) continue;
      if (best_complete && h.status != LocalizationStatus::kComplete) continue;
      const double size = CovarianceSize(h.covariance);
      if (size < smallest) {
        smallest = size;
        shortest = i;
      }
    }
    chosen = shortest;
  }
  const PoseHypothesis& c = candidates[chosen];
  TakePose(c, estimate);
  estimate.ambiguous = is_ambiguous;
  for (size_t i : order) {
    if (i == chosen) continue;
    if (static_cast<int>(estimate.alternatives.size()) >= options_.num_alternatives) break;
    estimate.alternatives.push_back(candidates[i]);
  }
  if (estimate.status == PoseStatus::kPartial) {
    const Node& node = *map_.FindNode(c.node);
    const Eigen::Vector2d v2 = sources[chosen]->relative.well_determined_direction;
    estimate.degenerate_direction = node.pose.rotation() * Eigen::Vector2d(-v2.y(), v2.x());
  } else if (const auto [weak, ratio] = LeastConstrained(*map_.FindNode(c.node), *sources[chosen]);
             ratio >= 2.0) {
    const std::optional<Eigen::Vector2d> along =
        AliasedAlongLine(candidates, order, chosen, mo, weak);
    if (along.has_value()) {
      // Equally good hypotheses strung along one line (a corridor, 7.4): the direction across
      // and the rotation are bound, the position along the line is not. Only partial
      // localization is possible (6.2.2), whatever the covariance of each hypothesis says.
      estimate.status = PoseStatus::kPartial;
      estimate.degenerate_direction = *along;
      estimate.covariance.topLeftCorner<2, 2>() +=
          kUnknownTranslationVariance * *along * along->transpose();
    }
  }
  if (estimate.status == PoseStatus::kPartial && predicted.has_value() &&
      options_.fuse_odometry && c.frame == frame_) {
    // A partial localization leaves the pose along its degenerate direction undetermined
    // (6.2.2; the relative localization puts it at the reference node's own position along a
    // corridor): the odometry's prediction keeps it there, fused by information as in CHAINED.
    // Without it, a robot driving down the ACES corridors was held at one node for 9 m and the
    // link into the next frame measured -0.2 m for 9.3 m (raw odometry, all-pairs mean after
    // loop closure 240 -> 55.6 cm; CSAIL 155 -> 45.1 cm).
    const PoseWithCovariance fused =
        engine_internal::FuseStep({estimate.pose, estimate.covariance}, *predicted);
    estimate.pose = fused.pose;
    estimate.covariance = fused.covariance;
  }
  pose_ = {estimate.pose, estimate.covariance};
  frame_ = c.frame;
  have_pose_ = true;
  last_status_ = estimate.status;

  if (estimate.status == PoseStatus::kPartial) {
    if (options_.mode == EngineMode::kMapping) lost_complete_ = true;
    return estimate;  // no node is made from a partial localization
  }
  if (options_.mode == EngineMode::kBestMatch && node_worthy) {
    // Every completely localized scan is recorded (7.2.1).
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
    if (!id.ok()) return id.status();
    last_node_ = *id;
  } else if (options_.mode == EngineMode::kMapping) {
    if (MaxTranslationSigma(c.covariance) > options_.max_frame_sigma_m ||
        (lost_complete_ && c.similarity < options_.recognition_similarity)) {
      // Complete again, but with the uncertainty accumulated outside the frame's catchment area
      // (the corridor of 7.4): complete localization is re-established in another frame, one
      // that already maps this place if there is one, else a new one.
      const std::optional<PoseHypothesis> place =
          node_worthy ? Rejoin(scan, frame_, {}) : std::nullopt;
      const PoseWithCovariance here = pose_;
      if (place.has_value()) {
        if (absl::Status s = AdoptRejoined(scan, raw, *place, here, estimate); !s.ok()) return s;
        return estimate;
      }
      if (node_worthy) {
        const NodeId previous = last_node_;
        const bool measured = previous != kNoNode && map_.FindNode(previous)->frame == frame_;
        absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
        if (!id.ok()) return id.status();
        if (absl::Status s = measured ? LinkAcrossFrames(previous, here, *id, {}, estimate)
                                      : Link(previous, *id, true, estimate);
            !s.ok()) {
          return s;
        }
        last_node_ = *id;
        estimate.frame = frame_;
        estimate.node = *id;
        estimate.pose = Pose2();
        estimate.covariance.setZero();
      }
    } else {
      // A recognized place (6.4.2, case 1): an edge from the previous node if there is none.
      if (absl::Status s = Link(last_node_, c.node, false, estimate); !s.ok()) return s;
      last_node_ = c.node;
      // Variable refinement (6.4.2 with figure 6.5): a new node where the scene has changed, i.e.
      // no node of the frame shares enough of it with the current scan, or where the nearest
      // node is far.
      absl::StatusOr<std::vector<NodeId>> nearest =
          map_.NearestNodes(frame_, c.pose.translation(), 1);
      const double distance =
          nearest.ok() && !nearest->empty()
              ? (map_.FindNode(nearest->front())->pose.translation() - c.pose.translation()).norm()
              : std::numeric_limits<double>::infinity();
      double shared = 0.0;
      for (size_t i : order) {
        const PoseHypothesis& h = candidates[i];
        if (h.frame != frame_ || h.status != LocalizationStatus::kComplete) continue;
        shared =
            std::max(shared, SharedFraction(scan, map_.FindNode(h.node)->scan, sources[i]->pairs));
      }
      if (node_worthy && (shared < options_.new_node_shared_fraction ||
                          c.similarity < options_.new_node_similarity ||
                          distance > options_.new_node_distance_m)) {
        // A node is due here; if another frame already maps this place (a frame opened after a
        // corridor leads back into mapped rooms), continue there instead.
        // Only older frames, so that two frames mapping the same rooms do not take turns.
        if (const std::optional<PoseHypothesis> place =
                Rejoin(scan, frame_, {}, /*older_only=*/true)) {
          if (absl::Status s = AdoptRejoined(scan, raw, *place, pose_, estimate); !s.ok()) {
            return s;
          }
          return estimate;
        }
        absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
        if (!id.ok()) return id.status();
        if (absl::Status s = Link(c.node, *id, false, estimate); !s.ok()) return s;
        last_node_ = *id;
      }
    }
    lost_complete_ = false;
  }
  return estimate;
}

RelocalizationResult Relocalize(const SegmentScan& scan, const GraphMap& map,
                                const RelocalizationOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid RelocalizationOptions");
  const std::vector<NodeId> ids = map.NodeIds();
  RelocalizationResult result;
  result.map_nodes = static_cast<int>(ids.size());
  // The nodes to match, as indices into `ids`, in the order they are searched.
  std::vector<int> order(ids.size());
  for (size_t k = 0; k < ids.size(); ++k) order[k] = static_cast<int>(k);
  const bool preselect =
      options.max_candidates > 0 && options.max_candidates < static_cast<int>(ids.size());
  if (options.order_by_signature || preselect) {
    std::vector<const SegmentScan*> all(ids.size());
    for (size_t k = 0; k < ids.size(); ++k) all[k] = &map.FindNode(ids[k])->scan;
    order = RankBySignature(scan, all, options.signature, preselect ? options.max_candidates : 0);
    // Searched best first, or in node order when only the selection is wanted.
    if (!options.order_by_signature) std::sort(order.begin(), order.end());
  }
  std::vector<const SegmentScan*> refs;
  refs.reserve(order.size());
  for (int k : order) refs.push_back(&map.FindNode(ids[k])->scan);
  result.nodes_matched = static_cast<int>(refs.size());
  std::vector<RankedMatch> ranked = MatchAgainstReferences(scan, refs, options.matcher);
  // Back to node order: MatchAgainstReferences ranks by Q_max with ties in input order; ranking
  // with ties in node order makes the result that of the search in node order. A reference cut
  // short by the shared floor (not complete) has lost locks depending on what was searched
  // before it, so its hypotheses (all below min_hypothesis_ratio times the best Q_max) would
  // make the result depend on the order: they are dropped.
  for (RankedMatch& r : ranked) r.ref_index = order[r.ref_index];
  std::erase_if(ranked, [](const RankedMatch& r) { return !r.complete; });
  std::stable_sort(ranked.begin(), ranked.end(), [](const RankedMatch& a, const RankedMatch& b) {
    return a.q_max() > b.q_max() || (a.q_max() == b.q_max() && a.ref_index < b.ref_index);
  });
  for (const RankedMatch& r : ranked) {
    const Node& node = *map.FindNode(ids[r.ref_index]);
    for (const MatchHypothesis& h : r.result.hypotheses) {
      // The same per-scan sensor terms as Engine::Process, so that a relocalized pose is as
      // honest as a tracked one (6.28)-(6.30).
      PoseHypothesis p =
          MakeHypothesis(node, scan, h, ScanNoise(options, scan, node.scan, h.pairs));
      if (p.status == LocalizationStatus::kFailed || p.similarity < options.min_similarity) {
        continue;
      }
      result.hypotheses.push_back(p);
    }
  }
  std::stable_sort(result.hypotheses.begin(), result.hypotheses.end(),
                   [](const PoseHypothesis& a, const PoseHypothesis& b) { return a.q > b.q; });
  if (!result.hypotheses.empty()) {
    const PoseHypothesis& best = result.hypotheses.front();
    for (size_t i = 1; i < result.hypotheses.size(); ++i) {
      const PoseHypothesis& h = result.hypotheses[i];
      if (h.q < options.ambiguity_ratio * best.q) break;
      if (Distinct(best, h, options.matcher)) {
        result.ambiguous = true;
        break;
      }
    }
  }
  if (static_cast<int>(result.hypotheses.size()) > options.max_hypotheses) {
    result.hypotheses.resize(options.max_hypotheses);
  }
  return result;
}

}  // namespace panoloc::core

#include "core/verified_match.h"

#include <algorithm>
#include <cmath>
#include <tuple>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

namespace panoloc::core {
namespace {

bool Near(const Pose2& a, const Pose2& b, double translation_m, double rotation_rad) {
  return (a.translation() - b.translation()).norm() <= translation_m &&
         std::abs(NormalizeAngle(a.phi() - b.phi())) <= rotation_rad;
}

double Mahalanobis2(const Pose2& pose, const MotionPrior& prior) {
  const Eigen::Vector3d e(pose.x() - prior.T_ref_test.x(), pose.y() - prior.T_ref_test.y(),
                          NormalizeAngle(pose.phi() - prior.T_ref_test.phi()));
  const Eigen::Matrix3d c = 0.5 * (prior.covariance + prior.covariance.transpose());
  return e.dot(c.ldlt().solve(e));
}

// When the segments cannot localize the pose (too few pairs), the point residuals can: the
// inverse of their information, inflated for the correlation of neighbouring residuals on one
// surface (a factor of 4 in variance: the information counts every point of a wall as an
// independent measurement, while the errors that matter, range bias and the wall's own
// roughness, are common to runs of them), and classified with the thresholds of 6.2.2.
RelativePose FromPointInformation(const PointMatchResult& evidence,
                                  const RelativeLocalizationOptions& localization) {
  constexpr double kCorrelationInflation = 4.0;
  RelativePose r;
  r.T_ref_test = evidence.T_ref_test;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(evidence.information);
  const Eigen::Vector3d lambda = solver.eigenvalues();
  if (!(lambda.minCoeff() > 0.0)) return r;  // kFailed
  r.covariance = kCorrelationInflation * solver.eigenvectors() *
                 lambda.cwiseInverse().asDiagonal() * solver.eigenvectors().transpose();
  const Eigen::Matrix2d cxy = r.covariance.topLeftCorner<2, 2>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> s2(0.5 * (cxy + cxy.transpose()));
  const double max_sigma = std::sqrt(std::max(0.0, s2.eigenvalues().maxCoeff()));
  const double phi_sigma = std::sqrt(std::max(0.0, r.covariance(2, 2)));
  r.delta_phi_sigma_rad = phi_sigma;
  if (phi_sigma > localization.max_rotation_sigma_rad) return r;
  r.well_determined_direction = s2.eigenvectors().col(0);
  if (r.well_determined_direction.x() < 0.0) r.well_determined_direction *= -1.0;
  r.well_determined_offset_m = r.well_determined_direction.dot(r.T_ref_test.translation());
  r.well_determined_sigma_m = std::sqrt(std::max(0.0, s2.eigenvalues().minCoeff()));
  r.status = max_sigma <= localization.max_translation_sigma_m ? LocalizationStatus::kComplete
                                                               : LocalizationStatus::kPartial;
  return r;
}

// The translatory direction of least point-level information, rotation marginalized (the Schur
// complement of the phi block); zero without information.
Eigen::Vector2d WeakestDirection(const Eigen::Matrix3d& information) {
  if (!(information(2, 2) > 0.0) || !information.allFinite()) return Eigen::Vector2d::Zero();
  const Eigen::Matrix2d schur =
      information.topLeftCorner<2, 2>() -
      information.topRightCorner<2, 1>() * information.bottomLeftCorner<1, 2>() /
          information(2, 2);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(0.5 * (schur + schur.transpose()));
  if (!(solver.eigenvalues()(1) > 0.0)) return Eigen::Vector2d::Zero();
  return solver.eigenvectors().col(0);
}

// The evidence of a pose as one number in [-1, 1]: inlier minus violation fraction.
double EvidenceFraction(const PointMatchResult& r) {
  return r.InlierFraction() - r.ViolationFraction();
}

// Whether the scene leaves the direction `w` (unit, reference frame) unbound at `h`: moved by
// unbound_shift_m either way along it, the pose keeps unbound_keep_fraction of its evidence.
bool Unbound(const PointIndex& test_index, const PointIndex& ref_index,
             const VerifiedHypothesis& h, const Eigen::Vector2d& w, const VerificationOptions& o) {
  const double own = EvidenceFraction(h.evidence);
  if (!(own > 0.0)) return false;
  const Pose2& pose = h.relative.T_ref_test;
  for (const double sign : {1.0, -1.0}) {
    const Eigen::Vector2d t = pose.translation() + sign * o.unbound_shift_m * w;
    const PointMatchResult moved =
        Verify(test_index, ref_index, Pose2(t.x(), t.y(), pose.phi()), o.points);
    if (EvidenceFraction(moved) >= o.unbound_keep_fraction * own) return true;
  }
  return false;
}

// kPartial along `w`: the other direction is the determined one (6.25). Along `w` the evidence
// does not bind the pose to `min_sigma_m` (the threshold of a determined direction, 6.2.2),
// whatever the segments claimed, so its standard deviation there is raised to at least that;
// the laser's weak estimate is kept (fused with odometry, the odometry then carries it).
void MakePartialAlong(const Eigen::Vector2d& w, double min_sigma_m, RelativePose& r) {
  r.status = LocalizationStatus::kPartial;
  Eigen::Vector2d v(-w.y(), w.x());
  if (v.x() < 0.0 || (v.x() == 0.0 && v.y() < 0.0)) v = -v;
  r.well_determined_direction = v;
  r.well_determined_offset_m = v.dot(r.T_ref_test.translation());  // (6.26)
  const double along = w.dot(r.covariance.topLeftCorner<2, 2>() * w);
  const double wanted = min_sigma_m * min_sigma_m;
  if (along < wanted) r.covariance.topLeftCorner<2, 2>() += (wanted - along) * w * w.transpose();
  r.well_determined_sigma_m =
      std::sqrt(std::max(0.0, v.dot(r.covariance.topLeftCorner<2, 2>() * v)));
}

}  // namespace

absl::Status Validate(const VerificationOptions& o) {
  if (absl::Status s = Validate(o.points); !s.ok()) return s;
  if (!(o.min_inlier_fraction >= 0.0 && o.min_inlier_fraction <= 1.0) ||
      !(o.max_violation_fraction >= 0.0 && o.max_violation_fraction <= 1.0)) {
    return absl::InvalidArgumentError(
        "min_inlier_fraction and max_violation_fraction must be in [0, 1]");
  }
  if (o.min_inliers < 0) return absl::InvalidArgumentError("min_inliers must be >= 0");
  if (!(o.max_pair_angle_rad > 0.0) || !(o.max_pair_distance_m > 0.0) ||
      !(o.max_pair_gap_m >= 0.0) || !std::isfinite(o.max_pair_gap_m) ||
      !std::isfinite(o.max_pair_distance_m) || !std::isfinite(o.max_pair_angle_rad)) {
    return absl::InvalidArgumentError("segment pairing thresholds must be finite and positive");
  }
  if (!(o.distinct_translation_m > 0.0) || !(o.distinct_rotation_rad > 0.0)) {
    return absl::InvalidArgumentError("distinct thresholds must be > 0");
  }
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError("ambiguity_ratio must be in (0, 1]");
  }
  if (absl::Status s = Validate(o.search); !s.ok()) return s;
  if (o.max_map_candidates < 1) return absl::InvalidArgumentError("max_map_candidates must be >= 1");
  if (o.dp_hypotheses < 1 || !(o.dp_hypothesis_ratio > 0.0 && o.dp_hypothesis_ratio <= 1.0)) {
    return absl::InvalidArgumentError(
        "dp_hypotheses must be >= 1 and dp_hypothesis_ratio in (0, 1]");
  }
  if (!(o.unbound_shift_m >= 0.0) || !std::isfinite(o.unbound_shift_m) ||
      !(o.unbound_keep_fraction > 0.0 && o.unbound_keep_fraction <= 1.0)) {
    return absl::InvalidArgumentError(
        "unbound_shift_m must be finite and >= 0, unbound_keep_fraction in (0, 1]");
  }
  return absl::OkStatus();
}

const VerifiedHypothesis* VerifiedMatch::best() const {
  return !hypotheses.empty() && hypotheses.front().accepted ? &hypotheses.front() : nullptr;
}

std::vector<SegmentPair> PairsAtPose(const SegmentScan& test, const SegmentScan& ref,
                                     const Pose2& T_ref_test, const VerificationOptions& o) {
  const double min_cos = std::cos(o.max_pair_angle_rad);
  std::vector<std::tuple<double, int, int>> candidates;  // (distance, test, ref)
  for (int i = 0; i < test.size(); ++i) {
    const LineSegment t = TransformSegment(test.segments[i], T_ref_test);
    for (int j = 0; j < ref.size(); ++j) {
      const LineSegment& r = ref.segments[j];
      if (t.v2.dot(r.v2) < min_cos) continue;
      const double distance = std::abs(r.SignedDistance(t.mean));
      if (distance > o.max_pair_distance_m) continue;
      const double t0 = r.v1.dot(t.start_point), t1 = r.v1.dot(t.end_point);
      const double r0 = r.v1.dot(r.start_point), r1 = r.v1.dot(r.end_point);
      const double gap = std::max(std::min(t0, t1), std::min(r0, r1)) -
                         std::min(std::max(t0, t1), std::max(r0, r1));
      if (gap > o.max_pair_gap_m) continue;
      candidates.emplace_back(distance, i, j);
    }
  }
  std::sort(candidates.begin(), candidates.end());
  std::vector<bool> test_used(test.size()), ref_used(ref.size());
  std::vector<SegmentPair> pairs;
  for (const auto& [distance, i, j] : candidates) {
    if (test_used[i] || ref_used[j]) continue;
    test_used[i] = ref_used[j] = true;
    pairs.push_back({i, j});
  }
  std::sort(pairs.begin(), pairs.end(),
            [](const SegmentPair& a, const SegmentPair& b) { return a.test < b.test; });
  return pairs;
}

std::vector<double> CandidateRotations(const MatchResult& dp,
                                       const std::optional<MotionPrior>& prior) {
  constexpr double kSameRotationRad = 1.5 * 3.141592653589793 / 180.0;
  std::vector<double> rotations;
  auto add = [&](double phi) {
    for (double r : rotations) {
      if (std::abs(NormalizeAngle(r - phi)) <= kSameRotationRad) return;
    }
    rotations.push_back(phi);
  };
  if (prior.has_value()) add(prior->T_ref_test.phi());
  for (const MatchHypothesis& h : dp.hypotheses) {
    add(h.relative.status != LocalizationStatus::kFailed ? h.relative.T_ref_test.phi()
                                                         : h.T_lock.phi());
  }
  return rotations;
}

VerifiedMatch VerifyMatch(const SegmentScan& test, const SegmentScan& ref,
                          const PointIndex& test_index, const PointIndex& ref_index,
                          const MatchResult& dp, const std::optional<MotionPrior>& prior,
                          const VerificationOptions& o,
                          const RelativeLocalizationOptions& localization,
                          std::span<const Pose2> extra_seeds) {
  struct Seed {
    Pose2 pose;
    double q;
    bool from_prior;
  };
  std::vector<Seed> seeds;
  for (const MatchHypothesis& h : dp.hypotheses) {
    seeds.push_back({h.relative.status != LocalizationStatus::kFailed ? h.relative.T_ref_test
                                                                      : h.T_lock,
                     h.q, false});
  }
  if (prior.has_value()) seeds.push_back({prior->T_ref_test, 0.0, true});
  for (const Pose2& seed : extra_seeds) seeds.push_back({seed, 0.0, false});

  VerifiedMatch out;
  // Refined hypotheses closer than this are one (the ICP converged to the same pose).
  const double same_m = 0.25 * o.distinct_translation_m;
  const double same_rad = 0.25 * o.distinct_rotation_rad;
  for (const Seed& seed : seeds) {
    // A seed where a refinement has already converged would converge there again.
    if (std::any_of(out.hypotheses.begin(), out.hypotheses.end(),
                    [&](const VerifiedHypothesis& h) {
                      return Near(h.evidence.T_ref_test, seed.pose, same_m, same_rad);
                    })) {
      continue;
    }
    PointMatchResult evidence = o.refine ? RefineAndVerify(test_index, ref_index, seed.pose, o.points)
                                         : Verify(test_index, ref_index, seed.pose, o.points);
    auto same = std::find_if(out.hypotheses.begin(), out.hypotheses.end(),
                             [&](const VerifiedHypothesis& h) {
                               return Near(h.evidence.T_ref_test, evidence.T_ref_test, same_m,
                                           same_rad);
                             });
    if (same != out.hypotheses.end()) {
      same->q = std::max(same->q, seed.q);
      same->from_prior = same->from_prior || seed.from_prior;
      if (evidence.score <= same->evidence.score) continue;
    }
    VerifiedHypothesis h;
    h.q = same != out.hypotheses.end() ? same->q : seed.q;
    h.from_prior = same != out.hypotheses.end() ? same->from_prior : seed.from_prior;
    h.pairs = PairsAtPose(test, ref, evidence.T_ref_test, o);
    h.relative = LocalizeRelative(test, ref, h.pairs, localization);
    if (h.relative.status == LocalizationStatus::kFailed && o.refine) {
      h.relative = FromPointInformation(evidence, localization);
    }
    // The refined pose is the estimate; the segments give its status and covariance. For a
    // partial localization the pose along the undetermined direction is the seed's (the DP's
    // or the prior's), which is what the segments cannot correct.
    if (o.refine) h.relative.T_ref_test = evidence.T_ref_test;
    h.evidence = evidence;
    if (prior.has_value()) h.prior_distance2 = Mahalanobis2(h.relative.T_ref_test, *prior);
    const int inliers = evidence.forward.inliers + evidence.backward.inliers;
    h.accepted = h.relative.status != LocalizationStatus::kFailed &&
                 evidence.InlierFraction() >= o.min_inlier_fraction &&
                 evidence.ViolationFraction() <= o.max_violation_fraction &&
                 inliers >= o.min_inliers &&
                 !(prior.has_value() && prior->gate_chi2 > 0.0 &&
                   h.prior_distance2 > prior->gate_chi2);
    if (same != out.hypotheses.end()) {
      *same = std::move(h);
    } else {
      out.hypotheses.push_back(std::move(h));
    }
  }
  std::stable_sort(out.hypotheses.begin(), out.hypotheses.end(),
                   [](const VerifiedHypothesis& a, const VerifiedHypothesis& b) {
                     if (a.accepted != b.accepted) return a.accepted;
                     return a.evidence.score > b.evidence.score;
                   });
  if (out.hypotheses.empty() || !out.hypotheses.front().accepted) return out;
  const double best_score = out.hypotheses.front().evidence.score;
  auto near_equal = [&](const VerifiedHypothesis& h) {
    return h.accepted && h.evidence.score >= o.ambiguity_ratio * best_score;
  };
  if (prior.has_value()) {
    // The prior decides between near-equal hypotheses (5.1.2).
    size_t chosen = 0;
    for (size_t i = 1; i < out.hypotheses.size() && near_equal(out.hypotheses[i]); ++i) {
      if (out.hypotheses[i].prior_distance2 < out.hypotheses[chosen].prior_distance2) chosen = i;
    }
    std::rotate(out.hypotheses.begin(), out.hypotheses.begin() + chosen,
                out.hypotheses.begin() + chosen + 1);
  }
  VerifiedHypothesis& front = out.hypotheses.front();
  if (o.unbound_shift_m > 0.0 && front.relative.status == LocalizationStatus::kComplete) {
    const Eigen::Vector2d w = WeakestDirection(front.evidence.information);
    if (w.squaredNorm() > 0.0 && Unbound(test_index, ref_index, front, w, o)) {
      MakePartialAlong(w, localization.max_translation_sigma_m, front.relative);
    }
  }
  const Pose2& chosen = out.hypotheses.front().relative.T_ref_test;
  for (size_t i = 1; i < out.hypotheses.size(); ++i) {
    const VerifiedHypothesis& h = out.hypotheses[i];
    if (!near_equal(h)) continue;
    if (!Near(h.relative.T_ref_test, chosen, o.distinct_translation_m, o.distinct_rotation_rad)) {
      // With a gating prior (odometry) the twin it rules out is no real alternative; without
      // one, or when the twin is as close to the prior, the match stays ambiguous.
      if (prior.has_value() && prior->gate_chi2 > 0.0 &&
          h.prior_distance2 > 4.0 * out.hypotheses.front().prior_distance2 + 1.0) {
        continue;
      }
      out.ambiguous = true;
    }
  }
  return out;
}

}  // namespace panoloc::core

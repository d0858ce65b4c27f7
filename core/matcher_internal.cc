#include "core/matcher_internal.h"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <utility>

#include "core/relative_localization.h"

namespace panoloc::core::matcher_internal {

FirstLock MakeFirstLock(const LineSegment& seg_i, const LineSegment& seg_j) {
  // Turning by alpha_j - alpha_i makes the normal of l_i that of l_j; a rotation about the test
  // sensor keeps a_i, so a shift by (a_j - a_i) along the normal puts l_i onto l_j.
  FirstLock first;
  const double phi = PairRotation(seg_i, seg_j);
  first.T0 = Pose2((seg_j.a_m - seg_i.a_m) * seg_j.v2, phi);
  first.direction = seg_j.v1;
  return first;
}

PriorGate::PriorGate(const std::optional<MatcherPrior>& prior) {
  if (!prior.has_value()) return;
  active_ = true;
  mean_ = prior->T_ref_test;
  ldlt_.compute(prior->covariance);
  var_phi_ = prior->covariance(2, 2);
  gate_ = prior->gate_chi2;
}

double PriorGate::Distance2(const Pose2& T) const {
  if (!active_) return 0.0;
  const Eigen::Vector3d e(T.x() - mean_.x(), T.y() - mean_.y(),
                          NormalizeAngle(T.phi() - mean_.phi()));
  return e.dot(ldlt_.solve(e));
}

bool PriorGate::RotationMayPass(double phi_rad) const {
  if (!active_) return true;
  // For any quadratic form, e^T C^-1 e >= e_phi^2 / C_phiphi (the marginal of phi).
  const double e = NormalizeAngle(phi_rad - mean_.phi());
  return e * e / var_phi_ <= gate_ * (1.0 + 1e-9) + 1e-12;
}

bool Better(const LockResult& a, const LockResult& b) {
  if (a.q != b.q) return a.q > b.q;
  return std::tie(a.i, a.j, a.k, a.l) < std::tie(b.i, b.j, b.k, b.l);
}

namespace {

bool Distinct(const Pose2& a, const Pose2& b, const MatcherOptions& options) {
  return (a.translation() - b.translation()).norm() > options.distinct_translation_m ||
         std::abs(NormalizeAngle(a.phi() - b.phi())) > options.distinct_rotation_rad;
}

}  // namespace

MatchResult FinalizeMatch(const SegmentScan& test, const SegmentScan& ref,
                          std::vector<LockResult> candidates, const MatcherOptions& options,
                          const std::function<std::vector<SegmentPair>(const LockResult&)>& path_of,
                          const MatchStats& stats) {
  MatchResult result;
  result.stats = stats;
  if (candidates.empty()) return result;
  const auto best = std::min_element(candidates.begin(), candidates.end(), Better);
  const double threshold = options.min_hypothesis_ratio * best->q;
  std::erase_if(candidates, [&](const LockResult& c) { return !(c.q >= threshold); });
  std::sort(candidates.begin(), candidates.end(), Better);

  // Greedy selection of distinct transforms, best first. At least two are looked for so that
  // the ambiguity is seen even when only one hypothesis is reported. A candidate whose lock
  // transform is close to an accepted one is a duplicate (the cheap test that settles almost
  // all of them); otherwise its path is localized and compared by the refined pose, so that
  // locks differing only along an undetermined direction (a corridor) count as one.
  const int wanted = std::max(options.max_hypotheses, 2);
  std::vector<MatchHypothesis> accepted;
  for (const LockResult& c : candidates) {
    if (static_cast<int>(accepted.size()) >= wanted) break;
    const bool near_lock = std::any_of(accepted.begin(), accepted.end(), [&](const auto& a) {
      return !Distinct(a.T_lock, c.T, options);
    });
    if (near_lock) continue;
    MatchHypothesis h;
    h.q = c.q;
    h.pairs = path_of(c);
    h.T_lock = c.T;
    h.relative = LocalizeRelative(test, ref, h.pairs, options.localization);
    h.lock_i = c.i;
    h.lock_j = c.j;
    h.lock_k = c.k;
    h.lock_l = c.l;
    const Pose2& pose =
        h.relative.status == LocalizationStatus::kFailed ? h.T_lock : h.relative.T_ref_test;
    const bool near_pose = std::any_of(accepted.begin(), accepted.end(), [&](const auto& a) {
      const Pose2& other =
          a.relative.status == LocalizationStatus::kFailed ? a.T_lock : a.relative.T_ref_test;
      return !Distinct(other, pose, options);
    });
    if (near_pose) continue;
    accepted.push_back(std::move(h));
  }
  result.ambiguous =
      accepted.size() >= 2 && accepted[1].q >= options.ambiguity_ratio * accepted[0].q;
  if (static_cast<int>(accepted.size()) > options.max_hypotheses) {
    accepted.resize(options.max_hypotheses);
  }
  result.hypotheses = std::move(accepted);
  return result;
}

}  // namespace panoloc::core::matcher_internal

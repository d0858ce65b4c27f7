// Point-level verification of the candidates of the map-based modes (kBestMatch, kMapping,
// kLocalizeOnly): each hypothesis of the DP against a node is scored (and, with
// VerificationOptions::refine_map_candidates, refined) against that node's points
// (core/point_matcher.h), as kChained does against the previous scan.

#include <algorithm>
#include <numeric>

#include "core/engine.h"

namespace panoloc::core {

const PointIndex& Engine::NodeIndex(const Node& node) {
  auto it = node_index_.find(node.id);
  if (it == node_index_.end()) {
    it = node_index_.emplace(node.id, PointIndex(node.scan.points, options_.verification.points))
             .first;
  }
  return it->second;
}

bool Engine::VerifyCandidates(const SegmentScan& scan, std::vector<PoseHypothesis>& candidates,
                              std::vector<const MatchHypothesis*>& sources,
                              std::vector<bool>& ambiguous) {
  if (!options_.verify || scan.points.empty() || candidates.empty()) return false;
  const VerificationOptions& vo = options_.verification;
  const PointIndex test_index(scan.points, vo.points);
  // The strongest by Q only: each refinement costs a few hundred microseconds.
  std::vector<size_t> by_q(candidates.size());
  std::iota(by_q.begin(), by_q.end(), size_t{0});
  std::stable_sort(by_q.begin(), by_q.end(),
                   [&](size_t a, size_t b) { return candidates[a].q > candidates[b].q; });
  if (static_cast<int>(by_q.size()) > vo.max_map_candidates) by_q.resize(vo.max_map_candidates);
  std::sort(by_q.begin(), by_q.end());
  for (size_t i : by_q) {
    // A node known by its segments only (an old map) cannot be verified: then the DP decides
    // for all, as before verification.
    if (map_.FindNode(candidates[i].node)->scan.points.empty()) return false;
  }

  std::vector<PoseHypothesis> kept;
  std::vector<const MatchHypothesis*> kept_sources;
  std::vector<bool> kept_ambiguous;
  for (size_t i : by_q) {
    PoseHypothesis h = candidates[i];
    const Node& node = *map_.FindNode(h.node);
    const Pose2& seed = sources[i]->relative.T_ref_test;
    const PointMatchResult evidence =
        vo.refine_map_candidates ? RefineAndVerify(test_index, NodeIndex(node), seed, vo.points)
                  : Verify(test_index, NodeIndex(node), seed, vo.points);
    const int inliers = evidence.forward.inliers + evidence.backward.inliers;
    if (evidence.InlierFraction() < vo.min_inlier_fraction ||
        evidence.ViolationFraction() > vo.max_violation_fraction || inliers < vo.min_inliers) {
      continue;  // contradicted by the points
    }
    if (vo.refine_map_candidates) h.pose = node.pose * evidence.T_ref_test;
    kept.push_back(h);
    kept_sources.push_back(sources[i]);
    kept_ambiguous.push_back(ambiguous[i]);
  }
  candidates = std::move(kept);
  sources = std::move(kept_sources);
  ambiguous = std::move(kept_ambiguous);
  return true;
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_
#define PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_

#include <vector>

#include "absl/status/status.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/point_matcher.h"
#include "core/verified_match.h"

// Global relocalization (6.4.1) whose hypotheses are verified at point level. Relocalize ranks
// the DP's hypotheses over the map's nodes by Q (5.5, 5.28); in a rectilinear building a
// 180 degree scan pairs the walls of the wrong corridor or the wrong office as well as those of
// the right one. Each hypothesis is therefore refined and verified against its node's scan
// points (core/verified_match.h: inliers and free-space violations in both directions, the
// segments paired anew at the refined pose and localized (6.12)-(6.18) for the status and the
// covariance, the unbound-direction test for the partial case of 6.2.2); the hypotheses the
// points contradict are dropped, the others re-ranked by their verified score, and the
// ambiguity flag is set from those scores. A confidence in [0, 1] says how far the best answer
// stands out from the best distinct runner-up (EvaluateRelocalization in tools/eval_relocalize.h
// measures how often an answer at each confidence is right).
//
// Pure computation; thread-compatible (no state).

namespace panoloc::core {

struct VerifiedRelocalizationOptions {
  // The DP: its matcher and place signature. For VerifyRelocalization, the search that gave the
  // hypotheses (its matcher's localization options localize the refined poses).
  RelocalizationOptions relocalization;
  // Refinement, acceptance thresholds and pairing at the refined pose (VerifyMatch). Its
  // ambiguity_ratio is not used (see ambiguity_ratio below).
  VerificationOptions verification;
  // RelocalizeVerified: this many nodes, those of the highest place signature scores, are
  // matched and verified one by one, >= 0; 0 = every node. 100 rather than Relocalize's 50:
  // on the development logs (intel, ACES) the node nearest to a failed query was beyond the
  // signature's top 50 for a third of the failures.
  int max_candidates = 100;
  // ... and of the DP's hypotheses over those nodes at most this many, the best by Q (5.5), are
  // verified, >= 0; 0 = all. On intel and ACES 20 lost 1 and 12 points of recall@1 against 40,
  // 80 gained nothing more.
  int max_verified = 40;
  // How many verified hypotheses are returned, best verified score first, >= 1.
  int max_hypotheses = 5;
  // The result is ambiguous when an accepted hypothesis at a different place (another frame,
  // or in the same frame farther than the verification's distinct thresholds) scores at least
  // this fraction of the best verified score, in (0, 1] ...
  double ambiguity_ratio = 0.65;
  // ... or when the best verified score (PointMatchResult::score: inliers minus weighted
  // violations over both directions) is below this, >= 0: nothing contradicts a weak best, but
  // the right place may be among the nodes not searched. 0.65 and 100 were chosen on the
  // development logs intel and ACES (226 queries): no confident answer wrong, 82 confident;
  // with 0.8 and no floor 110 confident, 6 of them wrong; right answers scored mostly 150 to 300.
  double min_confident_score = 100.0;
  // The confidence of an unambiguous answer (see VerifiedRelocalizationResult::confidence) is
  // the margin 1 - s_2 / s_1 of the best verified score s_1 over the best distinct runner-up's
  // s_2 (0 without one), mapped linearly from [0, confidence_full_margin] onto
  // [0, 1], in (0, 1].
  double confidence_full_margin = 0.5;
};

absl::Status Validate(const VerifiedRelocalizationOptions& options);

struct VerifiedRelocalizationHypothesis {
  // The pose in the node's frame: the node's pose composed with the refined T_node_scan (6.28)-
  // (6.30); status from the segments paired at the refined pose and from the unbound-direction
  // test; covariance the DP hypothesis's, raised along a direction the points leave unbound.
  PoseHypothesis hypothesis;
  PointMatchResult evidence;  // at the refined pose
  // Its rank among the DP's hypotheses it came from (VerifyRelocalization: of the Relocalize
  // result; RelocalizeVerified: among the verified ones of its node), 0 = the best.
  int dp_rank = 0;
};

struct VerifiedRelocalizationResult {
  // The accepted hypotheses, best verified score first, at most max_hypotheses; empty when
  // every DP hypothesis was contradicted (or the DP found none).
  std::vector<VerifiedRelocalizationHypothesis> hypotheses;
  // Not one answer to trust: a distinct runner-up close to the best, or a weak best (see
  // VerifiedRelocalizationOptions).
  bool ambiguous = false;
  // In [0, 1]: 0 without an answer or when ambiguous; else the scaled margin of the best over
  // the best distinct runner-up (VerifiedRelocalizationOptions::confidence_full_margin).
  double confidence = 0.0;
  // Hypotheses verified (RelocalizeVerified: as VerifyMatch returned them, those whose
  // refinements converged together merged).
  int verified = 0;
  int rejected = 0;  // of them, contradicted by the points (not accepted)
  // As RelocalizationResult (RelocalizeVerified: the nodes it matched).
  int nodes_matched = 0;
  int map_nodes = 0;
};

// Verifies the hypotheses of `dp` (a Relocalize result for `scan` against `map`), each refined
// from its pose, and ranks the accepted ones (see the file comment). Hypotheses of
// nodes without points, or a scan without points, cannot be verified and are dropped. `options`
// must be valid (a CHECK).
VerifiedRelocalizationResult VerifyRelocalization(const SegmentScan& scan, const GraphMap& map,
                                                  const RelocalizationResult& dp,
                                                  const VerifiedRelocalizationOptions& options);

// Global relocalization with verification from the start: the max_candidates nodes of the
// highest place signature scores are each matched by the DP (chapter 5, with the more and
// weaker hypotheses of VerificationOptions::dp_hypotheses, and no floor shared across nodes,
// which in Relocalize drops a right node whose Q is below min_hypothesis_ratio of a wrong one's),
// every hypothesis is verified by VerifyMatch (a hypothesis whose segments do not localize it
// enters with its lock's transform), and the accepted ones are ranked as by
// VerifyRelocalization. A hypothesis's covariance is the node's concatenated with the verified
// displacement's (6.28)-(6.30), without Relocalize's per-scan noise terms. An empty scan, a scan
// without points or an empty map gives no hypothesis. `options` must be valid (a CHECK).
VerifiedRelocalizationResult RelocalizeVerified(const SegmentScan& scan, const GraphMap& map,
                                                const VerifiedRelocalizationOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_

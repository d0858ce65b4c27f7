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
// stands out from the best distinct runner-up.
//
// Pure computation; thread-compatible (no state).

namespace panoloc::core {

struct VerifiedRelocalizationOptions {
  // The DP search. Its max_hypotheses is how many of the DP's hypotheses (best Q first) are
  // verified, so it is larger than the number returned: the right place is often not the DP's
  // best on a narrow scan.
  RelocalizationOptions relocalization = [] {
    RelocalizationOptions o;
    o.max_hypotheses = 12;
    return o;
  }();
  // Refinement, acceptance thresholds and pairing at the refined pose (VerifyMatch). Its
  // ambiguity_ratio is not used (see ambiguity_ratio below).
  VerificationOptions verification;
  // How many verified hypotheses are returned, best verified score first, >= 1.
  int max_hypotheses = 5;
  // The result is ambiguous when an accepted hypothesis at a different place (another frame,
  // or in the same frame farther than the verification's distinct thresholds) scores at least
  // this fraction of the best verified score, in (0, 1].
  double ambiguity_ratio = 0.8;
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
  int dp_rank = 0;            // its rank among the DP's hypotheses (0 = the DP's best)
};

struct VerifiedRelocalizationResult {
  // The accepted hypotheses, best verified score first, at most max_hypotheses; empty when
  // every DP hypothesis was contradicted (or the DP found none).
  std::vector<VerifiedRelocalizationHypothesis> hypotheses;
  bool ambiguous = false;
  // In [0, 1]: 0 without an answer or when ambiguous; else the scaled margin of the best over
  // the best distinct runner-up (VerifiedRelocalizationOptions::confidence_full_margin).
  double confidence = 0.0;
  int verified = 0;  // DP hypotheses verified
  int rejected = 0;  // of them, contradicted by the points (not accepted)
  // As RelocalizationResult.
  int nodes_matched = 0;
  int map_nodes = 0;
};

// Verifies the hypotheses of `dp` (a Relocalize result for `scan` against `map`). Hypotheses of
// nodes without points, or a scan without points, cannot be verified and are dropped. `options`
// must be valid (a CHECK).
VerifiedRelocalizationResult VerifyRelocalization(const SegmentScan& scan, const GraphMap& map,
                                                  const RelocalizationResult& dp,
                                                  const VerifiedRelocalizationOptions& options);

// Relocalize(scan, map, options.relocalization), then VerifyRelocalization.
VerifiedRelocalizationResult RelocalizeVerified(const SegmentScan& scan, const GraphMap& map,
                                                const VerifiedRelocalizationOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_

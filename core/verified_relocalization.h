#ifndef PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_
#define PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_

#include <array>
#include <functional>
#include <optional>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/place_signature.h"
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
// ambiguity flag is set from those scores. A confidence in [0, 1] estimates the probability that
// the best answer is right, from its margin over the best distinct runner-up and its evidence
// (calibrated on real logs: EvaluateRelocalization in tools/eval_relocalize.h measures how often
// an answer at each confidence is right).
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
  // The confidence of an answer (VerifiedRelocalizationResult::confidence) is the logistic
  // 1 / (1 + exp(-w . x)) of the evidence x = (1, margin 1 - s_2 / s_1 of the best verified score
  // s_1 over the best distinct runner-up's s_2 (0 without one), the best's inlier fraction, its
  // violation fraction, ln(s_1 / 100), ln(segments of the scan)), an estimate of the probability
  // that the best hypothesis is right (within 10 cm / 3 degrees of the truth). The weights were
  // fitted by logistic regression (Newton's method, ridge 1e-3) to the 673 answered queries of
  // the development logs intel and ACES (every odd keyframe against the map of the even ones,
  // panoloc-eval relocalize --stride 1 --rows_out); CSAIL and Freiburg 079 were held out. Fitted
  // on one of the two logs and scored on the other, the answers of confidence >= 0.98 not flagged
  // ambiguous were right 63 of 63 and 88 of 88 times. The inlier fraction's weight is negative
  // given the others: a corridor's alias fits its walls as well as the truth, and what tells
  // them apart is the margin and the free-space violations.
  std::array<double, 6> confidence_weights = {1.9308, 5.5730, -8.1810, -31.7570, 4.2175, 1.9148};
  // An answer is confident when it is not ambiguous and its confidence is at least this, in
  // [0, 1]: the lowest threshold at which the development logs' confident answers were all
  // right (0.985: 178 of 178, 26 % of the answered queries; 0.97: 201 of 202; 0.9: 226 of 229).
  double min_confidence = 0.985;
  // RelocalizeVerified: an optional region prior. The candidates are then every node of its
  // frame (max_candidates does not apply: the signature knows nothing of the prior, and the
  // nodes near it may rank low), and a hypothesis is kept only when it is in that frame and its
  // position within 3 sigma of the prior's (squared Mahalanobis distance <= 9 under the sum of
  // both covariances; the DP's hypotheses before verification with a further 0.5 m standard
  // deviation, as the refinement moves them). The ambiguity flag and the confidence are then
  // those of the hypotheses within the region.
  std::optional<PoseHypothesis> prior;
};

absl::Status Validate(const VerifiedRelocalizationOptions& options);

// The options the confidence was calibrated with, for scans of `sensor`: the engine's matcher,
// similarity floor, per-scan noise terms and verification (EngineOptionsForSensor(sensor,
// kMapping)), the defaults of this file otherwise.
VerifiedRelocalizationOptions VerifiedRelocalizationOptionsForSensor(const SensorInfo& sensor);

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
  // In [0, 1]: 0 without an answer; else the estimated probability that the best hypothesis is
  // right (VerifiedRelocalizationOptions::confidence_weights), also when ambiguous.
  double confidence = 0.0;
  // An answer to trust: not ambiguous and confidence >= VerifiedRelocalizationOptions::
  // min_confidence.
  bool confident = false;
  // The best hypothesis's verified score s_1 and the best distinct runner-up's s_2 (0 without
  // one): the evidence the ambiguity flag and the confidence come from.
  double best_score = 0.0;
  double runner_up_score = 0.0;
  // Hypotheses verified (RelocalizeVerified: as VerifyMatch returned them, those whose
  // refinements converged together merged).
  int verified = 0;
  int rejected = 0;  // of them, contradicted by the points (not accepted)
  // As RelocalizationResult (RelocalizeVerified: the nodes it matched).
  int nodes_matched = 0;
  int map_nodes = 0;
};

// Verifies the hypotheses of `dp` (a Relocalize result for `scan` against `map`), each refined
// from its pose, and ranks the accepted ones (see the file comment). A node's points are its
// scan's, or made from its raw scan when the scan has none (a map loaded from the store keeps
// the raw samples only). Hypotheses of nodes without either, or a scan without points, cannot
// be verified and are dropped. `options`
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

// What RelocalizeVerified computes of a map before it searches: every node's place signature
// (the candidates' pre-selection) and, for the nodes with points (their scan's or their raw
// scan's), their point index (verification). Built once for a map that answers many queries (a
// server's stored map), it takes that work out of every query. Immutable after construction,
// so it may be shared by concurrent searches; it must be used with the map it was built from
// and options of the same signature and point options.
class RelocalizationIndex {
 public:
  RelocalizationIndex(const GraphMap& map, const VerifiedRelocalizationOptions& options);

  // Null for a node the index does not know or (point index) one without points.
  const PlaceSignature* signature(NodeId id) const;
  const PointIndex* points(NodeId id) const;
  int size() const { return static_cast<int>(signatures_.size()); }

 private:
  absl::flat_hash_map<NodeId, PlaceSignature> signatures_;
  absl::flat_hash_map<NodeId, PointIndex> points_;
};

// Asked before the search, before each candidate's DP and before each candidate's
// verification (from the worker threads, so it must be thread-safe); a non-OK status stops the
// search within one candidate's work and is returned. A client's deadline or cancellation.
using RelocalizationCheck = std::function<absl::Status()>;

// The same search, stopped when `check` (may be empty) fails; with
// relocalization.matcher.num_threads > 1 that many threads share the candidates out (the result
// is the same for every count: each candidate is matched and verified on its own and the
// results are merged in candidate order).
absl::StatusOr<VerifiedRelocalizationResult> RelocalizeVerified(
    const SegmentScan& scan, const GraphMap& map, const VerifiedRelocalizationOptions& options,
    const RelocalizationCheck& check);

// The same with the map's signatures and point indices taken from `index` (may be null: computed
// per call), the same answer.
absl::StatusOr<VerifiedRelocalizationResult> RelocalizeVerified(
    const SegmentScan& scan, const GraphMap& map, const VerifiedRelocalizationOptions& options,
    const RelocalizationCheck& check, const RelocalizationIndex* index);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_VERIFIED_RELOCALIZATION_H_

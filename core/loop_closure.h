#ifndef PANOLOC_CORE_LOOP_CLOSURE_H_
#define PANOLOC_CORE_LOOP_CLOSURE_H_

#include <map>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/dp_matcher.h"
#include "core/graph_map.h"
#include "core/place_signature.h"
#include "core/pose2.h"
#include "core/pose_graph.h"
#include "core/pose_graph_consistency.h"
#include "core/pose_graph_optimizer.h"
#include "core/verified_match.h"

namespace panoloc::core {

// An offline loop-closure and pose-graph pass over a finished map (the GraphMap of a MAPPING
// run): it relates the local coordinate systems that MAPPING leaves unconnected and gives every
// node a global pose in its connected component. The map itself is not changed, and the engine
// does not use this pass (yet).
//
//  1. Sequential constraints: every edge between two nodes of one frame becomes the relative
//     pose X_a^-1 X_b of its local poses, with a covariance recovered from the node covariances
//     by inverting the concatenation (6.28)-(6.30) (SequentialCovariance). A frame whose nodes
//     the edges leave in pieces is joined the same way between consecutive nodes (by id).
//     Each such constraint between two nodes with scan points is measured again: the pair is
//     matched by the DP and verified at point level (VerifyMatch, refined by the point-level
//     ICP) with the local relative pose as one more seed, and the verified relative pose
//     replaces the local one when it is accepted, unambiguous, COMPLETE and within
//     `remeasure_max_change_m` / `_rad` of it (`remeasure_sequential`). MAPPING places a node
//     by the relative localization of (6.12)-(6.18) on its segments, whose rotation is the
//     weaker part on a 180-degree scan; the point-level refinement of the same pair is the
//     finer estimate (Intel, raw odometry: all-pairs mean 62.9 -> 44.4 cm, rotation 2.09 ->
//     1.28 degrees), not on the simulated panoramic scans of chapter 7. The covariance stays
//     the recovered one: the verified match's own covariance is far more confident than the
//     pair's real error (with it, Intel: 87.6 cm).
//  2. Loop candidates: within a frame, node pairs within `loop_radius_m` of each other that are
//     not already within `min_hops` sequential constraints; across frames, the
//     `cross_frame_candidates` nodes of other frames with the best place signature
//     (core/place_signature.h). Each is matched by the DP (MatchScans) and verified at point
//     level (VerifyMatch); only an accepted, unambiguous, COMPLETE match is a constraint, its
//     covariance the verified hypothesis's (floored).
//  3. Acceptance: a constraint within a component (a frame, or frames already joined) must pass
//     the cycle check (CheckCycleConsistency). Across frames there is no cycle to check at first,
//     so a pair of frames is joined only by `min_cross_frame_support` matches between distinct
//     nodes on both sides that agree on the relative pose of the two frames (within
//     `cross_frame_agreement_m` / `_rad`), or by a single match whose inlier fraction is at least
//     `single_match_inlier_fraction`. A perceptual alias rarely repeats at two independent
//     places with the same frame offset; a single match that nearly every point confirms is rare
//     in aliased places too (corridors are ambiguous or PARTIAL and never get here).
//  4. Pose graph: nodes = map nodes, initial poses the local ones with each frame placed by the
//     first accepted constraint (or measured link) that reaches it (breadth first over frames,
//     from the lowest frame id of each component); optimised with switchable loop constraints
//     (core/pose_graph_optimizer.h). Loops the optimiser switches off are removed and the graph
//     optimised again (at most `max_rounds` times), so that a result never rests on a
//     constraint the optimiser rejected.
//  5. Proximity: node pairs of one component within `loop_radius_m` of each other in the
//     optimised poses (frames joined by measured links or loops, stretches of a frame that
//     drifted apart) that were not candidates yet are matched with their optimised relative pose
//     as one more seed, verified, cycle-checked and optimised again (`proximity_passes` times
//     while any is accepted).
//
// Stateless; thread-compatible (the map is only read).

struct LoopClosureOptions {
  // The DP matcher and the point-level verification of the candidates: as the engine's (tools
  // take core::EngineOptionsForSensor's for the sensor). The matcher reports at least
  // verification.dp_hypotheses hypotheses down to verification.dp_hypothesis_ratio.
  MatcherOptions matcher;
  VerificationOptions verification;
  PlaceSignatureOptions signature;

  // Within a frame: candidates are node pairs whose local positions are at most this far apart,
  // metres, > 0 ...
  double loop_radius_m = 4.0;
  // ... and that are more than this many sequential constraints apart, >= 1 (1: only pairs
  // not linked directly) ...
  int min_hops = 3;
  // ... at most this many per node (its nearest older nodes), >= 0; 0 = no candidate within
  // frames.
  int max_candidates_per_node = 4;
  // Across frames: per node, the nodes of other frames with the best place signature, >= 0;
  // 0 = no candidate across frames.
  int cross_frame_candidates = 4;
  // A cross-frame match needs at least this normalised similarity Q / min(m, n) of its DP
  // hypothesis, in [0, 1] (a cheap filter before the point-level verification).
  double min_cross_frame_similarity = 0.2;
  // ... and every point-level inlier fraction (both directions) of at least this, in [0, 1]:
  // the rooms of an office building alias each other at 90 degrees with 55-80 % of the points
  // inliers (on the development log Intel, every wrong cross-frame match that two-sided
  // support let through had at most 0.78, the correct ones 0.69 to 1.0, mostly above 0.8).
  double min_cross_frame_inlier_fraction = 0.8;
  // Cross-frame acceptance (see the class comment): agreeing matches between distinct nodes on
  // both sides, >= 1 ...
  int min_cross_frame_support = 3;
  // ... agreeing when the frame offsets T_F_G they imply differ by at most this much, metres
  // (> 0) and radians (> 0) ...
  double cross_frame_agreement_m = 0.3;
  double cross_frame_agreement_rad = 0.05235987755982988;  // 3 degrees
  // ... or a single match with at least this inlier fraction (both directions, in [0, 1]; above
  // 1 turns this rule off).
  double single_match_inlier_fraction = 1.5;
  // Two frames that no measured link relates are joined only when the agreeing matches' nodes
  // on at least one side spread at least this far across their line, metres (>= 0; 0 = off):
  // the square root of the smaller eigenvalue of their positions' covariance. Nodes strung
  // along one corridor see it the same way from both ends, so their 180-degree twins agree
  // with each other (ACES without odometry: 11 matches 180 degrees off, inliers 0.82 to 0.86,
  // spread 0.10 / 0.01 m). Between linked frames the link already relates them and the loops
  // correct it, so the rule does not apply there.
  double min_unlinked_support_spread_m = 0.0;

  // Step 1's second measurement of the sequential constraints (see the class comment), and the
  // largest change from the local relative pose it may make, metres (> 0) and radians (> 0):
  // a verified match further away is another hypothesis, not a finer estimate of this one.
  // Off by default: on the simulated panoramic scans of chapter 7 the relative localization is
  // the finer estimate (C drive, all pairs: max 10.2 cm with, 9.9 cm without); the presets turn
  // it on for scanners of less than a full turn (LoopClosureOptionsForSensor).
  bool remeasure_sequential = false;
  double remeasure_max_change_m = 0.3;
  double remeasure_max_change_rad = 0.1;

  // Floor of the standard deviations of every constraint (sequential and loop), metres (> 0)
  // and radians (> 0): errors common to a whole scan (its angle offsets, range drift) that the
  // segment statistics do not see, and a guard against singular information.
  double min_sigma_m = 0.01;
  double min_sigma_rad = 0.0034906585039886592;  // 0.2 degrees

  CycleCheckOptions cycle_check;
  PoseGraphOptions optimizer;
  // Re-optimisations after removing switched-off loops, >= 1.
  int max_rounds = 3;
  // Passes of step 5 (candidates by proximity in the optimised poses, then optimised again),
  // >= 0; 0 turns it off.
  int proximity_passes = 2;
};

absl::Status Validate(const LoopClosureOptions& options);

// A constraint candidate given from outside (tests, or a caller that has its own matches): it
// skips the matching and goes through the same acceptance as a matched one (the cycle check
// within a component; across frames it counts as a match with no inlier fraction).
struct ExternalLoopCandidate {
  NodeId from = kNoNode;  // the reference node
  NodeId to = kNoNode;    // the test node
  Pose2 T_from_to;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
};

// An accepted loop constraint, as it entered the pose graph.
struct LoopConstraint {
  NodeId from = kNoNode;
  NodeId to = kNoNode;
  Pose2 T_from_to;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  bool across_frames = false;
  bool external = false;       // an ExternalLoopCandidate
  double inlier_fraction = 0.0;  // of the verified match; 0 for external ones
  // Across frames: the agreeing support of its pair of frames (min_cross_frame_support); 0
  // within a frame.
  int support = 0;
  double switch_value = 1.0;   // after the last optimisation
  bool switched_off = false;   // rejected by the optimiser and removed

  std::string DebugString() const;
};

struct LoopClosureStats {
  int frames = 0;
  int nodes = 0;
  int nodes_without_points = 0;  // never candidates
  int sequential_constraints = 0;
  int frame_gap_constraints = 0;  // of those, joining the pieces of a frame (by id)
  int sequential_remeasured = 0;  // of those, measured again by a verified match (step 1)
  int frame_links = 0;  // edges between frames with a measured displacement (constraints too)
  // Candidates matched (within frames / across frames), and of them:
  int candidates_within = 0;
  int candidates_across = 0;
  int candidates_proximity = 0;  // step 5, by proximity in the optimised poses
  int matched = 0;                // accepted, unambiguous, COMPLETE verified matches
  int rejected_by_cycle_check = 0;
  int rejected_by_support = 0;    // cross-frame matches without enough agreeing support
  int rejected_by_spread = 0;     // ... or whose support lies along a line (unlinked frames)
  int accepted = 0;               // entered the pose graph and kept (not switched off)
  int switched_off = 0;           // removed after the optimiser switched them off
  int rounds = 0;                 // optimisations run
};

struct LoopClosureResult {
  // Per node: T_component_node, and its component (0, 1, ... ordered by the lowest node id).
  std::map<NodeId, Pose2> global_poses;
  std::map<NodeId, int> component;
  int num_components = 0;
  // The accepted loops (switched-off ones included, marked), in the order they were accepted.
  std::vector<LoopConstraint> loops;
  LoopClosureStats stats;
  PoseGraphSummary summary;  // of the last optimisation
};

// The covariance of the relative pose dX = X_a^-1 X_b of two nodes of one frame, from the node
// covariances: if X_b = X_a * dX by (6.28) with X_a and dX independent (6.30), then
// C_b = J1 C_a J1^T + J2 C_dX J2^T (6.29), so C_dX = J2^-1 (C_b - J1 C_a J1^T) J2^-T. The map
// does not record which node b was localized from, so the difference may be indefinite (b was
// placed from a node nearer the origin than a, or a from b): the approximation takes the
// eigenvalues of the difference in absolute value (the variance gained along the chain between
// the two, whichever way it ran) and floors the standard deviations at min_sigma_m /
// min_sigma_rad (their squares are added to the diagonal, see FloorCovariance). Always
// symmetric positive definite and finite for finite input.
Eigen::Matrix3d SequentialCovariance(const Pose2& X_a, const Pose2& X_b, const Eigen::Matrix3d& C_a,
                                     const Eigen::Matrix3d& C_b, double min_sigma_m,
                                     double min_sigma_rad);

// The floor of every constraint's covariance: C symmetrised plus diag(min_sigma_m^2,
// min_sigma_m^2, min_sigma_rad^2), the scan-wide errors that add to a match's own (as the
// engine adds its scan noise). Positive definite for a positive semi-definite C.
Eigen::Matrix3d FloorCovariance(const Eigen::Matrix3d& covariance, double min_sigma_m,
                                double min_sigma_rad);

// The pass of the class comment. InvalidArgument for invalid options, an empty map or an
// external candidate with unknown or equal ends or an invalid covariance; FailedPrecondition
// when no node has scan points (SegmentScan::points: nothing can be verified); an error of the
// optimiser (DeadlineExceeded, Internal) is passed on with no result.
absl::StatusOr<LoopClosureResult> CloseLoops(const GraphMap& map,
                                             const LoopClosureOptions& options,
                                             std::span<const ExternalLoopCandidate> external = {});

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_LOOP_CLOSURE_H_

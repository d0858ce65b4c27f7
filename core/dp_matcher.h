#ifndef PANOLOC_CORE_DP_MATCHER_H_
#define PANOLOC_CORE_DP_MATCHER_H_

#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/relative_localization.h"
#include "core/similarity.h"

namespace panoloc::core {

// Scan matching of chapter 5: a test scan L_test (m segments, indices i, k, o) against a
// reference scan L_ref (n segments, indices j, l, p), without an initial guess.
//
// Every start pair (i, j) fixes the rotation phi = alpha_j - alpha_i and, by the first lock, the
// translation across l_j (5.2 step 2). Its admitted set P_ij holds the pairs whose normals agree
// within angle_gate_rad after that rotation (step 3). Every second lock (k, l) in P_ij \ {(i, j)}
// fixes the remaining shift along l_j by xi_kl (5.17) (step 4). Under the resulting transform
// T_ref_test the pairwise similarities q(o, p), (o, p) in P_ij (5.3), are accumulated along the
// best order-preserving path through (i, j) and (k, l) by the DP of (5.24) restricted to the
// regions R1 and R2 (5.26) with the end point chosen online (5.27), giving Q_max,ijkl (5.4).
// Q_max and P_opt are the maximum over all locks and its path (5.5, 5.6).
//
// Sequences. A panoramic scan (SegmentScan::cyclic) is a cyclic sequence (5.25): the DP starts
// at (i, j) after re-sorting both sequences to begin there (figure 5.16). When neither scan is
// cyclic, the path is a monotone path in the plain order that contains both locks (it may start
// before the first lock). When exactly one is cyclic the cyclic treatment is exact as well: a
// set of pairs is order-preserving between a linear and a cyclic sequence iff it is between the
// two sequences taken as cyclic.

// Optional a-priori pose that rules out implausible hypotheses (section 5.1.2; 6.4.1): a lock
// whose transform has a squared Mahalanobis distance above gate_chi2 from the prior is skipped.
struct MatcherPrior {
  Pose2 T_ref_test;  // expected pose of the test sensor in the reference frame
  // Covariance of (x, y, phi), metres and radians; symmetric positive definite.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  // Gate on the squared Mahalanobis distance, > 0. 11.34 is the 99% quantile of chi^2 with 3
  // degrees of freedom.
  double gate_chi2 = 11.344866730144373;
};

struct MatcherOptions {
  // The pairwise similarity q of (5.15) (default) or (5.9).
  SimilarityOptions similarity;
  // Angle gate of P_ij (5.2 step 3): a pair is admitted when its normals differ by at most this
  // after the rotation of the start pair, radians, in (0, pi/2). The thesis gives no value; its
  // example rules out 90 degrees. 10 degrees is far above the direction noise of extracted
  // segments (< 1 degree for 0.5 m at 5 mm noise) and far below the 90 degrees between the
  // walls of a rectilinear room, which keeps P_ij small.
  double angle_gate_rad = 0.17453292519943295;  // 10 degrees
  // A second lock (k, l) whose pooled direction is within this angle of l_j cannot bind the
  // remaining shift (5.17 diverges); it is still evaluated, with the means aligned along l_j
  // (see SecondShift), radians, in [0, pi/2). 5 degrees: beyond it (5.17) amplifies the
  // positional noise of the means by at most 1 / sin(5 deg) = 11.
  double min_lock_angle_rad = 0.08726646259971647;  // 5 degrees
  // At most this many hypotheses with distinct transforms are reported, best first, >= 1.
  int max_hypotheses = 3;
  // Only hypotheses with Q >= this fraction of the best Q are reported, in (0, 1]. It is also
  // the fast matcher's pruning threshold (locks whose exact upper bound on Q is below it are
  // skipped), so lower values report weaker runner-ups at the price of speed. Must be <=
  // ambiguity_ratio so that an ambiguity is always seen. 0.8: a runner-up below 80% of the best
  // is not a serious alternative (the ambiguity flag needs 90%), and the bound prunes much more
  // than at 0.5.
  double min_hypothesis_ratio = 0.8;
  // The result is ambiguous when the runner-up's Q is at least this fraction of the best one,
  // in (0, 1]. In a rectangular room the 180-degree twin scores within noise of the truth.
  double ambiguity_ratio = 0.9;
  // Two transforms are distinct when they differ by more than this in translation (metres, > 0)
  // or in rotation (radians, > 0). Locks on the same correspondences differ by their noise
  // (millimetres, tenths of a degree); symmetric twins by metres or tens of degrees.
  double distinct_translation_m = 0.25;
  double distinct_rotation_rad = 0.17453292519943295;  // 10 degrees
  // Optional prior; unset means no initial guess (the thesis's setting).
  std::optional<MatcherPrior> prior;
  // Relative localization (6.4)-(6.18) run on each reported P_opt.
  RelativeLocalizationOptions localization;
  // MatchAgainstReferences: threads that match the references, >= 1 (MatchScans always runs on
  // the calling thread). The ranking and every complete reference (all serious candidates, see
  // RankedMatch) are the same for every value; only what is found of the incomplete ones, and
  // whether a reference far below the best is complete, depends on it. 1: the calling thread
  // alone.
  int num_threads = 1;
};

absl::Status Validate(const MatcherOptions& options);

// One hypothesis: a lock, its accumulated similarity and optimal path, and the pose that the
// relative localization derives from that path.
struct MatchHypothesis {
  double q = 0.0;                   // Q_max,ijkl (5.4)
  std::vector<SegmentPair> pairs;   // P_opt,ijkl (5.6), in path order (from the start pair)
  Pose2 T_lock;                     // the transform fixed by the two locks (5.2 steps 2-4)
  RelativePose relative;            // LocalizeRelative on `pairs`: T_ref_test, covariance, status
  int lock_i = -1, lock_j = -1;     // first lock (i, j)
  int lock_k = -1, lock_l = -1;     // second lock (k, l)

  std::string DebugString() const;
};

// Work counters, for benchmarks and tests of the pruning; they do not affect the result.
struct MatchStats {
  long start_pairs = 0;      // (i, j) examined
  long modelled_start_pairs = 0;  // (i, j) whose cells were modelled exactly (fast matcher)
  // Fast matcher: locks that survived the relaxed first stage and lie in the exact supports of
  // both lock cells; exhaustive matcher: every (i, j, k, l) with a valid second shift.
  long locks = 0;
  long gathered_locks = 0;   // locks whose active cells were collected for the exact bound
  long dp_runs = 0;          // locks whose DP was run
};

struct MatchResult {
  // The best hypotheses with pairwise distinct transforms, best (highest q) first. Empty when no
  // lock yields a path (fewer than two segments in a scan, nothing admitted, ...).
  std::vector<MatchHypothesis> hypotheses;
  // The runner-up's q is at least ambiguity_ratio times the best's.
  bool ambiguous = false;
  MatchStats stats;

  bool empty() const { return hypotheses.empty(); }
  double q_max() const { return hypotheses.empty() ? 0.0 : hypotheses.front().q; }  // (5.5)
  std::string DebugString() const;
};

// The matcher used everywhere: returns exactly the result of MatchScansExhaustive (same Q_max,
// P_opt and hypotheses, up to rounding), but skips locks and cells that provably cannot
// contribute. Every skip rests on an upper bound of Q that holds for every lock it discards, and
// a lock is only discarded when that bound is below min_hypothesis_ratio times the best Q found
// so far (such locks are dropped from the result anyway), so Q_max, P_opt, the n best and the
// ambiguity flag are those of the exhaustive search:
//  1. per start pair, the best rotation-invariant q bound per row (column) of P_ij;
//  2. a relaxed first stage without eigen-decompositions: for each admitted cell a superset of
//     the remaining shifts s with q > 0 (at most two intervals, from the cone in which the
//     pooled axis of (5.11) must lie) and a q bound (5.24 adds q > 0 only). The row and column
//     bound once more over the locks' shift range, its halves and its quarters, with the cells
//     whose superset meets the range; then per lock the sum over the rows (columns) of the
//     largest bound among the cells whose superset contains its s. Start pairs none of whose
//     locks can reach the threshold are never modelled exactly;
//  3. the exact closed-form model of the remaining cells as functions of s, so that cells with
//     q = 0 are discarded by an interval test, and the same per-lock bound with exact supports;
//  4. per lock, the exact q of its active cells, at most one per row and column (a path uses
//     each segment once); only then the list-based DP over R1 and R2 (5.24, 5.26, 5.27).
// Thread-compatible; allocates per call, not per lock. `options` must be valid (a CHECK).
MatchResult MatchScans(const SegmentScan& test, const SegmentScan& ref,
                       const MatcherOptions& options);

// One reference of a set L_ref (5.18) and its match with the test scan.
struct RankedMatch {
  int ref_index = -1;  // index into the span given to MatchAgainstReferences
  // With `complete`, exactly MatchScans(test, reference). Otherwise the hypotheses found are
  // genuine (each with its exact Q and P_opt) but the search stopped early, so better ones of
  // this reference may be missing; q_max() is then only a lower bound of its Q_max.
  MatchResult result;
  // Always true for every reference whose Q_max is >= min_hypothesis_ratio times the best
  // reference's Q_max (those are the serious candidates); may be false below.
  bool complete = true;
  // Upper bound of this reference's Q_max: q_max() when complete, else min_hypothesis_ratio
  // times the best reference's Q_max.
  double q_max_bound = 0.0;
  double q_max() const { return result.q_max(); }
};

// Matches `test` against every reference and ranks them by Q_max, best first (5.28); ties keep
// the input order. Null entries are treated as empty scans. Work is shared across the set: a
// reference that provably stays below min_hypothesis_ratio times the best one is not searched
// to the end (`complete` = false); those rank after all complete ones, by what was found. Put
// the likeliest reference first: the others are pruned against it. With num_threads > 1 the
// first reference is matched alone, then thread t takes references 1 + t, 1 + t + T, ... in
// order, each with its own running best, so the result does not depend on the scheduling.
std::vector<RankedMatch> MatchAgainstReferences(const SegmentScan& test,
                                                std::span<const SegmentScan* const> refs,
                                                const MatcherOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_DP_MATCHER_H_

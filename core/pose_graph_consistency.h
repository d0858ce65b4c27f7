#ifndef PANOLOC_CORE_POSE_GRAPH_CONSISTENCY_H_
#define PANOLOC_CORE_POSE_GRAPH_CONSISTENCY_H_

#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "core/pose_graph.h"
#include "core/relative_localization.h"

namespace panoloc::core {

// The cycle consistency check of a loop-closure candidate before it enters the pose graph.
//
// The candidate measures T_from_to with covariance C_c. The graph already relates its two ends
// through a chain of constraints: composing their relative poses along a path from `from` to
// `to` gives T_path with C_path by the concatenation of displacements (6.28)-(6.30), each leg
// a constraint taken forwards, or inverted when the path runs against it. Candidate and path
// are independent measurements of the same relative pose, so their discrepancy
//   e = [t_c - t_path ; wrap(phi_c - phi_path)]  (frame of `from`)
// has covariance C_c + C_path to first order, and its squared Mahalanobis distance
//   chi2 = e^T (C_c + C_path)^-1 e
// is chi-square with 3 degrees of freedom for a true loop. A false loop (perceptual aliasing,
// wrong by metres) lands far out in that distribution unless the path is so long that its
// drift covers it; then the switchable constraints of the optimiser are the second line.
//
// The path is the one of least summed variance (Dijkstra, each edge weighted by the trace of
// its covariance with the rotation taken at a 1 m lever arm), which prefers short chains of
// confident constraints. Stateless; thread-compatible.

struct CycleCheckOptions {
  // Accept when chi2 <= max_chi2, > 0. Default: the 99 % quantile of chi-square with 3 degrees
  // of freedom, so 1 % of true loops are turned away.
  double max_chi2 = 11.344866730144373;
};

absl::Status Validate(const CycleCheckOptions& options);

enum class CycleVerdict : int {
  kConsistent = 0,    // chi2 <= max_chi2: the candidate may enter the graph
  kInconsistent = 1,  // chi2 > max_chi2: reject it
  kNoCycle = 2,       // its ends are in different components: nothing to check against (the
                      // candidate would join two frames)
};

// "CONSISTENT", "INCONSISTENT" or "NO_CYCLE".
const char* CycleVerdictName(CycleVerdict verdict);

struct CycleCheckResult {
  CycleVerdict verdict = CycleVerdict::kNoCycle;
  double chi2 = 0.0;  // e^T (C_c + C_path)^-1 e; 0 for kNoCycle
  // The nodes of the path, from ... to; empty for kNoCycle.
  std::vector<NodeId> path;
  // T_from_to composed along the path with its covariance (frame of `from`).
  PoseWithCovariance T_from_to_path;
  // e of the header comment: metres, metres, radians.
  Eigen::Vector3d discrepancy = Eigen::Vector3d::Zero();

  bool accepted() const { return verdict == CycleVerdict::kConsistent; }
  std::string DebugString() const;
};

// Checks `candidate` (its kind is not looked at) against the constraints of `graph`.
// InvalidArgument for a graph that fails Validate, a candidate whose ends are not nodes of the
// graph or equal, or whose measurement or covariance is invalid (the message says which).
absl::StatusOr<CycleCheckResult> CheckCycleConsistency(const PoseGraph& graph,
                                                       const PoseGraphEdge& candidate,
                                                       const CycleCheckOptions& options);

// The inverse of a relative pose with its covariance: T_b_a = T_a_b^-1, covariance J C J^T with
// J the Jacobian of the inversion (first order). Exposed for the tests.
PoseWithCovariance InvertRelativePose(const PoseWithCovariance& T_a_b);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_POSE_GRAPH_CONSISTENCY_H_

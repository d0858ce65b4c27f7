#ifndef PANOLOC_CORE_POSE_GRAPH_H_
#define PANOLOC_CORE_POSE_GRAPH_H_

#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "core/pose2.h"

namespace panoloc::core {

// The input of pose-graph optimisation (core/pose_graph_optimizer.h) and of the cycle check
// (core/pose_graph_consistency.h): nodes with an estimate of their pose, and constraints, each
// the relative pose of two nodes with its covariance, as section 6.2 measures it between a test
// and a reference scan (T_ref_test with C of (x, y, phi), relative_localization.h).
//
// The pose graph itself is not part of the thesis, which keeps several local coordinate systems
// and never adjusts a node once it is placed (6.4.1); it is the standard graph formulation of
// SLAM (Lu & Milios 1997; Grisetti et al., "A tutorial on graph-based SLAM", 2010): find the
// node poses that minimise the sum over constraints of the squared Mahalanobis distance between
// the measured and the predicted relative pose. Poses are in one common frame per connected
// component, which is fixed by one or more "gauge" nodes held constant.
//
// Plain values; thread-compatible.

// What a constraint comes from. On-disk values should they be stored: never renumber.
enum class ConstraintKind : int {
  // Consecutive reference scans matched while driving (or odometry): trusted, never switched
  // off.
  kSequential = 0,
  // A loop closure: a match to a scan taken much earlier, possibly a false one (perceptual
  // aliasing). Optimised with a switchable constraint and/or a robust loss
  // (PoseGraphOptions).
  kLoopClosure = 1,
};

// "SEQUENTIAL" or "LOOP_CLOSURE".
const char* ConstraintKindName(ConstraintKind kind);

struct PoseGraphNode {
  NodeId id = kNoNode;  // >= 0, unique within a graph
  // The estimate to start from: T_component_node, the pose of the node in the frame of its
  // connected component. Finite.
  Pose2 pose;
  // Held constant by the optimiser (a gauge). A component without a fixed node gets its lowest
  // id fixed automatically.
  bool fixed = false;

  std::string DebugString() const;
};

struct PoseGraphEdge {
  NodeId from = kNoNode;
  NodeId to = kNoNode;
  // The measured pose of `to` in the frame of `from`: T_from_to = X_from^-1 * X_to, i.e.
  // RelativePose::T_ref_test with from = the reference scan and to = the test scan. Finite.
  Pose2 T_from_to;
  // Covariance of (x, y, phi) of T_from_to, metres and radians, in the frame of `from`:
  // symmetric positive definite and finite. Undetermined directions should carry the huge but
  // finite variances of relative_localization.h (kUnknownTranslationVariance), not zero
  // information: a singular covariance is refused.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  ConstraintKind kind = ConstraintKind::kSequential;
  // kLoopClosure with switchable constraints only: the switch value to start from, in [0, 1].
  // 1 trusts the loop; a previous result's switch_value carries a loop's state into the next
  // (e.g. windowed) optimisation.
  double initial_switch = 1.0;

  std::string DebugString() const;
};

struct PoseGraph {
  std::vector<PoseGraphNode> nodes;
  std::vector<PoseGraphEdge> edges;
};

// OK when every node id is >= 0 and unique, every pose finite, every edge joins two distinct
// known nodes with a finite measurement, a symmetric positive definite finite covariance and an
// initial_switch in [0, 1]. InvalidArgument otherwise, the message naming the node or the edge
// (its index and ends) and the problem.
absl::Status Validate(const PoseGraph& graph);

// OK when `covariance` is finite, symmetric (to a relative 1e-9) and positive definite with an
// eigenvalue ratio (smallest / largest) above kMinCovarianceEigenvalueRatio; otherwise
// InvalidArgument saying which.
absl::Status ValidateConstraintCovariance(const Eigen::Matrix3d& covariance);

// Below this ratio of smallest to largest eigenvalue a covariance counts as singular: about 5
// double epsilons, the relative accuracy of a 3x3 eigen-decomposition. A PARTIAL localization
// (a 1e6 m^2 undetermined direction beside a 1e-8 rad^2 rotation) is 1e-14 and passes.
inline constexpr double kMinCovarianceEigenvalueRatio = 1e-15;

// The square root of the information matrix: U with U^T U = covariance^-1, upper triangular
// (the transposed Cholesky factor of the information), so that r = U e has r^T r = e^T C^-1 e.
// The information is formed from the eigen-decomposition of C, which stays accurate for the
// badly conditioned covariances of partial localizations. InvalidArgument as
// ValidateConstraintCovariance.
absl::StatusOr<Eigen::Matrix3d> SqrtInformation(const Eigen::Matrix3d& covariance);

// The connected components of the graph, edges taken as undirected: each component's node ids
// ascending, the components ordered by their lowest id. A node without edges is a component of
// its own. InvalidArgument as Validate for an edge with an unknown end or duplicate node ids
// (other problems of the graph are not looked at).
absl::StatusOr<std::vector<std::vector<NodeId>>> ConnectedComponents(const PoseGraph& graph);

// The nodes within `hops` (>= 0) edges of any of `seeds` (edges undirected), ascending.
// InvalidArgument for an unknown seed, negative hops, or the problems of ConnectedComponents.
absl::StatusOr<std::vector<NodeId>> NodesWithinHops(const PoseGraph& graph,
                                                    std::span<const NodeId> seeds, int hops);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_POSE_GRAPH_H_

#include "core/pose_graph.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <deque>
#include <limits>
#include <numeric>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

constexpr double kSymmetryTolerance = 1e-9;  // relative to the largest entry

bool IsFinite(const Pose2& pose) {
  return std::isfinite(pose.x()) && std::isfinite(pose.y()) && std::isfinite(pose.phi());
}

std::string EdgeName(std::size_t index, const PoseGraphEdge& edge) {
  return absl::StrFormat("edge %d (%d -> %d, %s)", index, edge.from, edge.to,
                         ConstraintKindName(edge.kind));
}

// Node id -> index into graph.nodes; InvalidArgument for a negative or duplicate id.
absl::StatusOr<absl::flat_hash_map<NodeId, int>> IndexNodes(const PoseGraph& graph) {
  absl::flat_hash_map<NodeId, int> index;
  index.reserve(graph.nodes.size());
  for (std::size_t i = 0; i < graph.nodes.size(); ++i) {
    const NodeId id = graph.nodes[i].id;
    if (id < 0) {
      return absl::InvalidArgumentError(absl::StrFormat("pose graph node %d has id %d < 0", i, id));
    }
    if (!index.emplace(id, static_cast<int>(i)).second) {
      return absl::InvalidArgumentError(absl::StrFormat("pose graph node id %d is duplicated", id));
    }
  }
  return index;
}

absl::Status CheckEdgeEnds(const absl::flat_hash_map<NodeId, int>& index, std::size_t i,
                           const PoseGraphEdge& edge) {
  for (const NodeId end : {edge.from, edge.to}) {
    if (!index.contains(end)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("pose graph %s references unknown node %d", EdgeName(i, edge), end));
    }
  }
  if (edge.from == edge.to) {
    return absl::InvalidArgumentError(
        absl::StrFormat("pose graph %s joins a node to itself", EdgeName(i, edge)));
  }
  return absl::OkStatus();
}

// Undirected adjacency by node index.
std::vector<std::vector<int>> Adjacency(const PoseGraph& graph,
                                        const absl::flat_hash_map<NodeId, int>& index) {
  std::vector<std::vector<int>> adjacent(graph.nodes.size());
  for (const PoseGraphEdge& edge : graph.edges) {
    const int a = index.at(edge.from);
    const int b = index.at(edge.to);
    adjacent[a].push_back(b);
    adjacent[b].push_back(a);
  }
  return adjacent;
}

absl::StatusOr<absl::flat_hash_map<NodeId, int>> IndexAndCheckEnds(const PoseGraph& graph) {
  absl::StatusOr<absl::flat_hash_map<NodeId, int>> index = IndexNodes(graph);
  if (!index.ok()) return index.status();
  for (std::size_t i = 0; i < graph.edges.size(); ++i) {
    if (absl::Status s = CheckEdgeEnds(*index, i, graph.edges[i]); !s.ok()) return s;
  }
  return index;
}

}  // namespace

const char* ConstraintKindName(ConstraintKind kind) {
  switch (kind) {
    case ConstraintKind::kSequential:
      return "SEQUENTIAL";
    case ConstraintKind::kLoopClosure:
      return "LOOP_CLOSURE";
  }
  return "UNKNOWN";
}

std::string PoseGraphNode::DebugString() const {
  return absl::StrFormat("PoseGraphNode{id=%d, pose=%s%s}", id, pose.DebugString(),
                         fixed ? ", fixed" : "");
}

std::string PoseGraphEdge::DebugString() const {
  return absl::StrFormat("PoseGraphEdge{%d -> %d, %s, T_from_to=%s, sigma=(%.4g m, %.4g m, %.4g "
                         "rad)}",
                         from, to, ConstraintKindName(kind), T_from_to.DebugString(),
                         std::sqrt(std::max(0.0, covariance(0, 0))),
                         std::sqrt(std::max(0.0, covariance(1, 1))),
                         std::sqrt(std::max(0.0, covariance(2, 2))));
}

absl::Status ValidateConstraintCovariance(const Eigen::Matrix3d& covariance) {
  if (!covariance.allFinite()) return absl::InvalidArgumentError("covariance is not finite");
  const double scale = covariance.cwiseAbs().maxCoeff();
  if ((covariance - covariance.transpose()).cwiseAbs().maxCoeff() > kSymmetryTolerance * scale) {
    return absl::InvalidArgumentError("covariance is not symmetric");
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(covariance,
                                                             Eigen::EigenvaluesOnly);
  const Eigen::Vector3d& lambda = eigen.eigenvalues();  // ascending
  if (eigen.info() != Eigen::Success || !(lambda(2) > 0.0) ||
      !(lambda(0) > kMinCovarianceEigenvalueRatio * lambda(2))) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "covariance is not positive definite (singular): eigenvalues %.3g, %.3g, %.3g", lambda(0),
        lambda(1), lambda(2)));
  }
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Matrix3d> SqrtInformation(const Eigen::Matrix3d& covariance) {
  if (absl::Status s = ValidateConstraintCovariance(covariance); !s.ok()) return s;
  const Eigen::Matrix3d symmetric = 0.5 * (covariance + covariance.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(symmetric);
  const Eigen::Matrix3d& v = eigen.eigenvectors();
  const Eigen::Matrix3d information =
      v * eigen.eigenvalues().cwiseInverse().asDiagonal() * v.transpose();
  const Eigen::LLT<Eigen::Matrix3d> llt(0.5 * (information + information.transpose()));
  if (llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("covariance is not positive definite (information)");
  }
  const Eigen::Matrix3d upper = llt.matrixU();
  if (!upper.allFinite()) return absl::InvalidArgumentError("information is not finite");
  return upper;
}

absl::Status Validate(const PoseGraph& graph) {
  absl::StatusOr<absl::flat_hash_map<NodeId, int>> index = IndexNodes(graph);
  if (!index.ok()) return index.status();
  for (const PoseGraphNode& node : graph.nodes) {
    if (!IsFinite(node.pose)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("pose graph node %d has a non-finite pose %s", node.id,
                          node.pose.DebugString()));
    }
  }
  for (std::size_t i = 0; i < graph.edges.size(); ++i) {
    const PoseGraphEdge& edge = graph.edges[i];
    if (absl::Status s = CheckEdgeEnds(*index, i, edge); !s.ok()) return s;
    if (!IsFinite(edge.T_from_to)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "pose graph %s has a non-finite measurement %s", EdgeName(i, edge),
          edge.T_from_to.DebugString()));
    }
    if (absl::Status s = ValidateConstraintCovariance(edge.covariance); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("pose graph %s: %s", EdgeName(i, edge), s.message()));
    }
    if (edge.kind != ConstraintKind::kSequential && edge.kind != ConstraintKind::kLoopClosure) {
      return absl::InvalidArgumentError(
          absl::StrFormat("pose graph %s has an unknown kind %d", EdgeName(i, edge),
                          static_cast<int>(edge.kind)));
    }
    if (!(edge.initial_switch >= 0.0 && edge.initial_switch <= 1.0)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "pose graph %s has initial_switch %g outside [0, 1]", EdgeName(i, edge),
          edge.initial_switch));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<std::vector<NodeId>>> ConnectedComponents(const PoseGraph& graph) {
  absl::StatusOr<absl::flat_hash_map<NodeId, int>> index = IndexAndCheckEnds(graph);
  if (!index.ok()) return index.status();
  const std::vector<std::vector<int>> adjacent = Adjacency(graph, *index);

  // Visit the nodes in ascending id so that components come out ordered by their lowest id.
  std::vector<int> order(graph.nodes.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return graph.nodes[a].id < graph.nodes[b].id; });
  std::vector<bool> seen(graph.nodes.size(), false);
  std::vector<std::vector<NodeId>> components;
  std::vector<int> stack;
  for (const int start : order) {
    if (seen[start]) continue;
    std::vector<NodeId>& component = components.emplace_back();
    seen[start] = true;
    stack.push_back(start);
    while (!stack.empty()) {
      const int n = stack.back();
      stack.pop_back();
      component.push_back(graph.nodes[n].id);
      for (const int m : adjacent[n]) {
        if (!seen[m]) {
          seen[m] = true;
          stack.push_back(m);
        }
      }
    }
    std::sort(component.begin(), component.end());
  }
  return components;
}

absl::StatusOr<std::vector<NodeId>> NodesWithinHops(const PoseGraph& graph,
                                                    std::span<const NodeId> seeds, int hops) {
  if (hops < 0) return absl::InvalidArgumentError(absl::StrFormat("hops %d < 0", hops));
  absl::StatusOr<absl::flat_hash_map<NodeId, int>> index = IndexAndCheckEnds(graph);
  if (!index.ok()) return index.status();
  const std::vector<std::vector<int>> adjacent = Adjacency(graph, *index);

  // Breadth-first from all seeds at once; depth[n] is the hop distance to the nearest seed.
  std::vector<int> depth(graph.nodes.size(), std::numeric_limits<int>::max());
  std::deque<int> queue;
  for (const NodeId seed : seeds) {
    const auto it = index->find(seed);
    if (it == index->end()) {
      return absl::InvalidArgumentError(absl::StrFormat("window seed %d is not a node", seed));
    }
    if (depth[it->second] != 0) {
      depth[it->second] = 0;
      queue.push_back(it->second);
    }
  }
  std::vector<NodeId> within;
  while (!queue.empty()) {
    const int n = queue.front();
    queue.pop_front();
    within.push_back(graph.nodes[n].id);
    if (depth[n] == hops) continue;
    for (const int m : adjacent[n]) {
      if (depth[m] == std::numeric_limits<int>::max()) {
        depth[m] = depth[n] + 1;
        queue.push_back(m);
      }
    }
  }
  std::sort(within.begin(), within.end());
  return within;
}

}  // namespace panoloc::core

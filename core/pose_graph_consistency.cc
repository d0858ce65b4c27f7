#include "core/pose_graph_consistency.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <functional>
#include <limits>
#include <queue>
#include <utility>

#include <Eigen/Cholesky>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

// The lever arm at which a rotational variance is counted as a translational one when ranking
// paths, metres: the order of the spacing of reference scans.
constexpr double kPathLeverArmM = 1.0;

double PathWeight(const Eigen::Matrix3d& covariance) {
  return covariance(0, 0) + covariance(1, 1) + kPathLeverArmM * kPathLeverArmM * covariance(2, 2);
}

struct Leg {
  int edge = -1;
  int next = -1;          // node index at the other end
  bool reversed = false;  // travelled to -> from
};

}  // namespace

const char* CycleVerdictName(CycleVerdict verdict) {
  switch (verdict) {
    case CycleVerdict::kConsistent:
      return "CONSISTENT";
    case CycleVerdict::kInconsistent:
      return "INCONSISTENT";
    case CycleVerdict::kNoCycle:
      return "NO_CYCLE";
  }
  return "UNKNOWN";
}

std::string CycleCheckResult::DebugString() const {
  return absl::StrFormat(
      "CycleCheckResult{%s, chi2=%.4g, path of %d nodes, T_path=%s, e=(%.4f m, %.4f m, %.4f "
      "rad)}",
      CycleVerdictName(verdict), chi2, path.size(), T_from_to_path.pose.DebugString(),
      discrepancy(0), discrepancy(1), discrepancy(2));
}

absl::Status Validate(const CycleCheckOptions& options) {
  if (!(options.max_chi2 > 0.0) || !std::isfinite(options.max_chi2)) {
    return absl::InvalidArgumentError("max_chi2 must be > 0 and finite");
  }
  return absl::OkStatus();
}

PoseWithCovariance InvertRelativePose(const PoseWithCovariance& T_a_b) {
  const double c = std::cos(T_a_b.pose.phi());
  const double s = std::sin(T_a_b.pose.phi());
  const double x = T_a_b.pose.x();
  const double y = T_a_b.pose.y();
  // T^-1 = (-R^T t, -phi); the derivative of -R^T t by phi is (s x - c y, c x + s y).
  Eigen::Matrix3d j;
  j << -c, -s, s * x - c * y,  //
      s, -c, c * x + s * y,    //
      0.0, 0.0, -1.0;
  PoseWithCovariance out;
  out.pose = T_a_b.pose.inverse();
  out.covariance = j * T_a_b.covariance * j.transpose();
  out.covariance = 0.5 * (out.covariance + out.covariance.transpose());
  return out;
}

absl::StatusOr<CycleCheckResult> CheckCycleConsistency(const PoseGraph& graph,
                                                       const PoseGraphEdge& candidate,
                                                       const CycleCheckOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (absl::Status s = Validate(graph); !s.ok()) return s;
  absl::flat_hash_map<NodeId, int> index;
  for (std::size_t i = 0; i < graph.nodes.size(); ++i) {
    index.emplace(graph.nodes[i].id, static_cast<int>(i));
  }
  for (const NodeId end : {candidate.from, candidate.to}) {
    if (!index.contains(end)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "loop candidate %d -> %d references unknown node %d", candidate.from, candidate.to, end));
    }
  }
  if (candidate.from == candidate.to) {
    return absl::InvalidArgumentError(
        absl::StrFormat("loop candidate joins node %d to itself", candidate.from));
  }
  const Pose2& measured = candidate.T_from_to;
  if (!std::isfinite(measured.x()) || !std::isfinite(measured.y()) ||
      !std::isfinite(measured.phi())) {
    return absl::InvalidArgumentError(
        absl::StrFormat("loop candidate %d -> %d has a non-finite measurement %s", candidate.from,
                        candidate.to, measured.DebugString()));
  }
  if (absl::Status s = ValidateConstraintCovariance(candidate.covariance); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrFormat("loop candidate %d -> %d: %s",
                                                      candidate.from, candidate.to, s.message()));
  }

  const int num_nodes = static_cast<int>(graph.nodes.size());
  std::vector<std::vector<Leg>> legs(num_nodes);
  for (std::size_t e = 0; e < graph.edges.size(); ++e) {
    const int a = index.at(graph.edges[e].from);
    const int b = index.at(graph.edges[e].to);
    legs[a].push_back({static_cast<int>(e), b, false});
    legs[b].push_back({static_cast<int>(e), a, true});
  }

  // Dijkstra from `from` until `to` is settled.
  const int source = index.at(candidate.from);
  const int target = index.at(candidate.to);
  std::vector<double> distance(num_nodes, std::numeric_limits<double>::infinity());
  std::vector<Leg> arrived_by(num_nodes);
  using Entry = std::pair<double, int>;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> queue;
  distance[source] = 0.0;
  queue.emplace(0.0, source);
  while (!queue.empty()) {
    const auto [d, n] = queue.top();
    queue.pop();
    if (d > distance[n]) continue;
    if (n == target) break;
    for (const Leg& leg : legs[n]) {
      const double through = d + PathWeight(graph.edges[leg.edge].covariance);
      if (through < distance[leg.next]) {
        distance[leg.next] = through;
        arrived_by[leg.next] = leg;
        queue.emplace(through, leg.next);
      }
    }
  }

  CycleCheckResult result;
  if (!std::isfinite(distance[target])) return result;  // kNoCycle

  std::vector<Leg> path;  // target back to source
  for (int n = target; n != source;) {
    const Leg& leg = arrived_by[n];
    path.push_back(leg);
    const PoseGraphEdge& edge = graph.edges[leg.edge];
    n = index.at(leg.reversed ? edge.to : edge.from);
  }
  std::reverse(path.begin(), path.end());
  result.path.push_back(candidate.from);
  PoseWithCovariance composed;  // identity with zero covariance at `from`
  for (const Leg& leg : path) {
    const PoseGraphEdge& edge = graph.edges[leg.edge];
    const PoseWithCovariance step{edge.T_from_to, edge.covariance};
    composed = Concatenate(composed, leg.reversed ? InvertRelativePose(step) : step);  // (6.28)
    result.path.push_back(graph.nodes[leg.next].id);
  }
  result.T_from_to_path = composed;

  result.discrepancy << measured.x() - composed.pose.x(), measured.y() - composed.pose.y(),
      NormalizeAngle(measured.phi() - composed.pose.phi());
  const Eigen::Matrix3d total = candidate.covariance + composed.covariance;
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(0.5 * (total + total.transpose()));
  result.chi2 = result.discrepancy.dot(ldlt.solve(result.discrepancy));
  result.verdict = result.chi2 <= options.max_chi2 ? CycleVerdict::kConsistent
                                                   : CycleVerdict::kInconsistent;
  return result;
}

}  // namespace panoloc::core

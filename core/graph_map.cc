#include "core/graph_map.h"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <queue>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

// Tolerance of the symmetry check of a covariance, relative to its largest entry.
constexpr double kSymmetryTolerance = 1e-9;

bool IsFinite(const Eigen::Vector2d& v) { return std::isfinite(v.x()) && std::isfinite(v.y()); }

const char* KindName(EdgeKind kind) {
  switch (kind) {
    case EdgeKind::kDirect:
      return "direct";
    case EdgeKind::kWaypoints:
      return "waypoints";
    case EdgeKind::kTopological:
      return "topological";
  }
  return "unknown";
}

bool IsKnownDirective(TopologicalDirective d) {
  switch (d) {
    case TopologicalDirective::kNone:
    case TopologicalDirective::kFollowWallLeft:
    case TopologicalDirective::kFollowWallRight:
    case TopologicalDirective::kFollowCorridor:
    case TopologicalDirective::kGoStraight:
      return true;
  }
  return false;
}

}  // namespace

std::string Node::DebugString() const {
  return absl::StrFormat("Node{id=%d, frame=%d, X=%s, s=[%.4f m, %.4f m, %.3f deg], %d segments%s}",
                         id, frame, pose.DebugString(), std::sqrt(std::max(0.0, covariance(0, 0))),
                         std::sqrt(std::max(0.0, covariance(1, 1))),
                         std::sqrt(std::max(0.0, covariance(2, 2))) * 180.0 / std::numbers::pi,
                         scan.size(), raw_scan.has_value() ? ", raw" : "");
}

std::string Edge::DebugString() const {
  std::string s = absl::StrFormat("Edge{%d -> %d, %s", from, to, KindName(attributes.kind));
  if (attributes.kind == EdgeKind::kWaypoints) {
    absl::StrAppend(&s, ", ", attributes.waypoints.size(), " waypoints");
  } else if (attributes.kind == EdgeKind::kTopological) {
    absl::StrAppendFormat(&s, ", bearing=%.1f deg, directive=%d",
                          attributes.bearing_rad * 180.0 / std::numbers::pi,
                          static_cast<int>(attributes.directive));
  }
  if (attributes.length_m.has_value()) absl::StrAppendFormat(&s, ", %.2f m", *attributes.length_m);
  absl::StrAppend(&s, "}");
  return s;
}

absl::Status Validate(const EdgeAttributes& a) {
  if (a.length_m.has_value() && !(std::isfinite(*a.length_m) && *a.length_m >= 0.0)) {
    return absl::InvalidArgumentError("edge length_m must be finite and >= 0");
  }
  if (a.measured.has_value()) {
    const MeasuredDisplacement& m = *a.measured;
    const Eigen::Matrix3d& c = m.covariance;
    if (!std::isfinite(m.T_from_to.x()) || !std::isfinite(m.T_from_to.y()) ||
        !std::isfinite(m.T_from_to.phi()) || !c.allFinite()) {
      return absl::InvalidArgumentError("edge measured displacement must be finite");
    }
    if ((c - c.transpose()).cwiseAbs().maxCoeff() > 1e-9 * (1.0 + c.cwiseAbs().maxCoeff()) ||
        Eigen::LLT<Eigen::Matrix3d>(c).info() != Eigen::Success) {
      return absl::InvalidArgumentError(
          "edge measured covariance must be symmetric positive definite");
    }
  }
  if (!IsKnownDirective(a.directive)) {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown topological directive ", static_cast<int>(a.directive)));
  }
  switch (a.kind) {
    case EdgeKind::kDirect:
      if (!a.waypoints.empty() || a.directive != TopologicalDirective::kNone) {
        return absl::InvalidArgumentError("a direct edge has no waypoints and no directive");
      }
      return absl::OkStatus();
    case EdgeKind::kWaypoints:
      if (a.waypoints.empty()) {
        return absl::InvalidArgumentError("a waypoints edge needs at least one waypoint");
      }
      if (a.directive != TopologicalDirective::kNone) {
        return absl::InvalidArgumentError("a waypoints edge has no directive");
      }
      for (const Eigen::Vector2d& w : a.waypoints) {
        if (!IsFinite(w)) return absl::InvalidArgumentError("non-finite waypoint");
      }
      return absl::OkStatus();
    case EdgeKind::kTopological:
      if (!a.waypoints.empty()) {
        return absl::InvalidArgumentError("a topological edge has no waypoints");
      }
      if (!std::isfinite(a.bearing_rad)) {
        return absl::InvalidArgumentError("non-finite bearing");
      }
      return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown edge kind ", static_cast<int>(a.kind)));
}

absl::Status Validate(const RouteOptions& options) {
  if (!(std::isfinite(options.unknown_inter_frame_length_m) &&
        options.unknown_inter_frame_length_m >= 0.0)) {
    return absl::InvalidArgumentError("unknown_inter_frame_length_m must be finite and >= 0");
  }
  return absl::OkStatus();
}

absl::Status GraphMap::ValidatePose(const Pose2& pose, const Eigen::Matrix3d& covariance) {
  if (!std::isfinite(pose.x()) || !std::isfinite(pose.y()) || !std::isfinite(pose.phi())) {
    return absl::InvalidArgumentError(absl::StrCat("non-finite pose ", pose.DebugString()));
  }
  if (!covariance.allFinite()) return absl::InvalidArgumentError("non-finite covariance");
  const double scale = std::max(1.0, covariance.cwiseAbs().maxCoeff());
  if ((covariance - covariance.transpose()).cwiseAbs().maxCoeff() > kSymmetryTolerance * scale) {
    return absl::InvalidArgumentError("covariance is not symmetric");
  }
  if ((covariance.diagonal().array() < 0.0).any()) {
    return absl::InvalidArgumentError("covariance has a negative variance");
  }
  return absl::OkStatus();
}

absl::StatusOr<FrameId> GraphMap::AddFrame(Frame frame) {
  if (frame.id == kNoFrame) {
    frame.id = next_frame_id_;
  } else if (frame.id < 0) {
    return absl::InvalidArgumentError(absl::StrCat("invalid frame id ", frame.id));
  } else if (frames_.contains(frame.id)) {
    return absl::AlreadyExistsError(absl::StrCat("frame ", frame.id, " already exists"));
  }
  const FrameId id = frame.id;
  next_frame_id_ = std::max(next_frame_id_, id + 1);
  frames_[id].frame = std::move(frame);
  return id;
}

absl::StatusOr<NodeId> GraphMap::AddNode(Node node) {
  auto frame_it = frames_.find(node.frame);
  if (frame_it == frames_.end()) {
    return absl::NotFoundError(absl::StrCat("frame ", node.frame, " not found"));
  }
  if (node.id == kNoNode) {
    node.id = next_node_id_;
  } else if (node.id < 0) {
    return absl::InvalidArgumentError(absl::StrCat("invalid node id ", node.id));
  } else if (nodes_.contains(node.id)) {
    return absl::AlreadyExistsError(absl::StrCat("node ", node.id, " already exists"));
  }
  if (absl::Status s = ValidatePose(node.pose, node.covariance); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("node ", node.id, ": ", s.message()));
  }
  if (!std::isfinite(node.stamp_s)) {
    return absl::InvalidArgumentError(absl::StrCat("node ", node.id, ": non-finite stamp"));
  }
  FrameRecord& record = frame_it->second;
  if (record.initial_node == kNoNode) {
    // The initial node identifies the origin of its frame and is exact by definition (6.4.1).
    if (node.pose.translation() != Eigen::Vector2d::Zero() || node.pose.phi() != 0.0 ||
        !node.covariance.isZero(0.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("node ", node.id, " is the initial node of frame ", node.frame,
                       " and must have the identity pose and zero covariance"));
    }
    record.initial_node = node.id;
  }
  const NodeId id = node.id;
  record.nodes.insert(std::upper_bound(record.nodes.begin(), record.nodes.end(), id), id);
  next_node_id_ = std::max(next_node_id_, id + 1);
  nodes_.emplace(id, std::move(node));
  return id;
}

absl::StatusOr<NodeId> GraphMap::AddInitialNode(Node node, Frame frame) {
  if (frame.id != kNoFrame && frame.id < 0) {
    return absl::InvalidArgumentError(absl::StrCat("invalid frame id ", frame.id));
  }
  if (node.id != kNoNode && (node.id < 0 || nodes_.contains(node.id))) {
    return absl::InvalidArgumentError(absl::StrCat("invalid or used node id ", node.id));
  }
  if (!std::isfinite(node.stamp_s)) return absl::InvalidArgumentError("non-finite stamp");
  absl::StatusOr<FrameId> frame_id = AddFrame(std::move(frame));
  if (!frame_id.ok()) return frame_id.status();
  node.frame = *frame_id;
  node.pose = Pose2();
  node.covariance.setZero();
  return AddNode(std::move(node));
}

absl::Status GraphMap::AddEdge(const Edge& edge) {
  if (!nodes_.contains(edge.from)) {
    return absl::NotFoundError(absl::StrCat("node ", edge.from, " not found"));
  }
  if (!nodes_.contains(edge.to)) {
    return absl::NotFoundError(absl::StrCat("node ", edge.to, " not found"));
  }
  if (edge.from == edge.to) {
    return absl::InvalidArgumentError(absl::StrCat("self loop at node ", edge.from));
  }
  if (absl::Status s = Validate(edge.attributes); !s.ok()) return s;
  auto [it, inserted] = out_[edge.from].emplace(edge.to, edge);
  if (!inserted) {
    return absl::AlreadyExistsError(
        absl::StrCat("edge ", edge.from, " -> ", edge.to, " already exists"));
  }
  std::vector<NodeId>& in = in_[edge.to];
  in.insert(std::upper_bound(in.begin(), in.end(), edge.from), edge.from);
  ++num_edges_;
  return absl::OkStatus();
}

absl::Status GraphMap::SetEdgeAttributes(NodeId from, NodeId to, const EdgeAttributes& attributes) {
  auto it = out_.find(from);
  if (it == out_.end() || !it->second.contains(to)) {
    return absl::NotFoundError(absl::StrCat("edge ", from, " -> ", to, " not found"));
  }
  if (absl::Status s = Validate(attributes); !s.ok()) return s;
  it->second[to].attributes = attributes;
  return absl::OkStatus();
}

absl::Status GraphMap::SetNodePose(NodeId id, const Pose2& pose,
                                   const Eigen::Matrix3d& covariance) {
  auto it = nodes_.find(id);
  if (it == nodes_.end()) return absl::NotFoundError(absl::StrCat("node ", id, " not found"));
  if (frames_.at(it->second.frame).initial_node == id) {
    return absl::FailedPreconditionError(
        absl::StrCat("node ", id, " is an initial node; its pose is the frame's origin"));
  }
  if (absl::Status s = ValidatePose(pose, covariance); !s.ok()) return s;
  it->second.pose = pose;
  it->second.covariance = covariance;
  return absl::OkStatus();
}

const Node* GraphMap::FindNode(NodeId id) const {
  auto it = nodes_.find(id);
  return it == nodes_.end() ? nullptr : &it->second;
}

const Frame* GraphMap::FindFrame(FrameId id) const {
  auto it = frames_.find(id);
  return it == frames_.end() ? nullptr : &it->second.frame;
}

const Edge* GraphMap::FindEdge(NodeId from, NodeId to) const {
  auto it = out_.find(from);
  if (it == out_.end()) return nullptr;
  auto jt = it->second.find(to);
  return jt == it->second.end() ? nullptr : &jt->second;
}

std::vector<NodeId> GraphMap::NodeIds() const {
  std::vector<NodeId> ids;
  ids.reserve(nodes_.size());
  for (const auto& [id, node] : nodes_) ids.push_back(id);
  return ids;
}

std::vector<FrameId> GraphMap::FrameIds() const {
  std::vector<FrameId> ids;
  ids.reserve(frames_.size());
  for (const auto& [id, record] : frames_) ids.push_back(id);
  return ids;
}

std::vector<Edge> GraphMap::Edges() const {
  std::vector<Edge> edges;
  edges.reserve(num_edges_);
  for (const auto& [from, targets] : out_) {
    for (const auto& [to, edge] : targets) edges.push_back(edge);
  }
  return edges;
}

absl::StatusOr<NodeId> GraphMap::InitialNode(FrameId frame) const {
  auto it = frames_.find(frame);
  if (it == frames_.end()) return absl::NotFoundError(absl::StrCat("frame ", frame, " not found"));
  return it->second.initial_node;
}

NodeId GraphMap::LastNode() const { return nodes_.empty() ? kNoNode : nodes_.rbegin()->first; }

absl::StatusOr<std::vector<NodeId>> GraphMap::NodesInFrame(FrameId frame) const {
  auto it = frames_.find(frame);
  if (it == frames_.end()) return absl::NotFoundError(absl::StrCat("frame ", frame, " not found"));
  return it->second.nodes;
}

absl::StatusOr<std::vector<NodeId>> GraphMap::NodesWithinRadius(FrameId frame,
                                                                const Eigen::Vector2d& point_m,
                                                                double radius_m) const {
  if (!IsFinite(point_m)) return absl::InvalidArgumentError("non-finite point");
  if (!(std::isfinite(radius_m) && radius_m >= 0.0)) {
    return absl::InvalidArgumentError("radius_m must be finite and >= 0");
  }
  absl::StatusOr<std::vector<NodeId>> all =
      NearestNodes(frame, point_m, std::numeric_limits<int>::max());
  if (!all.ok()) return all.status();
  std::vector<NodeId> result;
  for (NodeId id : *all) {
    if ((nodes_.at(id).pose.translation() - point_m).norm() > radius_m) break;
    result.push_back(id);
  }
  return result;
}

absl::StatusOr<std::vector<NodeId>> GraphMap::NearestNodes(FrameId frame,
                                                           const Eigen::Vector2d& point_m,
                                                           int max_count) const {
  if (!IsFinite(point_m)) return absl::InvalidArgumentError("non-finite point");
  if (max_count < 0) return absl::InvalidArgumentError("max_count must be >= 0");
  auto it = frames_.find(frame);
  if (it == frames_.end()) return absl::NotFoundError(absl::StrCat("frame ", frame, " not found"));
  std::vector<std::pair<double, NodeId>> by_distance;
  by_distance.reserve(it->second.nodes.size());
  for (NodeId id : it->second.nodes) {
    by_distance.emplace_back((nodes_.at(id).pose.translation() - point_m).squaredNorm(), id);
  }
  const size_t n = std::min(by_distance.size(), static_cast<size_t>(max_count));
  std::partial_sort(by_distance.begin(), by_distance.begin() + n, by_distance.end());
  std::vector<NodeId> result;
  result.reserve(n);
  for (size_t i = 0; i < n; ++i) result.push_back(by_distance[i].second);
  return result;
}

absl::StatusOr<std::vector<NodeId>> GraphMap::Neighbours(NodeId id, EdgeDirection direction) const {
  if (!nodes_.contains(id)) return absl::NotFoundError(absl::StrCat("node ", id, " not found"));
  std::vector<NodeId> result;
  if (direction != EdgeDirection::kIncoming) {
    if (auto it = out_.find(id); it != out_.end()) {
      for (const auto& [to, edge] : it->second) result.push_back(to);
    }
  }
  if (direction != EdgeDirection::kOutgoing) {
    if (auto it = in_.find(id); it != in_.end()) {
      result.insert(result.end(), it->second.begin(), it->second.end());
    }
  }
  std::sort(result.begin(), result.end());
  result.erase(std::unique(result.begin(), result.end()), result.end());
  return result;
}

absl::StatusOr<std::vector<Edge>> GraphMap::OutgoingEdges(NodeId id) const {
  if (!nodes_.contains(id)) return absl::NotFoundError(absl::StrCat("node ", id, " not found"));
  std::vector<Edge> result;
  if (auto it = out_.find(id); it != out_.end()) {
    for (const auto& [to, edge] : it->second) result.push_back(edge);
  }
  return result;
}

absl::StatusOr<std::vector<Edge>> GraphMap::IncomingEdges(NodeId id) const {
  if (!nodes_.contains(id)) return absl::NotFoundError(absl::StrCat("node ", id, " not found"));
  std::vector<Edge> result;
  if (auto it = in_.find(id); it != in_.end()) {
    for (NodeId from : it->second) result.push_back(out_.at(from).at(id));
  }
  return result;
}

double GraphMap::EdgeLength(const Edge& edge, const RouteOptions& options) const {
  const Node* from = FindNode(edge.from);
  const Node* to = FindNode(edge.to);
  if (from == nullptr || to == nullptr || from->frame != to->frame) {
    return edge.attributes.length_m.value_or(options.unknown_inter_frame_length_m);
  }
  double length = 0.0;
  Eigen::Vector2d last = from->pose.translation();
  if (edge.attributes.kind == EdgeKind::kWaypoints) {
    for (const Eigen::Vector2d& w : edge.attributes.waypoints) {
      length += (w - last).norm();
      last = w;
    }
  }
  length += (to->pose.translation() - last).norm();
  return length;
}

absl::StatusOr<Route> GraphMap::ShortestRoute(NodeId from, NodeId to,
                                              const RouteOptions& options) const {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (!nodes_.contains(from)) return absl::NotFoundError(absl::StrCat("node ", from, " not found"));
  if (!nodes_.contains(to)) return absl::NotFoundError(absl::StrCat("node ", to, " not found"));

  // Dijkstra over the directed edges (and, if allowed, their reverses).
  struct Reached {
    double distance = std::numeric_limits<double>::infinity();
    NodeId previous = kNoNode;
    const Edge* edge = nullptr;
    bool reversed = false;
    bool done = false;
  };
  std::map<NodeId, Reached> reached;
  using Item = std::pair<double, NodeId>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  reached[from].distance = 0.0;
  queue.emplace(0.0, from);
  while (!queue.empty()) {
    const auto [distance, id] = queue.top();
    queue.pop();
    Reached& current = reached[id];
    if (current.done) continue;
    current.done = true;
    if (id == to) break;
    auto relax = [&](NodeId next, const Edge& edge, bool reversed) {
      const double d = distance + EdgeLength(edge, options);
      Reached& r = reached[next];
      if (!r.done && d < r.distance) {
        r.distance = d;
        r.previous = id;
        r.edge = &edge;
        r.reversed = reversed;
        queue.emplace(d, next);
      }
    };
    if (auto it = out_.find(id); it != out_.end()) {
      for (const auto& [next, edge] : it->second) relax(next, edge, false);
    }
    if (options.allow_reverse) {
      if (auto it = in_.find(id); it != in_.end()) {
        for (NodeId next : it->second) relax(next, out_.at(next).at(id), true);
      }
    }
  }
  auto goal = reached.find(to);
  if (goal == reached.end() || !goal->second.done) {
    return absl::NotFoundError(absl::StrCat("no route from node ", from, " to node ", to));
  }
  Route route;
  route.length_m = goal->second.distance;
  for (NodeId id = to; id != from; id = reached.at(id).previous) {
    const Reached& r = reached.at(id);
    route.nodes.push_back(id);
    route.steps.push_back(RouteStep{*r.edge, r.reversed, EdgeLength(*r.edge, options)});
  }
  route.nodes.push_back(from);
  std::reverse(route.nodes.begin(), route.nodes.end());
  std::reverse(route.steps.begin(), route.steps.end());
  return route;
}

std::string GraphMap::DebugString() const {
  std::string s = absl::StrFormat("GraphMap{%d frames, %d nodes, %d edges", num_frames(),
                                  num_nodes(), num_edges());
  for (const auto& [id, record] : frames_) {
    absl::StrAppendFormat(&s, "; frame %d: %d nodes, initial %d", id, record.nodes.size(),
                          record.initial_node);
  }
  absl::StrAppend(&s, "}");
  return s;
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_GRAPH_MAP_H_
#define PANOLOC_CORE_GRAPH_MAP_H_

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/scan.h"

namespace panoloc::core {

// The attributed, directed graph map of section 6.4.1.
//
// Nodes are places: the pose X of the sensor where a reference scan was taken, its covariance
// C_X, the scan itself (line segments with their statistics; the raw samples optionally) and the
// local coordinate system ("frame") the pose is expressed in. Edges are the paths between places,
// attributed with nothing (a direct path), a list of intermediate waypoints (the direct path is
// obstructed), or an approximate bearing plus a topological directive such as "follow the wall"
// (only partial localization is possible along the way, e.g. in a corridor). The map holds several
// frames connected only by edges; the first node of each frame, its initial node, identifies the
// frame's origin and therefore has the identity pose and zero uncertainty.
//
// Ids are assigned in increasing order and never reused, so that a stored map can be continued;
// explicit ids may be given to restore a map. Thread-compatible: concurrent const calls are safe,
// any mutation needs exclusive access.

using NodeId = int64_t;
using FrameId = int64_t;
inline constexpr NodeId kNoNode = -1;
inline constexpr FrameId kNoFrame = -1;

// A local coordinate system. Its initial node is the first node added to it.
struct Frame {
  FrameId id = kNoFrame;
  // Free text for people (e.g. "lab 2.07"), may be empty.
  std::string label;
};

struct Node {
  NodeId id = kNoNode;
  FrameId frame = kNoFrame;
  // X: the pose of the sensor in `frame` when `scan` was taken (T_frame_sensor).
  Pose2 pose;
  // C_X: covariance of (x, y, phi) of `pose`, metres and radians; symmetric, non-negative
  // diagonal, finite. Zero for an initial node.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  // The reference scan L_t of this place, in the sensor frame.
  SegmentScan scan;
  // The raw samples of that scan, when kept.
  std::optional<Scan> raw_scan;
  // Time the scan was taken, seconds (the clock of the scans).
  double stamp_s = 0.0;

  std::string DebugString() const;
};

// On-disk values: never renumber, only append.
enum class EdgeKind : int {
  kDirect = 0,       // a direct path, no attributes (6.4.1)
  kWaypoints = 1,    // go through `waypoints` in order, then to the target
  kTopological = 2,  // head along `bearing_rad` and follow `directive` until relocalized
};

// On-disk values: never renumber, only append.
enum class TopologicalDirective : int {
  kNone = 0,
  kFollowWallLeft = 1,   // keep the wall on the left
  kFollowWallRight = 2,  // keep the wall on the right
  kFollowCorridor = 3,   // stay between two parallel walls
  kGoStraight = 4,       // keep the bearing
};

// A displacement measured on the way between two nodes: X_from^-1 X_to with the covariance of
// its (x, y, phi), metres and radians.
struct MeasuredDisplacement {
  Pose2 T_from_to;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
};

struct EdgeAttributes {
  EdgeKind kind = EdgeKind::kDirect;
  // kWaypoints only: intermediate positions, metres, in the frame of the source node. Non-empty
  // for kWaypoints, empty otherwise.
  std::vector<Eigen::Vector2d> waypoints;
  // kTopological only: approximate heading to take, radians, in the frame of the source node.
  double bearing_rad = 0.0;
  // kTopological only: what to do along the way; kNone otherwise.
  TopologicalDirective directive = TopologicalDirective::kNone;
  // Approximate length of the path, metres, >= 0, when known (e.g. from odometry). Used as the
  // routing cost of edges whose length the node poses do not give (edges between frames).
  std::optional<double> length_m;
  // The displacement from -> to as the engine measured it on the way, when it did. On an edge
  // between two frames the nodes' poses (each in its own frame) do not give it, so the engine
  // records what the laser, the odometry or its motion model made of the way from the source
  // node to the target node; the loop-closure pass (core/loop_closure.h) joins the frames by
  // it. Finite, with a symmetric positive definite covariance.
  std::optional<MeasuredDisplacement> measured;
};

// A directed edge from -> to. At most one edge per ordered pair of nodes.
struct Edge {
  NodeId from = kNoNode;
  NodeId to = kNoNode;
  EdgeAttributes attributes;

  std::string DebugString() const;
};

absl::Status Validate(const EdgeAttributes& attributes);

struct RouteOptions {
  // Routing cost of an edge between two frames whose length_m is unknown, metres, >= 0. Such an
  // edge has no geometric length (the frames are unrelated geometrically); 10 m prefers a short
  // geometric detour within a frame over an unknown inter-frame passage.
  double unknown_inter_frame_length_m = 10.0;
  // When true, edges may also be travelled against their direction (the robot can usually go
  // back the way it came). False: only from -> to, the thesis's directed graph.
  bool allow_reverse = false;
};

absl::Status Validate(const RouteOptions& options);

// One leg of a route.
struct RouteStep {
  Edge edge;              // as stored in the map
  bool reversed = false;  // travelled to -> from (only with allow_reverse)
  double length_m = 0.0;  // routing cost of this leg
};

struct Route {
  std::vector<NodeId> nodes;     // from ... to; a single node when from == to
  std::vector<RouteStep> steps;  // nodes.size() - 1 legs, in travel order
  double length_m = 0.0;         // sum of the step lengths
};

enum class EdgeDirection { kOutgoing, kIncoming, kBoth };

class GraphMap {
 public:
  GraphMap() = default;

  // Adds a frame. frame.id == kNoFrame assigns the next free id; an explicit id must be >= 0 and
  // unused (AlreadyExists).
  absl::StatusOr<FrameId> AddFrame(Frame frame = {});

  // Adds a node to an existing frame (NotFound otherwise). node.id == kNoNode assigns the next
  // free id; an explicit id must be >= 0 and unused (AlreadyExists). InvalidArgument for a
  // non-finite pose or stamp, an invalid covariance, or a frame's first node whose pose is not
  // the identity or whose covariance is not zero.
  absl::StatusOr<NodeId> AddNode(Node node);

  // Adds a frame together with its initial node at the origin with zero uncertainty (6.4.1):
  // the node's pose and covariance are overwritten.
  absl::StatusOr<NodeId> AddInitialNode(Node node, Frame frame = {});

  // Adds a directed edge. NotFound for unknown nodes, InvalidArgument for a self loop or invalid
  // attributes, AlreadyExists when from -> to is already there.
  absl::Status AddEdge(const Edge& edge);
  // Replaces the attributes of an existing edge (NotFound otherwise).
  absl::Status SetEdgeAttributes(NodeId from, NodeId to, const EdgeAttributes& attributes);

  // Replaces pose and covariance of a node (e.g. after refinement); same checks as AddNode. An
  // initial node cannot be moved (FailedPrecondition).
  absl::Status SetNodePose(NodeId id, const Pose2& pose, const Eigen::Matrix3d& covariance);

  int num_nodes() const { return static_cast<int>(nodes_.size()); }
  int num_frames() const { return static_cast<int>(frames_.size()); }
  int num_edges() const { return num_edges_; }
  bool empty() const { return nodes_.empty(); }

  // Null when absent. Pointers stay valid until the map is destroyed or moved.
  const Node* FindNode(NodeId id) const;
  const Frame* FindFrame(FrameId id) const;
  const Edge* FindEdge(NodeId from, NodeId to) const;
  bool HasEdge(NodeId from, NodeId to) const { return FindEdge(from, to) != nullptr; }

  // All ids, ascending.
  std::vector<NodeId> NodeIds() const;
  std::vector<FrameId> FrameIds() const;
  // All edges, ordered by (from, to).
  std::vector<Edge> Edges() const;

  // The initial node of a frame; kNoNode for a frame without nodes. NotFound for an unknown
  // frame.
  absl::StatusOr<NodeId> InitialNode(FrameId frame) const;
  // The node with the highest id (the most recently added one), kNoNode when empty.
  NodeId LastNode() const;
  // Next ids that AddNode / AddFrame would assign.
  NodeId next_node_id() const { return next_node_id_; }
  FrameId next_frame_id() const { return next_frame_id_; }

  // --- Queries for navigation (end of 6.4.1) ---

  // The nodes of a frame, ascending id. NotFound for an unknown frame.
  absl::StatusOr<std::vector<NodeId>> NodesInFrame(FrameId frame) const;
  // The nodes of `frame` whose position lies within radius_m (>= 0, finite) of `point_m`
  // (metres, in `frame`), nearest first, ties by id.
  absl::StatusOr<std::vector<NodeId>> NodesWithinRadius(FrameId frame,
                                                        const Eigen::Vector2d& point_m,
                                                        double radius_m) const;
  // The at most `max_count` (>= 0) nodes of `frame` nearest to `point_m`, nearest first.
  absl::StatusOr<std::vector<NodeId>> NearestNodes(FrameId frame, const Eigen::Vector2d& point_m,
                                                   int max_count) const;
  // The nodes connected to `id` by an edge in the given direction, ascending, without
  // duplicates.
  absl::StatusOr<std::vector<NodeId>> Neighbours(
      NodeId id, EdgeDirection direction = EdgeDirection::kBoth) const;
  // Outgoing / incoming edges of a node, ordered by the other end's id.
  absl::StatusOr<std::vector<Edge>> OutgoingEdges(NodeId id) const;
  absl::StatusOr<std::vector<Edge>> IncomingEdges(NodeId id) const;

  // Routing cost of an edge: within one frame the length of the polyline from the source node
  // through the waypoints to the target node (the node poses give it), between frames
  // attributes.length_m or options.unknown_inter_frame_length_m.
  double EdgeLength(const Edge& edge, const RouteOptions& options = {}) const;

  // The shortest route from -> to over the edges (Dijkstra on EdgeLength), with the edges and
  // their attributes along it. Routes may cross frames only through edges. NotFound for an
  // unknown node or when no route exists; InvalidArgument for invalid options.
  absl::StatusOr<Route> ShortestRoute(NodeId from, NodeId to,
                                      const RouteOptions& options = {}) const;

  std::string DebugString() const;

 private:
  struct FrameRecord {
    Frame frame;
    std::vector<NodeId> nodes;      // ascending
    NodeId initial_node = kNoNode;  // the first node added
  };

  static absl::Status ValidatePose(const Pose2& pose, const Eigen::Matrix3d& covariance);

  std::map<FrameId, FrameRecord> frames_;
  std::map<NodeId, Node> nodes_;
  // Outgoing edges keyed by source, then target; incoming edges as source ids by target.
  std::map<NodeId, std::map<NodeId, Edge>> out_;
  std::map<NodeId, std::vector<NodeId>> in_;
  int num_edges_ = 0;
  NodeId next_node_id_ = 0;
  FrameId next_frame_id_ = 0;
};

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_GRAPH_MAP_H_

// kMapping between the laser's localizations: the displacement recorded on an edge into another
// frame, so that the frames of one map stay related for the pose graph (core/loop_closure.h).

#include <cmath>

#include "core/engine.h"
#include "core/loop_closure.h"
#include "core/pose_graph_consistency.h"

namespace panoloc::core {
namespace {

// Floors of the recovered displacement covariance: they keep it positive definite; the pose
// graph adds its own floors on top.
constexpr double kMinLinkSigmaM = 1e-3;
constexpr double kMinLinkSigmaRad = 1e-4;

// X_node^-1 P with the covariance gained on the way from the node to P, both in the node's frame
// (the node's covariance taken out of P's, inverting (6.29), SequentialCovariance).
PoseWithCovariance FromNode(const Node& node, const PoseWithCovariance& here) {
  return PoseWithCovariance{
      Pose2::Between(node.pose, here.pose),
      SequentialCovariance(node.pose, here.pose, node.covariance, here.covariance, kMinLinkSigmaM,
                           kMinLinkSigmaRad)};
}

}  // namespace

absl::Status Engine::LinkAcrossFrames(NodeId from, const PoseWithCovariance& here, NodeId to,
                                      const PoseWithCovariance& there, PoseEstimate& estimate) {
  if (from == kNoNode || to == kNoNode || from == to || map_.HasEdge(from, to)) {
    return absl::OkStatus();
  }
  if (absl::Status s = Link(from, to, /*topological=*/true, estimate); !s.ok()) return s;
  // from -> scan (in from's frame), then scan -> to (in to's frame): T = (X_from^-1 P_from)
  // (X_to^-1 P_to)^-1, the two independent (6.30).
  const PoseWithCovariance way =
      Concatenate(FromNode(*map_.FindNode(from), here),
                  InvertRelativePose(FromNode(*map_.FindNode(to), there)));
  if (!way.pose.translation().allFinite() || !std::isfinite(way.pose.phi()) ||
      !way.covariance.allFinite()) {
    return absl::OkStatus();  // nothing measurable: the edge stays topological only
  }
  EdgeAttributes attributes = map_.FindEdge(from, to)->attributes;
  attributes.measured = MeasuredDisplacement{way.pose, way.covariance};
  if (!Validate(attributes).ok()) return absl::OkStatus();
  return map_.SetEdgeAttributes(from, to, attributes);
}

}  // namespace panoloc::core

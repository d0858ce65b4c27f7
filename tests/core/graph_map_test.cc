#include "core/graph_map.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace panoloc::core {
namespace {

using ::testing::ElementsAre;
using ::testing::IsEmpty;

constexpr double kTol = 1e-12;

Node MakeNode(FrameId frame, double x, double y, double phi = 0.0) {
  Node node;
  node.frame = frame;
  node.pose = Pose2(x, y, phi);
  node.covariance = Eigen::Matrix3d::Identity() * 1e-4;
  return node;
}

// Frame 0: nodes 0 (origin), 1 (2, 0), 2 (2, 2), 3 (0, 2); frame 1: nodes 4 (origin), 5 (3, 0).
// Edges 0->1->2->3 and 0->3 (with a waypoint detour), 3->4 topological, 4->5.
class GraphMapQueryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(map_.AddInitialNode(Node{}).ok());
    ASSERT_TRUE(map_.AddNode(MakeNode(0, 2, 0)).ok());
    ASSERT_TRUE(map_.AddNode(MakeNode(0, 2, 2)).ok());
    ASSERT_TRUE(map_.AddNode(MakeNode(0, 0, 2)).ok());
    ASSERT_TRUE(map_.AddInitialNode(Node{}, Frame{kNoFrame, "corridor end"}).ok());
    ASSERT_TRUE(map_.AddNode(MakeNode(1, 3, 0)).ok());
    ASSERT_TRUE(map_.AddEdge({0, 1, {}}).ok());
    ASSERT_TRUE(map_.AddEdge({1, 2, {}}).ok());
    ASSERT_TRUE(map_.AddEdge({2, 3, {}}).ok());
    EdgeAttributes detour;
    detour.kind = EdgeKind::kWaypoints;
    detour.waypoints = {{-3, 0}, {-3, 2}};  // 3 + 2 + 3 = 8 m
    ASSERT_TRUE(map_.AddEdge({0, 3, detour}).ok());
    EdgeAttributes corridor;
    corridor.kind = EdgeKind::kTopological;
    corridor.bearing_rad = std::numbers::pi / 2;
    corridor.directive = TopologicalDirective::kFollowWallRight;
    corridor.length_m = 12.0;
    ASSERT_TRUE(map_.AddEdge({3, 4, corridor}).ok());
    ASSERT_TRUE(map_.AddEdge({4, 5, {}}).ok());
  }

  GraphMap map_;
};

TEST(GraphMapTest, InitialNodeOfEachFrameIsExactOrigin) {
  GraphMap map;
  Node node = MakeNode(kNoFrame, 5, 5, 1);
  absl::StatusOr<NodeId> id = map.AddInitialNode(node);
  ASSERT_TRUE(id.ok()) << id.status();
  const Node* stored = map.FindNode(*id);
  ASSERT_NE(stored, nullptr);
  EXPECT_EQ(stored->pose.translation(), Eigen::Vector2d::Zero());
  EXPECT_EQ(stored->pose.phi(), 0.0);
  EXPECT_TRUE(stored->covariance.isZero(0.0));
  EXPECT_EQ(*map.InitialNode(stored->frame), *id);
  // A frame's first node given explicitly must already be the exact origin.
  absl::StatusOr<FrameId> frame = map.AddFrame();
  ASSERT_TRUE(frame.ok());
  EXPECT_EQ(map.AddNode(MakeNode(*frame, 1, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  Node origin;
  origin.frame = *frame;
  EXPECT_TRUE(map.AddNode(origin).ok());
  EXPECT_EQ(map.SetNodePose(*id, Pose2(1, 0, 0), Eigen::Matrix3d::Zero()).code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(GraphMapTest, AssignsIncreasingIdsAndAcceptsExplicitOnes) {
  GraphMap map;
  ASSERT_TRUE(map.AddInitialNode(Node{}).ok());
  Node explicit_node = MakeNode(0, 1, 0);
  explicit_node.id = 10;
  EXPECT_EQ(*map.AddNode(explicit_node), 10);
  EXPECT_EQ(*map.AddNode(MakeNode(0, 2, 0)), 11);
  EXPECT_EQ(map.AddNode(explicit_node).status().code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(map.LastNode(), 11);
  EXPECT_EQ(map.next_node_id(), 12);
  EXPECT_EQ(map.AddFrame(Frame{0, ""}).status().code(), absl::StatusCode::kAlreadyExists);
}

TEST(GraphMapTest, RejectsBadInput) {
  GraphMap map;
  EXPECT_EQ(map.AddNode(MakeNode(3, 0, 0)).status().code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(map.AddInitialNode(Node{}).ok());
  Node bad = MakeNode(0, NAN, 0);
  EXPECT_EQ(map.AddNode(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = MakeNode(0, 1, 0);
  bad.covariance(0, 1) = 1.0;
  EXPECT_EQ(map.AddNode(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad.covariance = -Eigen::Matrix3d::Identity();
  EXPECT_EQ(map.AddNode(bad).status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(map.AddNode(MakeNode(0, 1, 0)).ok());
  EXPECT_EQ(map.AddEdge({0, 0, {}}).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(map.AddEdge({0, 7, {}}).code(), absl::StatusCode::kNotFound);
  EdgeAttributes empty_waypoints;
  empty_waypoints.kind = EdgeKind::kWaypoints;
  EXPECT_EQ(map.AddEdge({0, 1, empty_waypoints}).code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(map.AddEdge({0, 1, {}}).ok());
  EXPECT_EQ(map.AddEdge({0, 1, {}}).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_TRUE(map.AddEdge({1, 0, {}}).ok());  // the reverse direction is another edge
  EXPECT_EQ(map.num_edges(), 2);
  EXPECT_EQ(map.SetEdgeAttributes(1, 5, {}).code(), absl::StatusCode::kNotFound);
  // A measured displacement must be finite with a positive definite covariance.
  EdgeAttributes measured;
  measured.measured = MeasuredDisplacement{Pose2(1.0, 0.0, 0.1), 1e-4 * Eigen::Matrix3d::Identity()};
  EXPECT_TRUE(map.SetEdgeAttributes(0, 1, measured).ok());
  ASSERT_TRUE(map.FindEdge(0, 1)->attributes.measured.has_value());
  EXPECT_DOUBLE_EQ(map.FindEdge(0, 1)->attributes.measured->T_from_to.x(), 1.0);
  EdgeAttributes singular = measured;
  singular.measured->covariance(2, 2) = 0.0;
  EXPECT_EQ(map.SetEdgeAttributes(0, 1, singular).code(), absl::StatusCode::kInvalidArgument);
  EdgeAttributes asymmetric = measured;
  asymmetric.measured->covariance(0, 1) = 1e-5;
  EXPECT_EQ(map.SetEdgeAttributes(0, 1, asymmetric).code(), absl::StatusCode::kInvalidArgument);
  EdgeAttributes infinite = measured;
  infinite.measured->T_from_to = Pose2(INFINITY, 0.0, 0.0);
  EXPECT_EQ(map.SetEdgeAttributes(1, 0, infinite).code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(GraphMapQueryTest, ListsNodesOfAFrame) {
  EXPECT_THAT(*map_.NodesInFrame(0), ElementsAre(0, 1, 2, 3));
  EXPECT_THAT(*map_.NodesInFrame(1), ElementsAre(4, 5));
  EXPECT_EQ(map_.NodesInFrame(9).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(map_.FindFrame(1)->label, "corridor end");
}

TEST_F(GraphMapQueryTest, FindsNodesWithinRadiusNearestFirst) {
  EXPECT_THAT(*map_.NodesWithinRadius(0, {1.8, 0.1}, 1.0), ElementsAre(1));
  EXPECT_THAT(*map_.NodesWithinRadius(0, {1.8, 0.1}, 2.1), ElementsAre(1, 0, 2));
  // The radius never crosses into another frame.
  EXPECT_THAT(*map_.NodesWithinRadius(1, {1.8, 0.1}, 2.1), ElementsAre(5, 4));
  EXPECT_THAT(*map_.NodesWithinRadius(0, {10, 10}, 1.0), IsEmpty());
  EXPECT_EQ(map_.NodesWithinRadius(0, {0, 0}, -1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(*map_.NearestNodes(0, {0.1, 1.8}, 2), ElementsAre(3, 0));
}

TEST_F(GraphMapQueryTest, ListsNeighboursByDirection) {
  EXPECT_THAT(*map_.Neighbours(3), ElementsAre(0, 2, 4));
  EXPECT_THAT(*map_.Neighbours(3, EdgeDirection::kOutgoing), ElementsAre(4));
  EXPECT_THAT(*map_.Neighbours(3, EdgeDirection::kIncoming), ElementsAre(0, 2));
  EXPECT_EQ(map_.Neighbours(42).status().code(), absl::StatusCode::kNotFound);
  std::vector<Edge> in = *map_.IncomingEdges(3);
  ASSERT_EQ(in.size(), 2u);
  EXPECT_EQ(in[0].attributes.kind, EdgeKind::kWaypoints);
}

TEST_F(GraphMapQueryTest, ShortestRouteUsesNodePosesAndWaypoints) {
  // 0 -> 3 directly is an 8 m detour; 0 -> 1 -> 2 -> 3 is 6 m.
  absl::StatusOr<Route> route = map_.ShortestRoute(0, 3);
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_THAT(route->nodes, ElementsAre(0, 1, 2, 3));
  EXPECT_NEAR(route->length_m, 6.0, kTol);
  EXPECT_NEAR(map_.EdgeLength(*map_.FindEdge(0, 3)), 8.0, kTol);
  ASSERT_TRUE(map_.SetNodePose(2, Pose2(2, 20, 0), Eigen::Matrix3d::Identity()).ok());
  route = map_.ShortestRoute(0, 3);
  ASSERT_TRUE(route.ok());
  EXPECT_THAT(route->nodes, ElementsAre(0, 3));
  ASSERT_EQ(route->steps.size(), 1u);
  EXPECT_EQ(route->steps[0].edge.attributes.kind, EdgeKind::kWaypoints);
  EXPECT_EQ(route->steps[0].edge.attributes.waypoints.size(), 2u);
}

TEST_F(GraphMapQueryTest, RoutesAcrossFramesOnlyThroughEdgesWithTheirDirectives) {
  absl::StatusOr<Route> route = map_.ShortestRoute(0, 5);
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_THAT(route->nodes, ElementsAre(0, 1, 2, 3, 4, 5));
  ASSERT_EQ(route->steps.size(), 5u);
  const RouteStep& corridor = route->steps[3];
  EXPECT_EQ(corridor.edge.attributes.kind, EdgeKind::kTopological);
  EXPECT_EQ(corridor.edge.attributes.directive, TopologicalDirective::kFollowWallRight);
  EXPECT_NEAR(corridor.length_m, 12.0, kTol);  // the given length, not the meaningless geometry
  EXPECT_NEAR(route->length_m, 6.0 + 12.0 + 3.0, kTol);
}

TEST_F(GraphMapQueryTest, RespectsEdgeDirectionUnlessReverseAllowed) {
  EXPECT_EQ(map_.ShortestRoute(5, 0).status().code(), absl::StatusCode::kNotFound);
  RouteOptions options;
  options.allow_reverse = true;
  absl::StatusOr<Route> route = map_.ShortestRoute(5, 0, options);
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_THAT(route->nodes, ElementsAre(5, 4, 3, 2, 1, 0));
  EXPECT_TRUE(route->steps[0].reversed);
  EXPECT_EQ(route->steps[0].edge.from, 4);
  EXPECT_EQ(map_.ShortestRoute(0, 99).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(GraphMapQueryTest, RouteToItselfIsOneNode) {
  absl::StatusOr<Route> route = map_.ShortestRoute(2, 2);
  ASSERT_TRUE(route.ok());
  EXPECT_THAT(route->nodes, ElementsAre(2));
  EXPECT_THAT(route->steps, IsEmpty());
  EXPECT_EQ(route->length_m, 0.0);
}

TEST(RouteOptionsTest, DefaultsArePinnedAndValid) {
  RouteOptions options;
  EXPECT_EQ(options.unknown_inter_frame_length_m, 10.0);
  EXPECT_FALSE(options.allow_reverse);
  EXPECT_TRUE(Validate(options).ok());
  options.unknown_inter_frame_length_m = -1;
  EXPECT_FALSE(Validate(options).ok());
}

}  // namespace
}  // namespace panoloc::core

// Maps at their global poses: AtGlobalPoses (client/map_svg.h), and `panoloc map optimize`,
// `map render` and `map export-grid` end to end over a loopback server on a map of the
// simulated laboratory made by the live MAPPING pipeline.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "client/map_svg.h"
#include "tests/client/svg_test_util.h"
#include "tests/client/live_lab_map.h"
#include "tests/client/cli_testing.h"
#include "tests/server/test_server.h"

namespace panoloc::client {
namespace {

using cli_testing::RunCli;
using cli_testing::ReadAll;
std::string TempPath(const std::string& suffix) {
  return cli_testing::TempPath("global", suffix);
}

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

v1::Node MakeNode(int64_t id, int64_t frame, double x, double y, double theta) {
  v1::Node n;
  n.set_id(id);
  n.set_frame(frame);
  n.mutable_pose()->set_x_m(x);
  n.mutable_pose()->set_y_m(y);
  n.mutable_pose()->set_theta_rad(theta);
  for (int i = 0; i < 9; ++i) n.mutable_covariance()->add_values(i % 4 == 0 ? 0.01 : 0.0);
  return n;
}

TEST(AtGlobalPosesTest, MovesNodesAndWaypointsIntoTheirComponents) {
  MapSvgInput input;
  input.map_name = "lab";
  // Frame 0: nodes 0 (origin) and 1; frame 1: node 2 at its origin, which the optimisation
  // placed at (5, 1) turned by 90 degrees in component 0; node 3 has no global pose.
  input.nodes = {MakeNode(0, 0, 0.0, 0.0, 0.0), MakeNode(1, 0, 1.0, 0.0, 0.0),
                 MakeNode(2, 1, 0.0, 0.0, 0.0), MakeNode(3, 2, 0.0, 0.0, 0.0)};
  const double g[3][3] = {{0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}, {5.0, 1.0, M_PI / 2.0}};
  for (int i = 0; i < 3; ++i) {
    v1::Pose2D* p = input.nodes[i].mutable_global_pose();
    p->set_x_m(g[i][0]);
    p->set_y_m(g[i][1]);
    p->set_theta_rad(g[i][2]);
    input.nodes[i].set_component(0);
  }
  v1::Edge via;  // 2 -> 0 through (1, 0) in frame 1: (5, 2) in the component
  via.set_from(2);
  via.set_to(0);
  via.set_kind(v1::EDGE_KIND_WAYPOINTS);
  v1::Point2D* w = via.add_waypoints();
  w->set_x_m(1.0);
  w->set_y_m(0.0);
  v1::Edge lost;  // to the node without a global pose: dropped
  lost.set_from(1);
  lost.set_to(3);
  input.edges = {via, lost};

  const MapSvgInput out = AtGlobalPoses(input);
  ASSERT_EQ(out.nodes.size(), 3u);
  for (const v1::Node& n : out.nodes) {
    EXPECT_EQ(n.frame(), 0);  // its component
    EXPECT_EQ(n.covariance().values_size(), 0);
  }
  EXPECT_DOUBLE_EQ(out.nodes[2].pose().x_m(), 5.0);
  EXPECT_DOUBLE_EQ(out.nodes[2].pose().y_m(), 1.0);
  ASSERT_EQ(out.edges.size(), 1u);
  ASSERT_EQ(out.edges[0].waypoints_size(), 1);
  EXPECT_NEAR(out.edges[0].waypoints(0).x_m(), 5.0, 1e-12);
  EXPECT_NEAR(out.edges[0].waypoints(0).y_m(), 2.0, 1e-12);
  EXPECT_EQ(out.frame_noun, "component");
  EXPECT_EQ(out.frame_labels.at(0), "(2 frames)");
  absl::StatusOr<std::string> svg = RenderMapSvg(out);
  ASSERT_TRUE(svg.ok()) << svg.status();
  EXPECT_THAT(*svg, HasSubstr("component 0 (2 frames)"));
  EXPECT_THAT(*svg, HasSubstr("3 nodes, 1 edges, 1 component<"));
}

TEST(GlobalMapEndToEndTest, OptimizeRenderAndExportGridOfALiveMap) {
  absl::StatusOr<cli_testing::LiveLabMap> live =
      cli_testing::MapTheLab(TempPath(".db"), 12);
  ASSERT_TRUE(live.ok()) << live.status();
  server::TestServer& server = *live->server;
  absl::StatusOr<v1::MapInfo> lab = server.client->GetMap("lab");
  ASSERT_TRUE(lab.ok()) << lab.status();
  ASSERT_GE(lab->num_nodes(), 1);
  const std::string address = absl::StrCat("127.0.0.1:", server.server->port());
  const std::string grid_dir = TempPath("_grid");
  std::filesystem::remove_all(grid_dir);

  // Before the optimisation there are no global poses: export-grid says so, render draws the
  // frames side by side.
  EXPECT_EQ(RunCli(absl::StrCat("map export-grid lab --out ", grid_dir, " --server ", address,
                                " 2>/dev/null")),
            1);
  EXPECT_FALSE(std::filesystem::exists(grid_dir + "/map.yaml"));

  ASSERT_EQ(RunCli(absl::StrCat("map optimize lab --server ", address)), 0);
  lab = server.client->GetMap("lab");
  ASSERT_TRUE(lab.ok());
  ASSERT_TRUE(lab->has_global_poses());
  EXPECT_FALSE(lab->global_poses_stale());

  const std::string svg_path = TempPath(".svg");
  ASSERT_EQ(RunCli(absl::StrCat("map render lab --scans --out ", svg_path, " --server ", address)),
            0);
  const std::string svg = ReadAll(svg_path);
  EXPECT_EQ(XmlProblem(svg), "") << svg;
  EXPECT_EQ(CountOf(svg, "<circle class=\"node\""), lab->num_nodes());
  // One floor plan per component (each a <g class="frame"> of the renderer).
  EXPECT_EQ(CountOf(svg, "<g class=\"frame\""), lab->num_components());
  EXPECT_THAT(svg, HasSubstr("component 0"));
  EXPECT_GT(CountOf(svg, "class=\"scan-segment\""), 0);
  EXPECT_EQ(CountOf(svg, "class=\"scan-points\""), 0);
  // --points draws the raw scans' returns (the live map keeps its raw scans), one path a node.
  ASSERT_EQ(RunCli(absl::StrCat("map render lab --points --out ", svg_path, " --server ", address)),
            0);
  const std::string with_points = ReadAll(svg_path);
  EXPECT_EQ(XmlProblem(with_points), "");
  EXPECT_EQ(CountOf(with_points, "class=\"scan-points\""), lab->num_nodes());
  EXPECT_EQ(CountOf(with_points, "class=\"scan-segment\""), 0);
  // --local keeps the frames side by side.
  ASSERT_EQ(RunCli(absl::StrCat("map render lab --local --out ", svg_path, " --server ", address)),
            0);
  EXPECT_EQ(CountOf(ReadAll(svg_path), "<g class=\"frame\""), lab->num_frames());

  ASSERT_EQ(RunCli(absl::StrCat("map export-grid lab --resolution 0.1 --out ", grid_dir,
                                " --server ", address)),
            0);
  const std::string yaml = ReadAll(grid_dir + "/map.yaml");
  EXPECT_THAT(yaml, HasSubstr("image: map.pgm\n"));
  EXPECT_THAT(yaml, HasSubstr("resolution: 0.100000\n"));
  EXPECT_THAT(yaml, HasSubstr("origin: ["));
  const std::string pgm = ReadAll(grid_dir + "/map.pgm");
  ASSERT_EQ(pgm.substr(0, 3), "P5\n");
  // Walls, free space and unknown cells all present.
  int occupied = 0, free = 0, unknown = 0;
  const size_t data = pgm.find("\n255\n") + 5;
  for (size_t i = data; i < pgm.size(); ++i) {
    const unsigned char v = static_cast<unsigned char>(pgm[i]);
    occupied += v == 0;
    free += v == 254;
    unknown += v == 205;
  }
  EXPECT_GT(occupied, 100);
  EXPECT_GT(free, occupied);
  EXPECT_GT(unknown, 0);
  EXPECT_EQ(occupied + free + unknown, static_cast<int>(pgm.size() - data));
  // A component the map does not have, and an unknown map: non-zero exits.
  EXPECT_NE(RunCli(absl::StrCat("map export-grid lab --component 99 --out ", grid_dir,
                                " --server ", address, " 2>/dev/null")),
            0);
  EXPECT_NE(RunCli(absl::StrCat("map optimize nowhere --server ", address, " 2>/dev/null")), 0);
  server.server->Shutdown();
}

}  // namespace
}  // namespace panoloc::client

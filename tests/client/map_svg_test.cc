#include "client/map_svg.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "tests/client/svg_test_util.h"

namespace panoloc::client {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;
using ::testing::Not;

v1::Node MakeNode(int64_t id, int64_t frame, double x, double y, double theta) {
  v1::Node n;
  n.set_id(id);
  n.set_frame(frame);
  n.mutable_pose()->set_x_m(x);
  n.mutable_pose()->set_y_m(y);
  n.mutable_pose()->set_theta_rad(theta);
  return n;
}

void SetCovariance(v1::Node& n, double xx, double xy, double yy) {
  for (double v : {xx, xy, 0.0, xy, yy, 0.0, 0.0, 0.0, 0.01}) n.mutable_covariance()->add_values(v);
}

void AddSegment(v1::Node& n, double x0, double y0, double x1, double y1) {
  v1::LineSegment* s = n.mutable_segments()->add_segments();
  s->set_start_x_m(x0);
  s->set_start_y_m(y0);
  s->set_end_x_m(x1);
  s->set_end_y_m(y1);
}

v1::Edge MakeEdge(int64_t from, int64_t to, v1::EdgeKind kind = v1::EDGE_KIND_DIRECT) {
  v1::Edge e;
  e.set_from(from);
  e.set_to(to);
  e.set_kind(kind);
  return e;
}

// Two frames. Frame 0: node 0 at its origin (zero covariance), node 1 at (2, 1) heading +y with
// a covariance tilted by 45 degrees. Frame 1: node 5 at its origin without covariance. Edges:
// 0 -> 1 direct, 1 -> 0 through the waypoint (2, 0), 1 -> 5 between the frames, 0 -> 99 to an
// unknown node.
MapSvgInput TwoFrames() {
  MapSvgInput input;
  input.map_name = "lab & \"test\" <1>";
  input.nodes.push_back(MakeNode(0, 0, 0.0, 0.0, 0.0));
  SetCovariance(input.nodes.back(), 0.0, 0.0, 0.0);
  input.nodes.push_back(MakeNode(1, 0, 2.0, 1.0, std::numbers::pi / 2));
  SetCovariance(input.nodes.back(), 0.02, 0.01, 0.02);
  input.nodes.push_back(MakeNode(5, 1, 0.0, 0.0, 0.0));
  input.edges.push_back(MakeEdge(0, 1));
  v1::Edge via = MakeEdge(1, 0, v1::EDGE_KIND_WAYPOINTS);
  v1::Point2D* w = via.add_waypoints();
  w->set_x_m(2.0);
  w->set_y_m(0.0);
  input.edges.push_back(via);
  input.edges.push_back(MakeEdge(1, 5, v1::EDGE_KIND_TOPOLOGICAL));
  input.edges.push_back(MakeEdge(0, 99));
  input.frame_labels[1] = "hall <A&B>";
  return input;
}

// Round numbers: 10 px per metre, 1 m margin, 2 m between frames.
MapSvgOptions TestOptions() {
  MapSvgOptions options;
  options.pixels_per_m = 10.0;
  options.margin_m = 1.0;
  options.frame_gap_m = 2.0;
  options.node_radius_m = 0.1;
  options.heading_tick_m = 0.5;
  options.axis_length_m = 1.0;
  return options;
}

std::string Render(const MapSvgInput& input, const MapSvgOptions& options) {
  absl::StatusOr<std::string> svg = RenderMapSvg(input, options);
  EXPECT_TRUE(svg.ok()) << svg.status();
  return svg.ok() ? *svg : "";
}

TEST(MapSvgOptionsTest, DefaultsArePinned) {
  const MapSvgOptions options;
  EXPECT_EQ(options.pixels_per_m, 50.0);
  EXPECT_EQ(options.margin_m, 1.0);
  EXPECT_EQ(options.frame_gap_m, 2.0);
  EXPECT_EQ(options.node_radius_m, 0.08);
  EXPECT_EQ(options.heading_tick_m, 0.35);
  EXPECT_EQ(options.axis_length_m, 1.0);
  EXPECT_TRUE(options.covariance_ellipses);
  EXPECT_FALSE(options.scans);
  EXPECT_TRUE(options.node_labels);
  EXPECT_TRUE(Validate(options).ok());
}

TEST(MapSvgOptionsTest, RefusesInvalidOptionsNamingTheField) {
  MapSvgOptions options;
  options.pixels_per_m = 0.0;
  absl::StatusOr<std::string> svg = RenderMapSvg(MapSvgInput{}, options);
  EXPECT_EQ(svg.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(svg.status().message(), HasSubstr("pixels_per_m"));
  options = MapSvgOptions{};
  options.frame_gap_m = -1.0;
  EXPECT_THAT(Validate(options).message(), HasSubstr("frame_gap_m"));
  options = MapSvgOptions{};
  options.node_radius_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(Validate(options).message(), HasSubstr("node_radius_m"));
}

TEST(MapSvgTest, IsOneWellFormedSvgDocument) {
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_EQ(svg.rfind("<?xml version=\"1.0\"", 0), 0u);
  EXPECT_THAT(svg, HasSubstr("<svg xmlns=\"http://www.w3.org/2000/svg\""));
  EXPECT_EQ(XmlProblem(svg), "") << svg;
}

TEST(MapSvgTest, DrawsEveryNodeEdgeAndFrame) {
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_EQ(CountOf(svg, "<circle class=\"node\""), 3) << svg;
  EXPECT_EQ(CountOf(svg, "class=\"heading\""), 3);
  // Node 0's zero covariance and node 5's missing one draw nothing.
  EXPECT_EQ(CountOf(svg, "<ellipse class=\"covariance\""), 1);
  // The edge to the unknown node 99 is left out; the waypoint edge is a polyline.
  EXPECT_EQ(CountOf(svg, "class=\"edge\""), 3);
  EXPECT_EQ(CountOf(svg, "<polyline class=\"edge\""), 1);
  EXPECT_THAT(svg, Not(HasSubstr("data-to=\"99\"")));
  EXPECT_EQ(CountOf(svg, "<g class=\"frame\""), 2);
  EXPECT_EQ(CountOf(svg, "class=\"axis\""), 4);
  EXPECT_EQ(CountOf(svg, "class=\"legend-swatch\""), 2);
  EXPECT_EQ(CountOf(svg, "class=\"scan-segment\""), 0);
  EXPECT_THAT(svg, HasSubstr("3 nodes, 3 edges, 2 frames"));
}

TEST(MapSvgTest, FlipsYAndLaysFramesOutSideBySide) {
  // Frame 0 spans x in [-0.1, 2.1] (node dots, heading ticks, axes), y in [-0.1, 1.5] (node 1's
  // tick); frame 1 follows 2 m to its right: x in [4.2, 5.3]. With the 1 m margin and 10 px/m,
  // pixel x = (x + offset + 1) * 10 and pixel y = (1.5 - y + 1) * 10.
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_EQ(AttributeOf(svg, "node-0", "cx"), "11.00");
  EXPECT_EQ(AttributeOf(svg, "node-0", "cy"), "25.00");
  EXPECT_EQ(AttributeOf(svg, "node-1", "cx"), "31.00");
  EXPECT_EQ(AttributeOf(svg, "node-1", "cy"), "15.00");  // higher y, smaller SVG y
  EXPECT_EQ(AttributeOf(svg, "node-1", "r"), "1.00");
  EXPECT_EQ(AttributeOf(svg, "node-5", "cx"), "53.00");
  EXPECT_EQ(AttributeOf(svg, "node-5", "cy"), "25.00");  // origins on one line
  // Node 1 heads +y: its tick points up the page.
  EXPECT_THAT(svg, HasSubstr("<line class=\"heading\" x1=\"31.00\" y1=\"15.00\" x2=\"31.00\" "
                             "y2=\"10.00\""));
  // The view box fits the content (at least the legend's width), the band below holds the
  // scale bar, the title and one line per frame.
  EXPECT_THAT(svg, HasSubstr("viewBox=\"0 0 280.00 126.00\""));
}

TEST(MapSvgTest, CovarianceEllipseIsOneSigmaAndRotatedClockwiseOnThePage) {
  // xy block [0.02 0.01; 0.01 0.02]: eigenvalues 0.03 and 0.01, major axis at +45 degrees.
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_THAT(svg, HasSubstr("<ellipse class=\"covariance\" cx=\"31.00\" cy=\"15.00\" "
                             "rx=\"1.73\" ry=\"1.00\" transform=\"rotate(-45.00 31.00 15.00)\""))
      << svg;
  MapSvgOptions options = TestOptions();
  options.covariance_ellipses = false;
  EXPECT_EQ(CountOf(Render(TwoFrames(), options), "<ellipse"), 0);
}

TEST(MapSvgTest, EdgesEndAtTheTargetsRimWithArrows) {
  const std::string svg = Render(TwoFrames(), TestOptions());
  // 0 -> 1 from (11, 25) to (31, 15), pulled back by r + 1 px = 2 px along the line.
  const double length = std::hypot(20.0, 10.0);
  const std::string x2 = absl::StrFormat("%.2f", 31.0 - 20.0 * 2.0 / length);
  const std::string y2 = absl::StrFormat("%.2f", 15.0 + 10.0 * 2.0 / length);
  EXPECT_THAT(svg,
              HasSubstr(absl::StrCat("x1=\"11.00\" y1=\"25.00\" x2=\"", x2, "\" y2=\"", y2, "\"")));
  // The waypoint (2, 0) of frame 0 is at (31, 25).
  EXPECT_THAT(svg, HasSubstr("points=\"31.00,15.00 31.00,25.00 "));
  EXPECT_EQ(CountOf(svg, "marker-end=\"url(#arrow-0)\""), 2 + 2);  // two edges, two axes
  // The edge between the frames is a dashed grey arrow.
  const size_t inter = svg.find("<g class=\"inter-frame-edges\">");
  ASSERT_NE(inter, std::string::npos);
  EXPECT_THAT(svg.substr(inter), HasSubstr("data-from=\"1\" data-to=\"5\""));
  EXPECT_THAT(svg.substr(inter), HasSubstr("stroke-dasharray"));
  EXPECT_THAT(svg.substr(inter), HasSubstr("url(#arrow-inter)"));
}

TEST(MapSvgTest, EscapesNamesAndLabels) {
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_THAT(svg, HasSubstr("<title>panoloc map lab &amp; &quot;test&quot; &lt;1&gt;</title>"));
  EXPECT_THAT(svg, HasSubstr("frame 1 hall &lt;A&amp;B&gt;"));
  EXPECT_THAT(svg, Not(HasSubstr("<A&B>")));
  EXPECT_THAT(svg, Not(HasSubstr("<1>")));
  EXPECT_EQ(XmlEscape("a<b>&'\"\x01"), "a&lt;b&gt;&amp;&apos;&quot;?");
}

TEST(MapSvgTest, ScansAreDrawnAtTheirNodesPose) {
  MapSvgInput input = TwoFrames();
  AddSegment(input.nodes[0], 1.0, -0.5, 1.0, 0.5);
  // Node 1 at (2, 1) heading +y: the sensor's (1, 0) -> (1, 1) is (2, 2) -> (1, 2) in the frame.
  AddSegment(input.nodes[1], 1.0, 0.0, 1.0, 1.0);
  MapSvgOptions options = TestOptions();
  EXPECT_EQ(CountOf(Render(input, options), "class=\"scan-segment\""), 0);
  options.scans = true;
  const std::string svg = Render(input, options);
  EXPECT_EQ(CountOf(svg, "class=\"scan-segment\""), 2);
  EXPECT_EQ(XmlProblem(svg), "");
  // The box now reaches y = 2 at the top: pixel y = (2 - y + 1) * 10; x is unchanged.
  EXPECT_EQ(AttributeOf(svg, "node-1", "cy"), "20.00");
  EXPECT_THAT(svg, HasSubstr("<line class=\"scan-segment\" x1=\"31.00\" y1=\"10.00\" "
                             "x2=\"21.00\" y2=\"10.00\""));
  EXPECT_THAT(svg, HasSubstr("<line class=\"scan-segment\" x1=\"21.00\" y1=\"35.00\" "
                             "x2=\"21.00\" y2=\"25.00\""));
}

TEST(MapSvgTest, ScaleBarHasARoundLengthInMetres) {
  // The content is 5.3 m wide: a quarter of it rounds down to 1 m = 10 px.
  const std::string svg = Render(TwoFrames(), TestOptions());
  EXPECT_THAT(svg, HasSubstr("<g class=\"scale-bar\"><line x1=\"10.00\" y1=\"45.00\" "
                             "x2=\"20.00\" y2=\"45.00\""));
  EXPECT_THAT(svg, HasSubstr(">1 m</text>"));
}

TEST(MapSvgTest, EmptyMapIsStillAValidDrawing) {
  MapSvgInput input;
  input.map_name = "empty";
  const std::string svg = Render(input, TestOptions());
  EXPECT_EQ(XmlProblem(svg), "") << svg;
  EXPECT_EQ(CountOf(svg, "<circle"), 0);
  EXPECT_THAT(svg, HasSubstr("0 nodes, 0 edges, 0 frames"));
}

TEST(MapSvgTest, SkipsNonFiniteNodesAndTheirEdges) {
  MapSvgInput input = TwoFrames();
  input.nodes.push_back(MakeNode(7, 0, std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0));
  input.edges.push_back(MakeEdge(0, 7));
  const std::string svg = Render(input, TestOptions());
  EXPECT_EQ(CountOf(svg, "<circle class=\"node\""), 3);
  EXPECT_THAT(svg, Not(HasSubstr("nan")));
  EXPECT_THAT(svg, Not(HasSubstr("data-to=\"7\"")));
  EXPECT_EQ(XmlProblem(svg), "");
}

TEST(MapSvgTest, RepeatedNodeIdIsDrawnOnce) {
  MapSvgInput input = TwoFrames();
  input.nodes.push_back(MakeNode(1, 0, 5.0, 5.0, 0.0));
  const std::string svg = Render(input, TestOptions());
  EXPECT_EQ(CountOf(svg, "id=\"node-1\""), 1);
  EXPECT_EQ(AttributeOf(svg, "node-1", "cx"), "31.00");
  EXPECT_THAT(svg, HasSubstr("3 nodes, 3 edges, 2 frames"));
}

TEST(MapSvgTest, WellFormednessCheckCatchesBrokenXml) {
  // The checker itself: the tests above rely on it.
  EXPECT_NE(XmlProblem("<svg><g></svg>"), "");
  EXPECT_NE(XmlProblem("<svg>a & b</svg>"), "");
  EXPECT_NE(XmlProblem("<svg x=\"1></svg>"), "");
  EXPECT_NE(XmlProblem("<a/><b/>"), "");
  EXPECT_EQ(XmlProblem("<?xml version=\"1.0\"?>\n<svg><g/><t>&amp;</t></svg>"), "");
}

}  // namespace
}  // namespace panoloc::client

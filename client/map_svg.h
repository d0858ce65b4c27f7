#ifndef PANOLOC_CLIENT_MAP_SVG_H_
#define PANOLOC_CLIENT_MAP_SVG_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "panoloc/v1/map.pb.h"

// A stored graph map (6.4.1) drawn as an SVG image: pure rendering, no I/O.

namespace panoloc::client {

struct MapSvgOptions {
  // Output pixels per metre, > 0 and finite.
  double pixels_per_m = 50.0;
  // Empty space around the drawing and between two frames laid side by side, metres, >= 0.
  double margin_m = 1.0;
  double frame_gap_m = 2.0;
  // Radius of a node's dot and length of its heading tick, metres, > 0.
  double node_radius_m = 0.08;
  double heading_tick_m = 0.35;
  // Length of the x and y axes drawn at each frame's origin, metres, > 0.
  double axis_length_m = 1.0;
  // Draw each node's 1-sigma ellipse of its x/y covariance (when it has one).
  bool covariance_ellipses = true;
  // Draw the reference scans' line segments (of the nodes that carry `segments`).
  bool scans = false;
  // Draw the returns of the raw scans (of the nodes that carry `raw_scan`: the samples with a
  // range within the sensor's limits) as dots, one path per node. They do not widen the view
  // box (a beam through a window may end tens of metres away).
  bool points = false;
  // Write each node's id next to it.
  bool node_labels = true;
};

// InvalidArgument naming the field.
absl::Status Validate(const MapSvgOptions& options);

// What is drawn: nodes (any frames, each pose in its own frame), the edges between them and
// optional frame labels.
struct MapSvgInput {
  std::string map_name;
  std::vector<panoloc::v1::Node> nodes;
  std::vector<panoloc::v1::Edge> edges;
  // Optional names of frames by id ("frame ID" when absent); a labelled frame without nodes is
  // drawn as its origin axes only.
  std::map<int64_t, std::string> frame_labels;
  // What a "frame" of `nodes` is, in the legend: "frame" (a local coordinate system) or
  // "component" (AtGlobalPoses).
  std::string frame_noun = "frame";
};

// The map as a standalone SVG document. Frames are unrelated local coordinate systems, so each
// is laid out on its own, left to right in ascending id with `frame_gap_m` between them, their
// origins on one horizontal line; each has its colour (legend below the drawing) and its origin
// axes. Within a frame, y points up (the SVG's y axis is flipped). Nodes are a dot, a heading
// tick and optionally a 1-sigma ellipse; edges are arrows (waypoint edges polylines through the
// waypoints, which are in the source node's frame); edges between frames are dashed grey arrows
// between the laid-out nodes. With `scans`, each reference segment is drawn at its node's pose.
// The view box fits nodes, heading ticks, waypoints, segments and axes (not the ellipses, which
// may be unbounded). A metre scale bar sits under the drawing. Non-finite values and edges to
// unknown nodes are skipped. InvalidArgument for invalid options.
absl::StatusOr<std::string> RenderMapSvg(const MapSvgInput& input,
                                         const MapSvgOptions& options = {});

// The input as RenderMapSvg draws a map at its global poses (OptimizeMap): every node moved to
// Node.global_pose and into its component as its "frame" (labelled "component K (F frames)"),
// each waypoint moved with its edge's source node, covariances dropped (they are relative to
// the local frame's origin, which the component does not keep). Each component is then one
// floor plan; components are laid out side by side as frames were. Nodes without a global
// pose are dropped, with their edges.
MapSvgInput AtGlobalPoses(const MapSvgInput& input);

// `text` with & < > " ' replaced by XML entities and control characters that XML 1.0 cannot
// carry (all below 0x20 but tab, newline, carriage return) replaced by '?'.
std::string XmlEscape(const std::string& text);

}  // namespace panoloc::client

#endif  // PANOLOC_CLIENT_MAP_SVG_H_

#include "client/map_svg.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace panoloc::client {
namespace {

namespace v1 = panoloc::v1;

// Colours of the frames, in order of their ids (cycled); edges between frames are grey.
constexpr const char* kPalette[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e",
                                    "#17becf", "#8c564b", "#e377c2", "#bcbd22", "#7f7f7f"};
constexpr int kPaletteSize = sizeof(kPalette) / sizeof(kPalette[0]);
constexpr char kInterFrameColour[] = "#888888";
// The band under the drawing: one row for the scale bar, one for the title, one per frame.
constexpr double kRowPx = 18.0;
constexpr double kFontPx = 12.0;
constexpr double kLegendMinWidthPx = 280.0;

struct Vec {
  double x = 0.0;
  double y = 0.0;
};

struct Box {
  double min_x = std::numeric_limits<double>::infinity();
  double min_y = std::numeric_limits<double>::infinity();
  double max_x = -std::numeric_limits<double>::infinity();
  double max_y = -std::numeric_limits<double>::infinity();

  void Add(Vec p) {
    min_x = std::min(min_x, p.x);
    min_y = std::min(min_y, p.y);
    max_x = std::max(max_x, p.x);
    max_y = std::max(max_y, p.y);
  }
  void Add(const Box& b) {
    if (b.empty()) return;
    Add(Vec{b.min_x, b.min_y});
    Add(Vec{b.max_x, b.max_y});
  }
  bool empty() const { return min_x > max_x; }
};

bool Finite(const v1::Pose2D& p) {
  return std::isfinite(p.x_m()) && std::isfinite(p.y_m()) && std::isfinite(p.theta_rad());
}

// A point of the sensor frame in the node's frame: pose * (x, y).
Vec Transform(const v1::Pose2D& pose, double x, double y) {
  const double c = std::cos(pose.theta_rad());
  const double s = std::sin(pose.theta_rad());
  return {pose.x_m() + c * x - s * y, pose.y_m() + s * x + c * y};
}

// A drawable segment of a reference scan, in the node's frame.
bool SegmentEnds(const v1::Node& node, const v1::LineSegment& s, Vec* a, Vec* b) {
  if (!std::isfinite(s.start_x_m()) || !std::isfinite(s.start_y_m()) ||
      !std::isfinite(s.end_x_m()) || !std::isfinite(s.end_y_m())) {
    return false;
  }
  *a = Transform(node.pose(), s.start_x_m(), s.start_y_m());
  *b = Transform(node.pose(), s.end_x_m(), s.end_y_m());
  return true;
}

// Pixels with two decimals; never "-0.00".
std::string Px(double v) { return absl::StrFormat("%.2f", std::abs(v) < 0.005 ? 0.0 : v); }

// Largest of 1, 2, 5 times a power of ten not above `target_m` (at least 0.1 m).
double NiceLength(double target_m) {
  if (!(target_m > 0.1)) return 0.1;
  const double decade = std::pow(10.0, std::floor(std::log10(target_m)));
  for (double f : {5.0, 2.0, 1.0}) {
    if (f * decade <= target_m) return f * decade;
  }
  return decade;
}

// The 1-sigma ellipse of the x/y block of a row-major 3x3 covariance: radii (metres) and the
// angle of the major axis (radians, counter-clockwise from x). False when there is none.
bool CovarianceEllipse(const v1::Covariance3& cov, double* major_m, double* minor_m,
                       double* angle_rad) {
  if (cov.values_size() != 9) return false;
  const double a = cov.values(0);
  const double b = 0.5 * (cov.values(1) + cov.values(3));
  const double d = cov.values(4);
  if (!std::isfinite(a) || !std::isfinite(b) || !std::isfinite(d)) return false;
  const double mean = 0.5 * (a + d);
  const double radius = std::hypot(0.5 * (a - d), b);
  const double l1 = mean + radius;
  const double l2 = mean - radius;
  if (!(l1 > 0.0)) return false;
  *major_m = std::sqrt(l1);
  *minor_m = std::sqrt(std::max(l2, 0.0));
  *angle_rad = 0.5 * std::atan2(2.0 * b, a - d);
  return true;
}

class Renderer {
 public:
  Renderer(const MapSvgInput& input, const MapSvgOptions& options)
      : input_(input), options_(options) {}

  std::string Render() {
    CollectNodes();
    Layout();
    std::string body;
    for (const auto& [frame, colour] : colours_) DrawFrame(frame, body);
    InterFrameEdges(body);
    return Header() + body + Legend() + "</svg>\n";
  }

 private:
  struct FrameInfo {
    Box box;                // in the frame's own coordinates
    double offset_x = 0.0;  // added to x to lay the frame out
    int num_nodes = 0;
  };

  void CollectNodes() {
    for (size_t i = 0; i < input_.nodes.size(); ++i) {
      const v1::Node& n = input_.nodes[i];
      if (!Finite(n.pose())) continue;
      // A repeated id keeps its first node.
      if (by_id_.emplace(n.id(), i).second) ++frames_[n.frame()].num_nodes;
    }
    for (const auto& [frame, label] : input_.frame_labels) frames_[frame];
    int k = 0;
    for (const auto& [frame, info] : frames_) colours_[frame] = kPalette[k++ % kPaletteSize];
  }

  const v1::Node* NodeById(int64_t id) const {
    auto it = by_id_.find(id);
    return it == by_id_.end() ? nullptr : &input_.nodes[it->second];
  }

  // Bounding boxes per frame, then frames left to right.
  void Layout() {
    const double r = options_.node_radius_m;
    for (auto& [frame, info] : frames_) {
      info.box.Add(Vec{0.0, 0.0});
      info.box.Add(Vec{options_.axis_length_m, options_.axis_length_m});
    }
    for (const auto& [id, index] : by_id_) {
      const v1::Node& n = input_.nodes[index];
      Box& box = frames_[n.frame()].box;
      box.Add(Vec{n.pose().x_m() - r, n.pose().y_m() - r});
      box.Add(Vec{n.pose().x_m() + r, n.pose().y_m() + r});
      box.Add(Transform(n.pose(), options_.heading_tick_m, 0.0));
      if (!options_.scans) continue;
      for (const v1::LineSegment& s : n.segments().segments()) {
        Vec a, b;
        if (!SegmentEnds(n, s, &a, &b)) continue;
        box.Add(a);
        box.Add(b);
      }
    }
    for (const v1::Edge& e : input_.edges) {
      const v1::Node* from = NodeById(e.from());
      if (from == nullptr) continue;
      for (const v1::Point2D& w : e.waypoints()) {
        if (std::isfinite(w.x_m()) && std::isfinite(w.y_m())) {
          frames_[from->frame()].box.Add(Vec{w.x_m(), w.y_m()});
        }
      }
    }
    double cursor = 0.0;
    for (auto& [frame, info] : frames_) {
      info.offset_x = cursor - info.box.min_x;
      cursor += info.box.max_x - info.box.min_x + options_.frame_gap_m;
      Box shifted = info.box;
      shifted.min_x += info.offset_x;
      shifted.max_x += info.offset_x;
      all_.Add(shifted);
    }
    if (all_.empty()) all_.Add(Vec{0.0, 0.0});
    const double s = options_.pixels_per_m;
    map_width_px_ = (all_.max_x - all_.min_x + 2.0 * options_.margin_m) * s;
    map_height_px_ = (all_.max_y - all_.min_y + 2.0 * options_.margin_m) * s;
    width_px_ = std::max(map_width_px_, kLegendMinWidthPx);
    height_px_ = map_height_px_ + kRowPx * (3.0 + static_cast<double>(frames_.size()));
  }

  // Frame coordinates (metres) -> SVG pixels: laid out, y flipped.
  Vec ToPx(int64_t frame, Vec p) const {
    const double s = options_.pixels_per_m;
    return {(p.x + frames_.at(frame).offset_x - all_.min_x + options_.margin_m) * s,
            (all_.max_y - p.y + options_.margin_m) * s};
  }

  std::string Header() const {
    std::string out = absl::StrFormat(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%s\" height=\"%s\" "
        "viewBox=\"0 0 %s %s\" font-family=\"sans-serif\" font-size=\"%s\">\n",
        Px(width_px_), Px(height_px_), Px(width_px_), Px(height_px_), Px(kFontPx));
    absl::StrAppend(&out, "<title>panoloc map ", XmlEscape(input_.map_name), "</title>\n");
    absl::StrAppend(&out, "<defs>\n");
    auto marker = [&out](const std::string& id, const std::string& colour) {
      absl::StrAppend(&out, "<marker id=\"", id,
                      "\" viewBox=\"0 0 10 10\" refX=\"10\" refY=\"5\" markerWidth=\"7\" "
                      "markerHeight=\"7\" markerUnits=\"userSpaceOnUse\" orient=\"auto\">"
                      "<path d=\"M0,0 L10,5 L0,10 z\" fill=\"",
                      colour, "\"/></marker>\n");
    };
    for (const auto& [frame, colour] : colours_) marker(absl::StrCat("arrow-", frame), colour);
    marker("arrow-inter", kInterFrameColour);
    absl::StrAppend(&out, "</defs>\n");
    absl::StrAppend(&out, "<rect x=\"0\" y=\"0\" width=\"", Px(width_px_), "\" height=\"",
                    Px(height_px_), "\" fill=\"white\"/>\n");
    return out;
  }

  // The points of an edge in pixels, the last one pulled back to the rim of the target's dot.
  std::vector<Vec> EdgePoints(const v1::Edge& e, const v1::Node& from, const v1::Node& to) const {
    std::vector<Vec> points = {ToPx(from.frame(), Vec{from.pose().x_m(), from.pose().y_m()})};
    for (const v1::Point2D& w : e.waypoints()) {
      if (std::isfinite(w.x_m()) && std::isfinite(w.y_m())) {
        points.push_back(ToPx(from.frame(), Vec{w.x_m(), w.y_m()}));
      }
    }
    points.push_back(ToPx(to.frame(), Vec{to.pose().x_m(), to.pose().y_m()}));
    Vec& last = points.back();
    const Vec& before = points[points.size() - 2];
    const double length = std::hypot(last.x - before.x, last.y - before.y);
    const double pull = options_.node_radius_m * options_.pixels_per_m + 1.0;
    if (length > 2.0 * pull) {
      last.x -= (last.x - before.x) * pull / length;
      last.y -= (last.y - before.y) * pull / length;
    }
    return points;
  }

  void DrawEdge(const v1::Edge& e, const v1::Node& from, const v1::Node& to,
                const std::string& colour, const std::string& marker, bool dashed,
                std::string& out) const {
    const std::vector<Vec> points = EdgePoints(e, from, to);
    const std::string style = absl::StrCat(
        "class=\"edge\" data-from=\"", e.from(), "\" data-to=\"", e.to(),
        "\" fill=\"none\" stroke=\"", colour, "\" stroke-width=\"1.5\"",
        dashed ? " stroke-dasharray=\"6 4\"" : "", " marker-end=\"url(#", marker, ")\"");
    if (points.size() == 2) {
      absl::StrAppend(&out, "<line ", style, " x1=\"", Px(points[0].x), "\" y1=\"", Px(points[0].y),
                      "\" x2=\"", Px(points[1].x), "\" y2=\"", Px(points[1].y), "\"/>\n");
      return;
    }
    std::string list;
    for (const Vec& p : points) {
      absl::StrAppend(&list, list.empty() ? "" : " ", Px(p.x), ",", Px(p.y));
    }
    absl::StrAppend(&out, "<polyline ", style, " points=\"", list, "\"/>\n");
  }

  void DrawFrame(int64_t frame, std::string& out) const {
    const std::string& colour = colours_.at(frame);
    absl::StrAppend(&out, "<g class=\"frame\" id=\"frame-", frame, "\">\n");
    // Origin axes: x and y of the frame, then its name.
    const Vec o = ToPx(frame, Vec{0.0, 0.0});
    const Vec ax = ToPx(frame, Vec{options_.axis_length_m, 0.0});
    const Vec ay = ToPx(frame, Vec{0.0, options_.axis_length_m});
    for (const Vec& end : {ax, ay}) {
      absl::StrAppend(&out, "<line class=\"axis\" x1=\"", Px(o.x), "\" y1=\"", Px(o.y), "\" x2=\"",
                      Px(end.x), "\" y2=\"", Px(end.y), "\" stroke=\"", colour,
                      "\" stroke-width=\"2\" marker-end=\"url(#arrow-", frame, ")\"/>\n");
    }
    absl::StrAppend(&out, "<text class=\"axis-label\" x=\"", Px(ax.x + 3.0), "\" y=\"",
                    Px(ax.y + 4.0), "\" fill=\"", colour, "\">x</text>\n");
    absl::StrAppend(&out, "<text class=\"axis-label\" x=\"", Px(ay.x + 4.0), "\" y=\"",
                    Px(ay.y - 3.0), "\" fill=\"", colour, "\">y</text>\n");
    absl::StrAppend(&out, "<text class=\"frame-label\" x=\"", Px(o.x + 4.0), "\" y=\"",
                    Px(o.y + kFontPx + 4.0), "\" fill=\"", colour, "\">", FrameName(frame),
                    "</text>\n");

    if (options_.scans) {
      for (const auto& [id, index] : by_id_) {
        const v1::Node& n = input_.nodes[index];
        if (n.frame() != frame) continue;
        for (const v1::LineSegment& s : n.segments().segments()) {
          Vec a, b;
          if (!SegmentEnds(n, s, &a, &b)) continue;
          a = ToPx(frame, a);
          b = ToPx(frame, b);
          absl::StrAppend(&out, "<line class=\"scan-segment\" x1=\"", Px(a.x), "\" y1=\"", Px(a.y),
                          "\" x2=\"", Px(b.x), "\" y2=\"", Px(b.y), "\" stroke=\"", colour,
                          "\" stroke-opacity=\"0.45\" stroke-width=\"1.5\"/>\n");
        }
      }
    }

    if (options_.points) {
      for (const auto& [id, index] : by_id_) {
        const v1::Node& n = input_.nodes[index];
        if (n.frame() != frame || !n.has_raw_scan()) continue;
        const v1::Scan& scan = n.raw_scan();
        std::string d;
        const int count = std::min(scan.ranges_m_size(), scan.angles_rad_size());
        for (int i = 0; i < count; ++i) {
          const double r = scan.ranges_m(i);
          const double a = scan.angles_rad(i);
          if (!std::isfinite(r) || !std::isfinite(a) || r <= 0.0 ||
              r <= scan.sensor().min_range_m() || r >= scan.sensor().max_range_m()) {
            continue;
          }
          const Vec p = ToPx(frame, Transform(n.pose(), r * std::cos(a), r * std::sin(a)));
          if (!std::isfinite(p.x) || !std::isfinite(p.y)) continue;
          absl::StrAppend(&d, d.empty() ? "" : " ", "M", Px(p.x), " ", Px(p.y), "h0");
        }
        if (d.empty()) continue;
        absl::StrAppend(&out, "<path class=\"scan-points\" data-node=\"", n.id(), "\" d=\"", d,
                        "\" stroke=\"black\" stroke-opacity=\"0.6\" stroke-width=\"1.6\" "
                        "stroke-linecap=\"round\" fill=\"none\"/>\n");
      }
    }

    for (const v1::Edge& e : input_.edges) {
      const v1::Node* from = NodeById(e.from());
      const v1::Node* to = NodeById(e.to());
      if (from == nullptr || to == nullptr || from->frame() != frame || to->frame() != frame) {
        continue;
      }
      DrawEdge(e, *from, *to, colour, absl::StrCat("arrow-", frame),
               e.kind() == v1::EDGE_KIND_TOPOLOGICAL, out);
    }

    const double s = options_.pixels_per_m;
    for (const auto& [id, index] : by_id_) {
      const v1::Node& n = input_.nodes[index];
      if (n.frame() != frame) continue;
      const Vec c = ToPx(frame, Vec{n.pose().x_m(), n.pose().y_m()});
      double major_m = 0.0, minor_m = 0.0, angle_rad = 0.0;
      if (options_.covariance_ellipses &&
          CovarianceEllipse(n.covariance(), &major_m, &minor_m, &angle_rad)) {
        // The y flip turns counter-clockwise angles into clockwise SVG rotations.
        absl::StrAppend(&out, "<ellipse class=\"covariance\" cx=\"", Px(c.x), "\" cy=\"", Px(c.y),
                        "\" rx=\"", Px(major_m * s), "\" ry=\"", Px(minor_m * s),
                        "\" transform=\"rotate(", Px(-angle_rad * 180.0 / std::numbers::pi), " ",
                        Px(c.x), " ", Px(c.y), ")\" fill=\"", colour,
                        "\" fill-opacity=\"0.15\" stroke=\"", colour, "\" stroke-width=\"1\"/>\n");
      }
      const Vec tip = ToPx(frame, Transform(n.pose(), options_.heading_tick_m, 0.0));
      absl::StrAppend(&out, "<line class=\"heading\" x1=\"", Px(c.x), "\" y1=\"", Px(c.y),
                      "\" x2=\"", Px(tip.x), "\" y2=\"", Px(tip.y), "\" stroke=\"", colour,
                      "\" stroke-width=\"2\"/>\n");
      absl::StrAppend(&out, "<circle class=\"node\" id=\"node-", n.id(), "\" cx=\"", Px(c.x),
                      "\" cy=\"", Px(c.y), "\" r=\"", Px(options_.node_radius_m * s), "\" fill=\"",
                      colour, "\"/>\n");
      if (options_.node_labels) {
        absl::StrAppend(&out, "<text class=\"node-label\" x=\"",
                        Px(c.x + options_.node_radius_m * s + 2.0), "\" y=\"",
                        Px(c.y - options_.node_radius_m * s - 2.0), "\" font-size=\"9\" fill=\"",
                        colour, "\">", n.id(), "</text>\n");
      }
    }
    absl::StrAppend(&out, "</g>\n");
  }

  void InterFrameEdges(std::string& out) const {
    absl::StrAppend(&out, "<g class=\"inter-frame-edges\">\n");
    for (const v1::Edge& e : input_.edges) {
      const v1::Node* from = NodeById(e.from());
      const v1::Node* to = NodeById(e.to());
      if (from == nullptr || to == nullptr || from->frame() == to->frame()) continue;
      DrawEdge(e, *from, *to, kInterFrameColour, "arrow-inter", /*dashed=*/true, out);
    }
    absl::StrAppend(&out, "</g>\n");
  }

  std::string FrameName(int64_t frame) const {
    std::string name = absl::StrCat(XmlEscape(input_.frame_noun), " ", frame);
    auto it = input_.frame_labels.find(frame);
    if (it != input_.frame_labels.end() && !it->second.empty()) {
      absl::StrAppend(&name, " ", XmlEscape(it->second));
    }
    return name;
  }

  // Scale bar, title line and one legend line per frame, under the drawing.
  std::string Legend() const {
    std::string out = "<g class=\"legend\">\n";
    const double s = options_.pixels_per_m;
    const double bar_m = NiceLength((all_.max_x - all_.min_x) / 4.0);
    const double x0 = options_.margin_m * s;
    double y = map_height_px_ + kRowPx * 0.5;
    absl::StrAppend(&out, "<g class=\"scale-bar\"><line x1=\"", Px(x0), "\" y1=\"", Px(y),
                    "\" x2=\"", Px(x0 + bar_m * s), "\" y2=\"", Px(y),
                    "\" stroke=\"black\" stroke-width=\"3\"/><text x=\"", Px(x0 + bar_m * s + 6.0),
                    "\" y=\"", Px(y + 4.0), "\">", absl::StrFormat("%g m", bar_m), "</text></g>\n");
    y += kRowPx;
    int num_edges = 0;
    for (const v1::Edge& e : input_.edges) {
      if (NodeById(e.from()) != nullptr && NodeById(e.to()) != nullptr) ++num_edges;
    }
    absl::StrAppend(&out, "<text class=\"map-title\" x=\"", Px(x0), "\" y=\"", Px(y + 4.0),
                    "\">map ", XmlEscape(input_.map_name), ": ", by_id_.size(), " nodes, ",
                    num_edges, " edges, ", frames_.size(), " ", XmlEscape(input_.frame_noun),
                    frames_.size() == 1 ? "" : "s", "</text>\n");
    for (const auto& [frame, info] : frames_) {
      y += kRowPx;
      absl::StrAppend(&out, "<rect class=\"legend-swatch\" x=\"", Px(x0), "\" y=\"", Px(y - 5.0),
                      "\" width=\"10\" height=\"10\" fill=\"", colours_.at(frame), "\"/><text x=\"",
                      Px(x0 + 16.0), "\" y=\"", Px(y + 4.0), "\">", FrameName(frame), " (",
                      info.num_nodes, " nodes)</text>\n");
    }
    absl::StrAppend(&out, "</g>\n");
    return out;
  }

  const MapSvgInput& input_;
  const MapSvgOptions& options_;
  std::map<int64_t, size_t> by_id_;  // drawable nodes, ascending id -> index into input_.nodes
  std::map<int64_t, FrameInfo> frames_;
  std::map<int64_t, std::string> colours_;
  Box all_;  // laid out, metres
  double map_width_px_ = 0.0;
  double map_height_px_ = 0.0;
  double width_px_ = 0.0;
  double height_px_ = 0.0;
};

}  // namespace

absl::Status Validate(const MapSvgOptions& options) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  if (!positive(options.pixels_per_m)) {
    return absl::InvalidArgumentError("pixels_per_m must be positive and finite");
  }
  if (!non_negative(options.margin_m)) {
    return absl::InvalidArgumentError("margin_m must be >= 0 and finite");
  }
  if (!non_negative(options.frame_gap_m)) {
    return absl::InvalidArgumentError("frame_gap_m must be >= 0 and finite");
  }
  if (!positive(options.node_radius_m)) {
    return absl::InvalidArgumentError("node_radius_m must be positive and finite");
  }
  if (!positive(options.heading_tick_m)) {
    return absl::InvalidArgumentError("heading_tick_m must be positive and finite");
  }
  if (!positive(options.axis_length_m)) {
    return absl::InvalidArgumentError("axis_length_m must be positive and finite");
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> RenderMapSvg(const MapSvgInput& input, const MapSvgOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  return Renderer(input, options).Render();
}

std::string XmlEscape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        // XML 1.0 cannot carry other control characters at all.
        out +=
            (static_cast<unsigned char>(c) < 0x20 && c != '\t' && c != '\n' && c != '\r') ? '?' : c;
    }
  }
  return out;
}

MapSvgInput AtGlobalPoses(const MapSvgInput& input) {
  MapSvgInput out;
  out.map_name = input.map_name;
  out.frame_noun = "component";
  // Per node: the map from its local frame to its component, X_global * X_local^-1.
  struct Move {
    double c = 1.0, s = 0.0, tx = 0.0, ty = 0.0;
    v1::Point2D Apply(const v1::Point2D& p) const {
      v1::Point2D q;
      q.set_x_m(c * p.x_m() - s * p.y_m() + tx);
      q.set_y_m(s * p.x_m() + c * p.y_m() + ty);
      return q;
    }
  };
  std::map<int64_t, Move> moves;
  std::map<int64_t, std::set<int64_t>> frames_of_component;
  for (const v1::Node& n : input.nodes) {
    if (!n.has_global_pose()) continue;
    const v1::Pose2D& l = n.pose();
    const v1::Pose2D& g = n.global_pose();
    const double dphi = g.theta_rad() - l.theta_rad();
    Move m{std::cos(dphi), std::sin(dphi), 0.0, 0.0};
    m.tx = g.x_m() - (m.c * l.x_m() - m.s * l.y_m());
    m.ty = g.y_m() - (m.s * l.x_m() + m.c * l.y_m());
    moves[n.id()] = m;
    v1::Node moved = n;
    moved.set_frame(n.component());
    *moved.mutable_pose() = g;
    moved.clear_covariance();
    out.nodes.push_back(std::move(moved));
    frames_of_component[n.component()].insert(n.frame());
  }
  for (const v1::Edge& e : input.edges) {
    auto from = moves.find(e.from());
    if (from == moves.end() || moves.count(e.to()) == 0) continue;
    v1::Edge moved = e;
    for (v1::Point2D& w : *moved.mutable_waypoints()) w = from->second.Apply(w);
    out.edges.push_back(std::move(moved));
  }
  for (const auto& [component, frames] : frames_of_component) {
    out.frame_labels[component] =
        absl::StrCat("(", frames.size(), frames.size() == 1 ? " frame)" : " frames)");
  }
  return out;
}

}  // namespace panoloc::client

#include "hw/scenario.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <numbers>
#include <optional>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"

namespace panoloc::hw {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;

// One non-empty, non-comment line split into tokens.
struct Line {
  int number = 0;
  std::vector<std::string> tokens;
};

std::vector<Line> Tokenize(std::string_view text) {
  std::vector<Line> lines;
  int number = 0;
  size_t pos = 0;
  while (pos <= text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    ++number;
    std::string line(text.substr(pos, end - pos));
    if (const size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    std::istringstream in(line);
    Line l{number, {}};
    for (std::string token; in >> token;) l.tokens.push_back(token);
    if (!l.tokens.empty()) lines.push_back(std::move(l));
    pos = end + 1;
  }
  return lines;
}

absl::Status LineError(const Line& line, const std::string& message) {
  return absl::InvalidArgumentError(absl::StrFormat("line %d: %s", line.number, message));
}

// Parses tokens[first..] as numbers.
absl::Status Numbers(const Line& line, size_t first, std::vector<double>* out) {
  out->clear();
  for (size_t i = first; i < line.tokens.size(); ++i) {
    const std::string& t = line.tokens[i];
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(t.c_str(), &end);
    if (end == t.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      return LineError(line, absl::StrFormat("'%s': argument %d is not a finite number: '%s'",
                                             line.tokens[0], i, t));
    }
    out->push_back(v);
  }
  return absl::OkStatus();
}

absl::Status Arity(const Line& line, size_t min_args, size_t max_args, const char* usage) {
  const size_t n = line.tokens.size() - 1;
  if (n < min_args || n > max_args) {
    return LineError(
        line, absl::StrFormat("'%s' expects %s, got %d arguments", line.tokens[0], usage, n));
  }
  return absl::OkStatus();
}

std::map<std::string, Surface> PredefinedSurfaces() {
  return {
      {"white", Surface{SurfaceKind::kDiffuse, 0.85, 0.0}},
      {"paint", Surface{SurfaceKind::kDiffuse, 0.75, 0.0005}},
      {"concrete", Surface{SurfaceKind::kDiffuse, 0.2, 0.002}},
      {"wood", Surface{SurfaceKind::kDiffuse, 0.5, 0.0005}},
      {"black", Surface{SurfaceKind::kDiffuse, 0.05, 0.0}},
      {"metal", Surface{SurfaceKind::kSpecular, 0.15, 0.0}},
      {"glass", Surface{SurfaceKind::kGlass, 0.0, 0.0}},
  };
}

}  // namespace

absl::StatusOr<Scene> ParseWorld(std::string_view text) {
  Scene scene;
  std::map<std::string, Surface> surfaces = PredefinedSurfaces();
  std::vector<double> v;
  auto surface_of = [&](const Line& line, Surface* out) -> absl::Status {
    const auto it = surfaces.find(line.tokens[1]);
    if (it == surfaces.end()) {
      return LineError(
          line, absl::StrFormat("unknown surface '%s' (define it with 'surface')", line.tokens[1]));
    }
    *out = it->second;
    return absl::OkStatus();
  };
  for (const Line& line : Tokenize(text)) {
    const std::string& cmd = line.tokens[0];
    Surface surface;
    absl::Status status;
    if (cmd == "surface") {
      status = Arity(line, 3, 4, "NAME KIND REFLECTIVITY [ROUGHNESS_M]");
      if (!status.ok()) return status;
      const std::string& kind = line.tokens[2];
      if (kind == "diffuse") {
        surface.kind = SurfaceKind::kDiffuse;
      } else if (kind == "specular") {
        surface.kind = SurfaceKind::kSpecular;
      } else if (kind == "glass") {
        surface.kind = SurfaceKind::kGlass;
      } else {
        return LineError(
            line, absl::StrFormat("unknown surface kind '%s' (diffuse, specular or glass)", kind));
      }
      if (status = Numbers(line, 3, &v); !status.ok()) return status;
      surface.reflectivity = v[0];
      surface.roughness_m = v.size() > 1 ? v[1] : 0.0;
      if (status = Validate(surface); !status.ok()) {
        return LineError(line, std::string(status.message()));
      }
      surfaces[line.tokens[1]] = surface;
      continue;
    }
    if (cmd == "person") {
      if (status = Arity(line, 5, 8, "X0 Y0 X1 Y1 SPEED_MPS [WIDTH_M DEPTH_M [PHASE_S]]");
          !status.ok()) {
        return status;
      }
      if (line.tokens.size() - 1 == 6) {
        return LineError(line, "'person' takes WIDTH_M and DEPTH_M together");
      }
      if (status = Numbers(line, 1, &v); !status.ok()) return status;
      Person p;
      p.from = {v[0], v[1]};
      p.to = {v[2], v[3]};
      p.speed_mps = v[4];
      if (v.size() >= 7) {
        p.width_m = v[5];
        p.depth_m = v[6];
      }
      if (v.size() == 8) p.phase_s = v[7];
      if (status = Validate(p); !status.ok()) return LineError(line, std::string(status.message()));
      scene.people.push_back(p);
      continue;
    }
    if (cmd != "wall" && cmd != "polyline" && cmd != "polygon" && cmd != "rect" &&
        cmd != "circle") {
      return LineError(line, absl::StrFormat("unknown world command '%s'", cmd));
    }
    if (line.tokens.size() < 2)
      return LineError(line, absl::StrFormat("'%s' needs a surface", cmd));
    if (status = surface_of(line, &surface); !status.ok()) return status;
    if (status = Numbers(line, 2, &v); !status.ok()) return status;
    const size_t n = v.size();
    if (cmd == "wall" || cmd == "rect") {
      if (n != 4) {
        return LineError(
            line, absl::StrFormat("'%s' expects SURFACE X0 Y0 X1 Y1, got %d numbers", cmd, n));
      }
      if (cmd == "wall") {
        if (v[0] == v[2] && v[1] == v[3]) return LineError(line, "'wall' has zero length");
        scene.world.AddWall({v[0], v[1]}, {v[2], v[3]}, surface);
      } else {
        if (v[0] == v[2] || v[1] == v[3]) return LineError(line, "'rect' has zero area");
        scene.world.AddRectangle(v[0], v[1], v[2], v[3], surface);
      }
    } else if (cmd == "polyline" || cmd == "polygon") {
      const size_t min_points = cmd == "polyline" ? 2 : 3;
      if (n % 2 != 0 || n / 2 < min_points) {
        return LineError(line, absl::StrFormat("'%s' expects SURFACE and at least %d X Y pairs, "
                                               "got %d numbers",
                                               cmd, min_points, n));
      }
      std::vector<Eigen::Vector2d> points;
      for (size_t i = 0; i < n; i += 2) points.emplace_back(v[i], v[i + 1]);
      scene.world.AddPolyline(points, /*closed=*/cmd == "polygon", surface);
    } else {  // circle
      if (n != 3 && n != 4) {
        return LineError(
            line,
            absl::StrFormat("'circle' expects SURFACE CX CY RADIUS [SEGMENTS], got %d numbers", n));
      }
      const int segments = n == 4 ? static_cast<int>(v[3]) : 16;
      if (!(v[2] > 0.0) || segments < 3 || segments > 1000 || (n == 4 && v[3] != segments)) {
        return LineError(line, "'circle' needs RADIUS > 0 and an integer SEGMENTS in [3, 1000]");
      }
      scene.world.AddCircle({v[0], v[1]}, v[2], segments, surface);
    }
  }
  if (scene.world.walls().empty()) {
    return absl::InvalidArgumentError("world has no walls");
  }
  return scene;
}

absl::StatusOr<Path> ParsePath(std::string_view text) {
  Path path;
  bool have_start = false;
  std::vector<double> v;
  using Type = PathCommand::Type;
  struct Spec {
    Type type;
    size_t min_args, max_args;
    const char* usage;
  };
  const std::map<std::string, Spec> specs = {
      {"speed", {Type::kSpeed, 2, 2, "V_MPS OMEGA_DEG_PER_S"}},
      {"scan_interval", {Type::kScanInterval, 1, 1, "SECONDS"}},
      {"scan_dwell", {Type::kScanDwell, 1, 1, "SECONDS"}},
      {"forward", {Type::kForward, 1, 1, "METRES"}},
      {"turn", {Type::kTurn, 1, 1, "DEGREES"}},
      {"arc", {Type::kArc, 2, 2, "RADIUS_M DEGREES"}},
      {"wait", {Type::kWait, 1, 1, "SECONDS"}},
      {"scan", {Type::kScan, 0, 1, "[COUNT]"}},
  };
  for (const Line& line : Tokenize(text)) {
    const std::string& cmd = line.tokens[0];
    absl::Status status;
    if (cmd == "start") {
      if (have_start) return LineError(line, "'start' given twice");
      if (!path.commands.empty()) return LineError(line, "'start' must come before any command");
      if (status = Arity(line, 3, 3, "X Y THETA_DEG"); !status.ok()) return status;
      if (status = Numbers(line, 1, &v); !status.ok()) return status;
      path.start = core::Pose2(v[0], v[1], v[2] * kDegToRad);
      have_start = true;
      continue;
    }
    const auto it = specs.find(cmd);
    if (it == specs.end()) {
      return LineError(line, absl::StrFormat("unknown path command '%s'", cmd));
    }
    const Spec& spec = it->second;
    if (status = Arity(line, spec.min_args, spec.max_args, spec.usage); !status.ok()) return status;
    if (status = Numbers(line, 1, &v); !status.ok()) return status;
    PathCommand c;
    c.type = spec.type;
    c.line = line.number;
    c.a = v.empty() ? 1.0 : v[0];
    c.b = v.size() > 1 ? v[1] : 0.0;
    switch (spec.type) {
      case Type::kSpeed:
        if (!(c.a > 0.0 && c.a <= 5.0)) return LineError(line, "speed must be in (0, 5] m/s");
        if (!(c.b > 0.0 && c.b <= 360.0)) {
          return LineError(line, "rotational speed must be in (0, 360] deg/s");
        }
        c.b *= kDegToRad;
        break;
      case Type::kScanInterval:
      case Type::kWait:
        if (!(c.a >= 0.0)) return LineError(line, absl::StrFormat("'%s' must be >= 0", cmd));
        break;
      case Type::kScanDwell:
        if (!(c.a > 0.0)) return LineError(line, "'scan_dwell' must be > 0");
        break;
      case Type::kTurn:
        c.a *= kDegToRad;
        break;
      case Type::kArc:
        if (!(c.a > 0.0)) return LineError(line, "arc radius must be > 0");
        c.b *= kDegToRad;
        break;
      case Type::kScan:
        if (!(c.a >= 1.0 && c.a <= 100000.0 && c.a == std::floor(c.a))) {
          return LineError(line, "scan count must be an integer in [1, 100000]");
        }
        break;
      case Type::kForward:
        break;
    }
    path.commands.push_back(c);
  }
  if (!have_start) return absl::InvalidArgumentError("path has no 'start' line");
  return path;
}

absl::StatusOr<std::string> ReadTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path));
  std::ostringstream out;
  out << in.rdbuf();
  if (in.bad()) return absl::UnavailableError(absl::StrCat("cannot read ", path));
  return out.str();
}

namespace {
template <typename T, typename Parse>
absl::StatusOr<T> ReadAndParse(const std::string& path, Parse parse) {
  absl::StatusOr<std::string> text = ReadTextFile(path);
  if (!text.ok()) return text.status();
  absl::StatusOr<T> parsed = parse(*text);
  if (!parsed.ok()) {
    return absl::Status(parsed.status().code(),
                        absl::StrCat(path, ": ", std::string(parsed.status().message())));
  }
  return parsed;
}
}  // namespace

absl::StatusOr<Scene> ReadWorldFile(const std::string& path) {
  return ReadAndParse<Scene>(path, [](const std::string& t) { return ParseWorld(t); });
}

absl::StatusOr<Path> ReadPathFile(const std::string& path) {
  return ReadAndParse<Path>(path, [](const std::string& t) { return ParsePath(t); });
}

// ------------------------------------------------------------------------------------------------
// Built-in worlds and drives (chapter 7).
namespace {

constexpr char kLaboratory[] =
    R"(# Laboratory (7.2): white painted walls, a large window front on the
# right of the zero position (x = 11) that the PLRF cannot see, furniture left in place.
# Zero position: 2 5 90 (facing +y). 11 m x 10 m.
polyline white  11 1  11 0  0 0  0 10  11 10  11 9
wall glass      11 1  11 9                 # window front: invisible (3.2)
rect concrete   10.8 3.6  11 4.0           # window pillars
rect concrete   10.8 6.0  11 6.4
rect wood       1 9.2  3.5 10              # desks along the walls
rect wood       5 9.2  8 10
rect wood       0.5 0  3 0.8
rect wood       6 0  8.5 0.8
rect metal      8.7 0  10.2 0.6            # metal cabinet: specular outliers
wall wood       0.3 7.5  1.2 9.0           # cabinet at an angle in the corner
rect wood       0 4  0.4 6                 # shelf
rect wood       4.5 4.3  6.5 5.7           # table inside the C
rect concrete   9.0 4.7  9.5 5.3           # pillar
polyline wood   8.5 8  9 8.4  9.4 8        # chair
rect wood       9.8 8.6  10.6 9.6          # model of a high bay racking
circle metal    3.2 8.6  0.03  8           # antenna for the video link
)";

constexpr char kElevatorHall[] =
    R"(# Elevator hall (7.3): rough dark grey concrete, steel and glass,
# heavily reflecting vertical pipes, and a doorway into a small room (7.3.4) on the east side.
# Zero position: 3 4.5 0. Hall 12 m x 9 m, room 3.8 m x 4 m behind a 0.9 m doorway at x = 12.
surface steel specular 0.2
polyline concrete  12 4.0  12 0  0 0  0 9  2 9
wall glass         2 9  10 9                # glass front
polyline concrete  10 9  12 9  12 4.9
rect steel         4.6 8.9  4.8 9.1         # steel mullions of the glass front
rect steel         7.2 8.9  7.4 9.1
rect concrete      6 3  8.5 6               # elevator shaft
wall steel         6 3.8  6 5.2             # elevator doors
circle steel       1 8.5  0.08 12           # reflective pipes
circle steel       11.5 0.5  0.08 12
circle steel       3 0.4  0.08 12
circle steel       9.5 8.6  0.08 12
circle steel       11.6 7.5  0.08 12
wall concrete      12 4.0  12.2 4.0         # door reveals
wall concrete      12 4.9  12.2 4.9
polyline paint     12.2 4.0  12.2 2.5  16 2.5  16 6.5  12.2 6.5  12.2 4.9   # small room
rect wood          14.5 5.7  16 6.5         # desk in the small room
rect wood          15.4 2.5  16 4           # cabinet
person             2 7  5 7.5  0.8          # people crossing the hall (used with --people)
person             10.5 1  10.5 7  1.1  0.5 0.3  2.0
)";

// The corridor (7.4): one concrete wall, a gallery with a window front on the other side, very
// slightly bent (2 degrees in the middle), with structure at both ends.
std::string CorridorWorld() {
  const double bend = 2.0 * kDegToRad;
  const double len = 15.0;
  const double width = 2.5;
  auto P = [&](double s, double d) {
    // Point at arc position s along the wall line and offset d across (left).
    if (s < len) return Eigen::Vector2d(s, d);
    // At the bend, the mitre point where the offset lines of both halves meet.
    if (s == len) return Eigen::Vector2d(len - d * std::tan(0.5 * bend), d);
    const double t = s - len;
    return Eigen::Vector2d(len + t * std::cos(bend) - d * std::sin(bend),
                           t * std::sin(bend) + d * std::cos(bend));
  };
  auto xy = [](const Eigen::Vector2d& p) { return absl::StrFormat("%.4f %.4f", p.x(), p.y()); };
  std::string out =
      "# Corridor (7.4): rough dark concrete wall on one side only; on the other a gallery with a\n"
      "# window front the PLRF cannot see; very slightly bent (2 deg at 15 m). Start 1.5 1.25 0.\n";
  const double end = 2.0 * len;
  // Start hall: end wall with a door niche, a side room opening.
  absl::StrAppend(&out, "polyline concrete ", xy(P(0, 0)), "  ", xy(P(0, -1.5)), "  ",
                  xy(P(-3, -1.5)), "  ", xy(P(-3, width + 1.0)), "  ", xy(P(0, width + 1.0)), "  ",
                  xy(P(0, width)), "\n");
  absl::StrAppend(&out, "rect wood -2.5 1.0  -2.0 2.6   # notice board\n");
  // The wall: plain concrete along the whole length, bent at the middle. Nothing on it binds
  // the direction along the corridor, so that only partial localization is possible there (7.4,
  // (7.30): s_Y = 0.33 m).
  absl::StrAppend(&out, "polyline concrete ", xy(P(0, 0)), "  ", xy(P(len, 0)), "  ",
                  xy(P(end, 0)), "\n");
  // The gallery: a window front the PLRF cannot see.
  absl::StrAppend(&out, "polyline glass ", xy(P(0, width)), "  ", xy(P(len, width)), "  ",
                  xy(P(end, width)), "\n");
  // End of the corridor: a cross wall with a doorway and a stair well box.
  absl::StrAppend(&out, "polyline concrete ", xy(P(end, 0)), "  ", xy(P(end + 3, 0)), "  ",
                  xy(P(end + 3, 1.0)), "\n");
  absl::StrAppend(&out, "polyline concrete ", xy(P(end + 3, 1.9)), "  ", xy(P(end + 3, width + 1)),
                  "  ", xy(P(end, width + 1)), "  ", xy(P(end, width)), "\n");
  absl::StrAppend(&out, "polygon wood ", xy(P(end + 1.5, 1.8)), "  ", xy(P(end + 2.2, 1.8)), "  ",
                  xy(P(end + 2.2, 2.6)), "  ", xy(P(end + 1.5, 2.6)), "   # cabinet\n");
  return out;
}

constexpr char kTIntersection[] =
    R"(# T-intersection of two corridors (figure 5.1): white walls. The stem
# runs along y up to the crossing corridor; the platform approaches and turns right.
# Start: 0 -8 90.
polyline white  -1 -10  -1 0  -10 0  -10 2.2  10 2.2  10 0  1.2 0  1.2 -10
rect wood       -1 -6.0  -0.7 -4.5      # a cupboard in the stem
rect wood       4 1.8  5.2 2.2          # a bench in the crossing corridor
)";

constexpr char kLabStanding[] = R"(# 7.2.1: MARVIN standing still at the zero position, 40 scans.
start 2 5 90
scan_dwell 0.5
scan 40
)";

constexpr char kLabCDrive[] = R"(# 7.2.2: the C-shaped drive of about 26 m that returns to the zero
# position: to the upper right turning point, back through zero to the lower right one, and back.
start 2 5 90
speed 0.4 45
scan               # the zero position scan, standing (figure 7.4)
scan_interval 1.5
arc 2 -90          # upper arc of the C
forward 3.35       # upper right turning point
turn 180
forward 3.35
arc 2 90           # back at zero, heading on
arc 2 90           # lower arc of the C
forward 3.35       # lower right turning point
turn 180
forward 3.35
arc 2 -90          # back at zero, facing +y again
scan_interval 0
scan
)";

constexpr char kLabLowDensity[] =
    R"(# 7.2.3: low scan density, four scans from very different positions.
start 2 5 90
speed 0.4 45
scan
arc 2 -90
forward 3.35
scan
turn -90
forward 4
scan
turn -90
forward 3.35
scan
)";

constexpr char kHallStanding[] = R"(# 7.3.1: standing still in the elevator hall, 40 scans.
start 3 4.5 0
scan_dwell 0.5
scan 40
)";

constexpr char kHallODrive[] = R"(# 7.3.2: clockwise O-shaped drive of about 8 m, about 20 scans.
start 3 4.5 0
speed 0.3 45
scan               # the zero position scan, standing (figure 7.11)
scan_interval 1.5
forward 1.3
arc 0.6 -90
forward 0.8
arc 0.6 -90
forward 1.3
arc 0.6 -90
forward 0.8
arc 0.6 -90
scan_interval 0
scan
)";

constexpr char kHallLowDensity[] = R"(# 7.3.3: low scan density in the elevator hall, three scans.
start 3 4.5 0
speed 0.4 45
scan
forward 2
turn 90
forward 3
scan
turn 90
forward 3.5
turn 90
forward 5
scan
)";

constexpr char kHallDoorway[] =
    R"(# 7.3.4: from the zero position a left turn around the elevator shaft,
# then right through the doorway into the small room; dense scans, slow at the door.
start 3 4.5 0
speed 0.3 45
scan               # the zero position scan, standing (figure 7.11)
scan_interval 1.0
turn 90
forward 2.5
turn -90
forward 6.5
turn -90
forward 2.55
turn 90
scan_interval 0.5
speed 0.15 30
forward 3
speed 0.3 45
scan_interval 1.0
forward 1.5
scan_interval 0
scan
)";

constexpr char kCorridorDrive[] =
    R"(# 7.4: along the slightly bent corridor, two scans standing at the
# start and at the end.
start 1.5 1.25 0
speed 0.5 45
scan 2
scan_interval 2
forward 13.5
turn 2
forward 15
scan_interval 0
scan 2
)";

constexpr char kTDrive[] =
    R"(# 5.1: approaching the T-intersection and turning right, positions p0-p3.
start 0 -8 90
speed 0.4 45
scan
forward 4
scan
forward 5.1
scan
turn -90
forward 4
scan
)";

// ------------------------------------------------------------------------------------------------
// Aliasing worlds for the trust tests of the engine: places that look alike, so that a scan
// matcher without a good prior can be confidently wrong.

// A warehouse aisle system (shelves_drive): a 24 m x 17 m hall with five identical shelf rows,
// 16 m long and 1 m deep, every 2.5 m (1.5 m aisles), uprights every 2.5 m along both faces, and
// cross aisles of 4 m at both ends.
std::string WarehouseWorld() {
  std::string out =
      "# Warehouse (aliasing): 24 m x 17 m hall, five identical shelf rows 16 m x 1 m every 2.5 m\n"
      "# (y = 3, 5.5, 8, 10.5, 13), 1.5 m aisles centred at y = 4.75, 7.25, 9.75, 12.25,\n"
      "# uprights every 2.5 m on both faces, cross aisles x in [0, 4] and [20, 24].\n"
      "# Start: 2 4.75 0.\n"
      "rect concrete  0 0  24 17\n";
  for (int row = 0; row < 5; ++row) {
    const double y0 = 3.0 + 2.5 * row;
    absl::StrAppend(&out, absl::StrFormat("rect wood  4 %.2f  20 %.2f   # shelf row %d\n", y0,
                                          y0 + 1.0, row + 1));
    for (int k = 0; k <= 6; ++k) {
      const double x = 4.0 + 2.5 * k + (k == 6 ? 0.9 : 0.0);  // the last one at the row's end
      absl::StrAppend(
          &out, absl::StrFormat("rect paint  %.2f %.2f  %.2f %.2f\n", x, y0 - 0.08, x + 0.1, y0));
      absl::StrAppend(&out, absl::StrFormat("rect paint  %.2f %.2f  %.2f %.2f\n", x, y0 + 1.0,
                                            x + 0.1, y0 + 1.08));
    }
  }
  return out;
}

constexpr char kCorridor40[] =
    R"(# Featureless corridor (aliasing): 40 m x 2 m, plain painted walls,
# closed at both ends. Beyond 15 m the PLRF sees no end: only the cross position is determined.
# Start: 1 1 0.
rect paint  0 0  40 2
)";

constexpr char kSymmetricRoom[] =
    R"(# Symmetric room (aliasing): an empty 8 m x 5 m rectangle with white walls
# and no door: every scan matches its pose and the pose turned by 180 deg about (4, 2.5).
# Start: 2 2.5 0.
rect white  0 0  8 5
)";

constexpr char kPeopleOffice[] =
    R"(# Office with people (dynamic obstacles): 12 m x 8 m, desks, cabinets,
# a meeting table, a door niche; six people walk across and along the drive (they need
# --people in panoloc-sim; the server's sim: scanner always lets them walk).
# Start: 2 4 0.
polyline paint   5.5 8  0 8  0 0  12 0  12 8  6.5 8
polyline paint   5.5 8  5.5 8.6  6.5 8.6  6.5 8     # door niche
rect wood        0 0  1.6 0.8                        # desks along the south wall
rect wood        3 0  4.6 0.8
rect wood        7 0  8.6 0.8
rect wood        0 6.8  1.6 8                        # desks along the north wall
rect wood        8.5 7.2  11 8
rect wood        11.4 2  12 5                        # cabinets on the east wall
rect wood        4.5 3.3  7.5 4.7                    # meeting table
circle concrete  9.5 4  0.25 12                      # round pillar
rect black       0 3  0.3 5                          # dark notice board
person  1 1.3  11 1.3  1.2                           # walking along the south desks
person  3 7  3 1  0.9  0.5 0.3  4.5                  # crossing the drive
person  8 1.2  8 6.8  1.0  0.5 0.3  4.0              # crossing the drive
person  10.5 6.5  6.8 6.5  0.7  0.5 0.3  2.0         # along the north side
person  6 6.1  6 7.6  0.5  0.5 0.3  0.0              # to and from the north desks
person  11 1  11 7  1.4  0.45 0.3  3.0               # fast, along the east side
)";

constexpr char kShelvesDrive[] =
    R"(# Warehouse: along aisle 1, across the rear cross aisle into aisle 3,
# back along it, across the front into aisle 4 and along it; about 67 m, about 70 scans.
start 2 4.75 0
speed 0.5 45
scan
scan_interval 2
forward 20        # along aisle 1 (y = 4.75) into the rear cross aisle
turn 90
forward 5         # across to aisle 3 (y = 9.75)
turn 90
forward 20        # back along aisle 3
turn -90
forward 2.5       # across the front to aisle 4 (y = 12.25)
turn -90
forward 20        # along aisle 4
scan_interval 0
scan
)";

constexpr char kCorridor40Drive[] =
    R"(# Featureless corridor: end to end along the centre line, 38 m.
start 1 1 0
speed 0.5 45
scan
scan_interval 2
forward 38
scan_interval 0
scan
)";

constexpr char kSymmetricRoomDrive[] =
    R"(# Symmetric room: a 4 m x 1 m loop around the centre, a half turn on
# the spot half way, back to the start; 10 m.
start 2 2.5 0
speed 0.4 45
scan
scan_interval 1
forward 4
turn 90
forward 1
turn 90
forward 4
turn 180
turn 180
turn 90
forward 1
turn 90
scan_interval 0
scan
)";

constexpr char kPeopleOfficeDrive[] =
    R"(# Office with people: a loop around the meeting table and back to the
# start, through the paths of the people crossing it; about 20 m.
start 2 4 0
speed 0.4 45
scan
scan_interval 1
turn -90
forward 1.8       # to (2, 2.2)
turn 90
forward 6.8       # along the south side, to (8.8, 2.2)
turn 90
forward 3.4       # between the table and the pillar, to (8.8, 5.6)
turn 90
forward 6.8       # along the north side, to (2, 5.6)
turn 90
forward 1.6       # back to the start
turn 90
scan_interval 0
scan
)";

struct Builtin {
  const char* name;
  const char* world;
  const char* path;
  const char* description;
  double rate_hz;
  double rpm;
};

constexpr Builtin kBuiltins[] = {
    {"lab_standing", "laboratory", kLabStanding, "laboratory, standing still, 40 scans (7.2.1)",
     50000.0, 1280.0},
    {"lab_c_drive", "laboratory", kLabCDrive,
     "laboratory, C-shaped 26 m drive back to zero, about 50 scans (7.2.2)", 50000.0, 1280.0},
    {"lab_low_density", "laboratory", kLabLowDensity,
     "laboratory, four scans from very different positions (7.2.3)", 50000.0, 1280.0},
    {"hall_standing", "elevator_hall", kHallStanding,
     "elevator hall, standing still, 40 scans (7.3.1)", 50000.0, 1280.0},
    {"hall_o_drive", "elevator_hall", kHallODrive,
     "elevator hall, clockwise O-shaped 8 m drive, about 20 scans (7.3.2)", 50000.0, 1280.0},
    {"hall_low_density", "elevator_hall", kHallLowDensity,
     "elevator hall, three scans from very different positions (7.3.3)", 50000.0, 1280.0},
    {"hall_doorway", "elevator_hall", kHallDoorway,
     "elevator hall, around the shaft and through the doorway into the small room (7.3.4)", 50000.0,
     1280.0},
    {"corridor_drive", "corridor", kCorridorDrive,
     "corridor with one wall and a window gallery, slightly bent, 28 m drive (7.4)", 50000.0,
     1280.0},
    {"t_intersection", "t_intersection", kTDrive,
     "T-intersection, approach and right turn, positions p0-p3 (figure 5.1)", 16667.0, 2190.0},
};

constexpr Builtin kAliasingBuiltins[] = {
    {"shelves_drive", "warehouse", kShelvesDrive,
     "warehouse, identical shelf rows every 2.5 m, along and across the aisles, 67 m (aliasing)",
     50000.0, 1280.0},
    {"corridor40_drive", "corridor40", kCorridor40Drive,
     "featureless 40 m x 2 m corridor, closed ends, driven end to end, 38 m (aliasing)", 50000.0,
     1280.0},
    {"symmetric_room_drive", "symmetric_room", kSymmetricRoomDrive,
     "empty symmetric 8 m x 5 m room, a loop with a full turn, 10 m (aliasing)", 50000.0, 1280.0},
    {"people_office_drive", "people_office", kPeopleOfficeDrive,
     "office with six people walking by (use --people), loop around the table, 20 m", 50000.0,
     1280.0},
};

}  // namespace

std::vector<std::string> BuiltinWorldNames() {
  return {"laboratory", "elevator_hall", "corridor",       "t_intersection",
          "warehouse",  "corridor40",    "symmetric_room", "people_office"};
}

absl::StatusOr<std::string> BuiltinWorldText(std::string_view name) {
  if (name == "laboratory") return std::string(kLaboratory);
  if (name == "elevator_hall") return std::string(kElevatorHall);
  if (name == "corridor") return CorridorWorld();
  if (name == "t_intersection") return std::string(kTIntersection);
  if (name == "warehouse") return WarehouseWorld();
  if (name == "corridor40") return std::string(kCorridor40);
  if (name == "symmetric_room") return std::string(kSymmetricRoom);
  if (name == "people_office") return std::string(kPeopleOffice);
  return absl::NotFoundError(absl::StrCat("unknown built-in world '", std::string(name),
                                          "'; known: ", absl::StrJoin(BuiltinWorldNames(), ", ")));
}

std::vector<std::string> BuiltinScenarioNames() {
  std::vector<std::string> names;
  for (const Builtin& b : kBuiltins) names.push_back(b.name);
  return names;
}

std::vector<std::string> AliasingScenarioNames() {
  std::vector<std::string> names;
  for (const Builtin& b : kAliasingBuiltins) names.push_back(b.name);
  return names;
}

std::vector<std::string> AllScenarioNames() {
  std::vector<std::string> names = BuiltinScenarioNames();
  for (std::string& name : AliasingScenarioNames()) names.push_back(std::move(name));
  return names;
}

absl::StatusOr<ScenarioSpec> BuiltinScenario(std::string_view name) {
  auto find = [&](const auto& builtins) -> std::optional<absl::StatusOr<ScenarioSpec>> {
    for (const Builtin& b : builtins) {
      if (name != b.name) continue;
      absl::StatusOr<std::string> world = BuiltinWorldText(b.world);
      if (!world.ok()) return world.status();
      return ScenarioSpec{b.name, b.description, *std::move(world), b.path, b.rate_hz, b.rpm};
    }
    return std::nullopt;
  };
  if (auto found = find(kBuiltins)) return *std::move(found);
  if (auto found = find(kAliasingBuiltins)) return *std::move(found);
  return absl::NotFoundError(absl::StrCat("unknown scenario '", std::string(name),
                                          "'; known: ", absl::StrJoin(AllScenarioNames(), ", ")));
}

}  // namespace panoloc::hw

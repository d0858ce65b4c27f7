// panoloc: the command line of the panoloc service.
//
//   panoloc status --server 127.0.0.1:50051           exit status 0 when serving
//   panoloc poses [--count N] [--duration S] [--tum OUT.tum] [--jsonl OUT.jsonl] [--quiet]
//                 [--compare]
//   panoloc mode mapping|chained|best-match|localize-only [--map NAME]
//   panoloc relocalize --map NAME --log LOG [--top N] [--jsonl OUT.jsonl]
//   panoloc map ls | show NAME | create NAME | delete NAME | nodes NAME [--frame F --radius R
//               --x X --y Y] | edges NAME [--node N] | route NAME --from A --to B |
//               export NAME OUT | import NAME IN | render NAME --out FILE.svg [--scans]
//               [--points] [--local] | optimize NAME | export-grid NAME --out DIR
//               [--resolution M] [--component K]
//   panoloc batch submit LOG --mode mapping|chained|best-match|localize-only [--map NAME]
//                [--use-odometry] [--wait] [--tum OUT.tum] [--jsonl OUT.jsonl]
//   panoloc batch ls | status ID | results ID [--tum OUT.tum] [--jsonl OUT.jsonl] | cancel ID
//   panoloc scanner info | configure [--sampling_rate HZ --mirror_rpm RPM --max_range M
//                                    --laser on|off]

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/time.h"
#include "client/client.h"
#include "client/map_svg.h"
#include "client/output.h"
#include "core/occupancy_grid.h"
#include "core/pose2.h"
#include "hw/carmen_log.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "server address host:port");
ABSL_FLAG(double, timeout, 10.0, "deadline of every call, seconds");
ABSL_FLAG(std::string, token_file, "", "file whose first line is the bearer token");
ABSL_FLAG(std::string, tls_ca, "", "TLS: CA of the server certificate (PEM); empty: plaintext");
ABSL_FLAG(std::string, tls_cert, "", "TLS: client certificate (PEM)");
ABSL_FLAG(std::string, tls_key, "", "TLS: client key (PEM)");
ABSL_FLAG(int, count, 0, "poses: stop after this many poses (0: no limit)");
ABSL_FLAG(double, duration, 0.0, "poses: stop after this many seconds (0: one day)");
ABSL_FLAG(int, queue, 0, "poses: server-side queue length (0: default)");
ABSL_FLAG(std::string, tum, "", "poses: write a TUM trajectory here");
ABSL_FLAG(std::string, jsonl, "", "poses, relocalize: write JSON lines here");
ABSL_FLAG(bool, quiet, false, "poses: do not print each pose");
ABSL_FLAG(bool, compare, false,
          "poses: at the end, compare the poses with the ground truth and the odometry the "
          "scanner reports (simulator), relative to the first scan");
ABSL_FLAG(std::string, map, "", "map name (relocalize, mode)");
ABSL_FLAG(std::string, log, "", "relocalize: CARMEN log whose scans are relocalized");
ABSL_FLAG(int, top, 5, "relocalize: hypotheses per scan");
ABSL_FLAG(int64_t, frame, -1, "map nodes: frame (-1: all)");
ABSL_FLAG(double, radius, 0.0, "map nodes: radius around --x --y, metres (0: whole frame)");
ABSL_FLAG(double, x, 0.0, "map nodes: x, metres");
ABSL_FLAG(double, y, 0.0, "map nodes: y, metres");
ABSL_FLAG(int64_t, node, -1, "map edges: only edges of this node");
ABSL_FLAG(int64_t, from, -1, "map route: start node");
ABSL_FLAG(int64_t, to, -1, "map route: goal node");
ABSL_FLAG(bool, allow_reverse, false, "map route: edges may be travelled backwards");
ABSL_FLAG(double, sampling_rate, 0.0, "scanner configure: samples per second (0: unchanged)");
ABSL_FLAG(double, mirror_rpm, 0.0, "scanner configure: mirror speed, rpm (0: unchanged)");
ABSL_FLAG(double, max_range, 0.0, "scanner configure: maximum range, m (0: unchanged)");
ABSL_FLAG(std::string, laser, "", "scanner configure: on | off (empty: unchanged)");
ABSL_FLAG(std::string, mode, "", "batch submit: mapping | chained | best-match | localize-only");
ABSL_FLAG(bool, use_odometry, false, "batch submit: the log's odometry as a prior (--use-odometry)");
ABSL_FLAG(bool, wait, false, "batch submit: wait for the job and write its results");
ABSL_FLAG(double, upload_timeout, 600.0, "batch submit: deadline of the upload, seconds");
ABSL_FLAG(std::string, out, "", "map render: the SVG file to write");
ABSL_FLAG(bool, scans, false, "map render: draw the nodes' reference scans");
ABSL_FLAG(bool, ellipses, true, "map render: draw 1-sigma covariance ellipses of the nodes");
ABSL_FLAG(bool, points, false, "map render: draw the returns of the nodes' raw scans as dots");
ABSL_FLAG(bool, local, false,
          "map render: draw the frames side by side even when the map has global poses");
ABSL_FLAG(double, optimize_timeout, 600.0, "map optimize: deadline of the call, seconds");
ABSL_FLAG(double, resolution, 0.05, "map export-grid: cell size, metres");
ABSL_FLAG(int64_t, component, -1, "map export-grid: the component (-1: the largest)");
ABSL_FLAG(double, occupied_fraction, panoloc::core::OccupancyGridOptions{}.occupied_fraction,
          "map export-grid: a cell is occupied when its hits are at least this fraction of the "
          "beams that hit or crossed it");

namespace {

namespace v1 = panoloc::v1;
using panoloc::client::Client;

int Fail(const absl::Status& status) {
  std::fprintf(stderr, "panoloc: %s: %s\n", absl::StatusCodeToString(status.code()).c_str(),
               std::string(status.message()).c_str());
  return 1;
}

int Usage(const std::string& message) {
  std::fprintf(stderr, "panoloc: %s (see --help)\n", message.c_str());
  return 2;
}

double Seconds(const google::protobuf::Timestamp& t) { return t.seconds() + 1e-9 * t.nanos(); }

int Status(Client& client) {
  absl::StatusOr<v1::GetStatusResponse> s = client.GetStatus();
  if (!s.ok()) return Fail(s.status());
  std::printf("serving:     %s\nmode:        %s\nmap:         %s (%d nodes in the engine)\n",
              s->serving() ? "yes" : "no", v1::Mode_Name(s->mode()).c_str(),
              s->map_name().empty() ? "(in memory)" : s->map_name().c_str(), s->map_nodes());
  std::printf("scanner:     %s [%s] %s\n", s->scanner_model().c_str(),
              s->scanner_health().c_str(), s->scanner_reason().c_str());
  std::printf("scans:       %lld processed, %lld poses published\n",
              static_cast<long long>(s->scans_processed()),
              static_cast<long long>(s->poses_published()));
  std::printf("subscribers: %d (%lld poses dropped)\n", s->subscribers(),
              static_cast<long long>(s->poses_dropped()));
  if (s->has_last_pose()) {
    std::printf("last pose:   %s\n", panoloc::client::PrettyLine(s->last_pose()).c_str());
  }
  if (!s->last_error().empty()) std::printf("last error:  %s\n", s->last_error().c_str());
  return s->serving() ? 0 : 1;
}

// A TUM trajectory holds the located poses only: a LOST pose is the last one kept, not a
// position of the robot.
void WriteTumIfLocated(std::ofstream& tum, const v1::PoseUpdate& pose) {
  if (tum.is_open() && pose.status() != v1::POSE_STATUS_LOST) {
    tum << panoloc::client::TumLine(pose) << "\n";
  }
}

// Opens the --tum and --jsonl files that are given.
absl::Status OpenOutputs(std::ofstream& tum, std::ofstream& jsonl) {
  for (auto [path, file] : {std::pair{absl::GetFlag(FLAGS_tum), &tum},
                            std::pair{absl::GetFlag(FLAGS_jsonl), &jsonl}}) {
    if (path.empty()) continue;
    file->open(path);
    if (!*file) return absl::UnavailableError("cannot write " + path);
  }
  return absl::OkStatus();
}

using panoloc::core::Pose2;

Pose2 FromProto(const v1::Pose2D& p) { return Pose2(p.x_m(), p.y_m(), p.theta_rad()); }

// The poses of a run against the ground truth and the odometry that came with them, both taken
// relative to the first scan: the engine's coordinate system has its origin at the first scan
// (the initial node, 6.4.1), so truth_0^-1 truth_k is what pose_k estimates.
struct TruthComparison {
  int poses = 0;
  int complete = 0;
  int partial = 0;
  int lost = 0;
  int predicted = 0;
  int ambiguous = 0;
  int64_t first_sequence = -1;
  int64_t first_frame = -1;
  std::optional<Pose2> truth0, odometry0;
  std::optional<v1::PoseUpdate> last;
  double sum_sq_error_m2 = 0.0;
  double max_error_m = 0.0;
  int scored = 0;

  void Add(const v1::PoseUpdate& pose) {
    ++poses;
    complete += pose.status() == v1::POSE_STATUS_COMPLETE;
    partial += pose.status() == v1::POSE_STATUS_PARTIAL;
    lost += pose.status() == v1::POSE_STATUS_LOST;
    predicted += pose.status() == v1::POSE_STATUS_PREDICTED;
    ambiguous += pose.status() == v1::POSE_STATUS_AMBIGUOUS;
    if (!pose.has_truth()) return;
    if (!truth0.has_value()) {
      first_sequence = pose.scan_sequence();
      first_frame = pose.frame();
      truth0 = FromProto(pose.truth());
      if (pose.has_odometry()) odometry0 = FromProto(pose.odometry());
    }
    last = pose;
    if (pose.status() == v1::POSE_STATUS_COMPLETE && pose.frame() == first_frame) {
      const Pose2 truth = Pose2::Between(*truth0, FromProto(pose.truth()));
      const double e = (FromProto(pose.pose()).translation() - truth.translation()).norm();
      sum_sq_error_m2 += e * e;
      max_error_m = std::max(max_error_m, e);
      ++scored;
    }
  }
};

int PrintComparison(const TruthComparison& c) {
  if (!c.last.has_value()) {
    return Fail(absl::FailedPreconditionError(
        "compare: the poses carry no ground truth (only simulated scanners report it)"));
  }
  constexpr double kDeg = 180.0 / M_PI;
  const Pose2 truth = Pose2::Between(*c.truth0, FromProto(c.last->truth()));
  const Pose2 estimate = FromProto(c.last->pose());
  std::printf("\nfinal pose (scan %lld) relative to scan %lld:\n",
              static_cast<long long>(c.last->scan_sequence()),
              static_cast<long long>(c.first_sequence));
  if (c.first_sequence != 0) {
    std::printf("  (scan 0 was missed: the coordinate system's origin is not the first pose "
                "received, so the comparison is off by their difference)\n");
  }
  std::printf("                       x [m]      y [m]  theta [deg]    error\n");
  std::printf("  ground truth    %10.4f %10.4f %12.3f\n", truth.x(), truth.y(),
              truth.phi() * kDeg);
  const auto row = [&](const char* name, const Pose2& p) {
    const double e = (p.translation() - truth.translation()).norm();
    const double de = panoloc::core::NormalizeAngle(p.phi() - truth.phi());
    std::printf("  %-14s  %10.4f %10.4f %12.3f    %.1f mm, %.3f deg\n", name, p.x(), p.y(),
                p.phi() * kDeg, 1000.0 * e, std::abs(de) * kDeg);
    return e;
  };
  const double e_panoloc = row(c.last->status() == v1::POSE_STATUS_LOST
                                   ? "panoloc (LOST)"
                                   : (c.last->frame() == c.first_frame ? "panoloc"
                                                                       : "panoloc (frame!)"),
                               estimate);
  if (c.odometry0.has_value() && c.last->has_odometry()) {
    const double e_odometry =
        row("odometry", Pose2::Between(*c.odometry0, FromProto(c.last->odometry())));
    if (e_panoloc > 0.0) {
      std::printf("  panoloc's final position error is %.0f times smaller than odometry's\n",
                  e_odometry / e_panoloc);
    }
  }
  std::printf("  %d poses: %d COMPLETE, %d PARTIAL, %d LOST, %d PREDICTED, %d AMBIGUOUS; position "
              "error over the %d COMPLETE poses in the first frame: RMS %.1f mm, max %.1f mm\n",
              c.poses, c.complete, c.partial, c.lost, c.predicted, c.ambiguous, c.scored,
              c.scored > 0 ? 1000.0 * std::sqrt(c.sum_sq_error_m2 / c.scored) : 0.0,
              1000.0 * c.max_error_m);
  return 0;
}

int Poses(Client& client) {
  std::ofstream tum, jsonl;
  if (absl::Status s = OpenOutputs(tum, jsonl); !s.ok()) return Fail(s);
  const int count = absl::GetFlag(FLAGS_count);
  const double duration_s = absl::GetFlag(FLAGS_duration);
  const bool quiet = absl::GetFlag(FLAGS_quiet);
  int received = 0;
  TruthComparison comparison;
  absl::Status status = client.StreamPoses(
      duration_s > 0.0 ? absl::Seconds(duration_s) : absl::Hours(24), absl::GetFlag(FLAGS_queue),
      [&](const v1::PoseUpdate& pose) {
        if (!quiet) std::printf("%s\n", panoloc::client::PrettyLine(pose).c_str());
        WriteTumIfLocated(tum, pose);
        if (jsonl.is_open()) jsonl << panoloc::client::JsonLine(pose) << "\n";
        comparison.Add(pose);
        ++received;
        return count <= 0 || received < count;
      });
  std::fflush(stdout);
  if (!status.ok()) return Fail(status);
  std::fprintf(stderr, "panoloc: %d poses\n", received);
  if (absl::GetFlag(FLAGS_compare)) return PrintComparison(comparison);
  return 0;
}

absl::StatusOr<v1::Mode> ParseMode(const std::string& name) {
  if (name == "chained") return v1::MODE_CHAINED;
  if (name == "best-match" || name == "best_match") return v1::MODE_BEST_MATCH;
  if (name == "mapping") return v1::MODE_MAPPING;
  if (name == "localize-only" || name == "localize_only") return v1::MODE_LOCALIZE_ONLY;
  return absl::InvalidArgumentError("mode: chained, best-match, mapping or localize-only");
}

int Mode(Client& client, const std::vector<std::string>& args) {
  if (args.size() < 3) return Usage("mode needs a mode");
  absl::StatusOr<v1::Mode> mode = ParseMode(args[2]);
  if (!mode.ok()) return Fail(mode.status());
  absl::StatusOr<v1::SetModeResponse> r = client.SetMode(*mode, absl::GetFlag(FLAGS_map));
  if (!r.ok()) return Fail(r.status());
  std::printf("mode %s %s\n", v1::Mode_Name(r->mode()).c_str(), r->map_name().c_str());
  return 0;
}

void ScanToProto(const panoloc::core::Scan& scan, v1::Scan* out) {
  const double stamp = scan.stamp_s();
  // A stamp beyond the Timestamp range (a log line at t = 1e308) is sent saturated, never cast
  // out of range (undefined behaviour), so that the server refuses it naming the field.
  constexpr double kTimestampLimitS = 253402300800.0;  // 10000-01-01T00:00:00Z
  if (!(std::abs(stamp) < kTimestampLimitS)) {
    out->mutable_stamp()->set_seconds(stamp > 0.0 ? INT64_MAX : INT64_MIN);
  } else {
    out->mutable_stamp()->set_seconds(static_cast<int64_t>(std::floor(stamp)));
    out->mutable_stamp()->set_nanos(static_cast<int>((stamp - std::floor(stamp)) * 1e9));
  }
  v1::SensorInfo* s = out->mutable_sensor();
  s->set_field_of_view_rad(scan.sensor().field_of_view_rad);
  s->set_angular_resolution_rad(scan.sensor().angular_resolution_rad);
  s->set_min_range_m(scan.sensor().min_range_m);
  s->set_max_range_m(scan.sensor().max_range_m);
  for (int u = 0; u < scan.size(); ++u) {
    out->add_ranges_m(scan.range_m(u));
    out->add_angles_rad(scan.angle_rad(u));
    if (scan.has_amplitudes()) out->add_amplitudes(scan.amplitude(u));
  }
}

// Why a log that parsed has no scan to relocalize: what its lines were instead.
std::string NoLaserReason(const std::string& path, const panoloc::hw::CarmenReadStats& stats) {
  if (stats.lines == stats.empty_lines) return absl::StrCat(path, ": the log is empty");
  std::vector<std::string> kinds;
  for (const auto& [type, n] : stats.records_by_type) kinds.push_back(absl::StrCat(n, " ", type));
  if (stats.unknown_type_lines > 0) {
    std::vector<std::string> names;
    for (const auto& [type, n] : stats.unknown_types) {
      if (names.size() == 3) break;
      names.push_back(absl::StrCat("'", absl::CHexEscape(type.substr(0, 16)), "'"));
    }
    const char* more = names.size() < stats.unknown_types.size() ? ", ..." : "";
    kinds.push_back(absl::StrCat(stats.unknown_type_lines, " of unknown types (",
                                 absl::StrJoin(names, ", "), more, ")"));
  }
  if (stats.comment_lines > 0) kinds.push_back(absl::StrCat(stats.comment_lines, " comments"));
  return absl::StrCat(path, ": no laser lines (FLASER, RLASER, ROBOTLASER1/2, RAWLASER1-4) among ",
                      stats.lines, " lines: ", absl::StrJoin(kinds, ", "),
                      "; is it a CARMEN log?");
}

int Relocalize(Client& client) {
  const std::string map = absl::GetFlag(FLAGS_map);
  const std::string log_path = absl::GetFlag(FLAGS_log);
  if (map.empty() || log_path.empty()) return Usage("relocalize needs --map and --log");
  absl::StatusOr<panoloc::hw::CarmenLog> log = panoloc::hw::ReadCarmenLog(log_path);
  if (!log.ok()) return Fail(log.status());
  if (log->RecordsOf<panoloc::hw::LaserRecord>().empty()) {
    return Fail(absl::InvalidArgumentError(NoLaserReason(log_path, log->stats)));
  }
  std::ofstream jsonl;
  if (const std::string p = absl::GetFlag(FLAGS_jsonl); !p.empty()) {
    jsonl.open(p);
    if (!jsonl) return Fail(absl::UnavailableError("cannot write " + p));
  }
  std::map<int64_t, double> node_stamps;  // node -> stamp of its source scan
  int index = 0;
  for (const panoloc::hw::LaserRecord* laser : log->RecordsOf<panoloc::hw::LaserRecord>()) {
    v1::RelocalizeRequest request;
    request.set_map_name(map);
    request.set_max_hypotheses(absl::GetFlag(FLAGS_top));
    ScanToProto(laser->scan, request.mutable_scan());
    absl::StatusOr<v1::RelocalizeResponse> r = client.Relocalize(request);
    if (!r.ok()) return Fail(r.status());
    v1::PoseUpdate pose;
    *pose.mutable_scan_stamp() = request.scan().stamp();
    pose.set_scan_sequence(index++);
    pose.set_status(v1::POSE_STATUS_LOST);
    pose.set_frame(-1);
    pose.set_node(-1);
    double node_stamp = 0.0;
    if (r->hypotheses_size() > 0) {
      const v1::Hypothesis& best = r->hypotheses(0);
      pose.set_status(best.status());
      *pose.mutable_pose() = best.pose();
      *pose.mutable_covariance() = best.covariance();
      pose.set_frame(best.frame());
      pose.set_node(best.node());
      pose.set_q(best.q());
      pose.set_ambiguous(r->ambiguous());
      if (!node_stamps.contains(best.node())) {
        absl::StatusOr<v1::Node> node = client.GetNode(map, best.node(), false);
        node_stamps[best.node()] = node.ok() ? Seconds(node->stamp()) : 0.0;
      }
      node_stamp = node_stamps[best.node()];
    }
    std::string line = panoloc::client::JsonLine(pose);
    line.pop_back();  // '}'
    line += absl::StrFormat(",\"node_stamp\":%.6f,\"hypotheses\":%d", node_stamp,
                            r->hypotheses_size());
    // The verdict: verified at point level, trusted (confident) and why not.
    std::string reason;
    for (char c : r->reason()) {
      if (c == '"' || c == '\\') reason += '\\';
      if (static_cast<unsigned char>(c) >= 0x20) reason += c;
    }
    line += absl::StrFormat(
        ",\"verified\":%s,\"confident\":%s,\"confidence\":%.4f,\"reason\":\"%s\"}",
        r->verified() ? "true" : "false", r->confident() ? "true" : "false", r->confidence(),
        reason);
    if (jsonl.is_open()) jsonl << line << "\n";
    std::printf("%s\n", line.c_str());
  }
  return 0;
}

void PrintNode(const v1::Node& n) {
  std::printf("node %lld frame %lld x=%.3f y=%.3f th=%.2f deg segments=%d stamp=%.3f",
              static_cast<long long>(n.id()), static_cast<long long>(n.frame()), n.pose().x_m(),
              n.pose().y_m(), n.pose().theta_rad() * 180.0 / M_PI, n.num_segments(),
              Seconds(n.stamp()));
  if (n.has_global_pose()) {
    std::printf(" component %lld gx=%.4f gy=%.4f gth=%.3f deg%s",
                static_cast<long long>(n.component()), n.global_pose().x_m(),
                n.global_pose().y_m(), n.global_pose().theta_rad() * 180.0 / M_PI,
                n.global_pose_stale() ? " (stale)" : "");
  }
  std::printf("\n");
}

void PrintEdge(const v1::Edge& e) {
  std::printf("edge %lld -> %lld %s", static_cast<long long>(e.from()),
              static_cast<long long>(e.to()), v1::EdgeKind_Name(e.kind()).c_str());
  if (e.kind() == v1::EDGE_KIND_TOPOLOGICAL) {
    std::printf(" bearing=%.2f deg %s", e.bearing_rad() * 180.0 / M_PI,
                v1::TopologicalDirective_Name(e.directive()).c_str());
  }
  if (e.has_length()) std::printf(" length=%.2f m", e.length_m());
  if (e.has_measured()) {
    std::printf(" measured=(%.3f, %.3f, %.2f deg)", e.measured().x_m(), e.measured().y_m(),
                e.measured().theta_rad() * 180.0 / M_PI);
  }
  std::printf("\n");
}

void PrintMap(const v1::MapInfo& m) {
  std::printf("%-24s id=%lld frames=%lld nodes=%lld edges=%lld", m.name().c_str(),
              static_cast<long long>(m.id()), static_cast<long long>(m.num_frames()),
              static_cast<long long>(m.num_nodes()), static_cast<long long>(m.num_edges()));
  if (m.has_global_poses()) {
    std::printf(" components=%lld%s", static_cast<long long>(m.num_components()),
                m.global_poses_stale() ? " (global poses stale: run map optimize)" : "");
  }
  std::printf("\n");
}

// map render: every node (with its scan for --scans) and edge of the stored map, as SVG.
int RenderMap(Client& client, const std::string& name) {
  const std::string out_path = absl::GetFlag(FLAGS_out);
  if (out_path.empty()) {
    return Usage("map render NAME --out FILE.svg [--scans] [--points] [--local]");
  }
  panoloc::client::MapSvgOptions options;
  options.scans = absl::GetFlag(FLAGS_scans);
  options.covariance_ellipses = absl::GetFlag(FLAGS_ellipses);
  panoloc::client::MapSvgInput input;
  input.map_name = name;
  v1::ListNodesRequest request;
  request.set_map_name(name);
  request.set_frame(-1);
  options.points = absl::GetFlag(FLAGS_points);
  // The scans of all nodes in the same call (one read of the map on the server).
  request.set_include_scans(options.scans || options.points);
  absl::StatusOr<std::vector<v1::Node>> nodes = client.ListNodes(request);
  if (!nodes.ok()) return Fail(nodes.status());
  input.nodes = *std::move(nodes);
  for (v1::Node& n : input.nodes) {
    if (!options.points) n.clear_raw_scan();
    if (!options.scans) n.clear_segments();
  }
  absl::StatusOr<std::vector<v1::Edge>> edges = client.ListEdges(name, -1);
  if (!edges.ok()) return Fail(edges.status());
  input.edges = *std::move(edges);
  // At the global poses, one floor plan per component, when the map has current ones.
  const bool has_global = std::any_of(input.nodes.begin(), input.nodes.end(),
                                      [](const v1::Node& n) { return n.has_global_pose(); });
  const bool stale = std::any_of(input.nodes.begin(), input.nodes.end(),
                                 [](const v1::Node& n) { return n.global_pose_stale(); });
  if (has_global && stale) {
    std::fprintf(stderr,
                 "panoloc: the global poses of %s are stale (the map changed since map "
                 "optimize): drawing its frames side by side\n",
                 name.c_str());
  }
  const bool global = has_global && !stale && !absl::GetFlag(FLAGS_local);
  if (global) input = panoloc::client::AtGlobalPoses(input);
  absl::StatusOr<std::string> svg = panoloc::client::RenderMapSvg(input, options);
  if (!svg.ok()) return Fail(svg.status());
  std::ofstream out(out_path, std::ios::binary);
  out << *svg;
  out.close();
  if (!out) return Fail(absl::UnavailableError("cannot write " + out_path));
  std::printf("rendered %s: %zu nodes, %zu edges, %s -> %s\n", name.c_str(), input.nodes.size(),
              input.edges.size(), global ? "at the global poses" : "frames side by side",
              out_path.c_str());
  return 0;
}

// map optimize: loop closure and pose-graph optimisation on the server.
int OptimizeMap(Client& client, const std::string& name) {
  absl::StatusOr<v1::OptimizeMapResponse> r =
      client.OptimizeMap(name, absl::Seconds(absl::GetFlag(FLAGS_optimize_timeout)));
  if (!r.ok()) return Fail(r.status());
  std::printf(
      "optimized %s: %d nodes, %d frames -> %d components (largest %d nodes); loops: %d "
      "candidates, %d verified, %d accepted, %d switched off; %d rounds; %.2f s (last solve "
      "%.2f s); global poses for revision %lld\n",
      name.c_str(), r->nodes(), r->frames_before(), r->components_after(),
      r->largest_component_nodes(), r->loop_candidates(), r->loops_verified(),
      r->loops_accepted(), r->loops_switched_off(), r->optimization_rounds(), r->time_s(),
      r->optimization_time_s(), static_cast<long long>(r->map().global_revision()));
  return 0;
}

// The returns of a node's scan in its sensor frame: the raw samples with a range (as
// core::Scan counts them valid), or points along its segments when it kept no raw scan.
std::vector<Eigen::Vector2d> ScanReturns(const v1::Node& node, double step_m) {
  std::vector<Eigen::Vector2d> points;
  if (node.has_raw_scan() && node.raw_scan().ranges_m_size() > 0) {
    const v1::Scan& scan = node.raw_scan();
    const int n = std::min(scan.ranges_m_size(), scan.angles_rad_size());
    for (int i = 0; i < n; ++i) {
      const double r = scan.ranges_m(i);
      if (!std::isfinite(r) || r <= 0.0 || r <= scan.sensor().min_range_m() ||
          r >= scan.sensor().max_range_m()) {
        continue;
      }
      points.emplace_back(r * std::cos(scan.angles_rad(i)), r * std::sin(scan.angles_rad(i)));
    }
    return points;
  }
  for (const v1::LineSegment& s : node.segments().segments()) {
    const Eigen::Vector2d a(s.start_x_m(), s.start_y_m()), b(s.end_x_m(), s.end_y_m());
    const int k = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step_m)));
    for (int j = 0; j <= k; ++j) points.push_back(a + (b - a) * (static_cast<double>(j) / k));
  }
  return points;
}

// map export-grid: the occupancy grid of one component at the global poses, as map_server's
// PGM + YAML.
int ExportGrid(Client& client, const std::string& name) {
  const std::string dir = absl::GetFlag(FLAGS_out);
  if (dir.empty()) {
    return Usage("map export-grid NAME --out DIR [--resolution M] [--component K]");
  }
  panoloc::core::OccupancyGridOptions options;
  options.resolution_m = absl::GetFlag(FLAGS_resolution);
  options.occupied_fraction = absl::GetFlag(FLAGS_occupied_fraction);
  if (absl::Status s = panoloc::core::Validate(options); !s.ok()) return Fail(s);
  v1::ListNodesRequest request;
  request.set_map_name(name);
  request.set_frame(-1);
  request.set_include_scans(true);
  absl::StatusOr<std::vector<v1::Node>> nodes = client.ListNodes(request);
  if (!nodes.ok()) return Fail(nodes.status());
  std::map<int64_t, int> sizes;
  for (const v1::Node& n : *nodes) {
    if (n.global_pose_stale()) {
      return Fail(absl::FailedPreconditionError(absl::StrCat(
          "the global poses of ", name,
          " are stale (the map changed since map optimize): run panoloc map optimize ", name)));
    }
    if (n.has_global_pose()) ++sizes[n.component()];
  }
  if (sizes.empty()) {
    return Fail(absl::FailedPreconditionError(absl::StrCat(
        name, " has no global poses: run panoloc map optimize ", name, " first")));
  }
  int64_t component = absl::GetFlag(FLAGS_component);
  if (component < 0) {
    component = std::max_element(sizes.begin(), sizes.end(), [](const auto& a, const auto& b) {
                  return a.second < b.second;
                })->first;
  } else if (sizes.count(component) == 0) {
    return Fail(absl::NotFoundError(absl::StrCat(name, " has no component ", component, " (0 to ",
                                                 sizes.rbegin()->first, ")")));
  }
  std::vector<panoloc::core::GridScan> scans;
  std::set<int64_t> frames;
  for (const v1::Node& n : *nodes) {
    if (!n.has_global_pose() || n.component() != component) continue;
    panoloc::core::GridScan scan;
    scan.T_world_sensor = panoloc::core::Pose2(n.global_pose().x_m(), n.global_pose().y_m(),
                                               n.global_pose().theta_rad());
    scan.points = ScanReturns(n, 0.5 * options.resolution_m);
    scans.push_back(std::move(scan));
    frames.insert(n.frame());
  }
  absl::StatusOr<panoloc::core::OccupancyGrid> grid =
      panoloc::core::BuildOccupancyGrid(scans, options);
  if (!grid.ok()) return Fail(grid.status());
  std::error_code error;
  std::filesystem::create_directories(dir, error);
  if (error) return Fail(absl::UnavailableError(absl::StrCat("cannot create ", dir, ": ",
                                                             error.message())));
  const std::string pgm_path = (std::filesystem::path(dir) / "map.pgm").string();
  const std::string yaml_path = (std::filesystem::path(dir) / "map.yaml").string();
  for (const auto& [path, text] :
       {std::pair{pgm_path, panoloc::core::OccupancyGridPgm(*grid)},
        std::pair{yaml_path, panoloc::core::OccupancyGridYaml(*grid, "map.pgm")}}) {
    std::ofstream out(path, std::ios::binary);
    out << text;
    out.close();
    if (!out) return Fail(absl::UnavailableError("cannot write " + path));
  }
  using panoloc::core::CellState;
  std::printf(
      "grid of %s component %lld (%zu nodes, %zu frames): %d x %d cells at %g m, origin (%.3f, "
      "%.3f); %lld occupied, %lld free, %lld unknown -> %s, %s\n",
      name.c_str(), static_cast<long long>(component), scans.size(), frames.size(), grid->width,
      grid->height, grid->resolution_m, grid->origin_m.x(), grid->origin_m.y(),
      static_cast<long long>(grid->Count(CellState::kOccupied)),
      static_cast<long long>(grid->Count(CellState::kFree)),
      static_cast<long long>(grid->Count(CellState::kUnknown)), pgm_path.c_str(),
      yaml_path.c_str());
  return 0;
}

int Map(Client& client, const std::vector<std::string>& args) {
  if (args.size() < 3) return Usage("map needs a subcommand: ls show create delete nodes ...");
  const std::string& sub = args[2];
  const std::string name = args.size() > 3 ? args[3] : "";
  if (sub == "ls") {
    absl::StatusOr<std::vector<v1::MapInfo>> maps = client.ListMaps();
    if (!maps.ok()) return Fail(maps.status());
    for (const v1::MapInfo& m : *maps) PrintMap(m);
    return 0;
  }
  if (name.empty()) return Usage("map " + sub + " needs a map name");
  if (sub == "show" || sub == "create") {
    absl::StatusOr<v1::MapInfo> m = sub == "show" ? client.GetMap(name) : client.CreateMap(name);
    if (!m.ok()) return Fail(m.status());
    PrintMap(*m);
    return 0;
  }
  if (sub == "delete") {
    if (absl::Status s = client.DeleteMap(name); !s.ok()) return Fail(s);
    return 0;
  }
  if (sub == "nodes") {
    v1::ListNodesRequest request;
    request.set_map_name(name);
    request.set_frame(absl::GetFlag(FLAGS_frame));
    request.set_radius_m(absl::GetFlag(FLAGS_radius));
    request.set_x_m(absl::GetFlag(FLAGS_x));
    request.set_y_m(absl::GetFlag(FLAGS_y));
    absl::StatusOr<std::vector<v1::Node>> nodes = client.ListNodes(request);
    if (!nodes.ok()) return Fail(nodes.status());
    for (const v1::Node& n : *nodes) PrintNode(n);
    return 0;
  }
  if (sub == "edges") {
    absl::StatusOr<std::vector<v1::Edge>> edges = client.ListEdges(name, absl::GetFlag(FLAGS_node));
    if (!edges.ok()) return Fail(edges.status());
    for (const v1::Edge& e : *edges) PrintEdge(e);
    return 0;
  }
  if (sub == "route") {
    absl::StatusOr<v1::Route> route = client.FindRoute(
        name, absl::GetFlag(FLAGS_from), absl::GetFlag(FLAGS_to), absl::GetFlag(FLAGS_allow_reverse));
    if (!route.ok()) return Fail(route.status());
    std::printf("route %s, %.2f m\n", absl::StrJoin(route->nodes(), " -> ").c_str(),
                route->length_m());
    for (const v1::RouteStep& step : route->steps()) {
      std::printf("  %s", step.reversed() ? "(reversed) " : "");
      PrintEdge(step.edge());
    }
    return 0;
  }
  if (sub == "render") return RenderMap(client, name);
  if (sub == "optimize") return OptimizeMap(client, name);
  if (sub == "export-grid") return ExportGrid(client, name);
  if (sub == "export" || sub == "import") {
    if (args.size() < 5) return Usage("map " + sub + " NAME FILE");
    const std::string& file = args[4];
    if (sub == "export") {
      absl::StatusOr<panoloc::client::ExportedMap> m = client.ExportMap(name);
      if (!m.ok()) return Fail(m.status());
      // File: "PLMAP <version>\n" then the blob (which ends with the archive's trailer), written
      // beside FILE and renamed over it, so that FILE is never a partial archive.
      const std::string partial = file + ".partial";
      {
        std::ofstream out(partial, std::ios::binary | std::ios::trunc);
        out << "PLMAP " << m->format_version << "\n" << m->data;
        out.flush();
        if (!out) {
          std::remove(partial.c_str());
          return Fail(absl::UnavailableError("cannot write " + partial));
        }
      }
      if (std::rename(partial.c_str(), file.c_str()) != 0) {
        std::remove(partial.c_str());
        return Fail(absl::UnavailableError("cannot rename " + partial + " to " + file));
      }
      std::printf("exported %s: %zu bytes, format %u\n", name.c_str(), m->data.size(),
                  m->format_version);
      return 0;
    }
    std::ifstream in(file, std::ios::binary);
    std::string magic;
    panoloc::client::ExportedMap m;
    if (!(in >> magic >> m.format_version) || magic != "PLMAP" || in.get() != '\n') {
      return Fail(absl::InvalidArgumentError(file + " is not an exported panoloc map"));
    }
    std::stringstream rest;
    rest << in.rdbuf();
    m.data = rest.str();
    absl::StatusOr<v1::MapInfo> info = client.ImportMap(name, m);
    if (!info.ok()) return Fail(info.status());
    PrintMap(*info);
    return 0;
  }
  return Usage("unknown map subcommand " + sub);
}

int Scanner(Client& client, const std::vector<std::string>& args) {
  if (args.size() < 3 || (args[2] != "info" && args[2] != "configure")) {
    return Usage("scanner info | configure [--sampling_rate HZ] [--mirror_rpm RPM] "
                 "[--max_range M] [--laser on|off]");
  }
  absl::StatusOr<v1::ScannerInfo> info;
  if (args[2] == "info") {
    info = client.GetScannerInfo();
  } else {
    v1::ConfigureRequest request;
    request.set_sampling_rate_hz(absl::GetFlag(FLAGS_sampling_rate));
    request.set_mirror_speed_rpm(absl::GetFlag(FLAGS_mirror_rpm));
    request.set_max_range_m(absl::GetFlag(FLAGS_max_range));
    if (const std::string laser = absl::GetFlag(FLAGS_laser); !laser.empty()) {
      if (laser != "on" && laser != "off") return Usage("--laser on|off");
      request.set_set_laser(true);
      request.set_laser_on(laser == "on");
    }
    info = client.Configure(request);
  }
  if (!info.ok()) return Fail(info.status());
  std::printf("%s\n", info->DebugString().c_str());
  return 0;
}

// "[#####.....]  450/910" on stderr, overwritten in place.
void PrintProgress(const char* what, int64_t done, int64_t total) {
  constexpr int kWidth = 30;
  const int filled =
      total > 0 ? static_cast<int>(kWidth * std::min<int64_t>(done, total) / total) : 0;
  std::fprintf(stderr, "\r%s [%s%s] %lld/%lld", what, std::string(filled, '#').c_str(),
               std::string(kWidth - filled, '.').c_str(), static_cast<long long>(done),
               static_cast<long long>(total));
  std::fflush(stderr);
}

std::string JobStateName(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_QUEUED:
      return "queued";
    case v1::JOB_STATE_RUNNING:
      return "running";
    case v1::JOB_STATE_DONE:
      return "done";
    case v1::JOB_STATE_FAILED:
      return "failed";
    case v1::JOB_STATE_CANCELLED:
      return "cancelled";
    default:
      return "unspecified";
  }
}

void PrintJob(const v1::Job& job) {
  std::printf("job %lld: %s, mode %s%s%s, %lld/%lld scans (%lld complete, %lld partial, %lld lost, "
              "%lld predicted, %lld ambiguous)%s%s\n",
              static_cast<long long>(job.id()), JobStateName(job.state()).c_str(),
              v1::Mode_Name(job.header().mode()).c_str(),
              job.header().map_name().empty() ? "" : ", map ",
              job.header().map_name().c_str(), static_cast<long long>(job.scans_done()),
              static_cast<long long>(job.scans_total()), static_cast<long long>(job.complete()),
              static_cast<long long>(job.partial()), static_cast<long long>(job.lost()),
              static_cast<long long>(job.predicted()), static_cast<long long>(job.ambiguous()),
              job.error().empty() ? "" : ": ", job.error().c_str());
}

// Streams a job's results to the --tum / --jsonl files with a progress bar; 0 when the job is
// done and every result was written.
int WriteResults(Client& client, const v1::Job& job) {
  std::ofstream tum, jsonl;
  if (absl::Status s = OpenOutputs(tum, jsonl); !s.ok()) return Fail(s);
  const double duration_s = absl::GetFlag(FLAGS_duration);
  const bool quiet = absl::GetFlag(FLAGS_quiet) || tum.is_open() || jsonl.is_open();
  int64_t received = 0;
  absl::Status status = client.StreamResults(
      job.id(), 0, duration_s > 0.0 ? absl::Seconds(duration_s) : absl::Hours(24),
      [&](const v1::PoseUpdate& pose) {
        if (!quiet) std::printf("%s\n", panoloc::client::PrettyLine(pose).c_str());
        WriteTumIfLocated(tum, pose);
        if (jsonl.is_open()) jsonl << panoloc::client::JsonLine(pose) << "\n";
        ++received;
        if (quiet && (received % 16 == 0 || received == job.scans_total())) {
          PrintProgress("matching", received, job.scans_total());
        }
        return true;
      });
  if (quiet) std::fprintf(stderr, "\n");
  if (!status.ok()) return Fail(status);
  absl::StatusOr<v1::Job> final_job = client.GetJob(job.id());
  if (!final_job.ok()) return Fail(final_job.status());
  PrintJob(*final_job);
  if (final_job->state() != v1::JOB_STATE_DONE || received != final_job->scans_total()) {
    return Fail(absl::DeadlineExceededError(absl::StrFormat(
        "job %d is %s after %d of %d results", job.id(), JobStateName(final_job->state()),
        received, final_job->scans_total())));
  }
  return 0;
}

absl::StatusOr<int64_t> ParseJobId(const std::vector<std::string>& args) {
  int64_t id = 0;
  if (args.size() < 4 || !absl::SimpleAtoi(args[3], &id) || id <= 0) {
    return absl::InvalidArgumentError("a job id (a positive number) is required");
  }
  return id;
}

int Batch(Client& client, const std::vector<std::string>& args) {
  const std::string sub = args.size() >= 3 ? args[2] : "";
  if (sub == "submit") {
    if (args.size() < 4) return Usage("batch submit LOG --mode MODE [--map NAME] [--wait]");
    if (absl::GetFlag(FLAGS_mode).empty()) return Usage("batch submit needs --mode");
    absl::StatusOr<v1::Mode> mode = ParseMode(absl::GetFlag(FLAGS_mode));
    if (!mode.ok()) return Fail(mode.status());
    std::ifstream in(args[3], std::ios::binary);
    if (!in) return Fail(absl::NotFoundError("cannot read " + args[3]));
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    v1::JobHeader header;
    header.set_mode(*mode);
    header.set_map_name(absl::GetFlag(FLAGS_map));
    header.set_use_odometry(absl::GetFlag(FLAGS_use_odometry));
    absl::StatusOr<v1::Job> job = client.SubmitLog(
        header, bytes, absl::Seconds(absl::GetFlag(FLAGS_upload_timeout)),
        [](size_t sent, size_t total) {
          PrintProgress("upload  ", static_cast<int64_t>(sent), static_cast<int64_t>(total));
        });
    std::fprintf(stderr, "\n");
    if (!job.ok()) return Fail(job.status());
    PrintJob(*job);
    if (!absl::GetFlag(FLAGS_wait)) return 0;
    return WriteResults(client, *job);
  }
  if (sub == "ls") {
    absl::StatusOr<std::vector<v1::Job>> jobs = client.ListJobs();
    if (!jobs.ok()) return Fail(jobs.status());
    for (const v1::Job& job : *jobs) PrintJob(job);
    return 0;
  }
  if (sub == "status" || sub == "results" || sub == "cancel") {
    absl::StatusOr<int64_t> id = ParseJobId(args);
    if (!id.ok()) return Usage(std::string(id.status().message()));
    absl::StatusOr<v1::Job> job =
        sub == "cancel" ? client.CancelJob(*id) : client.GetJob(*id);
    if (!job.ok()) return Fail(job.status());
    if (sub == "results") return WriteResults(client, *job);
    PrintJob(*job);
    return 0;
  }
  return Usage("batch submit LOG | ls | status ID | results ID | cancel ID");
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "panoloc status|poses|mode|relocalize|map|batch|scanner --server HOST:PORT (see the header of "
      "client/panoloc_main.cc)");
  // Flags may be spelled with hyphens (--use-odometry) as well as underscores.
  std::vector<std::string> spelled(argv, argv + argc);
  for (std::string& arg : spelled) {
    if (arg.size() > 2 && arg.compare(0, 2, "--") == 0) {
      const size_t end = std::min(arg.find('='), arg.size());
      std::replace(arg.begin() + 2, arg.begin() + static_cast<std::ptrdiff_t>(end), '-', '_');
    }
  }
  std::vector<char*> argv_spelled;
  for (std::string& arg : spelled) argv_spelled.push_back(arg.data());
  std::vector<char*> positional =
      absl::ParseCommandLine(static_cast<int>(argv_spelled.size()), argv_spelled.data());
  std::vector<std::string> args(positional.begin(), positional.end());
  if (args.size() < 2) return Usage("a command is required");
  panoloc::client::ClientOptions options;
  options.deadline = absl::Seconds(absl::GetFlag(FLAGS_timeout));
  options.tls_ca_file = absl::GetFlag(FLAGS_tls_ca);
  options.tls_cert_file = absl::GetFlag(FLAGS_tls_cert);
  options.tls_key_file = absl::GetFlag(FLAGS_tls_key);
  if (const std::string path = absl::GetFlag(FLAGS_token_file); !path.empty()) {
    std::ifstream in(path);
    if (!in || !std::getline(in, options.token) || options.token.empty()) {
      return Fail(absl::NotFoundError("cannot read a token from " + path));
    }
  }
  absl::StatusOr<std::unique_ptr<Client>> client =
      Client::Create(absl::GetFlag(FLAGS_server), options);
  if (!client.ok()) return Fail(client.status());
  const std::string& command = args[1];
  if (command == "status") return Status(**client);
  if (command == "poses") return Poses(**client);
  if (command == "mode") return Mode(**client, args);
  if (command == "relocalize") return Relocalize(**client);
  if (command == "map") return Map(**client, args);
  if (command == "scanner") return Scanner(**client, args);
  if (command == "batch") return Batch(**client, args);
  return Usage("unknown command " + command);
}

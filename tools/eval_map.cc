#include "tools/eval_map.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/engine.h"
#include "core/loop_closure_presets.h"
#include "core/scan.h"
#include "core/segment_extractor.h"

namespace panoloc::tools {
namespace {

constexpr double kRadToDeg = 180.0 / 3.141592653589793;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

std::string Escape(std::string_view s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out.push_back('\\');
      out.push_back(c);
    } else if (static_cast<unsigned char>(c) < 0x20) {
      absl::StrAppendFormat(&out, "\\u%04x", static_cast<unsigned char>(c));
    } else {
      out.push_back(c);
    }
  }
  return out;
}

PairErrorStats Summarize(std::vector<double>& translation, std::vector<double>& rotation) {
  PairErrorStats stats;
  stats.pairs = static_cast<long>(translation.size());
  if (translation.empty()) return stats;
  const auto mean = [](const std::vector<double>& v) {
    double sum = 0.0;
    for (double x : v) sum += x;
    return sum / static_cast<double>(v.size());
  };
  const auto p95 = [](std::vector<double>& v) {
    const size_t rank =
        static_cast<size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1;
    std::nth_element(v.begin(), v.begin() + rank, v.end());
    return v[rank];
  };
  stats.mean_translation_m = mean(translation);
  stats.mean_rotation_rad = mean(rotation);
  stats.p95_translation_m = p95(translation);
  stats.p95_rotation_rad = p95(rotation);
  return stats;
}

std::string BandKey(DistanceBand band) {
  switch (band) {
    case DistanceBand::kAll:
      return "all";
    case DistanceBand::kNear:
      return "0_5m";
    case DistanceBand::kMiddle:
      return "5_20m";
    case DistanceBand::kFar:
      return "gt_20m";
  }
  return "?";
}

}  // namespace

absl::Status Validate(const MapOptions& options) {
  if (options.odometry == OdometrySource::kReference) {
    return absl::InvalidArgumentError("--odometry must be zero or raw for map");
  }
  if (options.max_scans < 0) return absl::InvalidArgumentError("--max_scans must be >= 0");
  return absl::OkStatus();
}

const char* DistanceBandName(DistanceBand band) {
  switch (band) {
    case DistanceBand::kAll:
      return "all";
    case DistanceBand::kNear:
      return "0-5m";
    case DistanceBand::kMiddle:
      return "5-20m";
    case DistanceBand::kFar:
      return ">20m";
  }
  return "?";
}

BandErrors ScoreAllPairs(const std::map<core::NodeId, core::Pose2>& poses,
                         const std::map<core::NodeId, int64_t>& group,
                         const std::map<core::NodeId, core::Pose2>& reference) {
  std::map<int64_t, std::vector<core::NodeId>> members;
  for (const auto& [id, g] : group) {
    if (poses.count(id) > 0 && reference.count(id) > 0) members[g].push_back(id);
  }
  std::array<std::vector<double>, kNumDistanceBands> translation, rotation;
  for (const auto& [g, ids] : members) {
    for (size_t i = 0; i < ids.size(); ++i) {
      const core::Pose2& xi = poses.at(ids[i]);
      const core::Pose2& ri = reference.at(ids[i]);
      for (size_t j = i + 1; j < ids.size(); ++j) {
        const core::Pose2 d_ref = core::Pose2::Between(ri, reference.at(ids[j]));
        const core::Pose2 d_est = core::Pose2::Between(xi, poses.at(ids[j]));
        const PairError e = DisplacementError(d_ref, d_est);
        const double distance = d_ref.translation().norm();
        const int band = distance < kNearBandM     ? static_cast<int>(DistanceBand::kNear)
                         : distance < kMiddleBandM ? static_cast<int>(DistanceBand::kMiddle)
                                                   : static_cast<int>(DistanceBand::kFar);
        for (int b : {static_cast<int>(DistanceBand::kAll), band}) {
          translation[b].push_back(e.translation_m);
          rotation[b].push_back(e.rotation_rad);
        }
      }
    }
  }
  BandErrors out;
  for (int b = 0; b < kNumDistanceBands; ++b) out[b] = Summarize(translation[b], rotation[b]);
  return out;
}

absl::StatusOr<MapReport> EvaluateMap(const hw::CarmenLog& log, const MapOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  const std::vector<const hw::LaserRecord*> keyframes = Keyframes(log, options.max_scans);
  if (keyframes.empty()) {
    return absl::InvalidArgumentError("the log has no laser records (FLASER, ROBOTLASER1, ...)");
  }
  MapReport report;
  report.options = options;
  report.scans = static_cast<int>(keyframes.size());

  const RawOdometry raw = ChainRawOdometry(log, options.max_scans);
  const core::SensorInfo& sensor = keyframes.front()->scan.sensor();
  core::EngineOptions engine_options = core::EngineOptionsForSensor(sensor, core::EngineMode::kMapping);
  engine_options.use_odometry = options.odometry == OdometrySource::kRaw;
  absl::StatusOr<core::Engine> engine = core::Engine::Create(engine_options);
  if (!engine.ok()) return engine.status();

  // The reference pose of a node is the logged pose of the keyframe that made it.
  std::map<core::NodeId, core::Pose2> reference;
  const auto mapping_start = std::chrono::steady_clock::now();
  for (size_t k = 0; k < keyframes.size(); ++k) {
    std::optional<core::Pose2> odometry;
    if (options.odometry == OdometrySource::kRaw && k < raw.chained.size()) {
      odometry = raw.chained[k];
    }
    core::SegmentScan segments;
    absl::StatusOr<core::PoseEstimate> estimate =
        ProcessKeyframe(*engine, *keyframes[k], k, odometry, segments);
    if (!estimate.ok()) return estimate.status();
    if (estimate->new_node.has_value()) reference[*estimate->new_node] = keyframes[k]->laser_pose;
  }
  report.mapping_time_s = Seconds(mapping_start);
  report.scans_per_s =
      report.mapping_time_s > 0.0 ? report.scans / report.mapping_time_s : 0.0;

  const core::GraphMap map = std::move(*engine).ReleaseMap();
  report.nodes = map.num_nodes();
  report.frames_before = map.num_frames();
  std::map<core::NodeId, core::Pose2> local;
  std::map<core::NodeId, int64_t> frame_of;
  std::map<int64_t, int> frame_size;
  for (core::NodeId id : map.NodeIds()) {
    const core::Node& node = *map.FindNode(id);
    local[id] = node.pose;
    frame_of[id] = node.frame;
    report.largest_frame_nodes = std::max(report.largest_frame_nodes, ++frame_size[node.frame]);
  }

  std::map<core::NodeId, core::Pose2> global = local;
  std::map<core::NodeId, int64_t> component_of = frame_of;
  report.components_after = report.frames_before;
  report.largest_component_nodes = report.largest_frame_nodes;
  if (options.loops && !map.empty()) {
    const auto loop_start = std::chrono::steady_clock::now();
    absl::StatusOr<core::LoopClosureResult> closed =
        core::CloseLoops(map, core::LoopClosureOptionsForSensor(sensor));
    if (!closed.ok()) return closed.status();
    report.loop_closure_time_s = Seconds(loop_start);
    report.optimization_time_s = closed->summary.time_s;
    report.loops = closed->stats;
    global = closed->global_poses;
    component_of.clear();
    std::map<int64_t, int> component_size;
    report.largest_component_nodes = 0;
    for (const auto& [id, c] : closed->component) {
      component_of[id] = c;
      report.largest_component_nodes =
          std::max(report.largest_component_nodes, ++component_size[c]);
    }
    report.components_after = closed->num_components;
    for (const core::LoopConstraint& loop : closed->loops) {
      LoopCheck check;
      check.loop = loop;
      if (reference.count(loop.from) > 0 && reference.count(loop.to) > 0) {
        check.error = DisplacementError(
            core::Pose2::Between(reference.at(loop.from), reference.at(loop.to)), loop.T_from_to);
        check.wrong = check.error.translation_m > kConfidentWrongM ||
                      check.error.rotation_rad > kConfidentWrongRad;
      }
      if (check.wrong && !loop.switched_off) {
        ++(loop.across_frames ? report.wrong_loops_across : report.wrong_loops_within);
      }
      report.loop_checks.push_back(check);
    }
  }

  const auto scoring_start = std::chrono::steady_clock::now();
  report.before = ScoreAllPairs(local, frame_of, reference);
  report.after = options.loops ? ScoreAllPairs(global, component_of, reference) : report.before;
  report.scoring_time_s = Seconds(scoring_start);
  return report;
}

std::string FormatMapReport(const MapReport& report, std::string_view log_name) {
  std::string out = absl::StrFormat("panoloc-eval map %s\n", log_name);
  absl::StrAppendFormat(&out, "  mapping, odometry %s: %d scans, %d nodes\n",
                        OdometrySourceName(report.options.odometry), report.scans, report.nodes);
  absl::StrAppendFormat(&out,
                        "  frames before %d (largest %d nodes), components after %d (largest %d "
                        "nodes)%s\n",
                        report.frames_before, report.largest_frame_nodes, report.components_after,
                        report.largest_component_nodes,
                        report.options.loops ? "" : " (--no_loops)");
  if (report.options.loops) {
    const core::LoopClosureStats& s = report.loops;
    absl::StrAppendFormat(&out,
                          "  loop candidates tried %d (%d within frames, %d across, %d by "
                          "proximity); verified %d; "
                          "rejected by the cycle check %d, without cross-frame support %d, "
                          "support along a line %d; accepted %d; switched off %d\n",
                          s.candidates_within + s.candidates_across + s.candidates_proximity,
                          s.candidates_within, s.candidates_across, s.candidates_proximity,
                          s.matched, s.rejected_by_cycle_check,
                          s.rejected_by_support, s.rejected_by_spread, s.accepted,
                          s.switched_off);
    absl::StrAppendFormat(&out,
                          "  accepted loops wrong against the reference (> 30 cm or 5 deg, kept): "
                          "%d within frames, %d across\n",
                          report.wrong_loops_within, report.wrong_loops_across);
    absl::StrAppendFormat(&out,
                          "  pose graph: %d sequential constraints (%d joining frame pieces, %d "
                          "measured again at point level), "
                          "%d measured links between frames, %d optimisation rounds\n",
                          s.sequential_constraints, s.frame_gap_constraints,
                          s.sequential_remeasured, s.frame_links, s.rounds);
  }
  out += "  all node pairs      pairs   mean cm   p95 cm  mean deg  p95 deg\n";
  const auto rows = [&out](const char* what, const BandErrors& errors) {
    for (int b = 0; b < kNumDistanceBands; ++b) {
      const PairErrorStats& e = errors[b];
      absl::StrAppendFormat(&out, "  %-6s %-6s %11ld %9.1f %8.1f %9.2f %8.2f\n",
                            b == 0 ? what : "", DistanceBandName(static_cast<DistanceBand>(b)),
                            e.pairs, 100.0 * e.mean_translation_m, 100.0 * e.p95_translation_m,
                            e.mean_rotation_rad * kRadToDeg, e.p95_rotation_rad * kRadToDeg);
    }
  };
  rows("before", report.before);
  if (report.options.loops) rows("after", report.after);
  absl::StrAppendFormat(&out,
                        "  time: mapping %.2f s (%.1f scans/s), loop closure %.2f s "
                        "(optimisation %.2f s), scoring %.2f s\n",
                        report.mapping_time_s, report.scans_per_s, report.loop_closure_time_s,
                        report.optimization_time_s, report.scoring_time_s);
  return out;
}

std::string FormatMapReportJson(const MapReport& report, std::string_view log_name) {
  const core::LoopClosureStats& s = report.loops;
  std::string out = absl::StrFormat(
      "{\"log\": \"%s\", \"odometry\": \"%s\", \"loops\": %s, \"scans\": %d, \"nodes\": %d, "
      "\"frames_before\": %d, \"components_after\": %d, \"largest_frame_nodes\": %d, "
      "\"largest_component_nodes\": %d, ",
      Escape(log_name), OdometrySourceName(report.options.odometry),
      report.options.loops ? "true" : "false", report.scans, report.nodes, report.frames_before,
      report.components_after, report.largest_frame_nodes, report.largest_component_nodes);
  absl::StrAppendFormat(&out,
                        "\"sequential_constraints\": %d, \"sequential_remeasured\": %d, "
                        "\"frame_links\": %d, "
                        "\"candidates_within\": %d, \"candidates_across\": %d, "
                        "\"candidates_proximity\": %d, \"candidates_tried\": %d, \"verified\": %d, "
                        "\"rejected_cycle_check\": %d, \"rejected_support\": %d, "
                        "\"rejected_spread\": %d, "
                        "\"accepted\": %d, \"switched_off\": %d, \"wrong_loops_within\": %d, "
                        "\"wrong_loops_across\": %d, ",
                        s.sequential_constraints, s.sequential_remeasured, s.frame_links,
                        s.candidates_within, s.candidates_across, s.candidates_proximity,
                        s.candidates_within + s.candidates_across + s.candidates_proximity,
                        s.matched,
                        s.rejected_by_cycle_check, s.rejected_by_support, s.rejected_by_spread,
                        s.accepted,
                        s.switched_off, report.wrong_loops_within, report.wrong_loops_across);
  const auto band_json = [&out](const char* prefix, const BandErrors& errors) {
    for (int b = 0; b < kNumDistanceBands; ++b) {
      const PairErrorStats& e = errors[b];
      const std::string key = absl::StrCat(prefix, "_", BandKey(static_cast<DistanceBand>(b)));
      absl::StrAppendFormat(&out,
                            "\"%s_pairs\": %ld, \"%s_mean_translation_m\": %.4f, "
                            "\"%s_p95_translation_m\": %.4f, \"%s_mean_rotation_deg\": %.3f, "
                            "\"%s_p95_rotation_deg\": %.3f, ",
                            key, e.pairs, key, e.mean_translation_m, key, e.p95_translation_m, key,
                            e.mean_rotation_rad * kRadToDeg, key, e.p95_rotation_rad * kRadToDeg);
    }
  };
  band_json("before", report.before);
  band_json("after", report.after);
  absl::StrAppendFormat(&out,
                        "\"mapping_time_s\": %.3f, \"scans_per_s\": %.2f, "
                        "\"loop_closure_time_s\": %.3f, \"optimization_time_s\": %.3f, "
                        "\"scoring_time_s\": %.3f}",
                        report.mapping_time_s, report.scans_per_s, report.loop_closure_time_s,
                        report.optimization_time_s, report.scoring_time_s);
  return out;
}

}  // namespace panoloc::tools

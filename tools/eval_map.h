#ifndef PANOLOC_TOOLS_EVAL_MAP_H_
#define PANOLOC_TOOLS_EVAL_MAP_H_

#include <array>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "core/loop_closure.h"
#include "core/pose2.h"
#include "hw/carmen_log.h"
#include "tools/eval_pairs.h"

// Evaluation of a map built by MAPPING over a recorded log (panoloc-eval map): the engine in
// kMapping mode over the log's keyframes, as EvaluatePairs runs it, then the offline
// loop-closure and pose-graph pass of core/loop_closure.h over the finished map. The relative
// pose of EVERY pair of nodes that share a coordinate system is scored against the logged
// poses of the keyframes the nodes were made from: within each original frame with the local
// poses (before), and within each component with the global poses (after). The engine does not
// use the loop-closure pass; this is an offline evaluation of it.

namespace panoloc::tools {

struct MapOptions {
  // kZero or kRaw (kReference is not offered here: the nodes' poses would be the reference).
  OdometrySource odometry = OdometrySource::kZero;
  // The first this many keyframes only, >= 0; 0 = all.
  int max_scans = 0;
  // Run the loop-closure pass (false: only the local frames are scored).
  bool loops = true;
};

// InvalidArgument for kReference or a negative max_scans.
absl::Status Validate(const MapOptions& options);

// Distance bands of node pairs by the reference distance between the two nodes.
enum class DistanceBand : int { kAll = 0, kNear = 1, kMiddle = 2, kFar = 3 };
inline constexpr int kNumDistanceBands = 4;
inline constexpr double kNearBandM = 5.0;     // kNear: [0, 5) m
inline constexpr double kMiddleBandM = 20.0;  // kMiddle: [5, 20) m; kFar: >= 20 m
// "all", "0-5m", "5-20m", ">20m".
const char* DistanceBandName(DistanceBand band);

struct PairErrorStats {
  long pairs = 0;
  // Of |t(E)| and |phi(E)|, E = D_ref^-1 D_est (DisplacementError); 0 without pairs.
  double mean_translation_m = 0.0;
  double p95_translation_m = 0.0;
  double mean_rotation_rad = 0.0;
  double p95_rotation_rad = 0.0;
};

using BandErrors = std::array<PairErrorStats, kNumDistanceBands>;

// Scores every pair of nodes with the same `group` (a frame or a component) whose ids are in
// all three maps: D_est = X_i^-1 X_j from `poses`, D_ref = R_i^-1 R_j from `reference`. The
// p95 is the value at rank ceil(0.95 n) - 1 of the sorted errors.
BandErrors ScoreAllPairs(const std::map<core::NodeId, core::Pose2>& poses,
                         const std::map<core::NodeId, int64_t>& group,
                         const std::map<core::NodeId, core::Pose2>& reference);

// An accepted loop constraint against the reference.
struct LoopCheck {
  core::LoopConstraint loop;
  PairError error;  // T_from_to against R_from^-1 R_to
  bool wrong = false;  // beyond kConfidentWrong{M,Rad} (30 cm or 5 degrees)
};

struct MapReport {
  MapOptions options;
  int scans = 0;
  int nodes = 0;
  int frames_before = 0;
  int components_after = 0;         // frames_before without the loop pass
  int largest_frame_nodes = 0;      // nodes of the largest original frame
  int largest_component_nodes = 0;  // nodes of the largest component after the pass
  core::LoopClosureStats loops;     // zero without the pass
  std::vector<LoopCheck> loop_checks;  // every accepted loop (switched-off ones included)
  int wrong_loops_within = 0;  // kept (not switched off) and wrong, within frames
  int wrong_loops_across = 0;  // ... across frames
  BandErrors before;                // local poses within each original frame
  BandErrors after;                 // global poses within each component (= before without)
  // Wall times, seconds; informational only.
  double mapping_time_s = 0.0;       // extraction and engine
  double loop_closure_time_s = 0.0;  // the whole pass, optimisation included
  double optimization_time_s = 0.0;  // of it, the last pose-graph solve (Ceres's report)
  double scoring_time_s = 0.0;
  double scans_per_s = 0.0;  // of the mapping
};

// Runs MAPPING over the keyframes of `log` (segments by core::ExtractSegments with default
// options, engine options by core::EngineOptionsForSensor(sensor, kMapping), odometry as
// options.odometry), remembers which keyframe made each node, and with options.loops runs
// core::CloseLoops with core::LoopClosureOptionsForSensor (core/loop_closure_presets.h, the
// server's OptimizeMap uses the same). InvalidArgument for invalid options or a log without
// laser records; errors of the engine and of the pass are passed on.
absl::StatusOr<MapReport> EvaluateMap(const hw::CarmenLog& log, const MapOptions& options);

// A readable multi-line summary (each line ending in '\n'); `log_name` heads it.
std::string FormatMapReport(const MapReport& report, std::string_view log_name);
// One JSON object on one line (no trailing newline) with flat keys; `log_name` is its "log".
std::string FormatMapReportJson(const MapReport& report, std::string_view log_name);

}  // namespace panoloc::tools

#endif  // PANOLOC_TOOLS_EVAL_MAP_H_

#include "core/loop_closure_presets.h"

#include <utility>

#include "core/engine.h"
#include "core/scan_points.h"

namespace panoloc::core {

LoopClosureOptions LoopClosureOptionsForSensor(const SensorInfo& sensor) {
  const EngineOptions engine = EngineOptionsForSensor(sensor, EngineMode::kMapping);
  LoopClosureOptions options;
  options.matcher = engine.matcher;
  options.verification = engine.verification;
  // The cycle check at chi2 30 instead of the 99 % quantile (11.34): the sequential
  // constraints that the pass recovers from MAPPING's node covariances are optimistic, by a
  // median squared Mahalanobis error against the reference of 5 to 10 on the development logs
  // Intel and ACES where 2.37 is expected, so that at 11.34 true loops were turned away (Intel
  // with raw odometry: all-pairs mean 92 cm at 11.34, 63 cm at 30; ACES 252 / 243 cm).
  options.cycle_check.max_chi2 = 30.0;
  // On a scan of less than a full turn the sequential constraints are measured again at point
  // level (LoopClosureOptions::remeasure_sequential; Intel with raw odometry: all-pairs mean
  // 62.9 -> 44.4 cm, rotation 2.09 -> 1.28 degrees).
  options.remeasure_sequential = !sensor.IsPanoramic();
  // Frames that no link relates are joined only by support spread across a line (0.3 m):
  // without odometry (no links) ACES 133.9 -> 111.6 cm all-pairs mean, Intel 555 -> 100 cm with
  // the engine's verified recognitions; the runs with raw odometry are unchanged.
  if (!sensor.IsPanoramic()) options.min_unlinked_support_spread_m = 0.3;
  return options;
}

absl::StatusOr<GraphMap> RestoreScanPoints(const GraphMap& map, int* restored) {
  GraphMap out;
  int with_points = 0;
  for (FrameId id : map.FrameIds()) {
    if (absl::StatusOr<FrameId> f = out.AddFrame(*map.FindFrame(id)); !f.ok()) return f.status();
  }
  for (NodeId id : map.NodeIds()) {
    Node node = *map.FindNode(id);
    if (node.scan.points.empty() && node.raw_scan.has_value() && !node.raw_scan->empty()) {
      node.scan.points = MakeScanPoints(*node.raw_scan);
    }
    with_points += node.scan.points.empty() ? 0 : 1;
    if (absl::StatusOr<NodeId> n = out.AddNode(std::move(node)); !n.ok()) return n.status();
  }
  for (const Edge& edge : map.Edges()) {
    if (absl::Status s = out.AddEdge(edge); !s.ok()) return s;
  }
  if (restored != nullptr) *restored = with_points;
  return out;
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_LOOP_CLOSURE_PRESETS_H_
#define PANOLOC_CORE_LOOP_CLOSURE_PRESETS_H_

#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "core/loop_closure.h"
#include "core/scan.h"

namespace panoloc::core {

// The loop-closure options that every caller of CloseLoops over a MAPPING map uses for a sensor
// (panoloc-eval map and the server's OptimizeMap), so that an evaluated figure is what the
// service does: LoopClosureOptions' defaults with the engine's matcher and verification for
// that sensor in kMapping (core::EngineOptionsForSensor), the cycle check at chi2 30 and, on
// a scanner of less than a full turn, the sequential constraints measured again at point level
// (see the .cc for why).
LoopClosureOptions LoopClosureOptionsForSensor(const SensorInfo& sensor);

// A copy of `map` (same frames, ids, poses and edges) in which every node whose scan has no
// points but which keeps its raw scan gets them back from it (MakeScanPoints, as
// ExtractSegments filled them when the node was made): a map loaded from storage has only its
// segments and, when the engine kept them, the raw scans, and CloseLoops verifies at point
// level. `restored` (optional) counts the nodes that now have points. Errors of rebuilding the
// map (none for a valid map) are passed on.
absl::StatusOr<GraphMap> RestoreScanPoints(const GraphMap& map, int* restored = nullptr);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_LOOP_CLOSURE_PRESETS_H_

// Benchmarks of the localization engine (issue 5, item 8). Run pinned to one core, e.g.
//   taskset -c 0 ./build/bench/engine_bench --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true  (one line)
// - BM_Engine<Mode>/<input>: throughput of Engine::Process in scans per second (items_per_second)
//   for each mode on the simulated C-shaped drive of the laboratory (7.2.2) and on the Intel log
//   (the tests/data excerpt; the full log when PANOLOC_DATA_DIR or ../shared/data holds it).
//   Segment extraction is done once up front: only the engine is timed.
// - BM_Relocalize/<nodes>: global relocalization (Relocalize, one scan against every node, no
//   prior) against maps of 100 and 1000 nodes, built by mapping every scan of the laboratory
//   drive and replicating those nodes at distinct places until the size is reached.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "absl/base/internal/raw_logging.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "hw/platform.h"
#include "hw/scenario.h"
#include "hw/sim_scanner.h"

namespace panoloc {
namespace {

// The segment scans of a built-in scenario (seeded, deterministic).
std::vector<core::SegmentScan> SimulatedDrive(const std::string& name) {
  absl::StatusOr<hw::ScenarioSpec> spec = hw::BuiltinScenario(name);
  ABSL_RAW_CHECK(spec.ok(), "unknown scenario");
  absl::StatusOr<hw::Scene> scene = hw::ParseWorld(spec->world_text);
  absl::StatusOr<hw::Path> path = hw::ParsePath(spec->path_text);
  ABSL_RAW_CHECK(scene.ok() && path.ok(), "bad scenario");
  absl::StatusOr<hw::Drive> drive = hw::SimulateDrive(*path, {});
  ABSL_RAW_CHECK(drive.ok(), "drive failed");
  hw::SimScannerOptions options;
  options.plrf.sampling_rate_hz = spec->sampling_rate_hz;
  options.plrf.mirror_speed_rpm = spec->mirror_speed_rpm;
  options.simulate_people = false;
  hw::SimScanner scanner(*scene, *drive, options);
  ABSL_RAW_CHECK(scanner.Open().ok() && scanner.Start().ok(), "scanner failed");
  std::vector<core::SegmentScan> scans;
  while (true) {
    absl::StatusOr<hw::ScanReading> reading = scanner.NextScan(absl::Seconds(10));
    if (!reading.ok()) break;  // OutOfRange at the end of the drive
    absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(reading->scan);
    ABSL_RAW_CHECK(segments.ok(), "extraction failed");
    scans.push_back(*std::move(segments));
  }
  return scans;
}

std::string IntelLogPath() {
  std::string dir = PANOLOC_SOURCE_DIR "/../shared/data";
  if (const char* env = std::getenv("PANOLOC_DATA_DIR"); env != nullptr && *env != '\0') {
    dir = env;
  }
  const std::filesystem::path full = std::filesystem::path(dir) / "radish/intel-corrected.log.gz";
  if (std::filesystem::exists(full)) return full.string();
  return PANOLOC_SOURCE_DIR "/tests/data/intel-excerpt.log.gz";
}

std::vector<core::SegmentScan> IntelLog() {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(IntelLogPath());
  ABSL_RAW_CHECK(log.ok(), "cannot read the intel log");
  std::vector<core::SegmentScan> scans;
  for (const core::Scan& scan : log->Scans()) {
    absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(scan);
    ABSL_RAW_CHECK(segments.ok(), "extraction failed");
    scans.push_back(*std::move(segments));
  }
  return scans;
}

const std::vector<core::SegmentScan>& Input(const std::string& name) {
  static auto* cache = new std::map<std::string, std::vector<core::SegmentScan>>();
  auto it = cache->find(name);
  if (it == cache->end()) {
    it = cache->emplace(name, name == "intel" ? IntelLog() : SimulatedDrive(name)).first;
  }
  return it->second;
}

// One iteration feeds every scan of the input to a fresh engine (LOCALIZE_ONLY: against the map
// MAPPING built from the same input).
void RunMode(benchmark::State& state, core::EngineMode mode, const std::string& input) {
  const std::vector<core::SegmentScan>& scans = Input(input);
  core::GraphMap map;
  if (mode == core::EngineMode::kLocalizeOnly) {
    core::EngineOptions mapping;
    mapping.mode = core::EngineMode::kMapping;
    absl::StatusOr<core::Engine> engine = core::Engine::Create(mapping);
    ABSL_RAW_CHECK(engine.ok(), "engine");
    for (const core::SegmentScan& scan : scans) ABSL_RAW_CHECK(engine->Process(scan).ok(), "");
    map = std::move(*engine).ReleaseMap();
  }
  core::EngineOptions options;
  options.mode = mode;
  for (auto _ : state) {
    absl::StatusOr<core::Engine> engine = core::Engine::Create(options, map);
    ABSL_RAW_CHECK(engine.ok(), "engine");
    for (const core::SegmentScan& scan : scans) {
      absl::StatusOr<core::PoseEstimate> e = engine->Process(scan);
      benchmark::DoNotOptimize(e);
    }
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(scans.size()));
  state.counters["scans"] = static_cast<double>(scans.size());
  if (mode == core::EngineMode::kLocalizeOnly) state.counters["nodes"] = map.num_nodes();
}

#define PANOLOC_MODE_BENCH(Mode, kMode)                                                  \
  void BM_Engine##Mode(benchmark::State& state, const char* input) {                    \
    RunMode(state, core::EngineMode::kMode, input);                                      \
  }                                                                                      \
  BENCHMARK_CAPTURE(BM_Engine##Mode, lab_c_drive, "lab_c_drive")                         \
      ->Unit(benchmark::kMillisecond);                                                   \
  BENCHMARK_CAPTURE(BM_Engine##Mode, intel, "intel")->Unit(benchmark::kMillisecond);

PANOLOC_MODE_BENCH(Chained, kChained)
PANOLOC_MODE_BENCH(BestMatch, kBestMatch)
PANOLOC_MODE_BENCH(Mapping, kMapping)
PANOLOC_MODE_BENCH(LocalizeOnly, kLocalizeOnly)

// A map of `size` nodes: one node per scan of the laboratory drive (BEST_MATCH records every
// completely localized scan), then copies of those nodes shifted by 50 m per copy so that every
// node is a distinct place. Each copy is its own coordinate system.
core::GraphMap MapOfSize(int size) {
  const std::vector<core::SegmentScan>& scans = Input("lab_c_drive");
  core::GraphMap map;
  std::vector<const core::SegmentScan*> pool;
  for (const core::SegmentScan& s : scans) {
    if (s.size() >= 3) pool.push_back(&s);
  }
  ABSL_RAW_CHECK(!pool.empty(), "no scans");
  for (int copy = 0; map.num_nodes() < size; ++copy) {
    core::NodeId previous = core::kNoNode;
    for (size_t i = 0; i < pool.size() && map.num_nodes() < size; ++i) {
      core::Node node;
      node.scan = *pool[i];
      if (previous == core::kNoNode) {
        absl::StatusOr<core::NodeId> id = map.AddInitialNode(node);
        ABSL_RAW_CHECK(id.ok(), "add");
        previous = *id;
      } else {
        node.frame = map.FindNode(previous)->frame;
        node.pose = core::Pose2(50.0 * copy + 0.1 * static_cast<double>(i), 0.0, 0.0);
        node.covariance = 1e-4 * Eigen::Matrix3d::Identity();
        absl::StatusOr<core::NodeId> id = map.AddNode(node);
        ABSL_RAW_CHECK(id.ok(), "add");
      }
    }
  }
  return map;
}

void BM_Relocalize(benchmark::State& state) {
  const core::GraphMap map = MapOfSize(static_cast<int>(state.range(0)));
  const std::vector<core::SegmentScan>& scans = Input("lab_c_drive");
  const core::SegmentScan& query = scans[scans.size() / 2];
  const core::RelocalizationOptions options;
  for (auto _ : state) {
    core::RelocalizationResult r = core::Relocalize(query, map, options);
    benchmark::DoNotOptimize(r);
  }
  state.counters["nodes"] = map.num_nodes();
}
BENCHMARK(BM_Relocalize)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

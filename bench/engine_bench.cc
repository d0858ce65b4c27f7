// Benchmarks of the localization engine (issue 5, item 8). Run pinned to one core, e.g.
//   taskset -c 0 ./build/bench/engine_bench --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true  (one line)
// - BM_Engine<Mode>/<input>: throughput of Engine::Process in scans per second (items_per_second)
//   for each mode on the simulated C-shaped drive of the laboratory (7.2.2) and on the Intel log
//   (the tests/data excerpt; the full log when PANOLOC_DATA_DIR or ../shared/data holds it).
//   Segment extraction is done once up front: only the engine is timed.
// - BM_Relocalize/<nodes>: global relocalization (Relocalize, one scan against every node, no
//   prior) against maps of 100 and 1000 nodes, built by mapping every scan of the laboratory
//   drive and replicating those nodes at distinct places until the size is reached: in node
//   order with every node matched (BM_Relocalize, the search before the place signature), best
//   signature first with every node matched (BM_RelocalizeOrdered, the same result), and only
//   the default RelocalizationOptions::max_candidates nodes by signature
//   (BM_RelocalizePreselected); BM_PlaceSignatures is the signature work alone.
// - BM_RelocalizeIntel{,Ordered,Preselected}: the same three on the map MAPPING builds from the
//   Intel log (distinct places; see IntelCase), 10 queries per iteration.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "absl/base/internal/raw_logging.h"
#include "absl/time/time.h"
#include "bench/bench_data.h"
#include "core/engine.h"
#include "core/place_signature.h"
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

std::vector<core::SegmentScan> IntelLog() {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(bench::IntelLogPath());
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
  // As the server configures it: the preset for a narrow scanner (the Intel log's SICK).
  const core::SensorInfo& sensor = scans.front().sensor;
  const auto options_for = [&sensor](core::EngineMode m) {
    core::EngineOptions o =
        sensor.IsPanoramic() ? core::EngineOptions{} : core::EngineOptionsForSensor(sensor, m);
    o.mode = m;
    return o;
  };
  core::GraphMap map;
  if (mode == core::EngineMode::kLocalizeOnly) {
    const core::EngineOptions mapping = options_for(core::EngineMode::kMapping);
    absl::StatusOr<core::Engine> engine = core::Engine::Create(mapping);
    ABSL_RAW_CHECK(engine.ok(), "engine");
    for (const core::SegmentScan& scan : scans) ABSL_RAW_CHECK(engine->Process(scan).ok(), "");
    map = std::move(*engine).ReleaseMap();
  }
  const core::EngineOptions options = options_for(mode);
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

void RunRelocalize(benchmark::State& state, const core::RelocalizationOptions& options) {
  const core::GraphMap map = MapOfSize(static_cast<int>(state.range(0)));
  const std::vector<core::SegmentScan>& scans = Input("lab_c_drive");
  const core::SegmentScan& query = scans[scans.size() / 2];
  int matched = 0;
  for (auto _ : state) {
    core::RelocalizationResult r = core::Relocalize(query, map, options);
    matched = r.nodes_matched;
    benchmark::DoNotOptimize(r);
  }
  state.counters["nodes"] = map.num_nodes();
  state.counters["matched"] = matched;
}

// Exhaustive in node order: the search before the place signature.
void BM_Relocalize(benchmark::State& state) {
  core::RelocalizationOptions options;
  options.max_candidates = 0;
  options.order_by_signature = false;
  RunRelocalize(state, options);
}
BENCHMARK(BM_Relocalize)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

// Exhaustive, best signature first: the same result, the shared floor prunes more.
void BM_RelocalizeOrdered(benchmark::State& state) {
  core::RelocalizationOptions options;
  options.max_candidates = 0;
  RunRelocalize(state, options);
}
BENCHMARK(BM_RelocalizeOrdered)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

// Pre-selected: the default max_candidates nodes by signature, best first.
void BM_RelocalizePreselected(benchmark::State& state) {
  RunRelocalize(state, core::RelocalizationOptions());
}
BENCHMARK(BM_RelocalizePreselected)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

// Relocalization on the Intel log (the full log when present, else the excerpt): the map that
// MAPPING builds from its even scans with the 180 degree preset, and 10 odd scans spread over
// the log as queries, all relocalized in each iteration (time per query = time / 10). Unlike
// the replicated laboratory above, the nodes are different places, as in a real map.
struct IntelRelocalization {
  core::GraphMap map;
  std::vector<core::SegmentScan> queries;
  core::RelocalizationOptions options;
};

const IntelRelocalization& IntelCase() {
  static const IntelRelocalization* c = [] {
    auto* c = new IntelRelocalization;
    const std::vector<core::SegmentScan>& scans = Input("intel");
    core::SensorInfo sick;
    sick.field_of_view_rad = std::numbers::pi;
    sick.angular_resolution_rad = std::numbers::pi / 180.0;
    const core::EngineOptions mapping =
        core::EngineOptionsForSensor(sick, core::EngineMode::kMapping);
    absl::StatusOr<core::Engine> engine = core::Engine::Create(mapping);
    ABSL_RAW_CHECK(engine.ok(), "engine");
    for (size_t k = 0; k < scans.size(); k += 2) {
      ABSL_RAW_CHECK(engine->Process(scans[k]).ok(), "");
    }
    c->map = std::move(*engine).ReleaseMap();
    constexpr int kQueries = 10;
    const size_t odd = scans.size() / 2;
    for (int q = 0; q < kQueries && odd > 0; ++q) {
      c->queries.push_back(scans[2 * (q * odd / kQueries) + 1]);
    }
    c->options.matcher = mapping.matcher;
    c->options.min_similarity = mapping.min_similarity;
    return c;
  }();
  return *c;
}

void RunIntelRelocalize(benchmark::State& state, int max_candidates, bool ordered) {
  const IntelRelocalization& c = IntelCase();
  core::RelocalizationOptions options = c.options;
  if (max_candidates >= 0) options.max_candidates = max_candidates;
  options.order_by_signature = ordered;
  int matched = 0;
  for (auto _ : state) {
    for (const core::SegmentScan& query : c.queries) {
      core::RelocalizationResult r = core::Relocalize(query, c.map, options);
      matched = r.nodes_matched;
      benchmark::DoNotOptimize(r);
    }
  }
  state.counters["nodes"] = c.map.num_nodes();
  state.counters["matched"] = matched;
  state.counters["queries"] = static_cast<double>(c.queries.size());
}

void BM_RelocalizeIntel(benchmark::State& state) { RunIntelRelocalize(state, 0, false); }
void BM_RelocalizeIntelOrdered(benchmark::State& state) { RunIntelRelocalize(state, 0, true); }
// -1: the default max_candidates; otherwise the given K.
void BM_RelocalizeIntelPreselected(benchmark::State& state) {
  RunIntelRelocalize(state, static_cast<int>(state.range(0)), true);
}
BENCHMARK(BM_RelocalizeIntel)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RelocalizeIntelOrdered)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RelocalizeIntelPreselected)
    ->Arg(-1)
    ->Arg(10)
    ->Arg(50)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond);

// The signatures alone: one per node plus the query's, and the scores (what the pre-selection
// adds to the matching).
void BM_PlaceSignatures(benchmark::State& state) {
  const core::GraphMap map = MapOfSize(static_cast<int>(state.range(0)));
  const std::vector<core::SegmentScan>& scans = Input("lab_c_drive");
  const core::SegmentScan& query = scans[scans.size() / 2];
  const std::vector<core::NodeId> ids = map.NodeIds();
  for (auto _ : state) {
    const core::PlaceSignature q = core::ComputePlaceSignature(query);
    double sum = 0.0;
    for (core::NodeId id : ids) {
      sum += core::PlaceSignatureScore(q, core::ComputePlaceSignature(map.FindNode(id)->scan));
    }
    benchmark::DoNotOptimize(sum);
  }
  state.counters["nodes"] = map.num_nodes();
}
BENCHMARK(BM_PlaceSignatures)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

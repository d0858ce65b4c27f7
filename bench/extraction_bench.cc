// Line-segment extraction (4.4.1) on the two PLRF configurations of figure 3.2 in a furnished
// room, and on a real 180-beam SICK scan of the Intel Research Lab log excerpt.
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/pose2.h"
#include "core/scan.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "hw/polygon_world.h"

namespace panoloc {
namespace {

core::Scan FurnishedRoomScan(int samples) {
  const hw::PolygonWorld world = hw::MakeFurnishedRoom();
  hw::RenderOptions render;
  render.num_samples = samples;
  render.range_noise_sigma_m = 0.005;
  std::mt19937_64 rng(42);
  return *hw::RenderScan(world, core::Pose2(3.2, 3.1, 0.4), render, rng);
}

void RunExtraction(benchmark::State& state, const core::Scan& scan) {
  const core::SegmentExtractorOptions options;
  int segments = 0;
  for (auto _ : state) {
    absl::StatusOr<core::SegmentScan> result = core::ExtractSegments(scan, options);
    benchmark::DoNotOptimize(result);
    segments = result->size();
  }
  state.counters["samples"] = scan.size();
  state.counters["segments"] = segments;
}

void BM_ExtractPanoramic456(benchmark::State& state) {
  RunExtraction(state, FurnishedRoomScan(456));
}
BENCHMARK(BM_ExtractPanoramic456)->Unit(benchmark::kMicrosecond);

void BM_ExtractPanoramic2344(benchmark::State& state) {
  RunExtraction(state, FurnishedRoomScan(2344));
}
BENCHMARK(BM_ExtractPanoramic2344)->Unit(benchmark::kMicrosecond);

void BM_ExtractRealSick180(benchmark::State& state) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path, hw::CarmenReadOptions{});
  if (!log.ok()) {
    state.SkipWithError(std::string(log.status().message()).c_str());
    return;
  }
  const std::vector<core::Scan> scans = log->Scans();
  if (scans.empty()) {
    state.SkipWithError("no scans in the excerpt");
    return;
  }
  RunExtraction(state, scans[scans.size() / 2]);
}
BENCHMARK(BM_ExtractRealSick180)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

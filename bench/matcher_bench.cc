// Benchmarks of the chapter-5 matcher. Run e.g.
//   ./build/bench/matcher_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "absl/base/internal/raw_logging.h"
#include "core/dp_matcher.h"
#include "core/matcher_internal.h"
#include "core/pose2.h"
#include "core/reference_matcher.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"

namespace panoloc {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kSegments = 20;

// A furnished 10 m x 8 m room, rich enough for about 20 segments per panoramic scan.
hw::PolygonWorld BenchRoom() {
  hw::PolygonWorld world;
  world.AddPolyline({{0.0, 0.0}, {10.0, 0.0}, {10.0, 6.0}, {8.5, 8.0}, {3.0, 8.0}, {3.0, 6.5},
                     {0.0, 6.5}},
                    /*closed=*/true);
  world.AddRectangle(0.0, 2.2, 0.6, 3.4);
  world.AddRectangle(4.2, 0.0, 5.6, 0.5);
  world.AddRectangle(6.2, 3.0, 7.0, 3.6);
  world.AddRectangle(9.4, 1.0, 10.0, 1.8);
  world.AddRectangle(2.0, 4.0, 2.6, 4.4);
  world.AddRectangle(7.5, 6.2, 8.2, 6.6);
  world.AddWall({1.2, 5.2}, {2.6, 5.6});
  world.AddWall({4.5, 6.8}, {5.8, 7.5});
  return world;
}

core::SegmentScan Render(const hw::PolygonWorld& world, const core::Pose2& pose,
                         std::mt19937_64& rng) {
  hw::RenderOptions render;
  render.num_samples = 1440;
  absl::StatusOr<core::Scan> scan = hw::RenderScan(world, pose, render, rng);
  ABSL_RAW_CHECK(scan.ok(), "render failed");
  absl::StatusOr<core::SegmentScan> segs = core::ExtractSegments(*scan, {});
  ABSL_RAW_CHECK(segs.ok(), "extraction failed");
  return *segs;
}

// Deterministically searches for scans with exactly kSegments segments: anywhere in the room,
// or, with `near`, within 0.5 m and 10 degrees of it.
core::SegmentScan ScanWithSegments(const hw::PolygonWorld& world, uint64_t seed,
                                   core::Pose2* pose_out,
                                   const core::Pose2* near = nullptr) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(1.0, 9.0), uy(1.0, 5.8), ua(-kPi, kPi);
  std::uniform_real_distribution<double> dxy(-0.35, 0.35), da(-kPi / 18.0, kPi / 18.0);
  for (int attempt = 0; attempt < 10000; ++attempt) {
    const core::Pose2 pose =
        near == nullptr ? core::Pose2(ux(rng), uy(rng), ua(rng))
                        : core::Pose2(near->x() + dxy(rng), near->y() + dxy(rng),
                                      core::NormalizeAngle(near->phi() + da(rng)));
    core::SegmentScan scan = Render(world, pose, rng);
    if (scan.size() == kSegments) {
      if (pose_out != nullptr) *pose_out = pose;
      return scan;
    }
  }
  ABSL_RAW_LOG(FATAL, "no scan with %d segments found", kSegments);
  return {};
}

struct Fixture {
  core::SegmentScan test;
  std::vector<core::SegmentScan> refs;  // anywhere in the room
  core::SegmentScan nearby;             // within 0.5 m and 10 degrees of the test pose
  Fixture() {
    const hw::PolygonWorld world = BenchRoom();
    core::Pose2 test_pose;
    test = ScanWithSegments(world, 1, &test_pose);
    for (uint64_t t = 0; t < 20; ++t) refs.push_back(ScanWithSegments(world, 100 + t, nullptr));
    nearby = ScanWithSegments(world, 7, nullptr, &test_pose);
  }
};

const Fixture& GetFixture() {
  static const Fixture* fixture = new Fixture();
  return *fixture;
}

// Times MatchScans(test, ref) and reports the result's size and the pruning counters.
void TimeMatch(benchmark::State& state, const core::SegmentScan& test,
               const core::SegmentScan& ref) {
  const core::MatcherOptions options;
  for (auto _ : state) {
    core::MatchResult r = core::MatchScans(test, ref, options);
    benchmark::DoNotOptimize(r);
  }
  const core::MatchResult r = core::MatchScans(test, ref, options);
  state.counters["Q_max"] = r.q_max();
  state.counters["locks"] = static_cast<double>(r.stats.locks);
  state.counters["dp_runs"] = static_cast<double>(r.stats.dp_runs);
  state.counters["gathered"] = static_cast<double>(r.stats.gathered_locks);
  state.counters["modelled"] = static_cast<double>(r.stats.modelled_start_pairs);
}

void TimeExhaustiveMatch(benchmark::State& state, const core::SegmentScan& test,
                         const core::SegmentScan& ref) {
  const core::MatcherOptions options;
  for (auto _ : state) {
    core::MatchResult r = core::MatchScansExhaustive(test, ref, options);
    benchmark::DoNotOptimize(r);
  }
}

void BM_MatchScans20x20(benchmark::State& state) {
  TimeMatch(state, GetFixture().test, GetFixture().refs[0]);
}
BENCHMARK(BM_MatchScans20x20)->Unit(benchmark::kMillisecond);

// The same with the scalar kernels, as on a CPU without AVX2 (the results are bitwise the same).
void BM_MatchScans20x20Scalar(benchmark::State& state) {
  core::matcher_internal::SetAvx2KernelsEnabled(false);
  TimeMatch(state, GetFixture().test, GetFixture().refs[0]);
  core::matcher_internal::SetAvx2KernelsEnabled(true);
}
BENCHMARK(BM_MatchScans20x20Scalar)->Unit(benchmark::kMillisecond);

// The tracking case: the reference was recorded near the test pose (as the engine's nearest
// nodes are), so the true match dominates and the bounds prune more.
void BM_MatchScansNearby20x20(benchmark::State& state) {
  TimeMatch(state, GetFixture().test, GetFixture().nearby);
}
BENCHMARK(BM_MatchScansNearby20x20)->Unit(benchmark::kMillisecond);

void BM_MatchScansExhaustiveNearby20x20(benchmark::State& state) {
  TimeExhaustiveMatch(state, GetFixture().test, GetFixture().nearby);
}
BENCHMARK(BM_MatchScansExhaustiveNearby20x20)->Unit(benchmark::kMillisecond)->Iterations(1);

void BM_MatchScansExhaustive20x20(benchmark::State& state) {
  TimeExhaustiveMatch(state, GetFixture().test, GetFixture().refs[0]);
}
BENCHMARK(BM_MatchScansExhaustive20x20)->Unit(benchmark::kMillisecond)->Iterations(1);

// Argument: MatcherOptions::num_threads.
void BM_MatchAgainst20References(benchmark::State& state) {
  const Fixture& f = GetFixture();
  core::MatcherOptions options;
  options.num_threads = static_cast<int>(state.range(0));
  std::vector<const core::SegmentScan*> ptrs;
  for (const core::SegmentScan& r : f.refs) ptrs.push_back(&r);
  for (auto _ : state) {
    std::vector<core::RankedMatch> ranked = core::MatchAgainstReferences(f.test, ptrs, options);
    benchmark::DoNotOptimize(ranked);
  }
  // References searched to the end (exact MatchScans results); the others provably stay below
  // min_hypothesis_ratio times the best (dp_matcher.h).
  int complete = 0;
  for (const core::RankedMatch& r : core::MatchAgainstReferences(f.test, ptrs, options)) {
    complete += r.complete ? 1 : 0;
  }
  state.counters["complete_refs"] = complete;
}
BENCHMARK(BM_MatchAgainst20References)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_MatchAgainst20ReferencesScalar(benchmark::State& state) {
  core::matcher_internal::SetAvx2KernelsEnabled(false);
  BM_MatchAgainst20References(state);
  core::matcher_internal::SetAvx2KernelsEnabled(true);
}
BENCHMARK(BM_MatchAgainst20ReferencesScalar)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

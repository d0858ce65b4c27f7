// Full re-optimisation of a 10,000-node pose graph on one core (issue 15: <= 2 s).
//
// The graph: a random walk of 10,000 nodes, 1 m apart, along the streets of a 25 x 25 block
// "Manhattan" grid (blocks of 5 m), odometry with 2 cm / 0.5 degree noise per step and a loop
// closure at every second revisit of a place (tests/core/pose_graph_testing.h). Two starts:
//   FromOdometry      the chained odometry, metres and degrees off: the worst case;
//   FromPreviousOptimum  the optimum of the graph without its newest loop closure, i.e. the
//                     full re-optimisation a live mapper runs after a loop closes.
// Both sparse backends (arg 0 SuiteSparse, 1 Eigen). Median of 5, 2 cores shared with another
// build (load 2.7): Eigen 1.38 s FromPreviousOptimum, 2.17 s FromOdometry (1.46 s when quieter);
// SuiteSparse 2.46 s and 2.83 s. Run for example with
//   ./build/bench/pose_graph_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

#include <cmath>
#include <numbers>
#include <string>
#include <utility>

#include <benchmark/benchmark.h>

#include "absl/base/internal/raw_logging.h"
#include "absl/status/statusor.h"
#include "core/pose_graph.h"
#include "core/pose_graph_optimizer.h"
#include "tests/core/pose_graph_testing.h"

namespace panoloc::core {
namespace {

constexpr int kNodes = 10000;

const testing::SimulatedGraph& Graph() {
  static const testing::SimulatedGraph* const sim = [] {
    const testing::NoiseModel odometry{.sigma_xy_m = 0.02,
                                       .sigma_phi_rad = 0.5 * std::numbers::pi / 180.0};
    const testing::NoiseModel loop{.sigma_xy_m = 0.03,
                                   .sigma_phi_rad = 0.5 * std::numbers::pi / 180.0};
    return new testing::SimulatedGraph(testing::ManhattanWalk(
        kNodes, /*block_m=*/5.0, /*step_m=*/1.0, /*num_blocks=*/25, odometry, loop, /*seed=*/1,
        /*min_loop_gap=*/20, /*loop_every=*/2));
  }();
  return *sim;
}

// The graph with its nodes at the optimum of the graph without the last loop closure.
const PoseGraph& FromPreviousOptimum() {
  static const PoseGraph* const graph = [] {
    PoseGraph previous = Graph().graph;
    previous.edges.pop_back();
    const absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(previous, {});
    ABSL_RAW_CHECK(result.ok(), "the previous optimisation failed");
    auto* out = new PoseGraph(Graph().graph);
    for (PoseGraphNode& node : out->nodes) node.pose = result->poses.at(node.id);
    return out;
  }();
  return *graph;
}

void Run(benchmark::State& state, const PoseGraph& graph, SparseBackend backend) {
  PoseGraphOptions options;
  options.num_threads = 1;
  options.sparse_backend = backend;
  int iterations = 0;
  for (auto _ : state) {
    absl::StatusOr<PoseGraphResult> result = OptimizePoseGraph(graph, options);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    iterations = result->summary.iterations;
    benchmark::DoNotOptimize(result);
  }
  state.counters["nodes"] = static_cast<double>(graph.nodes.size());
  state.counters["edges"] = static_cast<double>(graph.edges.size());
  state.counters["loops"] = Graph().num_loops;
  state.counters["lm_iterations"] = iterations;
}

void BM_FullOptimization_FromOdometry(benchmark::State& state) {
  Run(state, Graph().graph, static_cast<SparseBackend>(state.range(0)));
}
void BM_FullOptimization_FromPreviousOptimum(benchmark::State& state) {
  Run(state, FromPreviousOptimum(), static_cast<SparseBackend>(state.range(0)));
}

// Arg 0: SuiteSparse (CHOLMOD), 1: Eigen's sparse Cholesky.
BENCHMARK(BM_FullOptimization_FromOdometry)
    ->Arg(static_cast<int>(SparseBackend::kSuiteSparse))
    ->Arg(static_cast<int>(SparseBackend::kEigenSparse))
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_FullOptimization_FromPreviousOptimum)
    ->Arg(static_cast<int>(SparseBackend::kSuiteSparse))
    ->Arg(static_cast<int>(SparseBackend::kEigenSparse))
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace
}  // namespace panoloc::core

BENCHMARK_MAIN();

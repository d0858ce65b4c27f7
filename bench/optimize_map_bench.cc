// OptimizeMap, map render's and export-grid's fetch over the service on the Intel log (issue
// 15): the real CoreBackend and BatchRunner (SQLite in a temporary directory) behind the real
// gRPC server on a loopback port. Once, untimed: a MAPPING job of the log with its raw odometry
// (the FLASER odometry of the corrected log replaced by the ODOM increments chained as
// panoloc-eval --odometry raw chains them, tools::ChainRawOdometry). Timed:
//   BM_OptimizeMap          one OptimizeMap call (load with the raw scans, CloseLoops, store);
//   BM_ListNodesWithScans   one ListNodes with include_scans (what render --scans and
//                           export-grid fetch), with the reply's size.
//
//   ./build/bench/optimize_map_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
//
// The log: PANOLOC_DATA_DIR/radish/intel-corrected.log.gz, else
// PANOLOC_SOURCE_DIR/../shared/data/radish/intel-corrected.log.gz, else the 60-scan excerpt in
// tests/data (the label names the file used).

#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "bench/bench_data.h"
#include "bench/loopback_service.h"
#include "client/client.h"
#include "hw/carmen_log.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"
#include "tools/eval_pairs.h"

namespace panoloc {
namespace {

namespace v1 = panoloc::v1;

constexpr char kMap[] = "intel";

// The log's laser lines with the chained raw odometry in their odometry fields, as text.
absl::StatusOr<std::string> RawOdometryLog(const std::string& path) {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  if (!log.ok()) return log.status();
  return hw::FormatCarmenLog(tools::WithRawOdometry(*log));
}

// One server with the mapped log for the whole process; never destroyed.
struct Service : bench::LoopbackService {
  std::string log_name;
  std::string error;  // non-empty: setup failed
};

Service& TheService() {
  static Service* service = [] {
    auto* s = new Service;
    absl::StatusOr<bench::LoopbackService> started =
        bench::StartLoopbackService("panoloc_optimize");
    if (!started.ok()) {
      s->error = started.status().ToString();
      return s;
    }
    static_cast<bench::LoopbackService&>(*s) = *std::move(started);
    const std::string path = bench::IntelLogPath();
    s->log_name = std::filesystem::path(path).filename().string();
    absl::StatusOr<std::string> text = RawOdometryLog(path);
    if (!text.ok()) {
      s->error = text.status().ToString();
      return s;
    }
    v1::JobHeader header;
    header.set_mode(v1::MODE_MAPPING);
    header.set_map_name(kMap);
    header.set_use_odometry(true);
    absl::StatusOr<v1::Job> job = s->client->SubmitLog(header, *text, absl::Minutes(5));
    if (!job.ok()) {
      s->error = job.status().ToString();
      return s;
    }
    absl::Status done = s->client->StreamResults(job->id(), 0, absl::Minutes(30),
                                                 [](const v1::PoseUpdate&) { return true; });
    if (!done.ok()) s->error = done.ToString();
    return s;
  }();
  return *service;
}

void BM_OptimizeMap(benchmark::State& state) {
  Service& service = TheService();
  if (!service.error.empty()) {
    state.SkipWithError(service.error.c_str());
    return;
  }
  state.SetLabel(service.log_name);
  v1::OptimizeMapResponse last;
  for (auto _ : state) {
    const absl::Time start = absl::Now();
    absl::StatusOr<v1::OptimizeMapResponse> r =
        service.client->OptimizeMap(kMap, absl::Minutes(30));
    if (!r.ok()) {
      state.SkipWithError(r.status().ToString().c_str());
      return;
    }
    state.SetIterationTime(absl::ToDoubleSeconds(absl::Now() - start));
    last = *std::move(r);
  }
  state.counters["nodes"] = last.nodes();
  state.counters["frames_before"] = last.frames_before();
  state.counters["components_after"] = last.components_after();
  state.counters["loops_accepted"] = last.loops_accepted();
  state.counters["server_time_s"] = last.time_s();
  state.counters["solve_s"] = last.optimization_time_s();
}
BENCHMARK(BM_OptimizeMap)->UseManualTime()->Unit(benchmark::kSecond)->Iterations(1);

void BM_ListNodesWithScans(benchmark::State& state) {
  Service& service = TheService();
  if (!service.error.empty()) {
    state.SkipWithError(service.error.c_str());
    return;
  }
  state.SetLabel(service.log_name);
  v1::ListNodesRequest request;
  request.set_map_name(kMap);
  request.set_frame(-1);
  request.set_include_scans(true);
  size_t bytes = 0, nodes = 0;
  for (auto _ : state) {
    absl::StatusOr<std::vector<v1::Node>> r = service.client->ListNodes(request);
    if (!r.ok()) {
      state.SkipWithError(r.status().ToString().c_str());
      return;
    }
    nodes = r->size();
    bytes = 0;
    for (const v1::Node& n : *r) bytes += n.ByteSizeLong();
  }
  state.counters["nodes"] = static_cast<double>(nodes);
  state.counters["reply_mb"] = static_cast<double>(bytes) / 1e6;
}
BENCHMARK(BM_ListNodesWithScans)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

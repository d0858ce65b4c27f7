// Batch throughput of the service on the Intel log (issue 6, item 8): the real BatchRunner (SQLite
// in a temporary directory, one worker thread, the real engine) behind the real gRPC server on a
// loopback port, driven by the client library. Each iteration uploads the whole log
// (Client::SubmitLog, gzip as stored) as a new job and follows its results
// (Client::StreamResults) until the last one arrives; the time is from the start of the upload to
// the last result streamed, so it includes the upload, parsing the log, segment extraction, the
// engine, committing results to SQLite and streaming them back.
//
//   ./build/bench/batch_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
//
// The log: PANOLOC_DATA_DIR/radish/intel-corrected.log.gz, else
// PANOLOC_SOURCE_DIR/../shared/data/radish/intel-corrected.log.gz, else the 60-scan excerpt in
// tests/data (the label names the file used). Modes: MAPPING (into a new stored map each time),
// BEST_MATCH, and LOCALIZE_ONLY against the map a MAPPING job of the same log saved (made once,
// untimed). Counters: scans_per_s (scans of the job / time), scans, upload_s (until SubmitLog
// returned: transfer and parsing), complete / partial / lost (the job's counts).

#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "bench/bench_data.h"
#include "bench/loopback_service.h"
#include "client/client.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"

namespace panoloc {
namespace {

namespace v1 = panoloc::v1;

constexpr char kReferenceMap[] = "intel-reference";
constexpr absl::Duration kJobDeadline = absl::Minutes(30);

// One server for the whole process: a CoreBackend without a scanner (maps only), the runner on
// the same SQLite file, the gRPC server and a client. Never destroyed (benchmarks end the process).
struct Service : bench::LoopbackService {
  std::string log_path;
  std::string log_bytes;
  std::string error;  // non-empty: setup failed
  int maps_made = 0;
};

Service& TheService() {
  static Service* service = [] {
    auto* s = new Service;
    absl::StatusOr<bench::LoopbackService> started =
        bench::StartLoopbackService("panoloc_batch_bench");
    if (!started.ok()) {
      s->error = started.status().ToString();
      return s;
    }
    static_cast<bench::LoopbackService&>(*s) = *std::move(started);
    s->log_path = bench::IntelLogPath();
    std::ifstream in(s->log_path, std::ios::binary);
    if (!in) {
      s->error = "cannot read " + s->log_path;
      return s;
    }
    s->log_bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    return s;
  }();
  return *service;
}

struct JobRun {
  v1::Job job;            // as it ended
  absl::Duration upload;  // submit start -> SubmitLog returned
  absl::Duration total;   // submit start -> last result streamed
  int64_t results = 0;
};

absl::StatusOr<JobRun> RunJob(Service& service, v1::Mode mode, const std::string& map_name) {
  v1::JobHeader header;
  header.set_mode(mode);
  header.set_map_name(map_name);
  JobRun run;
  const absl::Time start = absl::Now();
  absl::StatusOr<v1::Job> job =
      service.client->SubmitLog(header, service.log_bytes, absl::Minutes(5));
  if (!job.ok()) return job.status();
  run.upload = absl::Now() - start;
  absl::Time last = absl::Now();
  absl::Status streamed =
      service.client->StreamResults(job->id(), 0, kJobDeadline, [&](const v1::PoseUpdate&) {
        ++run.results;
        last = absl::Now();
        return true;
      });
  if (!streamed.ok()) return streamed;
  run.total = last - start;
  absl::StatusOr<v1::Job> done = service.client->GetJob(job->id());
  if (!done.ok()) return done.status();
  if (done->state() != v1::JOB_STATE_DONE || run.results != done->scans_total()) {
    return absl::InternalError(absl::StrCat("job did not complete: ", done->DebugString()));
  }
  run.job = *std::move(done);
  return run;
}

void BM_BatchThroughput(benchmark::State& state) {
  const v1::Mode mode = static_cast<v1::Mode>(state.range(0));
  Service& service = TheService();
  if (!service.error.empty()) {
    state.SkipWithError(service.error.c_str());
    return;
  }
  state.SetLabel(absl::StrCat(v1::Mode_Name(mode), " ",
                              std::filesystem::path(service.log_path).filename().string()));
  if (mode == v1::MODE_LOCALIZE_ONLY && !service.client->GetMap(kReferenceMap).ok()) {
    absl::StatusOr<JobRun> mapped = RunJob(service, v1::MODE_MAPPING, kReferenceMap);
    if (!mapped.ok()) {
      state.SkipWithError(mapped.status().ToString().c_str());
      return;
    }
  }
  JobRun run;
  for (auto _ : state) {
    std::string map_name;
    if (mode == v1::MODE_MAPPING) map_name = absl::StrCat("intel-", service.maps_made++);
    if (mode == v1::MODE_LOCALIZE_ONLY) map_name = kReferenceMap;
    absl::StatusOr<JobRun> r = RunJob(service, mode, map_name);
    if (!r.ok()) {
      state.SkipWithError(r.status().ToString().c_str());
      return;
    }
    run = *std::move(r);
    state.SetIterationTime(absl::ToDoubleSeconds(run.total));
  }
  state.counters["scans_per_s"] =
      static_cast<double>(run.results) / absl::ToDoubleSeconds(run.total);
  state.counters["scans"] = static_cast<double>(run.results);
  state.counters["upload_s"] = absl::ToDoubleSeconds(run.upload);
  state.counters["complete"] = static_cast<double>(run.job.complete());
  state.counters["partial"] = static_cast<double>(run.job.partial());
  state.counters["lost"] = static_cast<double>(run.job.lost());
}

BENCHMARK(BM_BatchThroughput)
    ->ArgName("mode")
    ->Arg(v1::MODE_MAPPING)
    ->Arg(v1::MODE_BEST_MATCH)
    ->Arg(v1::MODE_LOCALIZE_ONLY)
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

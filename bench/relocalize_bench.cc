// Verified global relocalization over the service (issue 16): the real CoreBackend (SQLite in a
// temporary directory, no scanner) behind the real gRPC server on a loopback port, driven by the
// client library. The map is made once, untimed, by MAPPING (the engine preset of the log's
// sensor, no odometry, raw scans kept) from the EVEN keyframes of the Intel log and stored as
// "intel-even"; the queries are every third ODD keyframe (as panoloc-eval relocalize), sent as
// raw scans with no prior, round robin, one call per iteration.
//
//   ./build/bench/relocalize_bench
//
// The log: PANOLOC_DATA_DIR/radish/intel-corrected.log.gz, else
// PANOLOC_SOURCE_DIR/../shared/data/radish/intel-corrected.log.gz, else the 60-scan excerpt in
// tests/data (the label names the file used).
//
// BM_RelocalizeVerified/threads:T: one Relocalize call (segment extraction, the signature
// pre-selection, the DP over 100 candidates, point-level verification of the best 40 hypotheses,
// ranking), the search shared by T threads (the server's --match_threads). The server keeps the
// stored map with its raw scans and its core::RelocalizationIndex (signatures, point indices)
// while the map's revision stays the same, so only the first call of each server loads and
// indexes it. Counters: p50_ms, p90_ms (per call, wall clock, as the client sees it),
// confident_pct (answers flagged confident), nodes (of the map).
// BM_LoadStoredMap: what the first call pays besides (MapStore::LoadMap with the raw scans),
// which a persistent place index would also take out of the first call after a restart.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "bench/bench_data.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"

namespace panoloc {
namespace {

namespace v1 = panoloc::v1;

constexpr char kMap[] = "intel-even";

// One server per thread count, kept for the process (benchmarks end it).
struct Service {
  std::filesystem::path dir;
  std::unique_ptr<server::CoreBackend> backend;
  std::unique_ptr<server::GrpcServer> grpc_server;
  std::unique_ptr<client::Client> client;
  std::vector<v1::Scan> queries;
  std::string log_name;
  int nodes = 0;
  std::string error;  // non-empty: setup failed
};

// The map of the even keyframes and the queries, made once.
struct MapAndQueries {
  core::GraphMap map;
  std::vector<v1::Scan> queries;
  std::string log_name;
  std::string error;
};

const MapAndQueries& TheMap() {
  static const MapAndQueries* made = [] {
    auto* m = new MapAndQueries;
    const std::string path = bench::IntelLogPath();
    m->log_name = std::filesystem::path(path).filename().string();
    absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
    if (!log.ok()) {
      m->error = log.status().ToString();
      return m;
    }
    const std::vector<const hw::LaserRecord*> lasers = log->RecordsOf<hw::LaserRecord>();
    if (lasers.empty()) {
      m->error = "no laser records in " + path;
      return m;
    }
    core::EngineOptions options =
        core::EngineOptionsForSensor(lasers.front()->scan.sensor(), core::EngineMode::kMapping);
    options.use_odometry = false;
    options.keep_raw_scans = true;
    absl::StatusOr<core::Engine> engine = core::Engine::Create(options);
    if (!engine.ok()) {
      m->error = engine.status().ToString();
      return m;
    }
    for (size_t k = 0; k < lasers.size(); k += 2) {
      absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(lasers[k]->scan, {});
      if (!segments.ok()) continue;
      absl::StatusOr<core::PoseEstimate> e = engine->Process(*segments, lasers[k]->scan);
      if (!e.ok()) {
        m->error = e.status().ToString();
        return m;
      }
    }
    m->map = std::move(*engine).ReleaseMap();
    for (size_t k = 1; k < lasers.size(); k += 6) {
      v1::Scan scan;
      server::ToProto(lasers[k]->scan, 0, &scan);
      m->queries.push_back(std::move(scan));
    }
    return m;
  }();
  return *made;
}

Service& TheService(int threads) {
  static Service* services[3] = {nullptr, nullptr, nullptr};
  const int slot = std::clamp(threads, 1, 2);
  if (services[slot] != nullptr) return *services[slot];
  auto* s = new Service;
  services[slot] = s;
  const MapAndQueries& made = TheMap();
  if (!made.error.empty()) {
    s->error = made.error;
    return *s;
  }
  std::string dir_template =
      (std::filesystem::temp_directory_path() / "panoloc_relocalize_bench_XXXXXX").string();
  if (mkdtemp(dir_template.data()) == nullptr) {
    s->error = "cannot create a temporary directory";
    return *s;
  }
  s->dir = dir_template;
  server::CoreBackendOptions backend_options;
  backend_options.db_path = (s->dir / "panoloc.db").string();
  backend_options.relocalization.matcher.num_threads = slot;
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(backend_options, nullptr);
  if (!backend.ok()) {
    s->error = backend.status().ToString();
    return *s;
  }
  s->backend = *std::move(backend);
  absl::StatusOr<storage::MapInfo> stored = s->backend->ImportMap(kMap, made.map);
  if (!stored.ok()) {
    s->error = stored.status().ToString();
    return *s;
  }
  s->nodes = stored->num_nodes;
  server::GrpcServerOptions grpc_options;
  grpc_options.listen_address = "127.0.0.1:0";
  absl::StatusOr<std::unique_ptr<server::GrpcServer>> grpc_server =
      server::GrpcServer::Start(grpc_options, s->backend.get(), nullptr);
  if (!grpc_server.ok()) {
    s->error = grpc_server.status().ToString();
    return *s;
  }
  s->grpc_server = *std::move(grpc_server);
  client::ClientOptions client_options;
  client_options.deadline = absl::Seconds(60);
  absl::StatusOr<std::unique_ptr<client::Client>> c =
      client::Client::Create(absl::StrCat("127.0.0.1:", s->grpc_server->port()), client_options);
  if (!c.ok()) {
    s->error = c.status().ToString();
    return *s;
  }
  s->client = *std::move(c);
  s->queries = made.queries;
  s->log_name = made.log_name;
  return *s;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const size_t rank =
      std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + rank, v.end());
  return v[rank];
}

void BM_RelocalizeVerified(benchmark::State& state) {
  Service& s = TheService(static_cast<int>(state.range(0)));
  if (!s.error.empty()) {
    state.SkipWithError(s.error.c_str());
    return;
  }
  std::vector<double> ms;
  int confident = 0, calls = 0;
  size_t next = 0;
  for (auto _ : state) {
    v1::RelocalizeRequest request;
    request.set_map_name(kMap);
    *request.mutable_scan() = s.queries[next];
    next = (next + 1) % s.queries.size();
    const auto start = std::chrono::steady_clock::now();
    absl::StatusOr<v1::RelocalizeResponse> r = s.client->Relocalize(request);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                     .count());
    if (!r.ok()) {
      state.SkipWithError(r.status().ToString().c_str());
      return;
    }
    ++calls;
    if (r->confident()) ++confident;
  }
  state.counters["p50_ms"] = Quantile(ms, 0.5);
  state.counters["p90_ms"] = Quantile(ms, 0.9);
  state.counters["confident_pct"] = calls > 0 ? 100.0 * confident / calls : 0.0;
  state.counters["nodes"] = s.nodes;
  state.SetLabel(s.log_name);
}
BENCHMARK(BM_RelocalizeVerified)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Iterations(60)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_LoadStoredMap(benchmark::State& state) {
  Service& s = TheService(1);
  if (!s.error.empty()) {
    state.SkipWithError(s.error.c_str());
    return;
  }
  for (auto _ : state) {
    absl::StatusOr<core::GraphMap> map = s.backend->LoadMap(kMap, /*raw_scans=*/true);
    if (!map.ok()) {
      state.SkipWithError(map.status().ToString().c_str());
      return;
    }
    benchmark::DoNotOptimize(map->num_nodes());
  }
  state.counters["nodes"] = s.nodes;
  state.SetLabel(s.log_name);
}
BENCHMARK(BM_LoadStoredMap)->Iterations(10)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

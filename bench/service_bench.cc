// Latency of the service from a scan's arrival at the pipeline to its pose being delivered to a
// client: the real CoreBackend (simulated PLRF in real time, segment extraction, engine, SQLite in
// a temporary directory) behind the real gRPC server on a loopback port, with 1 or 50
// subscribers of the client library on StreamPoses. Delivered latency = the client's absl::Now()
// at receipt - PoseUpdate.arrival (the same machine clock).
//
//   ./build/bench/service_bench
//
// One benchmark per (mirror rpm, subscribers, engine mode): 600 rpm = 10 scans/s, 2400 rpm = 40
// scans/s; the engine in CHAINED mode (one reference per scan) and in BEST_MATCH (the server's
// default, several references per scan). Each runs kWarmUp, then measures kMeasure of wall time
// (one iteration, manual time). Counters: p50_us, p99_us, max_us (over every pose every
// subscriber received in the window), fanout_p50_us and fanout_p99_us (the part of it after the
// pipeline published the pose: fan-out, gRPC, loopback), delivered (poses received per
// subscriber per second), dropped (poses lost to full subscriber queues in the window, all
// subscribers together), scans_per_s (the pipeline's rate in the window: when it is below the
// scanner's, the pipeline does not keep up and the latency is mostly processing time).
// Filter one: --benchmark_filter='rpm:2400/subscribers:50/best_match:0'.
//
// BM_GetStatusLatency: the latency of GetStatus (and of ListMaps, from the map store) as a
// client sees it over the loopback channel, one call every kStatusPeriod, with the engine idle
// (the server started but its pipeline not: no matching) and with the live simulated lab at
// 2400 rpm in BEST_MATCH (the pipeline always busy matching, as in issue 18 item 3, where
// GetStatus waited for the engine's lock: median 150 ms, p90 296 ms). Counters: p50_us, p99_us,
// max_us of GetStatus, list_maps_p50_us, list_maps_p99_us, calls, scans_per_s. Target (issue 18):
// p99 <= 5 ms at any engine load. --benchmark_filter=BM_GetStatusLatency.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/client.h"
#include "hw/platform.h"
#include "hw/scenario.h"
#include "hw/sim_scanner.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"

namespace panoloc {
namespace {

namespace v1 = panoloc::v1;

constexpr absl::Duration kWarmUp = absl::Seconds(1);
constexpr absl::Duration kMeasure = absl::Seconds(4);
constexpr double kSamplingRateHz = 50000.0;  // the PLRF's default (chapter 3)

absl::Time FromProto(const google::protobuf::Timestamp& t) {
  return absl::FromUnixSeconds(t.seconds()) + absl::Nanoseconds(t.nanos());
}

// The laboratory's PLRF standing at the zero position (7.2.1) and turning continuously.
absl::StatusOr<std::unique_ptr<hw::Scanner>> MakeScanner(double mirror_rpm) {
  absl::StatusOr<std::string> world = hw::BuiltinWorldText("laboratory");
  if (!world.ok()) return world.status();
  absl::StatusOr<hw::Scene> scene = hw::ParseWorld(*world);
  if (!scene.ok()) return scene.status();
  // No scan times: back-to-back revolutions at the mirror's rate.
  hw::Drive drive = hw::Drive::Standing(core::Pose2(2.0, 5.0, std::numbers::pi / 2), 3600.0, 0.0);
  hw::SimScannerOptions sim;
  sim.plrf.sampling_rate_hz = kSamplingRateHz;
  sim.plrf.mirror_speed_rpm = mirror_rpm;
  sim.real_time = true;
  sim.source = "service_bench";
  if (absl::Status s = hw::Validate(sim); !s.ok()) return s;
  return std::unique_ptr<hw::Scanner>(new hw::SimScanner(*std::move(scene), std::move(drive), sim));
}

// One subscriber: its own client (channel) and thread, recording the latency of every pose.
class Subscriber {
 public:
  explicit Subscriber(const std::string& address) {
    absl::StatusOr<std::unique_ptr<client::Client>> c = client::Client::Create(address);
    if (!c.ok()) {
      status_ = c.status();
      return;
    }
    client_ = *std::move(c);
    thread_ = std::thread([this] {
      status_ = client_->StreamPoses(absl::Hours(1), 0, [this](const v1::PoseUpdate& pose) {
        const absl::Time now = absl::Now();
        const absl::Time arrival = FromProto(pose.arrival());
        absl::MutexLock lock(&mu_);
        samples_.push_back(
            {arrival, now - arrival,
             absl::Seconds(pose.latency().seconds()) + absl::Nanoseconds(pose.latency().nanos()),
             pose.dropped_before()});
        return !stop_.load();
      });
    });
  }
  ~Subscriber() { Join(); }

  void Stop() { stop_ = true; }
  void Join() {
    if (thread_.joinable()) thread_.join();
  }
  absl::Status status() const { return status_; }

  // Latencies of the poses whose scans arrived in [from, to), and the drops reported with them.
  void Collect(absl::Time from, absl::Time to, std::vector<double>* latencies_us,
               std::vector<double>* transport_us, int64_t* dropped) {
    absl::MutexLock lock(&mu_);
    for (const Sample& s : samples_) {
      if (s.arrival >= from && s.arrival < to) {
        latencies_us->push_back(absl::ToDoubleMicroseconds(s.latency));
        transport_us->push_back(absl::ToDoubleMicroseconds(s.latency - s.publication));
        *dropped += s.dropped_before;
      }
    }
  }

 private:
  struct Sample {
    absl::Time arrival;
    absl::Duration latency;      // arrival -> receipt by this client
    absl::Duration publication;  // arrival -> publication by the pipeline (PoseUpdate.latency)
    int64_t dropped_before = 0;
  };
  std::unique_ptr<client::Client> client_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  absl::Status status_;
  absl::Mutex mu_;
  std::vector<Sample> samples_ ABSL_GUARDED_BY(mu_);
};

double Percentile(std::vector<double>& v, double p) {
  if (v.empty()) return 0.0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

void BM_ArrivalToDelivery(benchmark::State& state) {
  const double mirror_rpm = static_cast<double>(state.range(0));
  const int num_subscribers = static_cast<int>(state.range(1));
  const bool best_match = state.range(2) != 0;
  state.SetLabel(best_match ? "best-match" : "chained");

  std::string dir_template =
      (std::filesystem::temp_directory_path() / "panoloc_service_bench_XXXXXX").string();
  if (mkdtemp(dir_template.data()) == nullptr) {
    state.SkipWithError("cannot create a temporary directory");
    return;
  }
  const std::filesystem::path dir(dir_template);

  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner = MakeScanner(mirror_rpm);
  if (!scanner.ok()) {
    state.SkipWithError(std::string(scanner.status().message()).c_str());
    return;
  }
  server::CoreBackendOptions options;
  options.db_path = (dir / "panoloc.db").string();
  options.engine.mode = best_match ? core::EngineMode::kBestMatch : core::EngineMode::kChained;
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(options, *std::move(scanner));
  if (!backend.ok()) {
    state.SkipWithError(std::string(backend.status().message()).c_str());
    return;
  }
  server::GrpcServerOptions grpc_options;
  grpc_options.listen_address = "127.0.0.1:0";
  absl::StatusOr<std::unique_ptr<server::GrpcServer>> grpc_server =
      server::GrpcServer::Start(grpc_options, backend->get());
  if (!grpc_server.ok()) {
    state.SkipWithError(std::string(grpc_server.status().message()).c_str());
    return;
  }
  const std::string address = absl::StrCat("127.0.0.1:", (*grpc_server)->port());

  std::vector<std::unique_ptr<Subscriber>> subscribers;
  for (int i = 0; i < num_subscribers; ++i) {
    subscribers.push_back(std::make_unique<Subscriber>(address));
  }
  const absl::Time subscribe_deadline = absl::Now() + absl::Seconds(10);
  while ((*backend)->poses().num_subscribers() < num_subscribers &&
         absl::Now() < subscribe_deadline) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  bool ok = (*backend)->poses().num_subscribers() == num_subscribers;
  if (ok && !(*backend)->Start().ok()) ok = false;

  absl::Time from, to;
  int64_t scans_before = 0, scans_after = 0;
  for (auto _ : state) {
    if (!ok) break;
    absl::SleepFor(kWarmUp);
    from = absl::Now();
    scans_before = (*backend)->GetStatus().scans_processed;
    absl::SleepFor(kMeasure);
    to = absl::Now();
    scans_after = (*backend)->GetStatus().scans_processed;
    state.SetIterationTime(absl::ToDoubleSeconds(to - from));
  }
  // Give the last poses of the window time to arrive, then end the streams.
  absl::SleepFor(absl::Milliseconds(200));
  for (auto& s : subscribers) s->Stop();
  (*grpc_server)->Shutdown();
  (*backend)->Stop();
  std::vector<double> latencies_us, transport_us;
  int64_t dropped = 0;
  for (auto& s : subscribers) {
    s->Join();
    if (!s->status().ok()) ok = false;
    s->Collect(from, to, &latencies_us, &transport_us, &dropped);
  }
  subscribers.clear();
  grpc_server->reset();
  backend->reset();
  std::filesystem::remove_all(dir);
  if (!ok) {
    state.SkipWithError(
        "subscribers did not connect, the pipeline did not start, or a stream "
        "failed");
    return;
  }

  const double window_s = absl::ToDoubleSeconds(to - from);
  const double delivered = static_cast<double>(latencies_us.size());
  state.counters["p50_us"] = Percentile(latencies_us, 0.50);
  state.counters["p99_us"] = Percentile(latencies_us, 0.99);
  state.counters["max_us"] = Percentile(latencies_us, 1.0);
  state.counters["fanout_p50_us"] = Percentile(transport_us, 0.50);
  state.counters["fanout_p99_us"] = Percentile(transport_us, 0.99);
  state.counters["delivered"] = delivered / num_subscribers / window_s;
  state.counters["dropped"] = static_cast<double>(dropped);
  state.counters["scans_per_s"] = static_cast<double>(scans_after - scans_before) / window_s;
}

BENCHMARK(BM_ArrivalToDelivery)
    ->ArgNames({"rpm", "subscribers", "best_match"})
    ->ArgsProduct({{600, 2400}, {1, 50}, {0, 1}})
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

constexpr absl::Duration kStatusPeriod = absl::Milliseconds(2);

void BM_GetStatusLatency(benchmark::State& state) {
  const bool busy = state.range(0) != 0;
  state.SetLabel(busy ? "best-match at 2400 rpm" : "idle");
  std::string dir_template =
      (std::filesystem::temp_directory_path() / "panoloc_service_bench_XXXXXX").string();
  if (mkdtemp(dir_template.data()) == nullptr) {
    state.SkipWithError("cannot create a temporary directory");
    return;
  }
  const std::filesystem::path dir(dir_template);
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner = MakeScanner(2400.0);
  if (!scanner.ok()) {
    state.SkipWithError(std::string(scanner.status().message()).c_str());
    return;
  }
  server::CoreBackendOptions options;
  options.db_path = (dir / "panoloc.db").string();
  options.engine.mode = core::EngineMode::kBestMatch;
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(options, *std::move(scanner));
  if (!backend.ok()) {
    state.SkipWithError(std::string(backend.status().message()).c_str());
    return;
  }
  server::GrpcServerOptions grpc_options;
  grpc_options.listen_address = "127.0.0.1:0";
  absl::StatusOr<std::unique_ptr<server::GrpcServer>> grpc_server =
      server::GrpcServer::Start(grpc_options, backend->get());
  if (!grpc_server.ok()) {
    state.SkipWithError(std::string(grpc_server.status().message()).c_str());
    return;
  }
  absl::StatusOr<std::unique_ptr<client::Client>> client =
      client::Client::Create(absl::StrCat("127.0.0.1:", (*grpc_server)->port()));
  bool ok = client.ok() && (*client)->CreateMap("bench").ok();
  if (ok && busy) ok = (*backend)->Start().ok();

  std::vector<double> status_us, list_maps_us;
  int64_t scans_before = 0, scans_after = 0;
  absl::Time from, to;
  for (auto _ : state) {
    if (!ok) break;
    // Warm-up: the connection, and in the busy case a pipeline that is matching.
    absl::SleepFor(kWarmUp);
    for (int i = 0; i < 10 && ok; ++i) ok = (*client)->GetStatus().ok();
    from = absl::Now();
    scans_before = (*backend)->GetStatus().scans_processed;
    for (int64_t k = 0; ok && absl::Now() - from < kMeasure; ++k) {
      const absl::Time t0 = absl::Now();
      ok = (*client)->GetStatus().ok();
      const absl::Time t1 = absl::Now();
      status_us.push_back(absl::ToDoubleMicroseconds(t1 - t0));
      if (k % 10 == 0) {
        ok = ok && (*client)->ListMaps().ok();
        list_maps_us.push_back(absl::ToDoubleMicroseconds(absl::Now() - t1));
      }
      absl::SleepFor(kStatusPeriod);
    }
    to = absl::Now();
    scans_after = (*backend)->GetStatus().scans_processed;
    state.SetIterationTime(absl::ToDoubleSeconds(to - from));
  }
  (*grpc_server)->Shutdown();
  (*backend)->Stop();
  client->reset();
  grpc_server->reset();
  backend->reset();
  std::filesystem::remove_all(dir);
  if (!ok) {
    state.SkipWithError("the server did not start or a call failed");
    return;
  }
  state.counters["calls"] = static_cast<double>(status_us.size());
  state.counters["p50_us"] = Percentile(status_us, 0.50);
  state.counters["p99_us"] = Percentile(status_us, 0.99);
  state.counters["max_us"] = Percentile(status_us, 1.0);
  state.counters["list_maps_p50_us"] = Percentile(list_maps_us, 0.50);
  state.counters["list_maps_p99_us"] = Percentile(list_maps_us, 0.99);
  state.counters["scans_per_s"] =
      static_cast<double>(scans_after - scans_before) / absl::ToDoubleSeconds(to - from);
}

BENCHMARK(BM_GetStatusLatency)
    ->ArgNames({"busy"})
    ->Args({0})
    ->Args({1})
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace panoloc

BENCHMARK_MAIN();

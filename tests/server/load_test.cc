// The bounded load test of the service (issue 6, item 7): for 30 s, 50 concurrent pose
// subscribers of the client library (45 fast, 5 deliberately slow) and 4 batch jobs in flight all
// the time, against the real CoreBackend (simulated PLRF paced in real time, segment extraction,
// engine, SQLite), the real BatchRunner on the same SQLite file and the real gRPC server on a
// loopback port. Passes when no RPC fails, every batch job that finished is DONE with all its
// results streamed in order, the pipeline kept the scanner's rate, and the fast subscribers got
// (almost) every pose while the slow ones were dropped for. Also run under AddressSanitizer in CI
// (build-asan), which checks that nothing leaks.
//
// The scanner: the laboratory's PLRF standing at the zero position (7.2.1) and turning
// continuously at 600 rpm, i.e. one revolution (scan) every 100 ms, 10 scans/s, for as long as
// the test runs. The built-in scenario sim:lab_standing would be the natural choice but it has
// 40 scans at its scheduled 0.5 s dwell, about 20 s at 2 scans/s, and then ends: too short and
// too slow for a 30 s test, so the drive is built here the way bench/service_bench.cc builds it.
// The mode: CHAINED (one reference per scan). Measured per-scan cost of the pipeline (scan
// arrival -> pose published, PoseUpdate.latency) under this load: about 10-16 ms in Release, a
// tenth of the 100 ms period; BEST_MATCH costs about 10x more (bench/service_bench.cc). Under
// ASan see kMirrorRpm below.

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <memory>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "hw/platform.h"
#include "hw/scenario.h"
#include "hw/sim_scanner.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;

constexpr absl::Duration kRun = absl::Seconds(30);
#if defined(__SANITIZE_ADDRESS__)
// Under ASan+UBSan the pipeline (rendering, extraction, engine) is several times slower: measured
// there at 600 rpm / 50 kHz, it kept only 5 of the 10 scans/s (about 200 ms per scan on the shared
// 2-core machine). So the sanitizer build turns the mirror at 300 rpm (5 scans/s) with a quarter
// of the sampling rate (2500 samples per revolution instead of 5000): about half the cost per scan
// in twice the period.
constexpr double kMirrorRpm = 300.0;
constexpr double kSamplingRateHz = 12500.0;
#else
constexpr double kMirrorRpm = 600.0;         // 10 revolutions (scans) per second
constexpr double kSamplingRateHz = 50000.0;  // the PLRF's default (chapter 3)
#endif
constexpr double kScannerRateHz = kMirrorRpm / 60.0;
constexpr int kFastSubscribers = 45;
constexpr int kSlowSubscribers = 5;
constexpr int kBatchJobsInFlight = 4;
// Fast subscribers read as fast as they can, with a queue of 6.4 s of poses so that a subscriber
// thread that is not scheduled for a while on a loaded machine still loses nothing.
constexpr int kFastQueue = 64;
// Slow subscribers take 250 ms per pose (2.5 scan periods) with a queue of 2: the server must
// drop for them. Their channels advertise a small HTTP/2 window so that the transport does not
// hide the backlog in its own buffers for the length of the test.
constexpr int kSlowQueue = 2;
constexpr absl::Duration kSlowPerPose = absl::Milliseconds(250);
constexpr int kSlowWindowBytes = 1024;
// The pipeline must process at least this share of the scans the scanner's rate implies over the
// measured window. The simulated scanner paces scans against an absolute schedule, so a pipeline
// that is briefly delayed (a descheduled thread, a slow commit) catches up afterwards; only a
// pipeline whose average cost exceeds the 100 ms period loses ground for good. 10 % of the window
// is 3 s of backlog at the very end, far more than a scheduler hiccup on a loaded 2-core CI
// machine, while a pipeline that cannot keep up (e.g. BEST_MATCH under ASan) falls well below.
constexpr double kMinShareOfScannerRate = 0.90;
// A fast subscriber receives at least this share of the poses published while it was
// subscribed (measured: all of them).
constexpr double kMinFastShare = 0.98;

// A job of the excerpt (60 scans) takes well under a second, even under ASan; the deadline of
// following one only bounds a hang.
constexpr absl::Duration kJobDeadline = absl::Seconds(120);

const std::string kExcerpt = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";

std::string TempDb() {
  const std::string path = ::testing::TempDir() + "/panoloc_load_test.db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in) << path;
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// The laboratory's PLRF at the zero position (7.2.1), back-to-back revolutions for an hour.
std::unique_ptr<hw::Scanner> MakeStandingScanner() {
  absl::StatusOr<std::string> world = hw::BuiltinWorldText("laboratory");
  EXPECT_TRUE(world.ok()) << world.status();
  absl::StatusOr<hw::Scene> scene = hw::ParseWorld(*world);
  EXPECT_TRUE(scene.ok()) << scene.status();
  if (!scene.ok()) return nullptr;
  hw::Drive drive = hw::Drive::Standing(core::Pose2(2.0, 5.0, std::numbers::pi / 2), 3600.0, 0.0);
  hw::SimScannerOptions sim;
  sim.plrf.sampling_rate_hz = kSamplingRateHz;
  sim.plrf.mirror_speed_rpm = kMirrorRpm;
  sim.real_time = true;
  sim.simulate_people = false;  // rendering the walking people doubles the scanner's cost
  sim.source = "load_test";
  EXPECT_TRUE(hw::Validate(sim).ok());
  return std::make_unique<hw::SimScanner>(*std::move(scene), std::move(drive), sim);
}

// One pose subscriber on its own client and thread.
class Subscriber {
 public:
  Subscriber(std::unique_ptr<client::Client> client, int queue_size, absl::Duration per_pose)
      : client_(std::move(client)) {
    thread_ = std::thread([this, queue_size, per_pose] {
      status_ = client_->StreamPoses(kRun + absl::Seconds(60), queue_size,
                                     [this, per_pose](const v1::PoseUpdate& pose) {
                                       Record(pose);
                                       if (per_pose > absl::ZeroDuration())
                                         absl::SleepFor(per_pose);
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

  int64_t received() const { return received_; }
  int64_t dropped() const { return dropped_; }
  int64_t first() const { return first_; }
  int64_t last() const { return last_; }
  bool in_order() const { return in_order_; }
  // Poses published while subscribed, from the first one received to the last one.
  int64_t span() const { return received_ == 0 ? 0 : last_ - first_ + 1; }
  absl::Duration max_latency() const { return max_latency_; }
  absl::Duration total_latency() const { return total_latency_; }

 private:
  void Record(const v1::PoseUpdate& pose) {
    const int64_t seq = pose.scan_sequence();
    if (received_ == 0) {
      first_ = seq;
    } else if (seq <= last_) {
      in_order_ = false;
    }
    last_ = seq;
    ++received_;
    if (received_ > 1) dropped_ += pose.dropped_before();  // drops before the first are not ours
    const absl::Duration latency =
        absl::Seconds(pose.latency().seconds()) + absl::Nanoseconds(pose.latency().nanos());
    max_latency_ = std::max(max_latency_, latency);
    total_latency_ += latency;
  }

  std::unique_ptr<client::Client> client_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  absl::Status status_;
  // Written by the stream thread only, read after Join.
  int64_t received_ = 0;
  int64_t dropped_ = 0;
  int64_t first_ = -1;
  int64_t last_ = -1;
  bool in_order_ = true;
  absl::Duration max_latency_;
  absl::Duration total_latency_;
};

// Figures of the batch side, all drivers together.
struct BatchFigures {
  absl::Mutex mu;
  int64_t submitted ABSL_GUARDED_BY(mu) = 0;
  int64_t completed ABSL_GUARDED_BY(mu) = 0;
  absl::Time last_done ABSL_GUARDED_BY(mu);
  int64_t scans_completed ABSL_GUARDED_BY(mu) = 0;
};

// Keeps one batch job in flight until `end`: submits the excerpt, follows its results to the end
// and checks them, submits the next. Modes cycle through MAPPING (into a map of its own, saved
// when the job is done), BEST_MATCH and CHAINED. The job in flight at `end` is followed to its
// end too, so that every job submitted is checked.
void DriveBatchJobs(client::Client& client, int driver, const std::string& log_bytes,
                    absl::Time end, BatchFigures& figures) {
  constexpr v1::Mode kModes[] = {v1::MODE_MAPPING, v1::MODE_BEST_MATCH, v1::MODE_CHAINED};
  for (int k = 0; absl::Now() < end; ++k) {
    v1::JobHeader header;
    header.set_mode(kModes[(driver + k) % 3]);
    if (header.mode() == v1::MODE_MAPPING) {
      header.set_map_name(absl::StrCat("load-", driver, "-", k));
    }
    absl::StatusOr<v1::Job> job = client.SubmitLog(header, log_bytes, absl::Seconds(60));
    ASSERT_TRUE(job.ok()) << job.status();
    {
      absl::MutexLock lock(&figures.mu);
      ++figures.submitted;
    }
    std::vector<int64_t> sequences;
    const absl::Status streamed =
        client.StreamResults(job->id(), 0, kJobDeadline, [&](const v1::PoseUpdate& p) {
          sequences.push_back(p.scan_sequence());
          return true;
        });
    ASSERT_TRUE(streamed.ok()) << "job " << job->id() << ": " << streamed;
    absl::StatusOr<v1::Job> done = client.GetJob(job->id());
    ASSERT_TRUE(done.ok()) << done.status();
    ASSERT_EQ(done->state(), v1::JOB_STATE_DONE) << done->DebugString();
    // Every result, in order, exactly once.
    ASSERT_EQ(static_cast<int64_t>(sequences.size()), done->scans_total()) << done->DebugString();
    for (size_t i = 0; i < sequences.size(); ++i) {
      ASSERT_EQ(sequences[i], static_cast<int64_t>(i)) << "job " << job->id();
    }
    EXPECT_EQ(done->scans_done(), done->scans_total());
    absl::MutexLock lock(&figures.mu);
    ++figures.completed;
    figures.scans_completed += static_cast<int64_t>(sequences.size());
    figures.last_done = absl::Now();
  }
}

TEST(LoadTest, FiftySubscribersAndFourBatchJobsKeepTheScannerRateFor30Seconds) {
  const std::string db = TempDb();
  CoreBackendOptions backend_options;
  backend_options.db_path = db;
  backend_options.engine.mode = core::EngineMode::kChained;
  std::unique_ptr<hw::Scanner> scanner = MakeStandingScanner();
  ASSERT_NE(scanner, nullptr);
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend =
      CoreBackend::Create(backend_options, std::move(scanner));
  ASSERT_TRUE(backend.ok()) << backend.status();

  BatchRunnerOptions runner_options;
  runner_options.db_path = db;
  // Two workers: two of the four jobs in flight run while two wait in the queue. Four workers on
  // the 2-core machine left the pipeline thread a fifth of the CPU under ASan, not enough.
  runner_options.num_workers = 2;
  runner_options.idle_poll = absl::Milliseconds(100);
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(runner_options);
  ASSERT_TRUE(runner.ok()) << runner.status();
  (*runner)->Start();

  const std::string log_bytes = ReadBytes(kExcerpt);
  TestServer server(backend->get(), {}, {}, runner->get());
  ASSERT_NE(server.client, nullptr);
  const std::string address = absl::StrCat("127.0.0.1:", server.server->port());

  std::vector<std::unique_ptr<Subscriber>> fast;
  std::vector<std::unique_ptr<Subscriber>> slow;
  BatchFigures batch;
  std::vector<std::thread> drivers;
  bool ran_to_the_end = false;
  // Ends everything in order, also when an assertion returns early (then the server is shut down
  // first, which ends every stream at once).
  absl::Cleanup tear_down = [&] {
    if (!ran_to_the_end) server.server->Shutdown();
    for (std::thread& t : drivers) t.join();
    for (auto& s : fast) s->Stop();
    for (auto& s : slow) s->Stop();
    for (auto& s : fast) s->Join();
    for (auto& s : slow) s->Join();
    server.server->Shutdown();
    (*backend)->Stop();
    (*runner)->Stop();
  };
  for (int i = 0; i < kFastSubscribers; ++i) {
    absl::StatusOr<std::unique_ptr<client::Client>> c = client::Client::Create(address);
    ASSERT_TRUE(c.ok()) << c.status();
    fast.push_back(std::make_unique<Subscriber>(*std::move(c), kFastQueue, absl::ZeroDuration()));
  }
  for (int i = 0; i < kSlowSubscribers; ++i) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, kSlowWindowBytes);
    args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection of its own
    client::ClientOptions options;
    auto c = std::make_unique<client::Client>(
        grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args), options);
    slow.push_back(std::make_unique<Subscriber>(std::move(c), kSlowQueue, kSlowPerPose));
  }
  const int subscribers = kFastSubscribers + kSlowSubscribers;
  for (int i = 0; i < 1000 && (*backend)->poses().num_subscribers() < subscribers; ++i) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  ASSERT_EQ((*backend)->poses().num_subscribers(), subscribers);

  ASSERT_TRUE((*backend)->Start().ok());
  const absl::Time start = absl::Now();
  const absl::Time end = start + kRun;
  for (int d = 0; d < kBatchJobsInFlight; ++d) {
    drivers.emplace_back([&, d, end] { DriveBatchJobs(*server.client, d, log_bytes, end, batch); });
  }

  // The pipeline's rate over the run, measured from its first scan (the first scan takes one
  // revolution to arrive).
  absl::StatusOr<v1::GetStatusResponse> before;
  absl::Time from;
  for (int i = 0; i < 500; ++i) {
    before = server.client->GetStatus();
    ASSERT_TRUE(before.ok()) << before.status();
    from = absl::Now();
    if (before->scans_processed() > 0) break;
    absl::SleepFor(absl::Milliseconds(10));
  }
  ASSERT_GT(before->scans_processed(), 0);
  absl::SleepFor(end - absl::Now());
  absl::StatusOr<v1::GetStatusResponse> after = server.client->GetStatus();
  const absl::Time to = absl::Now();
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_TRUE(after->serving());
  ran_to_the_end = true;
  std::move(tear_down).Invoke();

  // The pipeline kept the scanner's rate.
  const double window_s = absl::ToDoubleSeconds(to - from);
  const int64_t processed = after->scans_processed() - before->scans_processed();
  const double scans_per_s = static_cast<double>(processed) / window_s;
  EXPECT_GE(static_cast<double>(processed), kMinShareOfScannerRate * kScannerRateHz * window_s)
      << processed << " scans in " << window_s << " s";

  // Fast subscribers: every stream ended OK, in order, with (almost) every pose.
  int64_t fast_min = -1, fast_max = 0, fast_dropped = 0;
  absl::Duration max_latency, total_latency;
  int64_t latency_samples = 0;
  for (size_t i = 0; i < fast.size(); ++i) {
    const Subscriber& s = *fast[i];
    EXPECT_TRUE(s.status().ok()) << "fast subscriber " << i << ": " << s.status();
    EXPECT_TRUE(s.in_order()) << "fast subscriber " << i;
    EXPECT_GE(static_cast<double>(s.received()), kMinFastShare * static_cast<double>(s.span()))
        << "fast subscriber " << i << ": " << s.received() << " of " << s.span() << " poses";
    // Each saw the pipeline's poses up to (about) the end, i.e. it was never held back.
    EXPECT_GE(static_cast<double>(s.span()),
              kMinShareOfScannerRate * static_cast<double>(processed))
        << "fast subscriber " << i;
    fast_min = fast_min < 0 ? s.received() : std::min(fast_min, s.received());
    fast_max = std::max(fast_max, s.received());
    fast_dropped += s.dropped();
    max_latency = std::max(max_latency, s.max_latency());
    total_latency += s.total_latency();
    latency_samples += s.received();
  }
  // Slow subscribers: their streams ended OK too, and the server dropped for them.
  std::string slow_figures;
  int64_t slow_dropped = 0;
  for (size_t i = 0; i < slow.size(); ++i) {
    const Subscriber& s = *slow[i];
    EXPECT_TRUE(s.status().ok()) << "slow subscriber " << i << ": " << s.status();
    EXPECT_TRUE(s.in_order()) << "slow subscriber " << i;
    EXPECT_GT(s.received(), 0) << "slow subscriber " << i;
    slow_dropped += s.dropped();
    absl::StrAppend(&slow_figures, i == 0 ? "" : ", ", s.received(), " (", s.dropped(),
                    " dropped)");
  }
  EXPECT_GT(slow_dropped, 0) << "the slow subscribers were never dropped for";

  absl::MutexLock lock(&batch.mu);
  EXPECT_GT(batch.completed, 0);
  EXPECT_EQ(batch.completed, batch.submitted);
  std::printf(
      "load: %.2f scans/s kept of the scanner's %.1f (%lld scans in %.1f s); pipeline latency "
      "mean %.1f ms, max %.1f ms\n"
      "load: %d fast subscribers received %lld..%lld poses each, %lld dropped in all\n"
      "load: %d slow subscribers received %s\n"
      "load: batch jobs %lld submitted, %lld completed; %.1f batch scans/s\n",
      scans_per_s, kScannerRateHz, static_cast<long long>(processed), window_s,
      latency_samples == 0
          ? 0.0
          : absl::ToDoubleMilliseconds(total_latency) / static_cast<double>(latency_samples),
      absl::ToDoubleMilliseconds(max_latency), kFastSubscribers, static_cast<long long>(fast_min),
      static_cast<long long>(fast_max), static_cast<long long>(fast_dropped), kSlowSubscribers,
      slow_figures.c_str(), static_cast<long long>(batch.submitted),
      static_cast<long long>(batch.completed),
      static_cast<double>(batch.scans_completed) / absl::ToDoubleSeconds(batch.last_done - start));
}

}  // namespace
}  // namespace panoloc::server

// BatchService end to end: the real BatchRunner (SQLite in a temporary file, worker threads, the
// real engine) behind the real gRPC server on a loopback port, driven by the client library, on
// the real Radish Intel excerpt in tests/data.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <thread>
#include <variant>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "hw/carmen_log.h"
#include "server/batch_runner.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

const std::string kExcerpt = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = ::testing::TempDir() + "/panoloc_batch_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in) << path;
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::vector<double> LogStamps() {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(kExcerpt);
  EXPECT_TRUE(log.ok()) << log.status();
  std::vector<double> stamps;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    stamps.push_back(laser->scan.stamp_s());
  }
  return stamps;
}

// The excerpt's laser and odometry records `copies` times, each copy later than the one before
// by the excerpt's span and a second, as a plain CARMEN log: a job long enough that a test can
// act on it while it runs (the excerpt alone takes a few tens of milliseconds in BEST_MATCH).
constexpr int kLongLogCopies = 20;
constexpr int kLongLogScans = 60 * kLongLogCopies;
std::string LongLogBytes() {
  absl::StatusOr<hw::CarmenLog> excerpt = hw::ReadCarmenLog(kExcerpt);
  EXPECT_TRUE(excerpt.ok()) << excerpt.status();
  if (!excerpt.ok()) return "";
  const std::vector<double> stamps = LogStamps();
  const double period = stamps.back() - stamps.front() + 1.0;
  hw::CarmenLog log;
  for (int copy = 0; copy < kLongLogCopies; ++copy) {
    const double shift = copy * period;
    for (const hw::CarmenRecord& record : excerpt->records) {
      if (const auto* laser = std::get_if<hw::LaserRecord>(&record)) {
        hw::LaserRecord moved = *laser;
        moved.timestamp_s += shift;
        moved.logger_timestamp_s += shift;
        log.records.push_back(moved);
      } else if (const auto* odom = std::get_if<hw::OdometryRecord>(&record)) {
        hw::OdometryRecord moved = *odom;
        moved.timestamp_s += shift;
        moved.logger_timestamp_s += shift;
        log.records.push_back(moved);
      }
    }
  }
  absl::StatusOr<std::string> text = hw::FormatCarmenLog(log);
  EXPECT_TRUE(text.ok()) << text.status();
  return text.ok() ? *text : "";
}

std::unique_ptr<BatchRunner> MakeRunner(const std::string& db, int scans_per_commit = 32) {
  BatchRunnerOptions options;
  options.db_path = db;
  options.num_workers = 1;
  options.scans_per_commit = scans_per_commit;
  options.idle_poll = absl::Milliseconds(50);
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(options);
  EXPECT_TRUE(runner.ok()) << runner.status();
  return runner.ok() ? std::move(*runner) : nullptr;
}

std::unique_ptr<CoreBackend> MakeBackend(const std::string& db) {
  CoreBackendOptions options;
  options.db_path = db;
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
  EXPECT_TRUE(backend.ok()) << backend.status();
  return backend.ok() ? std::move(*backend) : nullptr;
}

v1::JobHeader Header(v1::Mode mode, const std::string& map = "") {
  v1::JobHeader header;
  header.set_mode(mode);
  header.set_map_name(map);
  return header;
}

double Stamp(const google::protobuf::Timestamp& t) { return t.seconds() + 1e-9 * t.nanos(); }

// Every result of a job, following it until it ends.
absl::StatusOr<std::vector<v1::PoseUpdate>> AllResults(client::Client& client, int64_t id) {
  std::vector<v1::PoseUpdate> results;
  absl::Status s = client.StreamResults(id, 0, absl::Seconds(120), [&](const v1::PoseUpdate& p) {
    results.push_back(p);
    return true;
  });
  if (!s.ok()) return s;
  return results;
}

TEST(BatchEndToEndTest, MapsALogThenLocalizesItAgainstTheStoredMap) {
  const std::string db = TempDb();
  std::unique_ptr<CoreBackend> backend = MakeBackend(db);
  std::unique_ptr<BatchRunner> runner = MakeRunner(db);
  ASSERT_NE(backend, nullptr);
  ASSERT_NE(runner, nullptr);
  runner->Start();
  TestServer server(backend.get(), {}, {}, runner.get());
  ASSERT_NE(server.client, nullptr);
  const std::vector<double> stamps = LogStamps();
  ASSERT_EQ(stamps.size(), 60u);

  absl::StatusOr<v1::Job> mapping =
      server.client->SubmitLog(Header(v1::MODE_MAPPING, "intel"), ReadBytes(kExcerpt),
                               absl::Seconds(30));
  ASSERT_TRUE(mapping.ok()) << mapping.status();
  EXPECT_EQ(mapping->scans_total(), 60);
  EXPECT_TRUE(mapping->state() == v1::JOB_STATE_QUEUED ||
              mapping->state() == v1::JOB_STATE_RUNNING);
  absl::StatusOr<std::vector<v1::PoseUpdate>> mapped = AllResults(*server.client, mapping->id());
  ASSERT_TRUE(mapped.ok()) << mapped.status();
  ASSERT_EQ(mapped->size(), 60u);
  for (int i = 0; i < 60; ++i) {
    EXPECT_EQ((*mapped)[i].scan_sequence(), i);
    EXPECT_NEAR(Stamp((*mapped)[i].scan_stamp()), stamps[i], 1e-6);  // the log's own stamps
    EXPECT_EQ((*mapped)[i].mode(), v1::MODE_MAPPING);
  }
  absl::StatusOr<v1::Job> done = server.client->GetJob(mapping->id());
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state(), v1::JOB_STATE_DONE);
  EXPECT_EQ(done->scans_done(), 60);
  EXPECT_EQ(done->complete() + done->partial() + done->lost(), 60);
  EXPECT_TRUE(done->has_finished());
  // The job's map was saved under its name.
  absl::StatusOr<v1::MapInfo> map = server.client->GetMap("intel");
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_GT(map->num_nodes(), 2);

  // The same scans against the stored map: each is recognized where mapping put it.
  absl::StatusOr<v1::Job> localizing =
      server.client->SubmitLog(Header(v1::MODE_LOCALIZE_ONLY, "intel"), ReadBytes(kExcerpt),
                               absl::Seconds(30));
  ASSERT_TRUE(localizing.ok()) << localizing.status();
  absl::StatusOr<std::vector<v1::PoseUpdate>> localized =
      AllResults(*server.client, localizing->id());
  ASSERT_TRUE(localized.ok()) << localized.status();
  ASSERT_EQ(localized->size(), 60u);
  int located = 0;
  int agreeing = 0;
  for (int i = 0; i < 60; ++i) {
    const v1::PoseUpdate& a = (*mapped)[i];
    const v1::PoseUpdate& b = (*localized)[i];
    if (b.status() == v1::POSE_STATUS_LOST) continue;
    ++located;
    if (a.status() != v1::POSE_STATUS_LOST && a.frame() == b.frame() &&
        std::hypot(a.pose().x_m() - b.pose().x_m(), a.pose().y_m() - b.pose().y_m()) < 0.05) {
      ++agreeing;
    }
  }
  std::printf("batch: mapping %lld complete / %lld partial / %lld lost, %lld nodes; localize-only "
              "located %d, agreeing with mapping within 5 cm %d\n",
              static_cast<long long>(done->complete()), static_cast<long long>(done->partial()),
              static_cast<long long>(done->lost()), static_cast<long long>(map->num_nodes()),
              located, agreeing);
  // Measured 48 and 46 of 60 with the 180 degree preset (core::EngineOptionsForSensor); the
  // bounds leave a margin of about 10 % for changes of the matcher's tie-breaking.
  EXPECT_GE(located, 44);
  EXPECT_GE(agreeing, 42);
  EXPECT_GE(done->complete() + done->partial(), 50);  // measured 54
  // LOCALIZE_ONLY never changes the map.
  EXPECT_EQ(server.client->GetMap("intel")->num_nodes(), map->num_nodes());

  absl::StatusOr<std::vector<v1::Job>> jobs = server.client->ListJobs();
  ASSERT_TRUE(jobs.ok());
  ASSERT_EQ(jobs->size(), 2u);
  EXPECT_EQ((*jobs)[0].id(), mapping->id());
  // Results can be read again, from any sequence number.
  std::vector<int64_t> tail;
  ASSERT_TRUE(server.client
                  ->StreamResults(mapping->id(), 57, absl::Seconds(10),
                                  [&](const v1::PoseUpdate& p) {
                                    tail.push_back(p.scan_sequence());
                                    return true;
                                  })
                  .ok());
  EXPECT_EQ(tail, (std::vector<int64_t>{57, 58, 59}));
}

TEST(BatchEndToEndTest, JobSurvivesAServerRestartWithCompleteOrderedResults) {
  const std::string db = TempDb();
  int64_t id = -1;
  {
    std::unique_ptr<CoreBackend> backend = MakeBackend(db);
    std::unique_ptr<BatchRunner> runner = MakeRunner(db, /*scans_per_commit=*/1);
    runner->Start();
    TestServer server(backend.get(), {}, {}, runner.get());
    absl::StatusOr<v1::Job> job = server.client->SubmitLog(Header(v1::MODE_BEST_MATCH),
                                                           LongLogBytes(), absl::Seconds(30));
    ASSERT_TRUE(job.ok()) << job.status();
    id = job->id();
    // Stop while the job is running, part-way through.
    for (int i = 0; i < 2000; ++i) {
      absl::StatusOr<v1::Job> now = server.client->GetJob(id);
      ASSERT_TRUE(now.ok());
      if (now->scans_done() >= 3) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    server.server->Shutdown();
    runner->Stop();
    absl::StatusOr<storage::JobInfo> left = runner->Get(id);
    ASSERT_TRUE(left.ok());
    ASSERT_EQ(left->state, storage::JobState::kRunning) << "the job ended before the restart";
    EXPECT_LT(left->scans_done, kLongLogScans);
  }
  // A new server on the same file picks the job up again from its first scan.
  std::unique_ptr<CoreBackend> backend = MakeBackend(db);
  std::unique_ptr<BatchRunner> runner = MakeRunner(db);
  runner->Start();
  TestServer server(backend.get(), {}, {}, runner.get());
  absl::StatusOr<std::vector<v1::PoseUpdate>> results = AllResults(*server.client, id);
  ASSERT_TRUE(results.ok()) << results.status();
  ASSERT_EQ(results->size(), static_cast<size_t>(kLongLogScans));
  for (int i = 0; i < kLongLogScans; ++i) EXPECT_EQ((*results)[i].scan_sequence(), i);
  absl::StatusOr<v1::Job> job = server.client->GetJob(id);
  EXPECT_EQ(job->state(), v1::JOB_STATE_DONE);
  EXPECT_EQ(job->scans_done(), kLongLogScans);
}

TEST(BatchEndToEndTest, CancelStopsARunningJob) {
  const std::string db = TempDb();
  std::unique_ptr<CoreBackend> backend = MakeBackend(db);
  std::unique_ptr<BatchRunner> runner = MakeRunner(db, /*scans_per_commit=*/1);
  runner->Start();
  TestServer server(backend.get(), {}, {}, runner.get());
  absl::StatusOr<v1::Job> job = server.client->SubmitLog(Header(v1::MODE_BEST_MATCH),
                                                         LongLogBytes(), absl::Seconds(30));
  ASSERT_TRUE(job.ok()) << job.status();
  absl::StatusOr<v1::Job> cancelled = server.client->CancelJob(job->id());
  ASSERT_TRUE(cancelled.ok()) << cancelled.status();
  absl::Status streamed = server.client->StreamResults(job->id(), 0, absl::Seconds(60),
                                                       [](const v1::PoseUpdate&) { return true; });
  EXPECT_EQ(streamed.code(), absl::StatusCode::kCancelled) << streamed;
  absl::StatusOr<v1::Job> final_job = server.client->GetJob(job->id());
  EXPECT_EQ(final_job->state(), v1::JOB_STATE_CANCELLED);
  EXPECT_LT(final_job->scans_done(), kLongLogScans);
  EXPECT_EQ(server.client->CancelJob(job->id()).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(BatchEndToEndTest, BadInputGetsTheRightCodes) {
  const std::string db = TempDb();
  std::unique_ptr<CoreBackend> backend = MakeBackend(db);
  std::unique_ptr<BatchRunner> runner = MakeRunner(db);
  runner->Start();
  TestServer server(backend.get(), {}, {}, runner.get());
  client::Client& c = *server.client;
  const absl::Duration d = absl::Seconds(10);
  auto expect = [](const absl::Status& s, absl::StatusCode code, const std::string& text) {
    EXPECT_EQ(s.code(), code) << s;
    EXPECT_THAT(std::string(s.message()), HasSubstr(text));
  };
  expect(c.SubmitLog(Header(v1::MODE_UNSPECIFIED), ReadBytes(kExcerpt), d).status(),
         absl::StatusCode::kInvalidArgument, "header.mode");
  expect(c.SubmitLog(Header(v1::MODE_LOCALIZE_ONLY), ReadBytes(kExcerpt), d).status(),
         absl::StatusCode::kInvalidArgument, "header.map_name");
  expect(c.SubmitLog(Header(v1::MODE_CHAINED, "lab"), ReadBytes(kExcerpt), d).status(),
         absl::StatusCode::kInvalidArgument, "header.map_name");
  expect(c.SubmitLog(Header(v1::MODE_LOCALIZE_ONLY, "nowhere"), ReadBytes(kExcerpt), d).status(),
         absl::StatusCode::kNotFound, "nowhere");
  expect(c.SubmitLog(Header(v1::MODE_CHAINED), "FLASER 3 1.0 x 2.0\n", d).status(),
         absl::StatusCode::kInvalidArgument, "line 1");
  std::string gz = ReadBytes(kExcerpt);
  gz.resize(gz.size() / 2);
  expect(c.SubmitLog(Header(v1::MODE_CHAINED), gz, d).status(), absl::StatusCode::kDataLoss,
         "gzip");
  expect(c.SubmitLog(Header(v1::MODE_CHAINED), "", d).status(),
         absl::StatusCode::kInvalidArgument, "no scans");
  expect(c.SubmitLog(Header(v1::MODE_CHAINED), "PARAM robot_name x\n", d).status(),
         absl::StatusCode::kInvalidArgument, "no laser lines");
  v1::Scan bad;
  bad.add_ranges_m(1.0);
  bad.add_ranges_m(2.0);
  bad.add_angles_rad(0.5);
  bad.add_angles_rad(0.1);  // not ascending
  expect(c.SubmitScans(Header(v1::MODE_CHAINED), {bad}, d).status(),
         absl::StatusCode::kInvalidArgument, "scan[0]");
  expect(c.GetJob(0).status(), absl::StatusCode::kInvalidArgument, "id");
  expect(c.GetJob(12345).status(), absl::StatusCode::kNotFound, "12345");
  expect(c.CancelJob(12345).status(), absl::StatusCode::kNotFound, "12345");
  expect(c.StreamResults(12345, 0, d, [](const v1::PoseUpdate&) { return true; }),
         absl::StatusCode::kNotFound, "12345");
  expect(c.StreamResults(1, -1, d, [](const v1::PoseUpdate&) { return true; }),
         absl::StatusCode::kInvalidArgument, "from_sequence");
  // Nothing of it created a job.
  EXPECT_TRUE(c.ListJobs()->empty());
}

TEST(BatchEndToEndTest, UploadedScansGiveTheSameResultsAsTheUploadedLog) {
  const std::string db = TempDb();
  std::unique_ptr<CoreBackend> backend = MakeBackend(db);
  std::unique_ptr<BatchRunner> runner = MakeRunner(db);
  runner->Start();
  TestServer server(backend.get(), {}, {}, runner.get());
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(kExcerpt);
  ASSERT_TRUE(log.ok());
  std::vector<v1::Scan> scans;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    v1::Scan scan;
    ToProto(laser->scan, 0, &scan);
    scans.push_back(std::move(scan));
    if (scans.size() == 20) break;
  }
  absl::StatusOr<v1::Job> by_scans =
      server.client->SubmitScans(Header(v1::MODE_MAPPING), scans, absl::Seconds(30));
  ASSERT_TRUE(by_scans.ok()) << by_scans.status();
  absl::StatusOr<v1::Job> by_log = server.client->SubmitLog(
      Header(v1::MODE_MAPPING), ReadBytes(kExcerpt), absl::Seconds(30));
  ASSERT_TRUE(by_log.ok()) << by_log.status();
  absl::StatusOr<std::vector<v1::PoseUpdate>> a = AllResults(*server.client, by_scans->id());
  absl::StatusOr<std::vector<v1::PoseUpdate>> b = AllResults(*server.client, by_log->id());
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  ASSERT_EQ(a->size(), 20u);
  ASSERT_EQ(b->size(), 60u);
  int located = 0;
  for (int i = 0; i < 20; ++i) {
    // The engine is deterministic: the same first 20 scans give the same first 20 poses.
    EXPECT_EQ((*a)[i].scan_sequence(), i);
    EXPECT_EQ(Stamp((*a)[i].scan_stamp()), Stamp(scans[i].stamp()));
    EXPECT_EQ((*a)[i].status(), (*b)[i].status()) << i;
    EXPECT_EQ((*a)[i].pose().x_m(), (*b)[i].pose().x_m()) << i;
    EXPECT_EQ((*a)[i].pose().theta_rad(), (*b)[i].pose().theta_rad()) << i;
    EXPECT_EQ((*a)[i].node(), (*b)[i].node()) << i;
    located += (*a)[i].status() != v1::POSE_STATUS_LOST;
  }
  EXPECT_GE(located, 15);
}

}  // namespace
}  // namespace panoloc::server

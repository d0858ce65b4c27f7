// A running batch job and another connection that holds the database's write lock for longer
// than the busy timeout (issue 18, item 7d): the insert of a 200,000-scan job being submitted did,
// and the running job failed with "database is locked" (its results' BEGIN IMMEDIATE gave up
// after 5 s), twice in a row. The job now waits for the lock and ends DONE with all its results.
// Real SQLite file; the lock is held by a plain connection, with a short busy timeout so that the
// test holds it for ten timeouts in one second.

#include <unistd.h>

#include <chrono>
#include <functional>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "hw/carmen_log.h"
#include "server/batch_runner.h"
#include "storage/job_store.h"
#include "storage/sqlite.h"

namespace panoloc::server {
namespace {

const std::string kExcerpt = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
constexpr int kCopies = 20;  // 1200 scans: a job that is still running when the lock is taken

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  // The process id too: test runs of other build directories share the temporary directory.
  const std::string path = absl::StrCat(::testing::TempDir(), "/panoloc_batch_busy_", getpid(), "_",
                                        info->name(), ".db");
  for (const char* extra : {"", "-wal", "-shm"}) std::remove((path + extra).c_str());
  return path;
}

// The excerpt's scans kCopies times, each copy later than the one before.
std::vector<storage::JobScan> LongScans() {
  absl::StatusOr<hw::CarmenLog> excerpt = hw::ReadCarmenLog(kExcerpt);
  EXPECT_TRUE(excerpt.ok()) << excerpt.status();
  if (!excerpt.ok()) return {};
  std::vector<const hw::LaserRecord*> lasers = excerpt->RecordsOf<hw::LaserRecord>();
  const double period = lasers.back()->timestamp_s - lasers.front()->timestamp_s + 1.0;
  hw::CarmenLog log;
  for (int copy = 0; copy < kCopies; ++copy) {
    for (const hw::LaserRecord* laser : lasers) {
      hw::LaserRecord moved = *laser;
      moved.timestamp_s += copy * period;
      moved.logger_timestamp_s += copy * period;
      log.records.push_back(moved);
    }
  }
  absl::StatusOr<std::string> text = hw::FormatCarmenLog(log);
  EXPECT_TRUE(text.ok()) << text.status();
  absl::StatusOr<hw::CarmenLog> parsed = hw::ParseCarmenLog(text.ok() ? *text : "");
  EXPECT_TRUE(parsed.ok()) << parsed.status();
  std::vector<storage::JobScan> scans;
  for (const core::Scan& scan : parsed->Scans()) {
    storage::JobScan s;
    s.scan = scan;
    scans.push_back(std::move(s));
  }
  return scans;
}

TEST(BatchBusyTest, ARunningJobWaitsForAWriteLockHeldBeyondTheBusyTimeout) {
  const std::string db = TempDb();
  const std::vector<storage::JobScan> scans = LongScans();
  ASSERT_EQ(scans.size(), 60u * kCopies);
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store = storage::JobStore::Open(db);
  ASSERT_TRUE(store.ok()) << store.status();
  storage::JobSpec spec;
  spec.mode = core::EngineMode::kChained;
  absl::StatusOr<storage::JobId> id = (*store)->CreateJob(spec, scans, 1.0);
  ASSERT_TRUE(id.ok()) << id.status();

  BatchRunnerOptions options;
  options.db_path = db;
  options.num_workers = 1;
  options.scans_per_commit = 1;  // a write per scan
  options.idle_poll = absl::Milliseconds(20);
  options.database.busy_timeout_ms = 100;
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(options);
  ASSERT_TRUE(runner.ok()) << runner.status();
  (*runner)->Start();
  for (int i = 0; i < 10000; ++i) {
    absl::StatusOr<storage::JobInfo> job = (*store)->GetJob(*id);
    ASSERT_TRUE(job.ok()) << job.status();
    if (job->state == storage::JobState::kRunning && job->scans_done > 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }

  // Another connection takes the write lock and keeps it for ten of the workers' busy timeouts.
  {
    absl::StatusOr<std::unique_ptr<storage::Database>> blocker = storage::Database::Open(db);
    ASSERT_TRUE(blocker.ok()) << blocker.status();
    ASSERT_TRUE((*blocker)->Execute("BEGIN IMMEDIATE").ok());
    absl::StatusOr<int64_t> done_then = (*blocker)->QueryInt64(
        absl::StrCat("SELECT scans_done FROM jobs WHERE job_id = ", *id));
    ASSERT_TRUE(done_then.ok()) << done_then.status();
    ASSERT_LT(*done_then, static_cast<int64_t>(scans.size()))
        << "the job ended before the lock was taken; the test needs a longer job";
    std::this_thread::sleep_for(std::chrono::seconds(1));
    ASSERT_TRUE((*blocker)->Execute("COMMIT").ok());
  }

  storage::JobInfo job;
  for (int i = 0; i < 6000; ++i) {
    absl::StatusOr<storage::JobInfo> read = (*store)->GetJob(*id);
    ASSERT_TRUE(read.ok()) << read.status();
    job = *read;
    if (job.state != storage::JobState::kQueued && job.state != storage::JobState::kRunning) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  (*runner)->Stop();
  EXPECT_EQ(job.state, storage::JobState::kDone) << job.error;
  EXPECT_EQ(job.scans_done, static_cast<int64_t>(scans.size()));
  absl::StatusOr<std::vector<storage::JobResult>> results =
      (*store)->ReadResults(*id, 0, static_cast<int>(scans.size()) + 1);
  ASSERT_TRUE(results.ok()) << results.status();
  EXPECT_EQ(results->size(), scans.size());
}

// Runs the runner until job `id` has ended; the job then.
storage::JobInfo RunToEnd(const BatchRunnerOptions& options, storage::JobStore& store,
                          storage::JobId id,
                          const std::function<void(const storage::JobInfo&)>& while_running) {
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(options);
  EXPECT_TRUE(runner.ok()) << runner.status();
  storage::JobInfo job;
  if (!runner.ok()) return job;
  (*runner)->Start();
  bool acted = false;
  for (int i = 0; i < 60000; ++i) {
    absl::StatusOr<storage::JobInfo> read = store.GetJob(id);
    EXPECT_TRUE(read.ok()) << read.status();
    if (!read.ok()) break;
    job = *read;
    if (job.state != storage::JobState::kQueued && job.state != storage::JobState::kRunning) break;
    if (!acted && job.state == storage::JobState::kRunning && job.scans_done > 0) {
      while_running(job);
      acted = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  (*runner)->Stop();
  return job;
}

// A MAPPING job continues the map as it loaded it; another writer that changes the map while
// the job runs (here: moves a node that was there before, which leaves the node ids as they were)
// makes the job refuse to save, instead of overwriting the change. The check is made in the
// transaction that saves the map and ends the job.
TEST(BatchBusyTest, AMappingJobDoesNotOverwriteAMapChangedWhileItRan) {
  const std::string db = TempDb();
  const std::vector<storage::JobScan> scans = LongScans();
  const std::vector<storage::JobScan> once(scans.begin(), scans.begin() + 60);  // the excerpt
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store = storage::JobStore::Open(db);
  ASSERT_TRUE(store.ok()) << store.status();
  storage::JobSpec spec;
  spec.mode = core::EngineMode::kMapping;
  spec.map_name = "m";
  BatchRunnerOptions options;
  options.db_path = db;
  options.num_workers = 1;
  options.scans_per_commit = 1;
  options.idle_poll = absl::Milliseconds(20);
  absl::StatusOr<storage::JobId> first = (*store)->CreateJob(spec, once, 1.0);
  ASSERT_TRUE(first.ok()) << first.status();
  ASSERT_EQ(RunToEnd(options, **store, *first, [](const storage::JobInfo&) {}).state,
            storage::JobState::kDone);

  // The excerpt kCopies times into the map (a job that localizes in the map is fast: the excerpt
  // once could end before the change); while the job runs, node 0 is moved by 0.5 m (with the
  // revision a MapStore write adds) in the transaction of another connection.
  absl::StatusOr<storage::JobId> second = (*store)->CreateJob(spec, scans, 2.0);
  ASSERT_TRUE(second.ok()) << second.status();
  const storage::JobInfo ended =
      RunToEnd(options, **store, *second, [&](const storage::JobInfo&) {
        absl::StatusOr<std::unique_ptr<storage::Database>> writer = storage::Database::Open(db);
        ASSERT_TRUE(writer.ok()) << writer.status();
        ASSERT_TRUE((*writer)->Execute("BEGIN IMMEDIATE").ok());
        absl::StatusOr<int64_t> done_then = (*writer)->QueryInt64(
            absl::StrCat("SELECT scans_done FROM jobs WHERE job_id = ", *second));
        ASSERT_TRUE(done_then.ok()) << done_then.status();
        ASSERT_LT(*done_then, static_cast<int64_t>(scans.size()))
            << "the job ended before the map was changed; the test needs a longer job";
        ASSERT_TRUE((*writer)
                        ->Execute("UPDATE nodes SET x_m = x_m + 0.5 WHERE node_id = 0; "
                                  "UPDATE maps SET revision = revision + 1")
                        .ok());
        ASSERT_TRUE((*writer)->Execute("COMMIT").ok());
      });
  EXPECT_EQ(ended.state, storage::JobState::kFailed);
  EXPECT_NE(ended.error.find("was changed by another writer"), std::string::npos) << ended.error;
}

}  // namespace
}  // namespace panoloc::server

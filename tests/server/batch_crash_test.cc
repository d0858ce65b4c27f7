// A MAPPING job killed between storing its map and ending (issue 18, item 7c): before the fix
// the map was saved in one transaction and the job ended in another, so a SIGKILL between them
// left the job RUNNING with its map saved, and the re-run after the restart continued the map it
// had already made (31 -> 51 nodes). Now both commit in one transaction: the process is killed
// there for real (a death test, so a child process), and the restarted runner's re-run must give
// the map an uninterrupted run gives, on a real SQLite file.

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "hw/carmen_log.h"
#include "server/batch_runner.h"
#include "storage/job_store.h"
#include "storage/map_store.h"

namespace panoloc::server {
namespace {

const std::string kExcerpt = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
constexpr char kMap[] = "intel";

// Unique to the test process (test runs of other build directories share the temporary
// directory); the death-test child, a new process started by this one, inherits the prefix
// through the environment and so uses the parent's files.
std::string TempDb(const std::string& suffix) {
  constexpr char kPrefix[] = "PANOLOC_BATCH_CRASH_TEST_PREFIX";
  if (std::getenv(kPrefix) == nullptr) {
    const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const std::string prefix = absl::StrCat(::testing::TempDir(), "/panoloc_batch_crash_",
                                            getpid(), "_", info->name());
    setenv(kPrefix, prefix.c_str(), 1);
  }
  const std::string path = absl::StrCat(std::getenv(kPrefix), suffix, ".db");
  for (const char* extra : {"", "-wal", "-shm"}) std::remove((path + extra).c_str());
  return path;
}

// A new database holding one queued MAPPING job of the excerpt's 60 scans into kMap.
storage::JobId QueueMappingJob(const std::string& db) {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(kExcerpt);
  EXPECT_TRUE(log.ok()) << log.status();
  std::vector<storage::JobScan> scans;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    storage::JobScan scan;
    scan.scan = laser->scan;
    scans.push_back(std::move(scan));
  }
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store = storage::JobStore::Open(db);
  EXPECT_TRUE(store.ok()) << store.status();
  storage::JobSpec spec;
  spec.mode = core::EngineMode::kMapping;
  spec.map_name = kMap;
  absl::StatusOr<storage::JobId> id = (*store)->CreateJob(spec, scans, 1.0);
  EXPECT_TRUE(id.ok()) << id.status();
  return id.ok() ? *id : -1;
}

BatchRunnerOptions RunnerOptions(const std::string& db) {
  BatchRunnerOptions options;
  options.db_path = db;
  options.num_workers = 1;
  options.idle_poll = absl::Milliseconds(20);
  return options;
}

// Runs the runner until job `id` has ended; its state.
storage::JobState RunToEnd(const std::string& db, storage::JobId id) {
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(RunnerOptions(db));
  EXPECT_TRUE(runner.ok()) << runner.status();
  if (!runner.ok()) return storage::JobState::kFailed;
  (*runner)->Start();
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store = storage::JobStore::Open(db);
  EXPECT_TRUE(store.ok()) << store.status();
  storage::JobState state = storage::JobState::kQueued;
  for (int i = 0; i < 6000; ++i) {
    absl::StatusOr<storage::JobInfo> job = (*store)->GetJob(id);
    EXPECT_TRUE(job.ok()) << job.status();
    if (!job.ok()) break;
    state = job->state;
    if (state != storage::JobState::kQueued && state != storage::JobState::kRunning) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  (*runner)->Stop();
  return state;
}

int64_t NodesOf(const std::string& db) {
  absl::StatusOr<std::unique_ptr<storage::MapStore>> maps = storage::MapStore::Open(db);
  EXPECT_TRUE(maps.ok()) << maps.status();
  absl::StatusOr<storage::MapId> id = (*maps)->FindMap(kMap);
  if (!id.ok()) return 0;
  absl::StatusOr<std::vector<core::NodeId>> nodes = (*maps)->NodeIds(*id);
  EXPECT_TRUE(nodes.ok()) << nodes.status();
  return nodes.ok() ? static_cast<int64_t>(nodes->size()) : -1;
}

TEST(BatchCrashTest, AJobKilledAfterWritingItsMapIsNotAppliedTwice) {
  // The map of an uninterrupted run.
  const std::string reference = TempDb("_reference");
  const storage::JobId reference_job = QueueMappingJob(reference);
  ASSERT_EQ(RunToEnd(reference, reference_job), storage::JobState::kDone);
  const int64_t expected_nodes = NodesOf(reference);
  ASSERT_GT(expected_nodes, 1);

  // The same job, the process killed after the map is written and before the job is ended.
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string db = TempDb("");
  const storage::JobId id = QueueMappingJob(db);
  EXPECT_EXIT(
      {
        BatchRunnerOptions options = RunnerOptions(db);
        options.after_map_written_for_testing = [](storage::JobId) { raise(SIGKILL); };
        absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(options);
        if (!runner.ok()) std::_Exit(2);
        (*runner)->Start();
        std::this_thread::sleep_for(std::chrono::seconds(120));
        std::_Exit(3);  // never killed
      },
      ::testing::KilledBySignal(SIGKILL), "");
  {
    absl::StatusOr<std::unique_ptr<storage::JobStore>> store = storage::JobStore::Open(db);
    ASSERT_TRUE(store.ok()) << store.status();
    absl::StatusOr<storage::JobInfo> job = (*store)->GetJob(id);
    ASSERT_TRUE(job.ok()) << job.status();
    EXPECT_EQ(job->state, storage::JobState::kRunning);  // killed before it ended
  }
  // Nothing of the map was committed without the job's end.
  EXPECT_EQ(NodesOf(db), 0);

  // The restart re-queues the job; its re-run starts from the map as it was.
  ASSERT_EQ(RunToEnd(db, id), storage::JobState::kDone);
  EXPECT_EQ(NodesOf(db), expected_nodes);
  absl::StatusOr<std::unique_ptr<storage::MapStore>> maps = storage::MapStore::Open(db);
  ASSERT_TRUE(maps.ok());
  EXPECT_TRUE((*maps)->CheckIntegrity().ok());
}

}  // namespace
}  // namespace panoloc::server

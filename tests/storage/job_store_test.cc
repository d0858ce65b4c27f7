#include "storage/job_store.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <set>
#include <thread>
#include <vector>

#include "storage/map_store.h"
#include "storage/schema.h"
#include "storage/sqlite.h"
#include "tests/storage/test_util.h"

namespace panoloc::storage {
namespace {

using ::panoloc::storage::testing::MakeRawScan;
using ::panoloc::storage::testing::TempDbPath;
using ::testing::HasSubstr;

std::vector<JobScan> MakeScans(int n) {
  std::vector<JobScan> scans;
  for (int i = 0; i < n; ++i) {
    JobScan s;
    s.scan = MakeRawScan(i);
    if (i % 2 == 0) s.odometry = core::Pose2(0.1 * i, -0.2 * i, 0.01 * i);
    scans.push_back(std::move(s));
  }
  return scans;
}

JobResult MakeResult(int64_t seq, core::PoseStatus status) {
  JobResult r;
  r.seq = seq;
  r.stamp_s = 1000.0 + seq;
  r.status = status;
  r.pose = core::Pose2(0.5 * seq, 0.25, -0.125);
  r.covariance << 1e-4, 2e-5, 3e-6, 2e-5, 4e-4, 5e-6, 3e-6, 5e-6, 6e-6;
  r.frame = 2;
  r.node = seq % 3;
  r.q = 1.5 + seq;
  r.ambiguous = seq % 2 == 1;
  return r;
}

TEST(JobStoreTest, JobLifecycleKeepsScansResultsAndCounters) {
  const std::string path = TempDbPath("jobs");
  auto store = JobStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  JobSpec spec;
  spec.mode = core::EngineMode::kLocalizeOnly;
  spec.map_name = "lab";
  spec.use_odometry = true;
  const std::vector<JobScan> scans = MakeScans(5);
  absl::StatusOr<JobId> id = (*store)->CreateJob(spec, scans, 1234.5);
  ASSERT_TRUE(id.ok()) << id.status();

  absl::StatusOr<JobInfo> job = (*store)->GetJob(*id);
  ASSERT_TRUE(job.ok());
  EXPECT_EQ(job->state, JobState::kQueued);
  EXPECT_EQ(job->spec.mode, core::EngineMode::kLocalizeOnly);
  EXPECT_EQ(job->spec.map_name, "lab");
  EXPECT_TRUE(job->spec.use_odometry);
  EXPECT_EQ(job->scans_total, 5);
  EXPECT_EQ(job->scans_done, 0);
  EXPECT_DOUBLE_EQ(job->created_unix_s, 1234.5);

  absl::StatusOr<std::optional<JobInfo>> claimed = (*store)->ClaimNextQueued();
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  EXPECT_EQ((*claimed)->id, *id);
  EXPECT_EQ((*claimed)->state, JobState::kRunning);
  absl::StatusOr<std::optional<JobInfo>> none = (*store)->ClaimNextQueued();
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());

  absl::StatusOr<std::vector<JobScan>> loaded = (*store)->LoadScans(*id, 1, 3);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_EQ(loaded->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ((*loaded)[i].scan.ranges_m(), scans[i + 1].scan.ranges_m());
    EXPECT_EQ((*loaded)[i].odometry.has_value(), scans[i + 1].odometry.has_value());
  }
  ASSERT_TRUE((*loaded)[1].odometry.has_value());
  EXPECT_DOUBLE_EQ((*loaded)[1].odometry->x(), 0.2);

  absl::StatusOr<bool> cancel = (*store)->AppendResults(
      *id, {MakeResult(0, core::PoseStatus::kComplete), MakeResult(1, core::PoseStatus::kPartial),
            MakeResult(2, core::PoseStatus::kLost)});
  ASSERT_TRUE(cancel.ok()) << cancel.status();
  EXPECT_FALSE(*cancel);
  // Results must continue the sequence.
  absl::StatusOr<bool> gap = (*store)->AppendResults(*id, {MakeResult(4, core::PoseStatus::kLost)});
  EXPECT_EQ(gap.status().code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE((*store)
                  ->AppendResults(*id, {MakeResult(3, core::PoseStatus::kComplete),
                                        MakeResult(4, core::PoseStatus::kComplete)})
                  .ok());
  job = (*store)->GetJob(*id);
  EXPECT_EQ(job->scans_done, 5);
  EXPECT_EQ(job->complete, 3);
  EXPECT_EQ(job->partial, 1);
  EXPECT_EQ(job->lost, 1);

  ASSERT_TRUE((*store)->FinishJob(*id, JobState::kDone, "", 1240.0).ok());
  job = (*store)->GetJob(*id);
  EXPECT_EQ(job->state, JobState::kDone);
  ASSERT_TRUE(job->finished_unix_s.has_value());
  // The scans are gone once the job ended, the results stay, bit-exact.
  EXPECT_TRUE((*store)->LoadScans(*id, 0, 10)->empty());
  absl::StatusOr<std::vector<JobResult>> results = (*store)->ReadResults(*id, 0, 100);
  ASSERT_TRUE(results.ok());
  ASSERT_EQ(results->size(), 5u);
  for (int i = 0; i < 5; ++i) {
    const JobResult expected = MakeResult(i, (*results)[i].status);
    EXPECT_EQ((*results)[i].seq, i);
    EXPECT_EQ((*results)[i].stamp_s, expected.stamp_s);
    EXPECT_EQ((*results)[i].pose.x(), expected.pose.x());
    EXPECT_EQ((*results)[i].covariance, expected.covariance);
    EXPECT_EQ((*results)[i].node, expected.node);
    EXPECT_EQ((*results)[i].ambiguous, expected.ambiguous);
  }
  EXPECT_EQ((*results)[1].status, core::PoseStatus::kPartial);
  EXPECT_EQ((*store)->ReadResults(*id, 3, 1)->front().seq, 3);
  // Ended jobs can be neither cancelled nor appended to.
  EXPECT_EQ((*store)->CancelJob(*id, 0).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ((*store)->AppendResults(*id, {MakeResult(5, core::PoseStatus::kLost)}).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(JobStoreTest, RefusesInvalidJobsAndUnknownIds) {
  auto store = JobStore::Open(TempDbPath("jobs"));
  ASSERT_TRUE(store.ok());
  JobSpec spec;
  EXPECT_THAT((*store)->CreateJob(spec, {}, 0).status().message(), HasSubstr("scans"));
  spec.mode = core::EngineMode::kLocalizeOnly;
  EXPECT_THAT((*store)->CreateJob(spec, MakeScans(1), 0).status().message(),
              HasSubstr("map_name"));
  spec.mode = core::EngineMode::kChained;
  spec.map_name = "x";
  EXPECT_EQ((*store)->CreateJob(spec, MakeScans(1), 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*store)->GetJob(42).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ((*store)->CancelJob(42, 0).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE((*store)->ListJobs()->empty());
}

TEST(JobStoreTest, CancelQueuedAtOnceAndRunningOnRequest) {
  auto store = JobStore::Open(TempDbPath("jobs"));
  ASSERT_TRUE(store.ok());
  const JobId a = *(*store)->CreateJob({}, MakeScans(2), 1);
  const JobId b = *(*store)->CreateJob({}, MakeScans(2), 2);
  ASSERT_TRUE((*store)->ClaimNextQueued().ok());  // a runs
  absl::StatusOr<JobInfo> cb = (*store)->CancelJob(b, 3);
  ASSERT_TRUE(cb.ok());
  EXPECT_EQ(cb->state, JobState::kCancelled);
  EXPECT_TRUE((*store)->LoadScans(b, 0, 10)->empty());
  absl::StatusOr<JobInfo> ca = (*store)->CancelJob(a, 3);
  ASSERT_TRUE(ca.ok());
  EXPECT_EQ(ca->state, JobState::kRunning);
  EXPECT_TRUE(ca->cancel_requested);
  absl::StatusOr<bool> requested = (*store)->AppendResults(a, {MakeResult(0, core::PoseStatus::kLost)});
  ASSERT_TRUE(requested.ok());
  EXPECT_TRUE(*requested);
  ASSERT_TRUE((*store)->FinishJob(a, JobState::kCancelled, "", 4).ok());
  absl::StatusOr<std::vector<JobInfo>> jobs = (*store)->ListJobs();
  ASSERT_EQ(jobs->size(), 2u);
  EXPECT_EQ((*jobs)[0].id, a);
  EXPECT_EQ((*jobs)[0].state, JobState::kCancelled);
  EXPECT_EQ((*jobs)[0].scans_done, 1);
}

TEST(JobStoreTest, InterruptedJobsAreRequeuedFromTheStartAfterReopening) {
  const std::string path = TempDbPath("jobs");
  JobId id = -1;
  {
    auto store = JobStore::Open(path);
    ASSERT_TRUE(store.ok());
    id = *(*store)->CreateJob({}, MakeScans(3), 1);
    ASSERT_TRUE((*store)->ClaimNextQueued().ok());
    ASSERT_TRUE((*store)->AppendResults(id, {MakeResult(0, core::PoseStatus::kComplete)}).ok());
  }  // the process "dies" with the job running
  auto store = JobStore::Open(path);
  ASSERT_TRUE(store.ok());
  EXPECT_EQ(*(*store)->RequeueInterrupted(), 1);
  absl::StatusOr<JobInfo> job = (*store)->GetJob(id);
  EXPECT_EQ(job->state, JobState::kQueued);
  EXPECT_EQ(job->scans_done, 0);
  EXPECT_EQ(job->complete, 0);
  EXPECT_TRUE((*store)->ReadResults(id, 0, 10)->empty());
  EXPECT_EQ((*store)->LoadScans(id, 0, 10)->size(), 3u);
  EXPECT_EQ(*(*store)->RequeueInterrupted(), 0);
}

TEST(JobStoreTest, TwoConnectionsNeverClaimTheSameJob) {
  const std::string path = TempDbPath("jobs");
  {
    auto store = JobStore::Open(path);
    ASSERT_TRUE(store.ok());
    for (int i = 0; i < 40; ++i) ASSERT_TRUE((*store)->CreateJob({}, MakeScans(1), i).ok());
  }
  std::vector<JobId> claimed[2];
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      auto store = JobStore::Open(path);
      ASSERT_TRUE(store.ok());
      while (true) {
        absl::StatusOr<std::optional<JobInfo>> job = (*store)->ClaimNextQueued();
        ASSERT_TRUE(job.ok()) << job.status();
        if (!job->has_value()) break;
        claimed[t].push_back((*job)->id);
      }
    });
  }
  for (std::thread& t : threads) t.join();
  std::set<JobId> all(claimed[0].begin(), claimed[0].end());
  all.insert(claimed[1].begin(), claimed[1].end());
  EXPECT_EQ(all.size(), 40u);
  EXPECT_EQ(claimed[0].size() + claimed[1].size(), 40u);
}

TEST(JobStoreTest, CorruptScanBlobIsDataLossNamingTheRow) {
  const std::string path = TempDbPath("jobs");
  auto store = JobStore::Open(path);
  ASSERT_TRUE(store.ok());
  const JobId id = *(*store)->CreateJob({}, MakeScans(2), 1);
  ASSERT_TRUE((*store)
                  ->database()
                  ->Execute("UPDATE job_scans SET data = substr(data, 1, 20) WHERE seq = 1")
                  .ok());
  absl::StatusOr<std::vector<JobScan>> scans = (*store)->LoadScans(id, 0, 10);
  EXPECT_EQ(scans.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(scans.status().message(), HasSubstr("scan 1"));
}

TEST(JobStoreTest, MapsAndJobsShareOneFileAtOneSchemaVersion) {
  const std::string path = TempDbPath("shared");
  auto maps = MapStore::Open(path);
  ASSERT_TRUE(maps.ok());
  ASSERT_TRUE((*maps)->CreateMap("lab").ok());
  auto jobs = JobStore::Open(path);
  ASSERT_TRUE(jobs.ok());
  ASSERT_TRUE((*jobs)->CreateJob({}, MakeScans(1), 1).ok());
  EXPECT_EQ(*(*jobs)->database()->QueryInt64("PRAGMA user_version"), kStoreSchemaVersion);
  // Deleting a map leaves the jobs alone.
  ASSERT_TRUE((*maps)->DeleteMap(*(*maps)->FindMap("lab")).ok());
  EXPECT_EQ((*jobs)->ListJobs()->size(), 1u);
  EXPECT_TRUE((*maps)->CheckIntegrity().ok());
}

TEST(JobStoreTest, CountsPredictedAndAmbiguousResultsOnTheirOwn) {
  auto store = JobStore::Open(TempDbPath("jobs"));
  ASSERT_TRUE(store.ok());
  const JobId id = *(*store)->CreateJob({}, MakeScans(6), 1);
  ASSERT_TRUE((*store)->ClaimNextQueued().ok());
  ASSERT_TRUE((*store)
                  ->AppendResults(id, {MakeResult(0, core::PoseStatus::kComplete),
                                       MakeResult(1, core::PoseStatus::kPredicted),
                                       MakeResult(2, core::PoseStatus::kAmbiguous),
                                       MakeResult(3, core::PoseStatus::kPredicted),
                                       MakeResult(4, core::PoseStatus::kLost),
                                       MakeResult(5, core::PoseStatus::kPartial)})
                  .ok());
  absl::StatusOr<JobInfo> job = (*store)->GetJob(id);
  ASSERT_TRUE(job.ok()) << job.status();
  EXPECT_EQ(job->scans_done, 6);
  EXPECT_EQ(job->complete, 1);
  EXPECT_EQ(job->partial, 1);
  EXPECT_EQ(job->lost, 1);
  EXPECT_EQ(job->predicted, 2);
  EXPECT_EQ(job->ambiguous, 1);
  absl::StatusOr<std::vector<JobResult>> results = (*store)->ReadResults(id, 0, 10);
  ASSERT_TRUE(results.ok()) << results.status();
  ASSERT_EQ(results->size(), 6u);
  EXPECT_EQ((*results)[1].status, core::PoseStatus::kPredicted);
  EXPECT_EQ((*results)[2].status, core::PoseStatus::kAmbiguous);
  // A restart drops the partial results and every counter with them.
  EXPECT_EQ(*(*store)->RequeueInterrupted(), 1);
  job = (*store)->GetJob(id);
  EXPECT_EQ(job->predicted, 0);
  EXPECT_EQ(job->ambiguous, 0);
  // A status beyond the known ones is a corrupt row.
  ASSERT_TRUE((*store)->ClaimNextQueued().ok());
  ASSERT_TRUE((*store)->AppendResults(id, {MakeResult(0, core::PoseStatus::kComplete)}).ok());
  ASSERT_TRUE((*store)->database()->Execute("UPDATE job_results SET status = 5").ok());
  EXPECT_EQ((*store)->ReadResults(id, 0, 10).status().code(), absl::StatusCode::kDataLoss);
}

// A file as a version-2 build left it (maps and jobs, no n_predicted / n_ambiguous) is migrated
// in place to the current version and keeps its maps, jobs, counters and results.
TEST(JobStoreTest, MigratesVersion2FileInPlaceKeepingItsData) {
  const std::string path = TempDbPath("v2");
  {
    absl::StatusOr<std::unique_ptr<Database>> db = OpenStoreDatabaseAtVersionForTesting(path, 2);
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_EQ(*(*db)->QueryInt64("PRAGMA user_version"), 2);
    ASSERT_TRUE((*db)
                    ->Execute("INSERT INTO maps(map_id, name, created_unix_s) VALUES (1, 'lab', 5);"
                              "INSERT INTO jobs(job_id, state, mode, map_name, use_odometry, "
                              "created_unix_s, finished_unix_s, scans_total, scans_done, "
                              "n_complete, n_partial, n_lost, error) VALUES "
                              "(7, 3, 1, '', 1, 10.5, 20.5, 3, 3, 1, 1, 1, ''),"
                              "(8, 2, 0, '', 0, 30.0, NULL, 4, 1, 1, 0, 0, '');"
                              "INSERT INTO job_results VALUES "
                              "(7, 0, 100.0, 0, 1.0, 2.0, 0.5, 1e-4, 0, 0, 1e-4, 0, 1e-6, 0, 0, "
                              "2.5, 0),"
                              "(7, 1, 101.0, 1, 1.5, 2.0, 0.5, 1e-4, 0, 0, 1e-4, 0, 1e-6, 0, 1, "
                              "2.0, 1),"
                              "(7, 2, 102.0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, -1, -1, 0, 0),"
                              "(8, 0, 200.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0, 0);")
                    .ok());
    // The version-2 table has no place for the new counters yet.
    EXPECT_FALSE((*db)->Execute("SELECT n_predicted FROM jobs").ok());
  }
  auto store = JobStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ(*(*store)->database()->QueryInt64("PRAGMA user_version"), kStoreSchemaVersion);
  EXPECT_GE(kStoreSchemaVersion, 3);
  absl::StatusOr<JobInfo> done = (*store)->GetJob(7);
  ASSERT_TRUE(done.ok()) << done.status();
  EXPECT_EQ(done->state, JobState::kDone);
  EXPECT_EQ(done->spec.mode, core::EngineMode::kBestMatch);
  EXPECT_TRUE(done->spec.use_odometry);
  EXPECT_DOUBLE_EQ(done->created_unix_s, 10.5);
  ASSERT_TRUE(done->finished_unix_s.has_value());
  EXPECT_DOUBLE_EQ(*done->finished_unix_s, 20.5);
  EXPECT_EQ(done->scans_total, 3);
  EXPECT_EQ(done->scans_done, 3);
  EXPECT_EQ(done->complete, 1);
  EXPECT_EQ(done->partial, 1);
  EXPECT_EQ(done->lost, 1);
  EXPECT_EQ(done->predicted, 0);
  EXPECT_EQ(done->ambiguous, 0);
  absl::StatusOr<std::vector<JobResult>> results = (*store)->ReadResults(7, 0, 10);
  ASSERT_TRUE(results.ok()) << results.status();
  ASSERT_EQ(results->size(), 3u);
  EXPECT_EQ((*results)[0].status, core::PoseStatus::kComplete);
  EXPECT_DOUBLE_EQ((*results)[0].q, 2.5);
  EXPECT_EQ((*results)[1].status, core::PoseStatus::kPartial);
  EXPECT_DOUBLE_EQ((*results)[1].pose.x(), 1.5);
  EXPECT_TRUE((*results)[1].ambiguous);
  EXPECT_EQ((*results)[2].status, core::PoseStatus::kLost);
  // The job that was running continues with the new statuses counted.
  ASSERT_TRUE((*store)
                  ->AppendResults(8, {MakeResult(1, core::PoseStatus::kPredicted),
                                      MakeResult(2, core::PoseStatus::kAmbiguous),
                                      MakeResult(3, core::PoseStatus::kComplete)})
                  .ok());
  absl::StatusOr<JobInfo> running = (*store)->GetJob(8);
  ASSERT_TRUE(running.ok());
  EXPECT_EQ(running->scans_done, 4);
  EXPECT_EQ(running->complete, 2);
  EXPECT_EQ(running->predicted, 1);
  EXPECT_EQ(running->ambiguous, 1);
  // The maps of the file are still there, and reopening does not migrate again.
  store->reset();
  auto maps = MapStore::Open(path);
  ASSERT_TRUE(maps.ok()) << maps.status();
  EXPECT_TRUE((*maps)->FindMap("lab").ok());
  EXPECT_TRUE((*maps)->CheckIntegrity().ok());
  auto again = JobStore::Open(path);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ((*again)->GetJob(8)->predicted, 1);
}

TEST(JobStoreTest, OpeningAtAnOlderVersionForTestingRefusesOutOfRange) {
  EXPECT_EQ(OpenStoreDatabaseAtVersionForTesting(TempDbPath("x"), kStoreSchemaVersion + 1)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(OpenStoreDatabaseAtVersionForTesting(TempDbPath("y"), -1).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace panoloc::storage

#ifndef PANOLOC_SERVER_BATCH_RUNNER_H_
#define PANOLOC_SERVER_BATCH_RUNNER_H_

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "storage/job_store.h"

namespace panoloc::server {

struct BatchRunnerOptions {
  // The panoloc database (maps and jobs); created when absent. Required.
  std::string db_path;
  // Engine and extraction parameters of every job; the job sets mode and use_odometry.
  core::EngineOptions engine;
  // Jobs whose scans are not panoramic use core::EngineOptionsForSensor instead of `engine`.
  bool adapt_to_sensor = true;
  core::SegmentExtractorOptions extractor;
  // Worker threads that run jobs, >= 1. Jobs run one per worker, oldest first.
  int num_workers = 2;
  // Scans processed between two commits of results and progress, >= 1.
  int scans_per_commit = 32;
  // Largest accepted job, scans, >= 1.
  int64_t max_scans_per_job = 200000;
  // How often an idle worker looks for jobs queued by another process, > 0.
  absl::Duration idle_poll = absl::Seconds(1);
  // The workers' SQLite connections (busy_timeout_ms: how long one statement waits for another
  // connection's write lock).
  storage::DatabaseOptions database;
  // How long a running job keeps retrying a write (results, its end, its map) that found the
  // database locked beyond the busy timeout before the job fails, >= 0. Another connection may
  // hold the write lock for longer: the insert of a 200,000-scan job being submitted took more
  // than the 5 s timeout and failed the running job with "database is locked" (issue 18,
  // item 7d). The retry stops when the runner stops.
  absl::Duration busy_retry = absl::Minutes(10);
  // Tests only: called inside the transaction that stores a MAPPING job's map and ends the job,
  // after the map is written and before the job is marked done (a crash test kills the
  // process there).
  std::function<void(storage::JobId)> after_map_written_for_testing;
};

// Offline matching of recorded scans: jobs are kept in SQLite (storage::JobStore), run on worker
// threads of their own (never on gRPC threads), each with a fresh core::Engine in the job's mode,
// and their results are committed in order in batches together with the progress. A MAPPING job
// with a map name continues that stored map (created when absent) and writes the result back
// in one transaction when it is done; a LOCALIZE_ONLY job localizes in a stored map and never
// changes it. Stop leaves a running job RUNNING; the next Create re-queues it from its first
// scan, so jobs survive a restart (or a crash) and their results are complete and in order.
// Thread-safe.
class BatchRunner {
 public:
  static absl::StatusOr<std::unique_ptr<BatchRunner>> Create(BatchRunnerOptions options);
  ~BatchRunner();
  BatchRunner(const BatchRunner&) = delete;
  BatchRunner& operator=(const BatchRunner&) = delete;

  // Starts the workers. Idempotent.
  void Start();
  // Stops the workers after their current scan batch; running jobs stay RUNNING in the store.
  // Idempotent.
  void Stop();

  // Queues a job. InvalidArgument for an invalid spec or too many / no scans, NotFound when a
  // LOCALIZE_ONLY job names a map that does not exist.
  absl::StatusOr<storage::JobInfo> Submit(const storage::JobSpec& spec,
                                          const std::vector<storage::JobScan>& scans);
  absl::StatusOr<storage::JobInfo> Get(storage::JobId id);
  absl::StatusOr<std::vector<storage::JobInfo>> List();
  absl::StatusOr<storage::JobInfo> Cancel(storage::JobId id);
  // Up to `limit` results of a job from `from_seq` on (NotFound for an unknown job).
  absl::StatusOr<std::vector<storage::JobResult>> Results(storage::JobId id, int64_t from_seq,
                                                          int limit);

  // `on_change` is called (from a worker thread, without locks of the runner held except the
  // watcher lock) whenever any job committed results or changed state. It must not block and
  // must not call Unwatch. Unwatch returns only when no call of that watcher is in progress.
  using WatchId = int64_t;
  WatchId Watch(std::function<void()> on_change);
  void Unwatch(WatchId id);

  const BatchRunnerOptions& options() const { return options_; }

 private:
  BatchRunner(BatchRunnerOptions options, std::unique_ptr<storage::JobStore> store);
  void Work();
  // `write` again while it fails with Unavailable (the database locked), for at most
  // options_.busy_retry and until Stop; its last result.
  template <typename Result>
  Result RetryWhileBusy(const std::function<Result()>& write);
  // Runs one claimed job to its end, or until Stop.
  void RunJob(storage::JobStore& store, const storage::JobInfo& job);
  // *finished: the job was ended with its map (MAPPING into a stored map), in one transaction.
  absl::Status RunJobScans(storage::JobStore& store, const storage::JobInfo& job,
                           bool* cancelled, bool* finished);
  void Notify();

  const BatchRunnerOptions options_;

  // The connection of the request side (the workers have their own).
  absl::Mutex store_mu_;
  std::unique_ptr<storage::JobStore> store_ ABSL_GUARDED_BY(store_mu_);

  absl::Mutex work_mu_;
  bool stopping_ ABSL_GUARDED_BY(work_mu_) = false;
  int64_t submitted_ ABSL_GUARDED_BY(work_mu_) = 0;  // wakes idle workers
  std::vector<std::thread> workers_;
  bool started_ = false;

  absl::Mutex watch_mu_;
  WatchId next_watch_ ABSL_GUARDED_BY(watch_mu_) = 0;
  std::map<WatchId, std::function<void()>> watchers_ ABSL_GUARDED_BY(watch_mu_);
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_BATCH_RUNNER_H_

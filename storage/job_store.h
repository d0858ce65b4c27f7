#ifndef PANOLOC_STORAGE_JOB_STORE_H_
#define PANOLOC_STORAGE_JOB_STORE_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/pose2.h"
#include "core/scan.h"
#include "storage/sqlite.h"

namespace panoloc::storage {

// Batch jobs (offline matching of recorded scans) in the panoloc database file, next to the maps
// (schema version 2, n_predicted and n_ambiguous since version 3, see schema.h):
//   jobs(job_id PK, state (JobState), mode (core::EngineMode), map_name, use_odometry,
//        created_unix_s, finished_unix_s NULL, scans_total, scans_done, n_complete, n_partial,
//        n_lost, cancel_requested, error, n_predicted, n_ambiguous)
//   job_scans(job_id -> jobs, seq, odom_x_m/odom_y_m/odom_phi_rad NULL, format_version,
//             data (raw scan blob, scan_codec.h); PK (job_id, seq))
//   job_results(job_id -> jobs, seq, stamp_s, status (core::PoseStatus), x_m, y_m, phi_rad,
//               upper triangle of the covariance, frame_id, node_id, q, ambiguous;
//               PK (job_id, seq))
// A job is QUEUED with all its scans in one transaction, claimed (RUNNING) by one worker, gets
// its results appended in order (each batch with the progress counters in one transaction), and
// ends DONE, FAILED or CANCELLED; its scans are deleted when it ends, its results stay. A job
// left RUNNING by a process that died is re-queued from the start by RequeueInterrupted (its
// partial results are dropped, because the engine state that produced them is gone).
//
// Thread safety: one connection, not thread-safe; give every thread its own JobStore on the file.

using JobId = int64_t;

// On-disk values of jobs.state: never renumber.
enum class JobState : int { kQueued = 1, kRunning = 2, kDone = 3, kFailed = 4, kCancelled = 5 };

// "queued", "running", "done", "failed", "cancelled".
const char* JobStateName(JobState state);
bool IsTerminal(JobState state);

struct JobSpec {
  core::EngineMode mode = core::EngineMode::kMapping;
  // kMapping: the stored map that is continued (created when absent) and receives the result;
  // kLocalizeOnly: the stored map to localize in; empty otherwise.
  std::string map_name;
  // Odometry of the scans as a prior (5.1.2); off: the laser alone.
  bool use_odometry = false;
};

struct JobInfo {
  JobId id = -1;
  JobState state = JobState::kQueued;
  JobSpec spec;
  double created_unix_s = 0.0;
  std::optional<double> finished_unix_s;
  int64_t scans_total = 0;
  int64_t scans_done = 0;
  int64_t complete = 0;
  int64_t partial = 0;
  int64_t lost = 0;
  int64_t predicted = 0;  // core::PoseStatus::kPredicted
  int64_t ambiguous = 0;  // core::PoseStatus::kAmbiguous
  bool cancel_requested = false;
  std::string error;
};

struct JobScan {
  core::Scan scan;
  std::optional<core::Pose2> odometry;
};

// The pose of one scan of a job, in scan order (seq = 0, 1, ...).
struct JobResult {
  int64_t seq = 0;
  double stamp_s = 0.0;
  core::PoseStatus status = core::PoseStatus::kLost;
  core::Pose2 pose;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  int64_t frame = -1;
  int64_t node = -1;
  double q = 0.0;
  bool ambiguous = false;
};

class JobStore {
 public:
  // Opens (creating if allowed) the file and migrates it (schema.h).
  static absl::StatusOr<std::unique_ptr<JobStore>> Open(const std::string& path,
                                                        const DatabaseOptions& options = {});

  // A new QUEUED job with these scans (one transaction). InvalidArgument for no scans or an
  // invalid spec (a map name where the mode uses none, none where it needs one).
  absl::StatusOr<JobId> CreateJob(const JobSpec& spec, const std::vector<JobScan>& scans,
                                  double created_unix_s);
  // NotFound for an unknown id.
  absl::StatusOr<JobInfo> GetJob(JobId id);
  // All jobs, oldest first.
  absl::StatusOr<std::vector<JobInfo>> ListJobs();

  // Marks the oldest QUEUED job RUNNING and returns it; nullopt when none is queued. Atomic
  // across connections: two workers never claim the same job.
  absl::StatusOr<std::optional<JobInfo>> ClaimNextQueued();
  // Up to `limit` scans of a job from `from_seq` on, in order. DataLoss naming the row for a
  // corrupt blob.
  absl::StatusOr<std::vector<JobScan>> LoadScans(JobId id, int64_t from_seq, int limit);
  // Appends results (seq must continue scans_done) and advances the counters, one transaction.
  // Returns whether a cancel was requested. FailedPrecondition unless the job is RUNNING or when
  // the sequence does not continue.
  absl::StatusOr<bool> AppendResults(JobId id, const std::vector<JobResult>& results);
  // Ends a RUNNING job as kDone, kFailed (with `error`) or kCancelled and deletes its scans.
  absl::Status FinishJob(JobId id, JobState state, const std::string& error,
                         double finished_unix_s);
  // FinishJob's writes on another connection `db` of the same file, inside the transaction it
  // holds (MapStore::SaveMapAndThen), which the caller commits.
  static absl::Status FinishJobIn(Database& db, JobId id, JobState state,
                                  const std::string& error, double finished_unix_s);
  // A QUEUED job is cancelled at once; a RUNNING one is asked to stop (the worker ends it at its
  // next batch). FailedPrecondition for a job that has ended; NotFound for an unknown id.
  absl::StatusOr<JobInfo> CancelJob(JobId id, double now_unix_s);
  // Up to `limit` results from `from_seq` on, in order.
  absl::StatusOr<std::vector<JobResult>> ReadResults(JobId id, int64_t from_seq, int limit);
  // Puts every RUNNING job back to QUEUED with its results dropped (after a restart). Returns
  // how many.
  absl::StatusOr<int> RequeueInterrupted();

  Database* database() { return db_.get(); }

 private:
  explicit JobStore(std::unique_ptr<Database> db) : db_(std::move(db)) {}

  std::unique_ptr<Database> db_;
};

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_JOB_STORE_H_

#include "storage/job_store.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/scan_codec.h"
#include "storage/schema.h"
#include "storage/status_macros.h"

namespace panoloc::storage {
namespace {

constexpr char kSelectJob[] =
    "SELECT job_id, state, mode, map_name, use_odometry, created_unix_s, finished_unix_s, "
    "scans_total, scans_done, n_complete, n_partial, n_lost, cancel_requested, error, "
    "n_predicted, n_ambiguous FROM jobs";

bool ValidState(int64_t v) { return v >= 1 && v <= 5; }
bool ValidMode(int64_t v) { return v >= 0 && v <= 3; }
// core::PoseStatus: kComplete (0) .. kAmbiguous (4).
bool ValidStatus(int64_t v) { return v >= 0 && v <= 4; }

absl::StatusOr<JobInfo> ReadJobRow(const Statement& row) {
  JobInfo job;
  job.id = row.ColumnInt64(0);
  const int64_t state = row.ColumnInt64(1);
  const int64_t mode = row.ColumnInt64(2);
  if (!ValidState(state) || !ValidMode(mode)) {
    return absl::DataLossError(
        absl::StrCat("job ", job.id, ": invalid state ", state, " or mode ", mode));
  }
  job.state = static_cast<JobState>(state);
  job.spec.mode = static_cast<core::EngineMode>(mode);
  job.spec.map_name = row.ColumnText(3);
  job.spec.use_odometry = row.ColumnInt64(4) != 0;
  job.created_unix_s = row.ColumnDouble(5);
  if (!row.ColumnIsNull(6)) job.finished_unix_s = row.ColumnDouble(6);
  job.scans_total = row.ColumnInt64(7);
  job.scans_done = row.ColumnInt64(8);
  job.complete = row.ColumnInt64(9);
  job.partial = row.ColumnInt64(10);
  job.lost = row.ColumnInt64(11);
  job.cancel_requested = row.ColumnInt64(12) != 0;
  job.error = row.ColumnText(13);
  job.predicted = row.ColumnInt64(14);
  job.ambiguous = row.ColumnInt64(15);
  return job;
}

bool UsesMap(core::EngineMode mode) {
  return mode == core::EngineMode::kMapping || mode == core::EngineMode::kLocalizeOnly;
}

}  // namespace

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kDone:
      return "done";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

bool IsTerminal(JobState state) {
  return state == JobState::kDone || state == JobState::kFailed || state == JobState::kCancelled;
}

absl::StatusOr<std::unique_ptr<JobStore>> JobStore::Open(const std::string& path,
                                                         const DatabaseOptions& options) {
  PANOLOC_ASSIGN_OR_RETURN(std::unique_ptr<Database> db, OpenStoreDatabase(path, options));
  return std::unique_ptr<JobStore>(new JobStore(std::move(db)));
}

absl::StatusOr<JobId> JobStore::CreateJob(const JobSpec& spec, const std::vector<JobScan>& scans,
                                          double created_unix_s) {
  if (scans.empty()) return absl::InvalidArgumentError("scans: a job needs at least one scan");
  if (spec.mode == core::EngineMode::kLocalizeOnly && spec.map_name.empty()) {
    return absl::InvalidArgumentError("map_name: required for LOCALIZE_ONLY");
  }
  if (!UsesMap(spec.mode) && !spec.map_name.empty()) {
    return absl::InvalidArgumentError("map_name: only MAPPING and LOCALIZE_ONLY use a map");
  }
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef ins,
        db_->Prepare("INSERT INTO jobs(state, mode, map_name, use_odometry, created_unix_s, "
                     "scans_total) VALUES (?1, ?2, ?3, ?4, ?5, ?6)"));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(1, static_cast<int>(JobState::kQueued)));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(2, static_cast<int>(spec.mode)));
    PANOLOC_RETURN_IF_ERROR(ins->BindText(3, spec.map_name));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(4, spec.use_odometry ? 1 : 0));
    PANOLOC_RETURN_IF_ERROR(ins->BindDouble(5, created_unix_s));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(6, static_cast<int64_t>(scans.size())));
    PANOLOC_RETURN_IF_ERROR(ins->Run());
  }
  const JobId id = db_->LastInsertRowId();
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef ins,
      db_->Prepare("INSERT INTO job_scans(job_id, seq, odom_x_m, odom_y_m, odom_phi_rad, "
                   "format_version, data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)"));
  for (size_t i = 0; i < scans.size(); ++i) {
    ins->Reset();
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(2, static_cast<int64_t>(i)));
    if (const std::optional<core::Pose2>& odom = scans[i].odometry; odom.has_value()) {
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(3, odom->x()));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(4, odom->y()));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(5, odom->phi()));
    } else {
      PANOLOC_RETURN_IF_ERROR(ins->BindNull(3));
      PANOLOC_RETURN_IF_ERROR(ins->BindNull(4));
      PANOLOC_RETURN_IF_ERROR(ins->BindNull(5));
    }
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(6, kScanBlobVersion));
    const std::vector<uint8_t> blob = EncodeRawScan(scans[i].scan);
    PANOLOC_RETURN_IF_ERROR(ins->BindBlob(7, blob));
    PANOLOC_RETURN_IF_ERROR(ins->Run());
  }
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return id;
}

absl::StatusOr<JobInfo> JobStore::GetJob(JobId id) {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt,
                           db_->Prepare(absl::StrCat(kSelectJob, " WHERE job_id = ?1")));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, id));
  PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
  if (!row) return absl::NotFoundError(absl::StrCat("job ", id, " not found"));
  return ReadJobRow(*stmt);
}

absl::StatusOr<std::vector<JobInfo>> JobStore::ListJobs() {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt,
                           db_->Prepare(absl::StrCat(kSelectJob, " ORDER BY job_id")));
  std::vector<JobInfo> jobs;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    PANOLOC_ASSIGN_OR_RETURN(JobInfo job, ReadJobRow(*stmt));
    jobs.push_back(std::move(job));
  }
  return jobs;
}

absl::StatusOr<std::optional<JobInfo>> JobStore::ClaimNextQueued() {
  // The immediate transaction holds the write lock, so the select and the update are atomic
  // with respect to every other connection.
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  JobId id = -1;
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef stmt,
        db_->Prepare("SELECT job_id FROM jobs WHERE state = ?1 ORDER BY job_id LIMIT 1"));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, static_cast<int>(JobState::kQueued)));
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) return std::optional<JobInfo>();
    id = stmt->ColumnInt64(0);
  }
  {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef upd,
                             db_->Prepare("UPDATE jobs SET state = ?2 WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(2, static_cast<int>(JobState::kRunning)));
    PANOLOC_RETURN_IF_ERROR(upd->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(JobInfo job, GetJob(id));
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return std::optional<JobInfo>(std::move(job));
}

absl::StatusOr<std::vector<JobScan>> JobStore::LoadScans(JobId id, int64_t from_seq, int limit) {
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("SELECT seq, odom_x_m, odom_y_m, odom_phi_rad, data FROM job_scans "
                   "WHERE job_id = ?1 AND seq >= ?2 ORDER BY seq LIMIT ?3"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, id));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, from_seq));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(3, limit));
  std::vector<JobScan> scans;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    const int64_t seq = stmt->ColumnInt64(0);
    if (seq != from_seq + static_cast<int64_t>(scans.size())) {
      return absl::DataLossError(absl::StrCat("job ", id, ": scan ",
                                              from_seq + static_cast<int64_t>(scans.size()),
                                              " is missing"));
    }
    JobScan scan;
    if (!stmt->ColumnIsNull(1)) {
      scan.odometry =
          core::Pose2(stmt->ColumnDouble(1), stmt->ColumnDouble(2), stmt->ColumnDouble(3));
    }
    absl::StatusOr<core::Scan> decoded = DecodeRawScan(stmt->ColumnBlob(4));
    if (!decoded.ok()) {
      return Annotate(decoded.status(), absl::StrCat("job ", id, " scan ", seq, " blob"));
    }
    scan.scan = *std::move(decoded);
    scans.push_back(std::move(scan));
  }
  return scans;
}

absl::StatusOr<bool> JobStore::AppendResults(JobId id, const std::vector<JobResult>& results) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_ASSIGN_OR_RETURN(JobInfo job, GetJob(id));
  if (job.state != JobState::kRunning) {
    return absl::FailedPreconditionError(
        absl::StrCat("job ", id, " is ", JobStateName(job.state), ", not running"));
  }
  int64_t complete = 0;
  int64_t partial = 0;
  int64_t lost = 0;
  int64_t predicted = 0;
  int64_t ambiguous = 0;
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef ins,
        db_->Prepare("INSERT INTO job_results(job_id, seq, stamp_s, status, x_m, y_m, phi_rad, "
                     "c_xx, c_xy, c_xphi, c_yy, c_yphi, c_phiphi, frame_id, node_id, q, "
                     "ambiguous) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, "
                     "?13, ?14, ?15, ?16, ?17)"));
    for (size_t i = 0; i < results.size(); ++i) {
      const JobResult& r = results[i];
      if (r.seq != job.scans_done + static_cast<int64_t>(i)) {
        return absl::FailedPreconditionError(absl::StrCat(
            "job ", id, ": result ", r.seq, " does not continue at ",
            job.scans_done + static_cast<int64_t>(i)));
      }
      const Eigen::Matrix3d& c = r.covariance;
      ins->Reset();
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(1, id));
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(2, r.seq));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(3, r.stamp_s));
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(4, static_cast<int>(r.status)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(5, r.pose.x()));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(6, r.pose.y()));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(7, r.pose.phi()));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(8, c(0, 0)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(9, c(0, 1)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(10, c(0, 2)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(11, c(1, 1)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(12, c(1, 2)));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(13, c(2, 2)));
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(14, r.frame));
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(15, r.node));
      PANOLOC_RETURN_IF_ERROR(ins->BindDouble(16, r.q));
      PANOLOC_RETURN_IF_ERROR(ins->BindInt64(17, r.ambiguous ? 1 : 0));
      PANOLOC_RETURN_IF_ERROR(ins->Run());
      switch (r.status) {
        case core::PoseStatus::kComplete:
          ++complete;
          break;
        case core::PoseStatus::kPartial:
          ++partial;
          break;
        case core::PoseStatus::kLost:
          ++lost;
          break;
        case core::PoseStatus::kPredicted:
          ++predicted;
          break;
        case core::PoseStatus::kAmbiguous:
          ++ambiguous;
          break;
      }
    }
  }
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef upd,
        db_->Prepare("UPDATE jobs SET scans_done = scans_done + ?2, n_complete = n_complete + ?3, "
                     "n_partial = n_partial + ?4, n_lost = n_lost + ?5, "
                     "n_predicted = n_predicted + ?6, n_ambiguous = n_ambiguous + ?7 "
                     "WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(2, static_cast<int64_t>(results.size())));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(3, complete));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(4, partial));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(5, lost));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(6, predicted));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(7, ambiguous));
    PANOLOC_RETURN_IF_ERROR(upd->Run());
  }
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return job.cancel_requested;
}

absl::Status JobStore::FinishJob(JobId id, JobState state, const std::string& error,
                                 double finished_unix_s) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(FinishJobIn(*db_, id, state, error, finished_unix_s));
  return txn.Commit();
}

absl::Status JobStore::FinishJobIn(Database& db, JobId id, JobState state,
                                   const std::string& error, double finished_unix_s) {
  if (!IsTerminal(state)) {
    return absl::InvalidArgumentError(
        absl::StrCat("state: ", JobStateName(state), " does not end a job"));
  }
  if (!db.InTransaction()) return absl::FailedPreconditionError("FinishJobIn needs a transaction");
  {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef sel,
                             db.Prepare("SELECT state FROM jobs WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(sel->BindInt64(1, id));
    PANOLOC_ASSIGN_OR_RETURN(bool row, sel->Step());
    if (!row) return absl::NotFoundError(absl::StrCat("job ", id, " not found"));
    const auto current = static_cast<JobState>(sel->ColumnInt64(0));
    if (current != JobState::kRunning) {
      return absl::FailedPreconditionError(
          absl::StrCat("job ", id, " is ", JobStateName(current), ", not running"));
    }
  }
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef upd,
        db.Prepare("UPDATE jobs SET state = ?2, error = ?3, finished_unix_s = ?4 "
                   "WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(2, static_cast<int>(state)));
    PANOLOC_RETURN_IF_ERROR(upd->BindText(3, error));
    PANOLOC_RETURN_IF_ERROR(upd->BindDouble(4, finished_unix_s));
    PANOLOC_RETURN_IF_ERROR(upd->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(StatementRef del, db.Prepare("DELETE FROM job_scans WHERE job_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(del->BindInt64(1, id));
  return del->Run();
}

absl::StatusOr<JobInfo> JobStore::CancelJob(JobId id, double now_unix_s) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_ASSIGN_OR_RETURN(JobInfo job, GetJob(id));
  if (IsTerminal(job.state)) {
    return absl::FailedPreconditionError(
        absl::StrCat("job ", id, " has already ended (", JobStateName(job.state), ")"));
  }
  if (job.state == JobState::kQueued) {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef upd,
        db_->Prepare("UPDATE jobs SET state = ?2, finished_unix_s = ?3, cancel_requested = 1 "
                     "WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(2, static_cast<int>(JobState::kCancelled)));
    PANOLOC_RETURN_IF_ERROR(upd->BindDouble(3, now_unix_s));
    PANOLOC_RETURN_IF_ERROR(upd->Run());
    PANOLOC_ASSIGN_OR_RETURN(StatementRef del,
                             db_->Prepare("DELETE FROM job_scans WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(del->Run());
  } else {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef upd,
                             db_->Prepare("UPDATE jobs SET cancel_requested = 1 WHERE job_id = ?1"));
    PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, id));
    PANOLOC_RETURN_IF_ERROR(upd->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(JobInfo updated, GetJob(id));
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return updated;
}

absl::StatusOr<std::vector<JobResult>> JobStore::ReadResults(JobId id, int64_t from_seq,
                                                             int limit) {
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("SELECT seq, stamp_s, status, x_m, y_m, phi_rad, c_xx, c_xy, c_xphi, c_yy, "
                   "c_yphi, c_phiphi, frame_id, node_id, q, ambiguous FROM job_results "
                   "WHERE job_id = ?1 AND seq >= ?2 ORDER BY seq LIMIT ?3"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, id));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, from_seq));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(3, limit));
  std::vector<JobResult> results;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    JobResult r;
    r.seq = stmt->ColumnInt64(0);
    r.stamp_s = stmt->ColumnDouble(1);
    const int64_t status = stmt->ColumnInt64(2);
    if (!ValidStatus(status)) {
      return absl::DataLossError(
          absl::StrCat("job ", id, " result ", r.seq, ": invalid status ", status));
    }
    r.status = static_cast<core::PoseStatus>(status);
    r.pose = core::Pose2(stmt->ColumnDouble(3), stmt->ColumnDouble(4), stmt->ColumnDouble(5));
    Eigen::Matrix3d& c = r.covariance;
    c(0, 0) = stmt->ColumnDouble(6);
    c(0, 1) = c(1, 0) = stmt->ColumnDouble(7);
    c(0, 2) = c(2, 0) = stmt->ColumnDouble(8);
    c(1, 1) = stmt->ColumnDouble(9);
    c(1, 2) = c(2, 1) = stmt->ColumnDouble(10);
    c(2, 2) = stmt->ColumnDouble(11);
    r.frame = stmt->ColumnInt64(12);
    r.node = stmt->ColumnInt64(13);
    r.q = stmt->ColumnDouble(14);
    r.ambiguous = stmt->ColumnInt64(15) != 0;
    results.push_back(r);
  }
  return results;
}

absl::StatusOr<int> JobStore::RequeueInterrupted() {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef del,
        db_->Prepare("DELETE FROM job_results WHERE job_id IN "
                     "(SELECT job_id FROM jobs WHERE state = ?1)"));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(1, static_cast<int>(JobState::kRunning)));
    PANOLOC_RETURN_IF_ERROR(del->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef upd,
      db_->Prepare("UPDATE jobs SET state = ?2, scans_done = 0, n_complete = 0, n_partial = 0, "
                   "n_lost = 0, n_predicted = 0, n_ambiguous = 0 WHERE state = ?1"));
  PANOLOC_RETURN_IF_ERROR(upd->BindInt64(1, static_cast<int>(JobState::kRunning)));
  PANOLOC_RETURN_IF_ERROR(upd->BindInt64(2, static_cast<int>(JobState::kQueued)));
  PANOLOC_RETURN_IF_ERROR(upd->Run());
  const int changed = db_->Changes();
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return changed;
}

}  // namespace panoloc::storage

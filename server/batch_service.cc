#include "server/batch_service.h"

#include <deque>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "hw/carmen_log.h"
#include "hw/odometry_interpolation.h"
#include "server/conversions.h"
#include "server/service_util.h"
#include "server/services.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using internal::Authorize;
using internal::Defer;
using internal::FailedWriter;
using internal::Invalid;
using internal::Reject;

// Results read from the store per step of a results stream.
constexpr int kResultsPerRead = 256;

// The scans of a CARMEN log upload: the laser lines of the first laser type in the log, with
// their odometry pose where the line type logs one, else (RAWLASER) the ODOM lines' pose
// interpolated at the scan's stamp where the log has ODOM lines around it (hw::LaserOdometry).
absl::StatusOr<std::vector<storage::JobScan>> ScansFromLog(std::string bytes) {
  absl::StatusOr<std::string> text =
      hw::DecompressLogBytes(std::move(bytes), kMaxDecompressedLogBytes);
  if (!text.ok()) {
    return absl::Status(text.status().code(), absl::StrCat("carmen_log_chunk: ",
                                                           text.status().message()));
  }
  absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(*text);
  if (!log.ok()) {
    return absl::Status(log.status().code(),
                        absl::StrCat("carmen_log_chunk: ", log.status().message()));
  }
  const std::vector<hw::OdometryRecord> odometry = hw::TimeOrderedOdometry(*log);
  std::vector<storage::JobScan> scans;
  std::optional<hw::LaserKind> kind;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    if (!kind.has_value()) kind = laser->kind;
    if (laser->kind != *kind) continue;
    storage::JobScan scan;
    scan.scan = laser->scan;
    scan.odometry = hw::LaserOdometry(*laser, odometry);
    // The results carry the stamp back as a Timestamp (1e308 was cast to INT64_MIN), and the
    // odometry feeds the engine's arithmetic: both must be representable.
    const std::string field = absl::StrCat("carmen_log_chunk: laser scan ", scans.size());
    if (absl::Status s = ValidateStamp(scan.scan.stamp_s(), field + " timestamp"); !s.ok()) {
      return s;
    }
    if (scan.odometry.has_value()) {
      if (absl::Status s = ValidatePose(*scan.odometry, field + " odometry"); !s.ok()) return s;
    }
    scans.push_back(std::move(scan));
  }
  if (scans.empty()) {
    // Say why when laser lines were there but malformed (a sensor step of 3e-9 rad, ...).
    return Invalid("carmen_log_chunk",
                   log->stats.skipped_messages.empty()
                       ? std::string("the log has no laser lines")
                       : absl::StrCat("the log has no valid laser lines; ",
                                      log->stats.skipped_lines, " skipped, the first: ",
                                      log->stats.skipped_messages.front()));
  }
  return scans;
}

// Collects an upload (header, then scans or log bytes), then creates the job on the executor.
class SubmitReader final : public grpc::ServerReadReactor<v1::SubmitJobRequest> {
 public:
  SubmitReader(BatchRunner* runner, Executor* executor, v1::Job* response)
      : runner_(runner), executor_(executor), response_(response) {
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (ok) {
      if (absl::Status s = Take(); !s.ok()) {
        Finish(ToGrpcStatus(s));
        return;
      }
      request_.Clear();
      StartRead(&request_);
      return;
    }
    // The client closed its side: the upload is complete.
    if (!have_header_) {
      Finish(ToGrpcStatus(Invalid("header", "the first message must be the job header")));
      return;
    }
    const bool scheduled = executor_->Schedule([this] { Finish(ToGrpcStatus(Create())); });
    if (!scheduled) Finish(ToGrpcStatus(absl::UnavailableError("server shutting down")));
  }
  void OnDone() override { delete this; }

 private:
  absl::Status Take() {
    switch (request_.payload_case()) {
      case v1::SubmitJobRequest::kHeader: {
        if (have_header_) return Invalid("header", "only the first message may be the header");
        const v1::JobHeader& h = request_.header();
        absl::StatusOr<core::EngineMode> mode = ModeFromProto(h.mode(), "header.mode");
        if (!mode.ok()) return mode.status();
        spec_.mode = *mode;
        if (!h.map_name().empty()) {
          if (absl::Status s = ValidateMapName(h.map_name(), "header.map_name"); !s.ok()) {
            return s;
          }
        }
        spec_.map_name = h.map_name();
        spec_.use_odometry = h.use_odometry();
        if (spec_.mode == core::EngineMode::kLocalizeOnly && spec_.map_name.empty()) {
          return Invalid("header.map_name", "required for LOCALIZE_ONLY");
        }
        if ((spec_.mode == core::EngineMode::kChained ||
             spec_.mode == core::EngineMode::kBestMatch) &&
            !spec_.map_name.empty()) {
          return Invalid("header.map_name", "only MAPPING and LOCALIZE_ONLY use a map");
        }
        have_header_ = true;
        return absl::OkStatus();
      }
      case v1::SubmitJobRequest::kScan: {
        if (!have_header_) return Invalid("header", "the first message must be the job header");
        if (!log_.empty()) return Invalid("scan", "a job is either scans or one CARMEN log");
        const std::string field = absl::StrCat("scan[", scans_.size(), "]");
        if (static_cast<int64_t>(scans_.size()) >= runner_->options().max_scans_per_job) {
          return Invalid(field, absl::StrCat("at most ", runner_->options().max_scans_per_job,
                                             " scans per job"));
        }
        absl::StatusOr<core::Scan> scan = ScanFromProto(request_.scan(), field);
        if (!scan.ok()) return scan.status();
        scans_.push_back(storage::JobScan{*std::move(scan), std::nullopt});
        return absl::OkStatus();
      }
      case v1::SubmitJobRequest::kCarmenLogChunk: {
        if (!have_header_) return Invalid("header", "the first message must be the job header");
        if (!scans_.empty()) {
          return Invalid("carmen_log_chunk", "a job is either scans or one CARMEN log");
        }
        if (log_.size() + request_.carmen_log_chunk().size() > kMaxUploadLogBytes) {
          return Invalid("carmen_log_chunk",
                         absl::StrCat("the log exceeds ", kMaxUploadLogBytes, " bytes"));
        }
        log_ += request_.carmen_log_chunk();
        return absl::OkStatus();
      }
      case v1::SubmitJobRequest::PAYLOAD_NOT_SET:
        break;
    }
    return Invalid("payload", "empty message");
  }

  absl::Status Create() {
    if (!log_.empty()) {
      absl::StatusOr<std::vector<storage::JobScan>> scans = ScansFromLog(std::move(log_));
      if (!scans.ok()) return scans.status();
      scans_ = std::move(*scans);
    }
    if (scans_.empty()) return Invalid("scan", "the job has no scans");
    absl::StatusOr<storage::JobInfo> job = runner_->Submit(spec_, scans_);
    if (!job.ok()) return job.status();
    ToProto(*job, response_);
    return absl::OkStatus();
  }

  BatchRunner* const runner_;
  Executor* const executor_;
  v1::Job* const response_;
  v1::SubmitJobRequest request_;
  bool have_header_ = false;
  storage::JobSpec spec_;
  std::vector<storage::JobScan> scans_;
  std::string log_;
};

// Streams a job's results in order and follows it until it ends: results are read from the
// store on the executor, at most one write is in flight, and a read that finds nothing new waits
// for the runner's change notification instead of polling.
class ResultsWriter final : public grpc::ServerWriteReactor<v1::PoseUpdate> {
 public:
  ResultsWriter(BatchRunner* runner, Executor* executor, storage::JobId id, int64_t from_seq)
      : runner_(runner), executor_(executor), id_(id) {
    // Not under mu_: the runner calls OnChange with its watcher lock held.
    watch_ = runner_->Watch([this] { OnChange(); });
    {
      absl::MutexLock lock(&mu_);
      next_seq_ = from_seq;
      ScheduleReadLocked();
    }
    Pump();  // finishes at once if the read could not be scheduled
  }

  void OnWriteDone(bool ok) override {
    {
      absl::MutexLock lock(&mu_);
      writing_ = false;
      if (!ok) broken_ = true;
    }
    Pump();
  }
  void OnCancel() override {
    {
      absl::MutexLock lock(&mu_);
      broken_ = true;
    }
    Pump();
  }
  void OnDone() override {
    runner_->Unwatch(watch_);  // no OnChange runs after this
    bool last;
    {
      absl::MutexLock lock(&mu_);
      done_ = true;
      last = pending_reads_ == 0;
    }
    if (last) delete this;
  }

 private:
  void OnChange() {
    absl::MutexLock lock(&mu_);
    ++changes_;
    if (!waiting_ || finished_) return;
    waiting_ = false;
    ScheduleReadLocked();
  }

  void ScheduleReadLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    reading_ = true;
    ++pending_reads_;
    if (!executor_->Schedule([this] { Read(); })) {
      reading_ = false;
      --pending_reads_;
      end_ = absl::UnavailableError("server shutting down");
    }
  }

  void Read() {
    int64_t from;
    int64_t changes_before;
    {
      absl::MutexLock lock(&mu_);
      from = next_seq_;
      changes_before = changes_;
    }
    // The state first: a job that has ended has committed all its results.
    absl::StatusOr<storage::JobInfo> job = runner_->Get(id_);
    absl::StatusOr<std::vector<storage::JobResult>> results =
        job.ok() ? runner_->Results(id_, from, kResultsPerRead)
                 : absl::StatusOr<std::vector<storage::JobResult>>(job.status());
    bool gone = false;
    bool delete_self = false;
    {
      absl::MutexLock lock(&mu_);
      --pending_reads_;
      reading_ = false;
      if (done_) {
        gone = true;
        delete_self = pending_reads_ == 0;
      } else if (!results.ok()) {
        end_ = results.status();
      } else {
        mode_ = job->spec.mode;
        for (storage::JobResult& r : *results) buffer_.push_back(std::move(r));
        next_seq_ += static_cast<int64_t>(results->size());
        const bool all_read = static_cast<int>(results->size()) < kResultsPerRead;
        if (storage::IsTerminal(job->state) && all_read) {
          end_ = EndStatus(*job);
        } else if (results->empty() && changes_ == changes_before) {
          waiting_ = true;  // OnChange schedules the next read
        }
      }
    }
    if (delete_self) delete this;
    if (gone) return;
    Pump();
  }

  static absl::Status EndStatus(const storage::JobInfo& job) {
    switch (job.state) {
      case storage::JobState::kFailed:
        return absl::AbortedError(absl::StrCat("job ", job.id, " failed: ", job.error));
      case storage::JobState::kCancelled:
        return absl::CancelledError(absl::StrCat("job ", job.id, " was cancelled"));
      default:
        return absl::OkStatus();
    }
  }

  // Starts the next write, the next read, or finishes; never blocks.
  void Pump() {
    enum class Action { kNone, kWrite, kFinish };
    Action action = Action::kNone;
    grpc::Status status;
    {
      absl::MutexLock lock(&mu_);
      if (writing_ || finished_) return;
      if (broken_) {
        finished_ = true;
        status = ToGrpcStatus(absl::CancelledError("stream cancelled"));
        action = Action::kFinish;
      } else if (!buffer_.empty()) {
        message_.Clear();
        ToProto(buffer_.front(), mode_, &message_);
        buffer_.pop_front();
        writing_ = true;
        action = Action::kWrite;
      } else if (end_.has_value()) {
        finished_ = true;
        status = ToGrpcStatus(*end_);
        action = Action::kFinish;
      } else if (!reading_ && !waiting_) {
        ScheduleReadLocked();
        if (end_.has_value() && !reading_) {
          finished_ = true;
          status = ToGrpcStatus(*end_);
          action = Action::kFinish;
        }
      }
    }
    if (action == Action::kWrite) StartWrite(&message_);
    if (action == Action::kFinish) Finish(status);
  }

  BatchRunner* const runner_;
  Executor* const executor_;
  const storage::JobId id_;
  BatchRunner::WatchId watch_ = -1;

  absl::Mutex mu_;
  int64_t next_seq_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t changes_ ABSL_GUARDED_BY(mu_) = 0;
  int pending_reads_ ABSL_GUARDED_BY(mu_) = 0;
  bool reading_ ABSL_GUARDED_BY(mu_) = false;
  bool waiting_ ABSL_GUARDED_BY(mu_) = false;
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool broken_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  bool done_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<absl::Status> end_ ABSL_GUARDED_BY(mu_);
  core::EngineMode mode_ ABSL_GUARDED_BY(mu_) = core::EngineMode::kMapping;
  std::deque<storage::JobResult> buffer_ ABSL_GUARDED_BY(mu_);
  v1::PoseUpdate message_;  // owned by the write in flight
};

absl::Status ValidateJobId(int64_t id) {
  return id > 0 ? absl::OkStatus() : Invalid("id", "must be > 0");
}

}  // namespace

grpc::ServerReadReactor<v1::SubmitJobRequest>* BatchService::SubmitJob(
    grpc::CallbackServerContext* context, v1::Job* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) {
    return new internal::FailedReader<v1::SubmitJobRequest>(s);
  }
  return new SubmitReader(runner_, executor_, response);
}

grpc::ServerUnaryReactor* BatchService::GetJob(grpc::CallbackServerContext* context,
                                               const v1::GetJobRequest* request,
                                               v1::Job* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateJobId(request->id()); !s.ok()) return Reject(context, s);
  return Defer(context, executor_, [this, id = request->id(), response] {
    absl::StatusOr<storage::JobInfo> job = runner_->Get(id);
    if (!job.ok()) return job.status();
    ToProto(*job, response);
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::PoseUpdate>* BatchService::StreamResults(
    grpc::CallbackServerContext* context, const v1::StreamResultsRequest* request) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) {
    return new FailedWriter<v1::PoseUpdate>(s);
  }
  if (absl::Status s = ValidateJobId(request->id()); !s.ok()) {
    return new FailedWriter<v1::PoseUpdate>(s);
  }
  if (request->from_sequence() < 0) {
    return new FailedWriter<v1::PoseUpdate>(Invalid("from_sequence", "must be >= 0"));
  }
  return new ResultsWriter(runner_, executor_, request->id(), request->from_sequence());
}

grpc::ServerUnaryReactor* BatchService::CancelJob(grpc::CallbackServerContext* context,
                                                  const v1::CancelJobRequest* request,
                                                  v1::Job* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) {
    return Reject(context, s);
  }
  if (absl::Status s = ValidateJobId(request->id()); !s.ok()) return Reject(context, s);
  return Defer(context, executor_, [this, id = request->id(), response] {
    absl::StatusOr<storage::JobInfo> job = runner_->Cancel(id);
    if (!job.ok()) return job.status();
    ToProto(*job, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* BatchService::ListJobs(grpc::CallbackServerContext* context,
                                                 const v1::ListJobsRequest* /*request*/,
                                                 v1::ListJobsResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  return Defer(context, executor_, [this, response] {
    absl::StatusOr<std::vector<storage::JobInfo>> jobs = runner_->List();
    if (!jobs.ok()) return jobs.status();
    for (const storage::JobInfo& job : *jobs) ToProto(job, response->add_jobs());
    return absl::OkStatus();
  });
}

}  // namespace panoloc::server

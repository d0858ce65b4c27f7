#include "server/batch_runner.h"

#include <algorithm>
#include <cstdio>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/map_store.h"

namespace panoloc::server {
namespace {

double NowUnix() { return absl::ToDoubleSeconds(absl::Now() - absl::UnixEpoch()); }

const absl::Status& StatusOf(const absl::Status& status) { return status; }
template <typename T>
const absl::Status& StatusOf(const absl::StatusOr<T>& result) {
  return result.status();
}

storage::JobResult ToResult(int64_t seq, double stamp_s, const core::PoseEstimate& e) {
  storage::JobResult r;
  r.seq = seq;
  r.stamp_s = stamp_s;
  r.status = e.status;
  r.pose = e.pose;
  r.covariance = e.covariance;
  r.frame = e.frame;
  r.node = e.node;
  r.q = e.q;
  r.ambiguous = e.ambiguous;
  return r;
}

}  // namespace

absl::StatusOr<std::unique_ptr<BatchRunner>> BatchRunner::Create(BatchRunnerOptions options) {
  if (options.db_path.empty()) return absl::InvalidArgumentError("db_path: required");
  if (options.num_workers < 1) return absl::InvalidArgumentError("num_workers: must be >= 1");
  if (options.scans_per_commit < 1) {
    return absl::InvalidArgumentError("scans_per_commit: must be >= 1");
  }
  if (options.max_scans_per_job < 1) {
    return absl::InvalidArgumentError("max_scans_per_job: must be >= 1");
  }
  if (options.idle_poll <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("idle_poll: must be > 0");
  }
  if (options.busy_retry < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("busy_retry: must be >= 0");
  }
  if (absl::Status s = storage::Validate(options.database); !s.ok()) return s;
  if (absl::StatusOr<core::Engine> probe = core::Engine::Create(options.engine); !probe.ok()) {
    return probe.status();
  }
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store =
      storage::JobStore::Open(options.db_path);
  if (!store.ok()) return store.status();
  // Jobs a previous process left running start again from their first scan.
  if (absl::StatusOr<int> requeued = (*store)->RequeueInterrupted(); !requeued.ok()) {
    return requeued.status();
  }
  return std::unique_ptr<BatchRunner>(new BatchRunner(std::move(options), std::move(*store)));
}

BatchRunner::BatchRunner(BatchRunnerOptions options, std::unique_ptr<storage::JobStore> store)
    : options_(std::move(options)), store_(std::move(store)) {}

BatchRunner::~BatchRunner() { Stop(); }

void BatchRunner::Start() {
  absl::MutexLock lock(&work_mu_);
  if (started_ || stopping_) return;
  started_ = true;
  for (int i = 0; i < options_.num_workers; ++i) workers_.emplace_back([this] { Work(); });
}

void BatchRunner::Stop() {
  {
    absl::MutexLock lock(&work_mu_);
    stopping_ = true;
  }
  for (std::thread& t : workers_) {
    if (t.joinable()) t.join();
  }
  workers_.clear();
}

absl::StatusOr<storage::JobInfo> BatchRunner::Submit(const storage::JobSpec& spec,
                                                     const std::vector<storage::JobScan>& scans) {
  if (scans.empty()) return absl::InvalidArgumentError("scans: the job has no scans");
  if (static_cast<int64_t>(scans.size()) > options_.max_scans_per_job) {
    return absl::InvalidArgumentError(
        absl::StrCat("scans: ", scans.size(), " scans, at most ", options_.max_scans_per_job));
  }
  if (spec.mode == core::EngineMode::kLocalizeOnly && !spec.map_name.empty()) {
    absl::StatusOr<std::unique_ptr<storage::MapStore>> maps =
        storage::MapStore::Open(options_.db_path);
    if (!maps.ok()) return maps.status();
    if (absl::StatusOr<storage::MapId> id = (*maps)->FindMap(spec.map_name); !id.ok()) {
      return id.status();
    }
  }
  absl::StatusOr<storage::JobInfo> job;
  {
    absl::MutexLock lock(&store_mu_);
    absl::StatusOr<storage::JobId> id = store_->CreateJob(spec, scans, NowUnix());
    if (!id.ok()) return id.status();
    job = store_->GetJob(*id);
  }
  {
    absl::MutexLock lock(&work_mu_);
    ++submitted_;
  }
  Notify();
  return job;
}

absl::StatusOr<storage::JobInfo> BatchRunner::Get(storage::JobId id) {
  absl::MutexLock lock(&store_mu_);
  return store_->GetJob(id);
}

absl::StatusOr<std::vector<storage::JobInfo>> BatchRunner::List() {
  absl::MutexLock lock(&store_mu_);
  return store_->ListJobs();
}

absl::StatusOr<storage::JobInfo> BatchRunner::Cancel(storage::JobId id) {
  absl::StatusOr<storage::JobInfo> job;
  {
    absl::MutexLock lock(&store_mu_);
    job = store_->CancelJob(id, NowUnix());
  }
  if (job.ok()) Notify();
  return job;
}

absl::StatusOr<std::vector<storage::JobResult>> BatchRunner::Results(storage::JobId id,
                                                                     int64_t from_seq,
                                                                     int limit) {
  absl::MutexLock lock(&store_mu_);
  if (absl::StatusOr<storage::JobInfo> job = store_->GetJob(id); !job.ok()) return job.status();
  return store_->ReadResults(id, from_seq, limit);
}

BatchRunner::WatchId BatchRunner::Watch(std::function<void()> on_change) {
  absl::MutexLock lock(&watch_mu_);
  const WatchId id = next_watch_++;
  watchers_.emplace(id, std::move(on_change));
  return id;
}

void BatchRunner::Unwatch(WatchId id) {
  absl::MutexLock lock(&watch_mu_);
  watchers_.erase(id);
}

void BatchRunner::Notify() {
  absl::MutexLock lock(&watch_mu_);
  for (const auto& [id, callback] : watchers_) callback();
}

template <typename Result>
Result BatchRunner::RetryWhileBusy(const std::function<Result()>& write) {
  const absl::Time give_up = absl::Now() + options_.busy_retry;
  absl::Duration pause = absl::Milliseconds(10);
  while (true) {
    Result result = write();
    const absl::Status& status = StatusOf(result);
    // Unavailable is SQLITE_BUSY / SQLITE_LOCKED (storage/sqlite.h); the transaction was rolled
    // back, so the write can be made again.
    if (status.code() != absl::StatusCode::kUnavailable || absl::Now() >= give_up) return result;
    absl::MutexLock lock(&work_mu_);
    auto stopping = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(work_mu_) { return stopping_; };
    if (work_mu_.AwaitWithTimeout(absl::Condition(&stopping), pause)) return result;
    pause = std::min(2 * pause, absl::Seconds(1));
  }
}

void BatchRunner::Work() {
  absl::StatusOr<std::unique_ptr<storage::JobStore>> store =
      storage::JobStore::Open(options_.db_path, options_.database);
  if (!store.ok()) {
    std::fprintf(stderr, "panoloc batch: worker cannot open %s: %s\n", options_.db_path.c_str(),
                 std::string(store.status().message()).c_str());
    return;
  }
  int64_t seen_submitted = 0;
  while (true) {
    {
      absl::MutexLock lock(&work_mu_);
      if (stopping_) return;
      seen_submitted = submitted_;
    }
    absl::StatusOr<std::optional<storage::JobInfo>> job = (*store)->ClaimNextQueued();
    if (job.ok() && job->has_value()) {
      RunJob(**store, **job);
      continue;
    }
    if (!job.ok()) {
      std::fprintf(stderr, "panoloc batch: claiming a job: %s\n",
                   std::string(job.status().message()).c_str());
    }
    // Idle: wait for a submission, a stop, or the poll interval (jobs of other processes).
    absl::MutexLock lock(&work_mu_);
    auto woken = [this, seen_submitted]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(work_mu_) {
      return stopping_ || submitted_ != seen_submitted;
    };
    work_mu_.AwaitWithTimeout(absl::Condition(&woken), options_.idle_poll);
  }
}

void BatchRunner::RunJob(storage::JobStore& store, const storage::JobInfo& job) {
  bool cancelled = job.cancel_requested;
  bool finished = false;
  absl::Status status =
      cancelled ? absl::OkStatus() : RunJobScans(store, job, &cancelled, &finished);
  if (status.ok() && finished) {  // ended with its map, in the map's transaction
    Notify();
    return;
  }
  {
    absl::MutexLock lock(&work_mu_);
    // Stopped mid-job: it stays RUNNING and is re-queued by the next start.
    if (stopping_ && status.code() == absl::StatusCode::kAborted) return;
  }
  storage::JobState end = storage::JobState::kDone;
  std::string error;
  if (!status.ok()) {
    end = storage::JobState::kFailed;
    error = std::string(status.message());
  } else if (cancelled) {
    end = storage::JobState::kCancelled;
  }
  if (absl::Status s = RetryWhileBusy<absl::Status>(
          [&] { return store.FinishJob(job.id, end, error, NowUnix()); });
      !s.ok()) {
    std::fprintf(stderr, "panoloc batch: ending job %lld: %s\n", static_cast<long long>(job.id),
                 std::string(s.message()).c_str());
  }
  Notify();
}

absl::Status BatchRunner::RunJobScans(storage::JobStore& store, const storage::JobInfo& job,
                                      bool* cancelled, bool* finished) {
  absl::StatusOr<std::vector<storage::JobScan>> first = store.LoadScans(job.id, 0, 1);
  if (!first.ok()) return first.status();
  if (first->empty()) return absl::DataLossError(absl::StrCat("job ", job.id, " has no scans"));
  const core::SensorInfo& sensor = first->front().scan.sensor();
  core::EngineOptions engine_options =
      options_.adapt_to_sensor && !sensor.IsPanoramic()
          ? core::EngineOptionsForSensor(sensor, job.spec.mode)
          : options_.engine;
  engine_options.mode = job.spec.mode;
  engine_options.use_odometry = job.spec.use_odometry;
  // A map being made keeps its raw scans: OptimizeMap verifies loops at point level with them
  // and export-grid casts their rays (the scan blobs hold only the segments).
  if (job.spec.mode == core::EngineMode::kMapping) engine_options.keep_raw_scans = true;
  core::GraphMap map;
  std::unique_ptr<storage::MapStore> maps;
  storage::MapId map_id = -1;
  int64_t loaded_revision = 0;
  if (!job.spec.map_name.empty()) {
    absl::StatusOr<std::unique_ptr<storage::MapStore>> opened =
        storage::MapStore::Open(options_.db_path, storage::MapStoreOptions{options_.database});
    if (!opened.ok()) return opened.status();
    maps = std::move(*opened);
    absl::StatusOr<storage::MapId> id = job.spec.mode == core::EngineMode::kMapping
                                            ? maps->FindOrCreateMap(job.spec.map_name)
                                            : maps->FindMap(job.spec.map_name);
    if (!id.ok()) return id.status();
    map_id = *id;
    // The map with its revision, read in one transaction.
    absl::StatusOr<storage::StoredMap> loaded = maps->LoadStoredMap(map_id);
    if (!loaded.ok()) return loaded.status();
    map = std::move(loaded->graph);
    loaded_revision = loaded->revision;
  }
  absl::StatusOr<core::Engine> engine = core::Engine::Create(engine_options, std::move(map));
  if (!engine.ok()) return engine.status();

  int64_t seq = 0;
  while (seq < job.scans_total) {
    {
      absl::MutexLock lock(&work_mu_);
      if (stopping_) return absl::AbortedError("server stopping");
    }
    absl::StatusOr<std::vector<storage::JobScan>> scans =
        store.LoadScans(job.id, seq, options_.scans_per_commit);
    if (!scans.ok()) return scans.status();
    if (scans->empty()) {
      return absl::DataLossError(absl::StrCat("job ", job.id, ": scan ", seq, " is missing"));
    }
    std::vector<storage::JobResult> results;
    results.reserve(scans->size());
    for (const storage::JobScan& s : *scans) {
      absl::StatusOr<core::SegmentScan> segments =
          core::ExtractSegments(s.scan, options_.extractor);
      if (!segments.ok()) {
        return absl::Status(segments.status().code(),
                            absl::StrCat("scan ", seq, ": ", segments.status().message()));
      }
      absl::StatusOr<core::PoseEstimate> estimate =
          engine->Process(*segments, std::optional<core::Scan>(s.scan), s.odometry);
      if (!estimate.ok()) {
        return absl::Status(estimate.status().code(),
                            absl::StrCat("scan ", seq, ": ", estimate.status().message()));
      }
      results.push_back(ToResult(seq, s.scan.stamp_s(), *estimate));
      ++seq;
    }
    absl::StatusOr<bool> cancel = RetryWhileBusy<absl::StatusOr<bool>>(
        [&] { return store.AppendResults(job.id, results); });
    if (!cancel.ok()) return cancel.status();
    Notify();
    if (*cancel) {
      *cancelled = true;
      return absl::OkStatus();
    }
  }
  if (maps != nullptr && job.spec.mode == core::EngineMode::kMapping) {
    // The job continued the map as it was loaded; if someone else wrote to it meanwhile (node
    // ids would collide, or their change would be overwritten), the result is refused rather
    // than merged. Checked in the transaction that saves (the save adds 1 to the revision).
    const absl::Status changed = absl::FailedPreconditionError(
        absl::StrCat("map '", job.spec.map_name,
                     "' was changed by another writer while the job ran; its result was not saved"));
    // The map and the job's end commit in one transaction (issue 18, item 7c: killed between a
    // separate save and FinishJob, the job stayed RUNNING and its re-run continued the map it
    // had already saved, 31 -> 51 nodes). Killed before the commit, neither is stored and the
    // re-run starts from the map as it was.
    auto save = [&] {
      return maps->SaveMapAndThen(map_id, engine->map(), [&](storage::Database& db) {
        absl::StatusOr<int64_t> revision = maps->Revision(map_id);
        if (!revision.ok()) return revision.status();
        if (*revision != loaded_revision + 1) return changed;
        if (options_.after_map_written_for_testing) options_.after_map_written_for_testing(job.id);
        return storage::JobStore::FinishJobIn(db, job.id, storage::JobState::kDone, "", NowUnix());
      });
    };
    if (absl::Status s = RetryWhileBusy<absl::Status>(save); !s.ok()) {
      return s;
    }
    *finished = true;
  }
  return absl::OkStatus();
}

}  // namespace panoloc::server

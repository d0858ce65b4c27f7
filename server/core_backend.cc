#include "server/core_backend.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <utility>

#include <Eigen/Eigenvalues>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "core/loop_closure_presets.h"

namespace panoloc::server {
namespace {

bool UsesStoredMap(core::EngineMode mode) {
  return mode == core::EngineMode::kMapping || mode == core::EngineMode::kLocalizeOnly;
}

// Keeps the hypotheses compatible with the prior: same frame and within 3 sigma in position
// (the Mahalanobis distance under the sum of both covariances).
void FilterByPrior(const core::PoseHypothesis& prior, core::RelocalizationResult& result) {
  std::vector<core::PoseHypothesis> kept;
  for (const core::PoseHypothesis& h : result.hypotheses) {
    if (h.frame != prior.frame) continue;
    const Eigen::Vector2d d = h.pose.translation() - prior.pose.translation();
    const Eigen::Matrix2d c = prior.covariance.topLeftCorner<2, 2>() +
                              h.covariance.topLeftCorner<2, 2>() +
                              1e-6 * Eigen::Matrix2d::Identity();
    if (d.dot(c.ldlt().solve(d)) <= 9.0) kept.push_back(h);
  }
  result.hypotheses = std::move(kept);
  if (result.hypotheses.size() < 2) result.ambiguous = false;
}

// Whether a pose counts as localized for the epoch of the published poses (PoseUpdate.epoch
// increases when localization is re-established after LOST). A PREDICTED pose (odometry or the
// motion model carried it over a scan without a match) and an AMBIGUOUS one (the best of several
// plausible tracks) are poses in the frame like COMPLETE and PARTIAL ones; only LOST has none.
bool IsLocalized(core::PoseStatus status) {
  switch (status) {
    case core::PoseStatus::kComplete:
    case core::PoseStatus::kPartial:
    case core::PoseStatus::kPredicted:
    case core::PoseStatus::kAmbiguous:
      return true;
    case core::PoseStatus::kLost:
      return false;
  }
  return false;
}

}  // namespace

absl::StatusOr<std::unique_ptr<CoreBackend>> CoreBackend::Create(
    CoreBackendOptions options, std::unique_ptr<hw::Scanner> scanner) {
  if (options.db_path.empty()) return absl::InvalidArgumentError("db_path: required");
  if (absl::Status s = core::Validate(options.engine); !s.ok()) return s;
  if (absl::Status s = core::Validate(options.extractor); !s.ok()) return s;
  if (absl::Status s = core::Validate(options.relocalization); !s.ok()) return s;
  if (options.scan_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("scan_timeout: must be > 0");
  }
  absl::StatusOr<std::unique_ptr<storage::MapStore>> store =
      storage::MapStore::Open(options.db_path);
  if (!store.ok()) return store.status();
  const core::EngineMode mode = options.engine.mode;
  const std::string map_name = options.map_name;
  std::unique_ptr<CoreBackend> backend(
      new CoreBackend(std::move(options), std::move(scanner), std::move(*store)));
  if (absl::Status s = backend->SetMode(mode, map_name); !s.ok()) return s;
  return backend;
}

CoreBackend::CoreBackend(CoreBackendOptions options, std::unique_ptr<hw::Scanner> scanner,
                         std::unique_ptr<storage::MapStore> store)
    : options_(std::move(options)),
      scanner_(std::move(scanner)),
      start_time_(absl::Now()),
      store_(std::move(store)) {
  auto status = std::make_shared<BackendStatus>();
  status->start_time = start_time_;
  status->has_scanner = scanner_ != nullptr;
  if (scanner_ != nullptr) {
    status->scanner_model = scanner_->device_info().model;
    status->scanner_health = scanner_->health();
  }
  published_ = std::move(status);
}

CoreBackend::~CoreBackend() { Stop(); }

absl::Status CoreBackend::Start() {
  if (started_) return absl::FailedPreconditionError("already started");
  if (scanner_ != nullptr) {
    if (absl::Status s = scanner_->Open(); !s.ok()) return s;
    if (absl::Status s = scanner_->Start(); !s.ok()) return s;
  }
  started_ = true;
  Publish([](BackendStatus& s) { s.serving = true; });
  PublishScannerHealth();
  if (scanner_ != nullptr) thread_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void CoreBackend::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (started_ && scanner_ != nullptr) {
    (void)scanner_->Stop();
    (void)scanner_->Close();
  }
  started_ = false;
  Publish([](BackendStatus& s) { s.serving = false; });
  PublishScannerHealth();
  poses_.Close();
  scans_.Close();
}

void CoreBackend::SetError(const std::string& error) {
  Publish([&](BackendStatus& s) { s.last_error = error; });
}

void CoreBackend::Publish(absl::FunctionRef<void(BackendStatus&)> change) {
  absl::MutexLock lock(&published_mu_);
  auto next = std::make_shared<BackendStatus>(*published_);
  change(*next);
  published_ = std::move(next);
}

void CoreBackend::PublishScannerHealth() {
  if (scanner_ == nullptr) return;
  // Read outside published_mu_: a scanner may hold its own lock for a while.
  const hw::Health health = scanner_->health();
  {
    absl::MutexLock lock(&published_mu_);
    if (published_->scanner_health.state == health.state &&
        published_->scanner_health.reason == health.reason) {
      return;
    }
  }
  Publish([&](BackendStatus& s) { s.scanner_health = health; });
}

void CoreBackend::Run() {
  while (!stop_) {
    absl::StatusOr<hw::ScanReading> reading = scanner_->NextScan(options_.scan_timeout);
    // The pipeline is the only caller of NextScan, which may hold the scanner's lock for the
    // whole timeout: it publishes the health so that GetStatus need not ask the scanner.
    PublishScannerHealth();
    if (!reading.ok()) {
      if (absl::IsDeadlineExceeded(reading.status())) continue;
      SetError(absl::StrCat("scanner: ", reading.status().message()));
      if (absl::IsOutOfRange(reading.status())) {
        // The recording (a simulated drive, a log without looping) has ended: no pose or scan
        // will follow, so the streams finish after their queued items. Maps, relocalization
        // and batch jobs keep being served.
        poses_.Close();
        scans_.Close();
        return;
      }
      // A device that is down: wait and retry until stopped.
      for (int i = 0; i < 10 && !stop_; ++i) absl::SleepFor(absl::Milliseconds(10));
      continue;
    }
    ProcessReading(std::move(*reading), absl::Now());
  }
}

void CoreBackend::ProcessReading(hw::ScanReading reading, absl::Time arrival) {
  absl::StatusOr<core::SegmentScan> segments =
      core::ExtractSegments(reading.scan, options_.extractor);
  if (!segments.ok()) {
    SetError(absl::StrCat("extraction: ", segments.status().message()));
    return;
  }
  if (scans_.num_subscribers() > 0) {
    scans_.Publish(ScanRecord{reading.scan, *segments, reading.sequence});
  }
  PoseRecord record;
  int map_nodes = 0;
  std::optional<storage::MapId> persist_to;
  storage::MapUpdate update;
  {
    absl::MutexLock lock(&engine_mu_);
    if (!engine_.has_value()) return;
    if (!engine_->sensor_checked) {
      // The first scan of this engine shows the sensor; a narrow one gets its own thresholds.
      engine_->sensor_checked = true;
      const core::SensorInfo& sensor = reading.scan.sensor();
      if (options_.adapt_to_sensor && !sensor.IsPanoramic()) {
        absl::StatusOr<core::Engine> adapted = core::Engine::Create(
            EngineOptionsFor(engine_->mode, &sensor), engine_->engine.map());
        if (!adapted.ok()) {
          SetError(absl::StrCat("engine: ", adapted.status().message()));
          return;
        }
        engine_->engine = *std::move(adapted);
      }
    }
    absl::StatusOr<core::PoseEstimate> estimate =
        engine_->engine.Process(*segments, std::optional<core::Scan>(reading.scan));
    if (!estimate.ok()) {
      SetError(absl::StrCat("engine: ", estimate.status().message()));
      return;
    }
    record.estimate = std::move(*estimate);
    record.mode = engine_->mode;
    map_nodes = engine_->engine.map().num_nodes();
    persist_to = engine_->persist_to;
    if (persist_to.has_value()) {
      const core::GraphMap& map = engine_->engine.map();
      if (record.estimate.new_frame.has_value()) {
        if (const core::Frame* f = map.FindFrame(*record.estimate.new_frame)) {
          update.frames.push_back(*f);
        }
      }
      if (record.estimate.new_node.has_value()) {
        if (const core::Node* n = map.FindNode(*record.estimate.new_node)) {
          update.nodes.push_back(*n);
        }
      }
      for (const auto& [from, to] : record.estimate.new_edges) {
        if (const core::Edge* e = map.FindEdge(from, to)) update.edges.push_back(*e);
      }
    }
  }
  if (persist_to.has_value() && !update.empty()) {
    absl::MutexLock lock(&store_mu_);
    if (absl::Status s = store_->Write(*persist_to, update); !s.ok()) {
      SetError(absl::StrCat("storage: ", s.message()));
    }
  }
  record.scan_sequence = reading.sequence;
  record.scan_stamp_s = reading.scan.stamp_s();
  record.arrival = arrival;
  record.odometry = reading.odometry_pose;
  record.truth = reading.true_pose;
  if (record.estimate.status == core::PoseStatus::kPartial) {
    // The determined direction is perpendicular to the degenerate one; its sigma from C_xy.
    const Eigen::Vector2d d = record.estimate.degenerate_direction;
    const Eigen::Vector2d w = d.norm() > 0.0 ? Eigen::Vector2d(-d.y(), d.x()).normalized()
                                             : Eigen::Vector2d::Zero();
    record.well_determined_direction = w;
    const double variance = w.dot(record.estimate.covariance.topLeftCorner<2, 2>() * w);
    record.well_determined_sigma_m = std::sqrt(std::max(0.0, variance));
  }
  const bool localized = IsLocalized(record.estimate.status);
  if (localized && !localized_) ++epoch_;
  localized_ = localized;
  record.epoch = epoch_;
  record.latency = absl::Now() - arrival;
  Publish([&](BackendStatus& s) {
    ++s.scans_processed;
    s.last_pose = record;
    s.map_nodes = map_nodes;
  });
  poses_.Publish(record);
}

BackendStatus CoreBackend::GetStatus() {
  std::shared_ptr<const BackendStatus> published;
  {
    absl::MutexLock lock(&published_mu_);
    published = published_;
  }
  return *published;
}

core::EngineOptions CoreBackend::EngineOptionsFor(core::EngineMode mode,
                                                  const core::SensorInfo* sensor) const {
  core::EngineOptions options = options_.engine;
  if (options_.adapt_to_sensor && sensor != nullptr && !sensor->IsPanoramic()) {
    options = core::EngineOptionsForSensor(*sensor, mode);
    options.use_odometry = options_.engine.use_odometry;
    options.keep_raw_scans = options_.engine.keep_raw_scans;
    options.matcher.num_threads = options_.engine.matcher.num_threads;
  }
  options.mode = mode;
  // A map being made keeps its raw scans: OptimizeMap verifies loops at point level with them
  // and export-grid casts their rays (the scan blobs hold only the segments).
  if (mode == core::EngineMode::kMapping) options.keep_raw_scans = true;
  return options;
}

absl::StatusOr<CoreBackend::EngineState> CoreBackend::MakeEngine(core::EngineMode mode,
                                                                 const std::string& map_name) {
  const core::EngineOptions engine_options = EngineOptionsFor(mode, nullptr);
  core::GraphMap map;
  std::optional<storage::MapId> persist_to;
  if (mode == core::EngineMode::kLocalizeOnly && map_name.empty()) {
    return absl::InvalidArgumentError("map_name: required for LOCALIZE_ONLY");
  }
  if (!UsesStoredMap(mode) && !map_name.empty()) {
    return absl::InvalidArgumentError("map_name: only MAPPING and LOCALIZE_ONLY use a map");
  }
  if (!map_name.empty()) {
    absl::MutexLock lock(&store_mu_);
    absl::StatusOr<storage::MapId> id = mode == core::EngineMode::kMapping
                                            ? store_->FindOrCreateMap(map_name)
                                            : store_->FindMap(map_name);
    if (!id.ok()) return id.status();
    absl::StatusOr<core::GraphMap> loaded = store_->LoadMap(*id);
    if (!loaded.ok()) return loaded.status();
    map = std::move(*loaded);
    if (mode == core::EngineMode::kMapping) persist_to = *id;
  }
  absl::StatusOr<core::Engine> engine = core::Engine::Create(engine_options, std::move(map));
  if (!engine.ok()) return engine.status();
  return EngineState{std::move(*engine), mode, map_name, persist_to, false};
}

absl::Status CoreBackend::SetMode(core::EngineMode mode, const std::string& map_name) {
  absl::StatusOr<EngineState> state = MakeEngine(mode, map_name);
  if (!state.ok()) return state.status();
  absl::MutexLock lock(&engine_mu_);
  engine_.reset();
  engine_.emplace(std::move(*state));
  // Published under engine_mu_ so that two concurrent mode changes publish in the order in
  // which they were installed.
  const int map_nodes = engine_->engine.map().num_nodes();
  Publish([&](BackendStatus& s) {
    s.mode = mode;
    s.map_name = map_name;
    s.map_nodes = map_nodes;
  });
  return absl::OkStatus();
}

absl::StatusOr<RelocalizeAnswer> CoreBackend::Relocalize(const RelocalizeQuery& query) {
  core::SegmentScan segments;
  if (query.segments.has_value()) {
    segments = *query.segments;
  } else if (query.scan.has_value()) {
    absl::StatusOr<core::SegmentScan> extracted =
        core::ExtractSegments(*query.scan, options_.extractor);
    if (!extracted.ok()) return extracted.status();
    segments = std::move(*extracted);
  } else {
    return absl::InvalidArgumentError("input: a scan or segments is required");
  }
  const core::VerifiedRelocalizationOptions options = RelocalizationOptionsFor(segments, query);
  // LOCALIZE_ONLY never changes its stored map, so the engine's map is read from the store,
  // with the raw scans the engine does not load (the nodes' points for verification), and
  // without waiting for the engine.
  std::string stored_name = query.map_name;
  if (stored_name.empty()) {
    const BackendStatus published = GetStatus();
    if (published.mode == core::EngineMode::kLocalizeOnly) stored_name = published.map_name;
  }
  if (stored_name.empty()) {
    core::GraphMap map;
    {
      absl::MutexLock lock(&engine_mu_);
      if (engine_.has_value()) map = engine_->engine.map();
    }
    if (map.empty()) return absl::FailedPreconditionError("the engine's map has no nodes yet");
    return RelocalizeIn(map, nullptr, segments, options, query);
  }
  absl::StatusOr<std::shared_ptr<const PreparedMap>> prepared =
      PrepareStoredMap(stored_name, options, segments.sensor);
  if (!prepared.ok()) return prepared.status();
  return RelocalizeIn((*prepared)->map, (*prepared)->index.get(), segments, options, query);
}

absl::StatusOr<std::shared_ptr<const CoreBackend::PreparedMap>> CoreBackend::PrepareStoredMap(
    const std::string& name, const core::VerifiedRelocalizationOptions& options,
    const core::SensorInfo& sensor) {
  // The index depends on the options, which depend on the query's sensor.
  const std::string sensor_key =
      absl::StrFormat("%a %a %a %a", sensor.field_of_view_rad, sensor.angular_resolution_rad,
                      sensor.min_range_m, sensor.max_range_m);
  auto prepared = std::make_shared<PreparedMap>();
  {
    // The store's lock only: a relocalization in a stored map never waits for the engine.
    absl::MutexLock lock(&store_mu_);
    absl::StatusOr<storage::MapInfo> info = InfoOf(name);
    if (!info.ok()) return info.status();
    if (info->num_nodes == 0) {
      return absl::FailedPreconditionError(absl::StrCat("map '", name, "' has no nodes"));
    }
    prepared->info = *info;
    prepared->sensor_key = sensor_key;
    {
      absl::MutexLock cache_lock(&prepared_mu_);
      auto it = prepared_maps_.find(name);
      if (it != prepared_maps_.end() && it->second->info.id == info->id &&
          it->second->info.revision == info->revision &&
          it->second->info.created_unix_s == info->created_unix_s &&
          it->second->sensor_key == sensor_key) {
        return it->second;
      }
    }
    storage::LoadOptions load;
    load.raw_scans = true;  // the nodes' points, for verification
    absl::StatusOr<core::GraphMap> loaded = store_->LoadMap(info->id, load);
    if (!loaded.ok()) return loaded.status();
    prepared->map = std::move(*loaded);
  }
  if (prepared->map.empty()) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' has no nodes"));
  }
  // Signatures and point indices once per revision, outside every lock.
  prepared->index = std::make_unique<core::RelocalizationIndex>(prepared->map, options);
  absl::MutexLock cache_lock(&prepared_mu_);
  if (prepared_maps_.size() >= kMaxPreparedMaps && !prepared_maps_.contains(name)) {
    prepared_maps_.erase(prepared_maps_.begin());
  }
  prepared_maps_[name] = prepared;
  return prepared;
}

core::VerifiedRelocalizationOptions CoreBackend::RelocalizationOptionsFor(
    const core::SegmentScan& segments, const RelocalizeQuery& query) const {
  core::VerifiedRelocalizationOptions options;
  options.relocalization = options_.relocalization;
  options.verification = options_.engine.verification;
  if (options_.adapt_to_sensor && !segments.sensor.IsPanoramic()) {
    // The options the confidence was calibrated with (a 180 degree SICK), the server's threads.
    options = core::VerifiedRelocalizationOptionsForSensor(segments.sensor);
    options.relocalization.matcher.num_threads = options_.relocalization.matcher.num_threads;
  }
  options.max_hypotheses = std::max(1, query.max_hypotheses);
  options.relocalization.max_hypotheses = options.max_hypotheses;
  if (query.prior.has_value()) options.prior = query.prior;
  return options;
}

absl::StatusOr<RelocalizeAnswer> CoreBackend::RelocalizeIn(
    const core::GraphMap& map, const core::RelocalizationIndex* index,
    const core::SegmentScan& segments, const core::VerifiedRelocalizationOptions& options,
    const RelocalizeQuery& query) const {
  RelocalizeAnswer answer;
  answer.num_segments = segments.size();
  answer.result.map_nodes = map.num_nodes();
  if (segments.size() < kMinRelocalizationSegments) {
    answer.verified = !segments.points.empty();
    answer.reason = absl::StrCat("too few line segments: the scan has ", segments.size(),
                                 ", relocalization needs at least ", kMinRelocalizationSegments);
    return answer;
  }
  // The stored nodes' points come from their raw scans (the scan blobs hold the segments only);
  // core::RelocalizeVerified makes them for the nodes it verifies.
  int nodes_with_points = 0;
  for (core::NodeId id : map.NodeIds()) {
    const core::Node& node = *map.FindNode(id);
    if (!node.scan.points.empty() || (node.raw_scan.has_value() && !node.raw_scan->empty())) {
      ++nodes_with_points;
    }
  }
  if (segments.points.empty() || nodes_with_points == 0) {
    // Nothing to verify with: the segment matcher's hypotheses, never confident.
    core::RelocalizationOptions dp = options.relocalization;
    // The signature pre-selection knows nothing of a prior: the nodes near it may not be among
    // the pre-selected ones, so a search filtered by a prior matches every node.
    if (query.prior.has_value()) dp.max_candidates = 0;
    if (query.check) {
      if (absl::Status s = query.check(); !s.ok()) return s;
    }
    core::RelocalizationResult r = core::Relocalize(segments, map, dp);
    if (query.prior.has_value()) FilterByPrior(*query.prior, r);
    for (const core::PoseHypothesis& h : r.hypotheses) {
      core::VerifiedRelocalizationHypothesis v;
      v.hypothesis = h;
      answer.result.hypotheses.push_back(std::move(v));
    }
    answer.result.ambiguous = r.ambiguous;
    answer.result.nodes_matched = r.nodes_matched;
    answer.verified = false;
    answer.reason = segments.points.empty()
                        ? "not verified: segments without the scan's samples (send the raw scan)"
                        : "not verified: the map's nodes keep no raw scans";
    return answer;
  }
  absl::StatusOr<core::VerifiedRelocalizationResult> result =
      core::RelocalizeVerified(segments, map, options, query.check, index);
  if (!result.ok()) return result.status();
  answer.result = *std::move(result);
  answer.verified = true;
  const core::VerifiedRelocalizationResult& r = answer.result;
  if (r.hypotheses.empty()) {
    answer.reason = r.verified > 0 ? "every hypothesis was contradicted by the points"
                                   : "no hypothesis: the segments match no node";
  } else if (r.ambiguous) {
    answer.reason = r.best_score < options.min_confident_score
                        ? absl::StrFormat("ambiguous: weak evidence (verified score %.0f < %.0f)",
                                          r.best_score, options.min_confident_score)
                        : absl::StrFormat(
                              "ambiguous: a distinct pose scores %.0f against the best's %.0f",
                              r.runner_up_score, r.best_score);
  } else if (!r.confident) {
    answer.reason = absl::StrFormat("confidence %.3f below %.3f", r.confidence,
                                    options.min_confidence);
  }
  return answer;
}

absl::StatusOr<storage::MapInfo> CoreBackend::InfoOf(const std::string& name) {
  absl::StatusOr<std::vector<storage::MapInfo>> maps = store_->ListMaps();
  if (!maps.ok()) return maps.status();
  for (const storage::MapInfo& info : *maps) {
    if (info.name == name) return info;
  }
  return absl::NotFoundError(absl::StrCat("no map named '", name, "'"));
}

absl::StatusOr<std::vector<storage::MapInfo>> CoreBackend::ListMaps() {
  absl::MutexLock lock(&store_mu_);
  return store_->ListMaps();
}

absl::StatusOr<storage::MapInfo> CoreBackend::CreateMap(const std::string& name) {
  absl::MutexLock lock(&store_mu_);
  absl::StatusOr<storage::MapId> id = store_->CreateMap(name);
  if (!id.ok()) return id.status();
  return InfoOf(name);
}

absl::Status CoreBackend::DeleteMap(const std::string& name) {
  // The published mode (SetMode publishes it when it installs the engine): no wait for a
  // matching step.
  if (GetStatus().map_name == name) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", name, "' is in use by the engine; change the mode first"));
  }
  absl::MutexLock lock(&store_mu_);
  absl::StatusOr<storage::MapId> id = store_->FindMap(name);
  if (!id.ok()) return id.status();
  return store_->DeleteMap(*id);
}

absl::StatusOr<storage::MapInfo> CoreBackend::GetMap(const std::string& name) {
  absl::MutexLock lock(&store_mu_);
  return InfoOf(name);
}

absl::StatusOr<core::GraphMap> CoreBackend::LoadMap(const std::string& name, bool raw_scans) {
  absl::MutexLock lock(&store_mu_);
  absl::StatusOr<storage::MapId> id = store_->FindMap(name);
  if (!id.ok()) return id.status();
  storage::LoadOptions load;
  load.raw_scans = raw_scans;
  return store_->LoadMap(*id, load);
}

absl::StatusOr<storage::MapInfo> CoreBackend::ImportMap(const std::string& name,
                                                        const core::GraphMap& map) {
  return ImportMapWithGlobalPoses(name, map, std::nullopt);
}

absl::StatusOr<storage::MapInfo> CoreBackend::ImportMapWithGlobalPoses(
    const std::string& name, const core::GraphMap& map,
    const std::optional<storage::GlobalPoses>& global) {
  absl::MutexLock lock(&store_mu_);
  absl::StatusOr<storage::MapId> id = store_->CreateMap(name);
  if (!id.ok()) return id.status();
  if (absl::Status s = store_->SaveMap(*id, map, global); !s.ok()) {
    (void)store_->DeleteMap(*id);
    return s;
  }
  return InfoOf(name);
}

absl::StatusOr<storage::StoredMap> CoreBackend::LoadStoredMap(const std::string& name,
                                                              bool raw_scans) {
  absl::MutexLock lock(&store_mu_);
  absl::StatusOr<storage::MapId> id = store_->FindMap(name);
  if (!id.ok()) return id.status();
  storage::LoadOptions load;
  load.raw_scans = raw_scans;
  return store_->LoadStoredMap(*id, load);
}

absl::StatusOr<OptimizeSummary> CoreBackend::OptimizeMap(const std::string& name,
                                                         absl::Time deadline) {
  const auto start = std::chrono::steady_clock::now();
  storage::MapId id = -1;
  storage::StoredMap stored;
  {
    absl::MutexLock lock(&store_mu_);
    absl::StatusOr<storage::MapId> found = store_->FindMap(name);
    if (!found.ok()) return found.status();
    id = *found;
    storage::LoadOptions load;
    load.raw_scans = true;  // the points to verify loops with
    absl::StatusOr<storage::StoredMap> loaded = store_->LoadStoredMap(id, load);
    if (!loaded.ok()) return loaded.status();
    stored = std::move(*loaded);
  }
  if (stored.graph.empty()) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' has no nodes"));
  }
  int with_points = 0;
  absl::StatusOr<core::GraphMap> graph = core::RestoreScanPoints(stored.graph, &with_points);
  if (!graph.ok()) return graph.status();
  if (with_points == 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "map '", name,
        "': no node keeps its raw scan, so no loop can be verified at point level (maps made "
        "by MAPPING since schema version 5 keep them; older or imported maps without them "
        "cannot be optimised)"));
  }
  stored.graph = core::GraphMap();  // the copy with points is what the pass reads
  const core::Node& first = *graph->FindNode(graph->NodeIds().front());
  absl::StatusOr<core::LoopClosureResult> closed =
      core::CloseLoops(*graph, core::LoopClosureOptionsForSensor(first.scan.sensor));
  if (!closed.ok()) {
    return absl::Status(closed.status().code(),
                        absl::StrCat("map '", name, "': ", closed.status().message()));
  }
  if (absl::Now() > deadline) {
    return absl::DeadlineExceededError(absl::StrCat(
        "map '", name, "': the deadline passed during the optimisation; nothing was stored"));
  }
  storage::GlobalPoses poses;
  poses.revision = stored.revision;
  for (const auto& [node, pose] : closed->global_poses) {
    auto c = closed->component.find(node);
    poses.nodes[node] = storage::GlobalPose{pose, c == closed->component.end() ? 0 : c->second};
  }
  OptimizeSummary summary;
  {
    absl::MutexLock lock(&store_mu_);
    if (absl::Status s = store_->WriteGlobalPoses(id, poses); !s.ok()) return s;
    absl::StatusOr<storage::MapInfo> info = InfoOf(name);
    if (!info.ok()) return info.status();
    summary.map = *std::move(info);
  }
  summary.nodes = graph->num_nodes();
  summary.frames_before = graph->num_frames();
  summary.components_after = closed->num_components;
  std::map<int, int> sizes;
  for (const auto& [node, c] : closed->component) {
    summary.largest_component_nodes = std::max(summary.largest_component_nodes, ++sizes[c]);
  }
  summary.stats = closed->stats;
  summary.optimization_time_s = closed->summary.time_s;
  summary.time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

absl::StatusOr<ScannerState> CoreBackend::GetScanner() {
  if (scanner_ == nullptr) {
    return absl::FailedPreconditionError("the server runs without a scanner (--scanner none)");
  }
  return ScannerState{scanner_->device_info(), scanner_->config(), scanner_->health()};
}

absl::StatusOr<ScannerState> CoreBackend::ConfigureScanner(const hw::ScannerConfig& config) {
  if (scanner_ == nullptr) {
    return absl::FailedPreconditionError("the server runs without a scanner (--scanner none)");
  }
  absl::Status configured = scanner_->Configure(config);
  PublishScannerHealth();
  if (!configured.ok()) return configured;
  return GetScanner();
}

}  // namespace panoloc::server

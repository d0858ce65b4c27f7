#ifndef PANOLOC_SERVER_CORE_BACKEND_H_
#define PANOLOC_SERVER_CORE_BACKEND_H_

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/scanner.h"
#include "server/backend.h"
#include "storage/map_store.h"

namespace panoloc::server {

struct CoreBackendOptions {
  // The SQLite file of the maps; created when absent. Required.
  std::string db_path;
  // Engine parameters; `engine.mode` is the initial mode.
  core::EngineOptions engine;
  core::SegmentExtractorOptions extractor;
  core::RelocalizationOptions relocalization;
  // The initial map: required for kLocalizeOnly (it must exist); for kMapping the map that is
  // continued (created when absent) and to which new nodes are persisted; empty otherwise.
  std::string map_name;
  // How long the pipeline waits for one scan before it checks for a stop, > 0.
  absl::Duration scan_timeout = absl::Milliseconds(100);
  // A scanner with a limited field of view (the 180 degree SICK of a replayed CARMEN log) gets
  // the thresholds of core::EngineOptionsForSensor instead of `engine`'s panoramic ones: the
  // engine is adapted when the first scan after a mode change shows the sensor; Relocalize
  // adapts to the query scan's sensor in the same way. `engine`'s mode, odometry switch, raw
  // scan keeping and matcher threads are kept. As BatchRunnerOptions::adapt_to_sensor.
  bool adapt_to_sensor = true;
};

// The real Backend: owns the scanner (optional), the pipeline thread (scanner -> segment
// extraction -> engine -> pose fan-out, and persistence of what MAPPING adds), and the map
// store. When a finite source ends (a simulated drive, a log played without looping) the
// pipeline stops and the pose and scan streams finish. The engine is single-writer: only the pipeline thread feeds it; SetMode replaces it
// between two scans. Thread-safe.
//
// Request threads never wait for matching: GetStatus reads an immutable snapshot
// (BackendStatus) that the pipeline publishes after every step and SetMode, Start, Stop and
// ConfigureScanner publish when they change it, swapped under a mutex that is held only to copy
// or replace the pointer. The engine's lock (held by the pipeline for a whole matching step) is
// taken only by the pipeline, SetMode and Relocalize of the engine's own map.
class CoreBackend final : public Backend {
 public:
  // Opens the store and creates the engine for the initial mode. `scanner` may be null (no
  // pipeline: maps and relocalization only).
  static absl::StatusOr<std::unique_ptr<CoreBackend>> Create(CoreBackendOptions options,
                                                             std::unique_ptr<hw::Scanner> scanner);
  ~CoreBackend() override;

  // Opens and starts the scanner and starts the pipeline thread.
  absl::Status Start();
  // Stops the pipeline and the scanner and closes the fan-outs so that streams finish.
  // Idempotent.
  void Stop();

  BackendStatus GetStatus() override;
  FanOut<PoseRecord>& poses() override { return poses_; }
  // Named map: loaded from the store with its raw scans (the nodes' points for verification)
  // under the store's lock only, never the engine's; the engine's own map: copied under the
  // engine's lock. The search itself runs with no lock held.
  absl::StatusOr<RelocalizeAnswer> Relocalize(const RelocalizeQuery& query) override;
  absl::Status SetMode(core::EngineMode mode, const std::string& map_name) override;

  absl::StatusOr<std::vector<storage::MapInfo>> ListMaps() override;
  absl::StatusOr<storage::MapInfo> CreateMap(const std::string& name) override;
  absl::Status DeleteMap(const std::string& name) override;
  absl::StatusOr<storage::MapInfo> GetMap(const std::string& name) override;
  absl::StatusOr<core::GraphMap> LoadMap(const std::string& name, bool raw_scans) override;
  absl::StatusOr<storage::MapInfo> ImportMap(const std::string& name,
                                             const core::GraphMap& map) override;
  absl::StatusOr<storage::StoredMap> LoadStoredMap(const std::string& name,
                                                   bool raw_scans) override;
  absl::StatusOr<storage::MapInfo> ImportMapWithGlobalPoses(
      const std::string& name, const core::GraphMap& map,
      const std::optional<storage::GlobalPoses>& global) override;
  // Loads the map (under the store's lock), runs the pass without any lock held, and stores
  // the result under the lock if the map's revision is still the one that was loaded.
  absl::StatusOr<OptimizeSummary> OptimizeMap(const std::string& name,
                                              absl::Time deadline) override;

  absl::StatusOr<ScannerState> GetScanner() override;
  absl::StatusOr<ScannerState> ConfigureScanner(const hw::ScannerConfig& config) override;
  FanOut<ScanRecord>& scans() override { return scans_; }

  // Test hook: the lock the pipeline holds for a whole matching step. A test holds it to check
  // that the request paths that must not wait for matching (GetStatus, map queries) answer.
  absl::Mutex& engine_mutex_for_testing() ABSL_LOCK_RETURNED(engine_mu_) { return engine_mu_; }

 private:
  struct EngineState {
    core::Engine engine;
    core::EngineMode mode;
    std::string map_name;
    std::optional<storage::MapId> persist_to;  // kMapping with a named map
    bool sensor_checked = false;  // the options were checked against the scanner's sensor
  };
  // options_.engine for `mode`, adapted to `sensor` (see CoreBackendOptions::adapt_to_sensor).
  // A stored map as Relocalize searches it: loaded with its raw scans, and its signatures and
  // point indices (core::RelocalizationIndex) for the options of one sensor. Kept for the
  // revision it was loaded at (storage::MapInfo::revision, id and creation time), so that
  // queries against an unchanged map neither read SQLite again nor recompute the index.
  struct PreparedMap {
    storage::MapInfo info;
    std::string sensor_key;
    core::GraphMap map;
    std::unique_ptr<core::RelocalizationIndex> index;
  };
  static constexpr size_t kMaxPreparedMaps = 4;
  // The prepared map `name` for `options` (those of `sensor`): the cached one when the stored
  // map did not change, else loaded (under the store's lock) and indexed (under none).
  // NotFound for an unknown map, FailedPrecondition for an empty one.
  absl::StatusOr<std::shared_ptr<const PreparedMap>> PrepareStoredMap(
      const std::string& name, const core::VerifiedRelocalizationOptions& options,
      const core::SensorInfo& sensor) ABSL_LOCKS_EXCLUDED(store_mu_, prepared_mu_);
  // Relocalize's options for a query scan.
  core::VerifiedRelocalizationOptions RelocalizationOptionsFor(const core::SegmentScan& segments,
                                                               const RelocalizeQuery& query) const;
  // Relocalize's search in a loaded, non-empty map (`index` may be null).
  absl::StatusOr<RelocalizeAnswer> RelocalizeIn(const core::GraphMap& map,
                                                const core::RelocalizationIndex* index,
                                                const core::SegmentScan& segments,
                                                const core::VerifiedRelocalizationOptions& options,
                                                const RelocalizeQuery& query) const;
  core::EngineOptions EngineOptionsFor(core::EngineMode mode,
                                       const core::SensorInfo* sensor) const;

  CoreBackend(CoreBackendOptions options, std::unique_ptr<hw::Scanner> scanner,
              std::unique_ptr<storage::MapStore> store);
  absl::StatusOr<EngineState> MakeEngine(core::EngineMode mode, const std::string& map_name);
  absl::StatusOr<storage::MapInfo> InfoOf(const std::string& name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(store_mu_);
  void Run();
  void ProcessReading(hw::ScanReading reading, absl::Time arrival);
  void SetError(const std::string& error);
  // Replaces the published snapshot by a copy of it changed by `change` (under published_mu_;
  // `change` must not block or take another lock).
  void Publish(absl::FunctionRef<void(BackendStatus&)> change) ABSL_LOCKS_EXCLUDED(published_mu_);
  // The scanner's health, published when it changed (pipeline thread, Start, Stop, Configure).
  void PublishScannerHealth();

  const CoreBackendOptions options_;
  const std::unique_ptr<hw::Scanner> scanner_;
  const absl::Time start_time_;

  absl::Mutex store_mu_;
  std::unique_ptr<storage::MapStore> store_ ABSL_GUARDED_BY(store_mu_);

  // Relocalize's prepared stored maps by name (a leaf lock, held only to look up or replace).
  absl::Mutex prepared_mu_;
  std::map<std::string, std::shared_ptr<const PreparedMap>> prepared_maps_
      ABSL_GUARDED_BY(prepared_mu_);
  mutable absl::Mutex engine_mu_;
  std::optional<EngineState> engine_ ABSL_GUARDED_BY(engine_mu_);

  // A leaf lock: never held while taking another one, never held for more than a copy.
  mutable absl::Mutex published_mu_;
  std::shared_ptr<const BackendStatus> published_ ABSL_GUARDED_BY(published_mu_);

  // Pipeline thread only.
  int64_t epoch_ = 0;
  bool localized_ = false;

  FanOut<PoseRecord> poses_;
  FanOut<ScanRecord> scans_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  bool started_ = false;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_CORE_BACKEND_H_

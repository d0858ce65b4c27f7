#ifndef PANOLOC_SERVER_BACKEND_H_
#define PANOLOC_SERVER_BACKEND_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/loop_closure.h"
#include "core/line_segment.h"
#include "core/scan.h"
#include "core/verified_relocalization.h"
#include "hw/scanner.h"
#include "server/fan_out.h"
#include "storage/map_store.h"

namespace panoloc::server {

// One pose of the pipeline, as published to subscribers.
struct PoseRecord {
  core::PoseEstimate estimate;
  core::EngineMode mode = core::EngineMode::kBestMatch;
  int64_t scan_sequence = 0;
  double scan_stamp_s = 0.0;
  // kPartial: the unit direction (frame) along which the pose is determined and its sigma.
  Eigen::Vector2d well_determined_direction = Eigen::Vector2d::Zero();
  double well_determined_sigma_m = 0.0;
  // From the scan's arrival at the pipeline to publication.
  absl::Duration latency = absl::ZeroDuration();
  // Increases whenever localization was lost and then re-established.
  int64_t epoch = 0;
  // Wall-clock arrival of the scan at the pipeline (UnixEpoch when unknown).
  absl::Time arrival = absl::UnixEpoch();
  // From the scanner, for evaluation: odometry and ground truth at the scan stamp.
  std::optional<core::Pose2> odometry;
  std::optional<core::Pose2> truth;
};

// One scan with its segments, for viewers.
struct ScanRecord {
  core::Scan scan;
  core::SegmentScan segments;
  int64_t sequence = 0;
};

struct BackendStatus {
  bool serving = false;
  core::EngineMode mode = core::EngineMode::kBestMatch;
  std::string map_name;          // empty: an in-memory map
  bool has_scanner = false;
  std::string scanner_model;
  hw::Health scanner_health;
  int64_t scans_processed = 0;
  int map_nodes = 0;
  std::optional<PoseRecord> last_pose;
  std::string last_error;
  absl::Time start_time = absl::UnixEpoch();
};

struct RelocalizeQuery {
  std::string map_name;  // empty: the engine's current map
  // Exactly one of them.
  std::optional<core::Scan> scan;
  std::optional<core::SegmentScan> segments;
  // Optional region prior: only the nodes of its frame are searched, hypotheses outside 3 sigma
  // of it are dropped.
  std::optional<core::PoseHypothesis> prior;
  int max_hypotheses = 5;
  // Asked while the search runs (thread-safe; may be empty): a non-OK status (the call's
  // deadline passed, the client cancelled) stops it and is returned.
  core::RelocalizationCheck check;
};

// Relocalize needs two segments at least: the segment matcher fixes a pose by two locks on
// non-parallel segments (5.2).
inline constexpr int kMinRelocalizationSegments = 2;

// What Relocalize found.
struct RelocalizeAnswer {
  // The hypotheses best first, the ambiguity flag, the confidence and the counts of
  // core::RelocalizeVerified. Unverified (segments without points, a map whose nodes have no
  // points): the segment matcher's hypotheses with empty evidence, confidence 0, not confident.
  core::VerifiedRelocalizationResult result;
  bool verified = false;
  int num_segments = 0;  // of the query scan
  // Why the answer is not confident or there is none; empty for a confident answer.
  std::string reason;
};

// What OptimizeMap did (core::CloseLoops over a stored map).
struct OptimizeSummary {
  storage::MapInfo map;  // after the global poses were stored
  int nodes = 0;
  int frames_before = 0;
  int components_after = 0;
  int largest_component_nodes = 0;
  core::LoopClosureStats stats;
  double time_s = 0.0;               // load, loop closure, store
  double optimization_time_s = 0.0;  // the last pose-graph solve
};

struct ScannerState {
  hw::DeviceInfo info;
  hw::ScannerConfig config;
  hw::Health health;
};

// What the gRPC services call: the pipeline, the engine and the map store behind one mockable
// interface. Every method may block (SQLite, matching) and is therefore called from the server's
// worker threads, never from a gRPC reaction; the exceptions, which only read published state,
// are marked. Implementations are thread-safe. Requests are validated by the services before
// they get here, but implementations still refuse what they cannot do (NotFound for unknown
// names and ids, FailedPrecondition for the wrong mode or a missing scanner).
class Backend {
 public:
  virtual ~Backend() = default;

  // --- Localization ---
  // Non-blocking.
  virtual BackendStatus GetStatus() = 0;
  // Non-blocking.
  virtual FanOut<PoseRecord>& poses() = 0;
  // NotFound for an unknown map, FailedPrecondition for an empty one; a scan with fewer than
  // kMinRelocalizationSegments segments is answered with no hypothesis and the reason.
  virtual absl::StatusOr<RelocalizeAnswer> Relocalize(const RelocalizeQuery& query) = 0;
  // LOCALIZE_ONLY needs a stored map (NotFound otherwise); MAPPING with a name continues that
  // map (created when absent) and persists what the engine adds.
  virtual absl::Status SetMode(core::EngineMode mode, const std::string& map_name) = 0;

  // --- Maps ---
  virtual absl::StatusOr<std::vector<storage::MapInfo>> ListMaps() = 0;
  virtual absl::StatusOr<storage::MapInfo> CreateMap(const std::string& name) = 0;
  virtual absl::Status DeleteMap(const std::string& name) = 0;
  virtual absl::StatusOr<storage::MapInfo> GetMap(const std::string& name) = 0;
  virtual absl::StatusOr<core::GraphMap> LoadMap(const std::string& name, bool raw_scans) = 0;
  // AlreadyExists when the name is taken.
  virtual absl::StatusOr<storage::MapInfo> ImportMap(const std::string& name,
                                                     const core::GraphMap& map) = 0;

  // --- Global poses (OptimizeMap) ---
  // The map with its revision and global poses (storage::MapStore::LoadStoredMap). The default,
  // for backends that store no global poses, is LoadMap with none.
  virtual absl::StatusOr<storage::StoredMap> LoadStoredMap(const std::string& name,
                                                           bool raw_scans) {
    absl::StatusOr<core::GraphMap> map = LoadMap(name, raw_scans);
    if (!map.ok()) return map.status();
    storage::StoredMap stored;
    stored.graph = std::move(*map);
    return stored;
  }
  // ImportMap with the archive's global poses, stored in the same write (all or nothing).
  // The default takes only maps without them.
  virtual absl::StatusOr<storage::MapInfo> ImportMapWithGlobalPoses(
      const std::string& name, const core::GraphMap& map,
      const std::optional<storage::GlobalPoses>& global) {
    if (global.has_value()) return absl::UnimplementedError("global poses are not stored here");
    return ImportMap(name, map);
  }
  // Loop closure and pose-graph optimisation over the stored map, with
  // core::LoopClosureOptionsForSensor for its sensor; the global poses are stored for the
  // revision that was optimised. NotFound for an unknown map; FailedPrecondition for an empty
  // map, one without raw scans (no points to verify a loop with) or one that changed meanwhile;
  // DeadlineExceeded when `deadline` passed before the result was stored (nothing stored).
  virtual absl::StatusOr<OptimizeSummary> OptimizeMap(const std::string& name,
                                                      absl::Time deadline) {
    (void)name;
    (void)deadline;
    return absl::UnimplementedError("OptimizeMap is not supported by this backend");
  }

  // --- Scanner ---
  // FailedPrecondition when the server has no scanner.
  virtual absl::StatusOr<ScannerState> GetScanner() = 0;
  virtual absl::StatusOr<ScannerState> ConfigureScanner(const hw::ScannerConfig& config) = 0;
  // Non-blocking.
  virtual FanOut<ScanRecord>& scans() = 0;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_BACKEND_H_

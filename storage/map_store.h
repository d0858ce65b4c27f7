#ifndef PANOLOC_STORAGE_MAP_STORE_H_
#define PANOLOC_STORAGE_MAP_STORE_H_

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "storage/schema.h"
#include "storage/sqlite.h"

namespace panoloc::storage {

// Persistent graph maps (section 6.4.1) in one SQLite file: named maps, their coordinate
// systems (frames), nodes with their scans, and edges with their attributes.
//
// Schema (since PRAGMA user_version 1; PRAGMA application_id 0x504C4F43 "PLOC"; the file also
// holds the batch jobs of job_store.h, see schema.h):
//   maps(map_id PK, name UNIQUE, created_unix_s)
//   frames(map_id -> maps, frame_id, label; PK (map_id, frame_id))
//   nodes(map_id, node_id, frame_id -> frames, x_m, y_m, phi_rad,
//         c_xx, c_xy, c_xphi, c_yy, c_yphi, c_phiphi (upper triangle of C_X), stamp_s;
//         PK (map_id, node_id))
//   scans(map_id, node_id -> nodes, kind (0 = SegmentScan, 1 = raw Scan), format_version, data
//         (see scan_codec.h); PK (map_id, node_id, kind))
//   edges(map_id, from_node -> nodes, to_node -> nodes, kind (core::EdgeKind), bearing_rad,
//         directive (core::TopologicalDirective), length_m NULL, since version 4 the measured
//         displacement measured_x_m, measured_y_m, measured_phi_rad, measured_c_xx ...
//         measured_c_phiphi (upper triangle), all NULL or none; PK (map_id, from_node, to_node))
//   edge_waypoints(map_id, from_node, to_node -> edges, seq, x_m, y_m; PK (..., seq))
// Since version 5: maps.revision (every Write / SaveMap of the map adds 1) and
// maps.global_revision (NULL: no global poses), nodes.global_x_m, global_y_m, global_phi_rad,
// component_id (all NULL or none).
// Every reference cascades on delete. Enum values on disk are those of core and never change.
// The schema is created and upgraded by ordered migrations keyed on PRAGMA user_version, each in
// its own transaction; a file newer than this build is refused (FailedPrecondition).
//
// Every write is one transaction (all of it or nothing survives a crash). The file is in WAL
// mode, so readers on other connections see the last committed state while a writer writes.
//
// Thread safety: a MapStore owns one connection and is not thread-safe; give every thread its own
// MapStore on the same file (one writer and any number of readers).

using MapId = int64_t;

// On-disk values of scans.kind: never renumber.
enum class ScanKind : int { kSegments = 0, kRaw = 1 };

struct MapInfo {
  MapId id = -1;
  std::string name;
  double created_unix_s = 0.0;
  int64_t num_frames = 0;
  int64_t num_nodes = 0;
  int64_t num_edges = 0;
  // Increases with every write of the map's frames, nodes or edges (0 for a new map).
  int64_t revision = 0;
  // The revision the stored global poses were computed for; absent without global poses.
  std::optional<int64_t> global_revision;
  // Distinct components among the nodes' global poses (0 without).
  int64_t num_components = 0;

  bool has_global_poses() const { return global_revision.has_value(); }
  // The map changed after its global poses were computed: they do not cover the nodes added
  // since and may be wrong for those rewritten, so a reader must not take them as current.
  bool global_poses_stale() const {
    return global_revision.has_value() && *global_revision != revision;
  }
};

// A node's pose in its connected component (core::LoopClosureResult): T_component_node.
struct GlobalPose {
  core::Pose2 pose;
  int64_t component = 0;  // >= 0
};

// The global poses of a map as computed for one revision of it.
struct GlobalPoses {
  int64_t revision = 0;
  std::map<core::NodeId, GlobalPose> nodes;
};

// A map with its revision and its stored global poses, read in one transaction.
struct StoredMap {
  core::GraphMap graph;
  int64_t revision = 0;
  // Absent when the map has none. Nodes added after the optimisation have none (absent from
  // `nodes`).
  std::optional<GlobalPoses> global;
  bool global_stale() const { return global.has_value() && global->revision != revision; }
};

struct MapStoreOptions {
  DatabaseOptions database;
};

struct LoadOptions {
  // Also load the raw samples of the nodes that have them (they are large; the matcher does not
  // need them).
  bool raw_scans = false;
};

// A batch of changes written in one transaction: typically what one engine step produced (a new
// frame, its node, the edge from the previous node). Rows that exist are replaced (upsert), so
// a refined node pose or changed edge attributes can be written back. Frames are written first,
// then nodes, then edges.
struct MapUpdate {
  std::vector<core::Frame> frames;
  std::vector<core::Node> nodes;
  std::vector<core::Edge> edges;

  bool empty() const { return frames.empty() && nodes.empty() && edges.empty(); }
};

class MapStore {
 public:
  static constexpr int kSchemaVersion = kStoreSchemaVersion;

  // Opens (creating if allowed) the file and migrates it to kSchemaVersion.
  static absl::StatusOr<std::unique_ptr<MapStore>> Open(const std::string& path,
                                                        const MapStoreOptions& options = {});

  // AlreadyExists when the name is taken; InvalidArgument for an empty name.
  absl::StatusOr<MapId> CreateMap(const std::string& name);
  // NotFound when there is no such map.
  absl::StatusOr<MapId> FindMap(const std::string& name);
  absl::StatusOr<MapId> FindOrCreateMap(const std::string& name);
  absl::StatusOr<std::vector<MapInfo>> ListMaps();
  // Removes a map and everything in it. NotFound when absent.
  absl::Status DeleteMap(MapId map);

  // One transaction. NotFound for an unknown map, FailedPrecondition when a row references a
  // frame or node that is neither stored nor in the update, InvalidArgument for invalid ids or
  // edge attributes.
  absl::Status Write(MapId map, const MapUpdate& update);
  absl::Status SaveFrame(MapId map, const core::Frame& frame);
  absl::Status SaveNode(MapId map, const core::Node& node);
  absl::Status SaveEdge(MapId map, const core::Edge& edge);
  // Writes every frame, node and edge of `graph` (one transaction). With `global`, also the
  // global poses (as WriteGlobalPoses, its revision ignored: they are stored as computed for
  // the revision this write makes), so that an imported map never has half of them.
  absl::Status SaveMap(MapId map, const core::GraphMap& graph,
                       const std::optional<GlobalPoses>& global = std::nullopt);
  // SaveMap without global poses, then `then` on this connection inside the same transaction:
  // both commit or neither does (an error of `then` rolls the map back). For a change that must
  // not outlive the map write or be lost with it: a batch job's completion
  // (JobStore::FinishJobIn), so that a job killed after its map was saved cannot run again on
  // top of its own result (issue 18, item 7c).
  absl::Status SaveMapAndThen(MapId map, const core::GraphMap& graph,
                              const std::function<absl::Status(Database&)>& then);

  // The map's current revision. NotFound for an unknown map.
  absl::StatusOr<int64_t> Revision(MapId map);
  // Stores the global poses of every node of the map, computed for `poses.revision`, in one
  // transaction, replacing any earlier ones; the revision is not changed. NotFound for an
  // unknown map; FailedPrecondition when the map's revision is no longer poses.revision (it was
  // changed while they were computed; nothing is written); InvalidArgument for a non-finite
  // pose or one beyond core::kMaxCoordinateM, a negative component, a node the map does not
  // have, or a node of the map without one.
  absl::Status WriteGlobalPoses(MapId map, const GlobalPoses& poses);
  // Removes the global poses (the map then has none). NotFound for an unknown map.
  absl::Status ClearGlobalPoses(MapId map);
  // The stored global poses (absent when none), as computed for their revision, which
  // MapInfo::global_revision / Revision compare with the map's.
  absl::StatusOr<std::optional<GlobalPoses>> LoadGlobalPoses(MapId map);
  // LoadMap, the revision and the global poses in one read transaction.
  absl::StatusOr<StoredMap> LoadStoredMap(MapId map, const LoadOptions& options = {});

  // The whole map, ready to be continued (new ids follow the stored ones). DataLoss naming the
  // row for a corrupt or truncated blob or rows that do not form a valid graph.
  absl::StatusOr<core::GraphMap> LoadMap(MapId map, const LoadOptions& options = {});
  absl::StatusOr<core::Node> LoadNode(MapId map, core::NodeId node,
                                      const LoadOptions& options = {});
  // Stored node ids of a map, ascending (cheap: no blobs are read).
  absl::StatusOr<std::vector<core::NodeId>> NodeIds(MapId map);

  // PRAGMA integrity_check: OK when it reports "ok", DataLoss with its report otherwise.
  absl::Status CheckIntegrity();

  Database* database() { return db_.get(); }

 private:
  explicit MapStore(std::unique_ptr<Database> db) : db_(std::move(db)) {}
  absl::Status RequireMap(MapId map);
  absl::Status SaveMapInTransaction(MapId map, const core::GraphMap& graph,
                                    const std::optional<GlobalPoses>& global);
  absl::Status WriteFrame(MapId map, const core::Frame& frame);
  absl::Status WriteNode(MapId map, const core::Node& node);
  absl::Status WriteEdge(MapId map, const core::Edge& edge);
  absl::Status WriteScan(MapId map, core::NodeId node, ScanKind kind,
                         const std::vector<uint8_t>& blob);
  absl::Status BumpRevision(MapId map);
  absl::Status WriteGlobalPosesInTransaction(MapId map, const GlobalPoses& poses,
                                             int64_t revision);
  absl::StatusOr<core::GraphMap> LoadMapInTransaction(MapId map, const LoadOptions& options);
  absl::StatusOr<std::optional<GlobalPoses>> LoadGlobalPosesInTransaction(MapId map);

  std::unique_ptr<Database> db_;
};

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_MAP_STORE_H_

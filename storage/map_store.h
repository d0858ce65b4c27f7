#ifndef PANOLOC_STORAGE_MAP_STORE_H_
#define PANOLOC_STORAGE_MAP_STORE_H_

#include <cstdint>
#include <memory>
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
  // Writes every frame, node and edge of `graph` (one transaction).
  absl::Status SaveMap(MapId map, const core::GraphMap& graph);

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
  absl::Status WriteFrame(MapId map, const core::Frame& frame);
  absl::Status WriteNode(MapId map, const core::Node& node);
  absl::Status WriteEdge(MapId map, const core::Edge& edge);
  absl::Status WriteScan(MapId map, core::NodeId node, ScanKind kind,
                         const std::vector<uint8_t>& blob);

  std::unique_ptr<Database> db_;
};

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_MAP_STORE_H_

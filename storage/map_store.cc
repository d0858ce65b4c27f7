#include "storage/map_store.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <iterator>
#include <map>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/scan_codec.h"
#include "storage/schema.h"
#include "storage/status_macros.h"

namespace panoloc::storage {
namespace {

constexpr char kSelectNode[] =
    "SELECT node_id, frame_id, x_m, y_m, phi_rad, c_xx, c_xy, c_xphi, c_yy, c_yphi, c_phiphi, "
    "stamp_s FROM nodes WHERE map_id = ?1";

core::Node ReadNodeRow(const Statement& row) {
  core::Node node;
  node.id = row.ColumnInt64(0);
  node.frame = row.ColumnInt64(1);
  node.pose = core::Pose2(row.ColumnDouble(2), row.ColumnDouble(3), row.ColumnDouble(4));
  Eigen::Matrix3d& c = node.covariance;
  c(0, 0) = row.ColumnDouble(5);
  c(0, 1) = c(1, 0) = row.ColumnDouble(6);
  c(0, 2) = c(2, 0) = row.ColumnDouble(7);
  c(1, 1) = row.ColumnDouble(8);
  c(1, 2) = c(2, 1) = row.ColumnDouble(9);
  c(2, 2) = row.ColumnDouble(10);
  node.stamp_s = row.ColumnDouble(11);
  return node;
}

// Decodes the scans rows of one node into it.
absl::Status ReadScanRow(const Statement& row, int kind_column, int data_column, MapId map,
                         core::Node& node) {
  const int64_t kind = row.ColumnInt64(kind_column);
  const std::span<const uint8_t> data = row.ColumnBlob(data_column);
  if (kind == static_cast<int>(ScanKind::kSegments)) {
    absl::StatusOr<core::SegmentScan> scan = DecodeSegmentScan(data);
    if (!scan.ok()) {
      return Annotate(scan.status(), absl::StrCat("map ", map, " node ", node.id, " scan blob"));
    }
    node.scan = *std::move(scan);
  } else if (kind == static_cast<int>(ScanKind::kRaw)) {
    absl::StatusOr<core::Scan> scan = DecodeRawScan(data);
    if (!scan.ok()) {
      return Annotate(scan.status(),
                      absl::StrCat("map ", map, " node ", node.id, " raw scan blob"));
    }
    node.raw_scan = *std::move(scan);
  } else {
    return absl::DataLossError(
        absl::StrCat("map ", map, " node ", node.id, ": unknown scan kind ", kind));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<MapStore>> MapStore::Open(const std::string& path,
                                                         const MapStoreOptions& options) {
  PANOLOC_ASSIGN_OR_RETURN(std::unique_ptr<Database> db,
                           OpenStoreDatabase(path, options.database));
  return std::unique_ptr<MapStore>(new MapStore(std::move(db)));
}

absl::Status MapStore::RequireMap(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt, db_->Prepare("SELECT 1 FROM maps WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
  if (!row) return absl::NotFoundError(absl::StrCat("map ", map, " not found"));
  return absl::OkStatus();
}

absl::StatusOr<MapId> MapStore::CreateMap(const std::string& name) {
  if (name.empty()) return absl::InvalidArgumentError("a map needs a name");
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef find,
                             db_->Prepare("SELECT map_id FROM maps WHERE name = ?1"));
    PANOLOC_RETURN_IF_ERROR(find->BindText(1, name));
    PANOLOC_ASSIGN_OR_RETURN(bool exists, find->Step());
    if (exists) return absl::AlreadyExistsError(absl::StrCat("map '", name, "' already exists"));
  }
  PANOLOC_ASSIGN_OR_RETURN(StatementRef insert,
                           db_->Prepare("INSERT INTO maps(name, created_unix_s) VALUES (?1, ?2)"));
  const double now_s =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  PANOLOC_RETURN_IF_ERROR(insert->BindText(1, name));
  PANOLOC_RETURN_IF_ERROR(insert->BindDouble(2, now_s));
  PANOLOC_RETURN_IF_ERROR(insert->Run());
  const MapId id = db_->LastInsertRowId();
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return id;
}

absl::StatusOr<MapId> MapStore::FindMap(const std::string& name) {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef find,
                           db_->Prepare("SELECT map_id FROM maps WHERE name = ?1"));
  PANOLOC_RETURN_IF_ERROR(find->BindText(1, name));
  PANOLOC_ASSIGN_OR_RETURN(bool row, find->Step());
  if (!row) return absl::NotFoundError(absl::StrCat("map '", name, "' not found"));
  return find->ColumnInt64(0);
}

absl::StatusOr<MapId> MapStore::FindOrCreateMap(const std::string& name) {
  absl::StatusOr<MapId> id = FindMap(name);
  if (id.ok() || !absl::IsNotFound(id.status())) return id;
  id = CreateMap(name);
  // Lost a race with another writer creating the same map: it exists now.
  if (absl::IsAlreadyExists(id.status())) return FindMap(name);
  return id;
}

absl::StatusOr<std::vector<MapInfo>> MapStore::ListMaps() {
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt, db_->Prepare("SELECT m.map_id, m.name, m.created_unix_s, "
                                      "(SELECT count(*) FROM frames f WHERE f.map_id = m.map_id), "
                                      "(SELECT count(*) FROM nodes n WHERE n.map_id = m.map_id), "
                                      "(SELECT count(*) FROM edges e WHERE e.map_id = m.map_id), "
                                      "m.revision, m.global_revision, "
                                      "(SELECT count(DISTINCT n.component_id) FROM nodes n "
                                      "WHERE n.map_id = m.map_id) "
                                      "FROM maps m ORDER BY m.map_id"));
  std::vector<MapInfo> maps;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    MapInfo info;
    info.id = stmt->ColumnInt64(0);
    info.name = stmt->ColumnText(1);
    info.created_unix_s = stmt->ColumnDouble(2);
    info.num_frames = stmt->ColumnInt64(3);
    info.num_nodes = stmt->ColumnInt64(4);
    info.num_edges = stmt->ColumnInt64(5);
    info.revision = stmt->ColumnInt64(6);
    if (!stmt->ColumnIsNull(7)) {
      info.global_revision = stmt->ColumnInt64(7);
      info.num_components = stmt->ColumnInt64(8);
    }
    maps.push_back(std::move(info));
  }
  return maps;
}

absl::Status MapStore::DeleteMap(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt, db_->Prepare("DELETE FROM maps WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(stmt->Run());
  return txn.Commit();
}

absl::Status MapStore::WriteFrame(MapId map, const core::Frame& frame) {
  if (frame.id < 0) return absl::InvalidArgumentError(absl::StrCat("invalid frame id ", frame.id));
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("INSERT INTO frames(map_id, frame_id, label) VALUES (?1, ?2, ?3) "
                   "ON CONFLICT(map_id, frame_id) DO UPDATE SET label = excluded.label"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, frame.id));
  PANOLOC_RETURN_IF_ERROR(stmt->BindText(3, frame.label));
  return Annotate(stmt->Run(), absl::StrCat("frame ", frame.id));
}

absl::Status MapStore::WriteScan(MapId map, core::NodeId node, ScanKind kind,
                                 const std::vector<uint8_t>& blob) {
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("INSERT INTO scans(map_id, node_id, kind, format_version, data) "
                   "VALUES (?1, ?2, ?3, ?4, ?5) ON CONFLICT(map_id, node_id, kind) DO UPDATE "
                   "SET format_version = excluded.format_version, data = excluded.data"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, node));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(3, static_cast<int>(kind)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(4, kScanBlobVersion));
  PANOLOC_RETURN_IF_ERROR(stmt->BindBlob(5, blob));
  return stmt->Run();
}

absl::Status MapStore::WriteNode(MapId map, const core::Node& node) {
  if (node.id < 0) return absl::InvalidArgumentError(absl::StrCat("invalid node id ", node.id));
  // Nothing that would make a reader's work unbounded (a sensor step of 3e-9 rad) or its
  // arithmetic overflow is stored, whoever writes it.
  if (absl::Status s = core::Validate(node.scan); !s.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("node ", node.id, ": invalid scan: ", s.message()));
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare(
          "INSERT INTO nodes(map_id, node_id, frame_id, x_m, y_m, phi_rad, c_xx, c_xy, c_xphi, "
          "c_yy, c_yphi, c_phiphi, stamp_s) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, "
          "?11, ?12, ?13) ON CONFLICT(map_id, node_id) DO UPDATE SET frame_id = "
          "excluded.frame_id, x_m = excluded.x_m, y_m = excluded.y_m, phi_rad = "
          "excluded.phi_rad, c_xx = excluded.c_xx, c_xy = excluded.c_xy, c_xphi = "
          "excluded.c_xphi, c_yy = excluded.c_yy, c_yphi = excluded.c_yphi, c_phiphi = "
          "excluded.c_phiphi, stamp_s = excluded.stamp_s"));
  const Eigen::Matrix3d& c = node.covariance;
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, node.id));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(3, node.frame));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(4, node.pose.x()));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(5, node.pose.y()));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(6, node.pose.phi()));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(7, c(0, 0)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(8, c(0, 1)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(9, c(0, 2)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(10, c(1, 1)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(11, c(1, 2)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(12, c(2, 2)));
  PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(13, node.stamp_s));
  PANOLOC_RETURN_IF_ERROR(Annotate(stmt->Run(), absl::StrCat("node ", node.id)));
  PANOLOC_RETURN_IF_ERROR(
      WriteScan(map, node.id, ScanKind::kSegments, EncodeSegmentScan(node.scan)));
  if (node.raw_scan.has_value() && !node.raw_scan->empty()) {
    PANOLOC_RETURN_IF_ERROR(WriteScan(map, node.id, ScanKind::kRaw, EncodeRawScan(*node.raw_scan)));
  } else {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef del,
        db_->Prepare("DELETE FROM scans WHERE map_id = ?1 AND node_id = ?2 AND kind = ?3"));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(2, node.id));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(3, static_cast<int>(ScanKind::kRaw)));
    PANOLOC_RETURN_IF_ERROR(del->Run());
  }
  return absl::OkStatus();
}

absl::Status MapStore::WriteEdge(MapId map, const core::Edge& edge) {
  const std::string name = absl::StrCat("edge ", edge.from, " -> ", edge.to);
  PANOLOC_RETURN_IF_ERROR(Annotate(core::Validate(edge.attributes), name));
  const core::EdgeAttributes& a = edge.attributes;
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef stmt,
        db_->Prepare("INSERT INTO edges(map_id, from_node, to_node, kind, bearing_rad, "
                     "directive, length_m, measured_x_m, measured_y_m, measured_phi_rad, "
                     "measured_c_xx, measured_c_xy, measured_c_xphi, measured_c_yy, "
                     "measured_c_yphi, measured_c_phiphi) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, "
                     "?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16) "
                     "ON CONFLICT(map_id, from_node, to_node) DO UPDATE SET kind = "
                     "excluded.kind, bearing_rad = excluded.bearing_rad, directive = "
                     "excluded.directive, length_m = excluded.length_m, measured_x_m = "
                     "excluded.measured_x_m, measured_y_m = excluded.measured_y_m, "
                     "measured_phi_rad = excluded.measured_phi_rad, measured_c_xx = "
                     "excluded.measured_c_xx, measured_c_xy = excluded.measured_c_xy, "
                     "measured_c_xphi = excluded.measured_c_xphi, measured_c_yy = "
                     "excluded.measured_c_yy, measured_c_yphi = excluded.measured_c_yphi, "
                     "measured_c_phiphi = excluded.measured_c_phiphi"));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, edge.from));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(3, edge.to));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(4, static_cast<int>(a.kind)));
    PANOLOC_RETURN_IF_ERROR(stmt->BindDouble(5, a.bearing_rad));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(6, static_cast<int>(a.directive)));
    PANOLOC_RETURN_IF_ERROR(a.length_m.has_value() ? stmt->BindDouble(7, *a.length_m)
                                                   : stmt->BindNull(7));
    // The measured displacement: x, y, phi, then the covariance's upper triangle row by row.
    std::array<std::optional<double>, 9> measured;
    if (a.measured.has_value()) {
      const core::Pose2& t = a.measured->T_from_to;
      const Eigen::Matrix3d& c = a.measured->covariance;
      measured = {t.x(),   t.y(),   t.phi(), c(0, 0), c(0, 1),
                  c(0, 2), c(1, 1), c(1, 2), c(2, 2)};
    }
    for (int k = 0; k < 9; ++k) {
      PANOLOC_RETURN_IF_ERROR(measured[k].has_value() ? stmt->BindDouble(8 + k, *measured[k])
                                                      : stmt->BindNull(8 + k));
    }
    PANOLOC_RETURN_IF_ERROR(Annotate(stmt->Run(), name));
  }
  {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef del,
                             db_->Prepare("DELETE FROM edge_waypoints WHERE map_id = ?1 AND "
                                          "from_node = ?2 AND to_node = ?3"));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(2, edge.from));
    PANOLOC_RETURN_IF_ERROR(del->BindInt64(3, edge.to));
    PANOLOC_RETURN_IF_ERROR(del->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef ins,
      db_->Prepare("INSERT INTO edge_waypoints(map_id, from_node, to_node, seq, x_m, y_m) "
                   "VALUES (?1, ?2, ?3, ?4, ?5, ?6)"));
  for (size_t i = 0; i < a.waypoints.size(); ++i) {
    ins->Reset();
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(2, edge.from));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(3, edge.to));
    PANOLOC_RETURN_IF_ERROR(ins->BindInt64(4, static_cast<int64_t>(i)));
    PANOLOC_RETURN_IF_ERROR(ins->BindDouble(5, a.waypoints[i].x()));
    PANOLOC_RETURN_IF_ERROR(ins->BindDouble(6, a.waypoints[i].y()));
    PANOLOC_RETURN_IF_ERROR(ins->Run());
  }
  return absl::OkStatus();
}

absl::Status MapStore::BumpRevision(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt, db_->Prepare("UPDATE maps SET revision = revision + 1 WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  return stmt->Run();
}

absl::Status MapStore::Write(MapId map, const MapUpdate& update) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  for (const core::Frame& frame : update.frames) PANOLOC_RETURN_IF_ERROR(WriteFrame(map, frame));
  for (const core::Node& node : update.nodes) PANOLOC_RETURN_IF_ERROR(WriteNode(map, node));
  for (const core::Edge& edge : update.edges) PANOLOC_RETURN_IF_ERROR(WriteEdge(map, edge));
  if (!update.empty()) PANOLOC_RETURN_IF_ERROR(BumpRevision(map));
  return txn.Commit();
}

absl::Status MapStore::SaveFrame(MapId map, const core::Frame& frame) {
  MapUpdate update;
  update.frames.push_back(frame);
  return Write(map, update);
}

absl::Status MapStore::SaveNode(MapId map, const core::Node& node) {
  MapUpdate update;
  update.nodes.push_back(node);
  return Write(map, update);
}

absl::Status MapStore::SaveEdge(MapId map, const core::Edge& edge) {
  MapUpdate update;
  update.edges.push_back(edge);
  return Write(map, update);
}

absl::Status MapStore::SaveMap(MapId map, const core::GraphMap& graph,
                               const std::optional<GlobalPoses>& global) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(SaveMapInTransaction(map, graph, global));
  return txn.Commit();
}

absl::Status MapStore::SaveMapAndThen(MapId map, const core::GraphMap& graph,
                                      const std::function<absl::Status(Database&)>& then) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(SaveMapInTransaction(map, graph, std::nullopt));
  PANOLOC_RETURN_IF_ERROR(then(*db_));
  return txn.Commit();
}

absl::Status MapStore::SaveMapInTransaction(MapId map, const core::GraphMap& graph,
                                            const std::optional<GlobalPoses>& global) {
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  for (core::FrameId id : graph.FrameIds()) {
    PANOLOC_RETURN_IF_ERROR(WriteFrame(map, *graph.FindFrame(id)));
  }
  for (core::NodeId id : graph.NodeIds()) {
    PANOLOC_RETURN_IF_ERROR(WriteNode(map, *graph.FindNode(id)));
  }
  for (const core::Edge& edge : graph.Edges()) PANOLOC_RETURN_IF_ERROR(WriteEdge(map, edge));
  PANOLOC_RETURN_IF_ERROR(BumpRevision(map));
  if (global.has_value()) {
    PANOLOC_ASSIGN_OR_RETURN(int64_t revision, Revision(map));
    PANOLOC_RETURN_IF_ERROR(WriteGlobalPosesInTransaction(map, *global, revision));
  }
  return absl::OkStatus();
}

absl::StatusOr<int64_t> MapStore::Revision(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt,
                           db_->Prepare("SELECT revision FROM maps WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
  if (!row) return absl::NotFoundError(absl::StrCat("map ", map, " not found"));
  return stmt->ColumnInt64(0);
}

absl::Status MapStore::WriteGlobalPosesInTransaction(MapId map, const GlobalPoses& poses,
                                                     int64_t revision) {
  for (const auto& [id, g] : poses.nodes) {
    const core::Pose2& p = g.pose;
    const bool bounded = std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.phi()) &&
                         std::abs(p.x()) <= core::kMaxCoordinateM &&
                         std::abs(p.y()) <= core::kMaxCoordinateM;
    if (!bounded) {
      return absl::InvalidArgumentError(absl::StrCat(
          "node ", id, ": the global pose must be finite with |x|, |y| <= ",
          core::kMaxCoordinateM));
    }
    if (g.component < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("node ", id, ": component ", g.component, " must be >= 0"));
    }
  }
  PANOLOC_ASSIGN_OR_RETURN(std::vector<core::NodeId> stored, NodeIds(map));
  for (core::NodeId id : stored) {
    if (poses.nodes.count(id) == 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("node ", id, " of map ", map, " has no global pose"));
    }
  }
  if (poses.nodes.size() != stored.size()) {
    for (const auto& [id, g] : poses.nodes) {
      if (!std::binary_search(stored.begin(), stored.end(), id)) {
        return absl::InvalidArgumentError(
            absl::StrCat("a global pose for node ", id, ", which map ", map, " does not have"));
      }
    }
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef update,
      db_->Prepare("UPDATE nodes SET global_x_m = ?3, global_y_m = ?4, global_phi_rad = ?5, "
                   "component_id = ?6 WHERE map_id = ?1 AND node_id = ?2"));
  for (const auto& [id, g] : poses.nodes) {
    update->Reset();
    PANOLOC_RETURN_IF_ERROR(update->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(update->BindInt64(2, id));
    PANOLOC_RETURN_IF_ERROR(update->BindDouble(3, g.pose.x()));
    PANOLOC_RETURN_IF_ERROR(update->BindDouble(4, g.pose.y()));
    PANOLOC_RETURN_IF_ERROR(update->BindDouble(5, g.pose.phi()));
    PANOLOC_RETURN_IF_ERROR(update->BindInt64(6, g.component));
    PANOLOC_RETURN_IF_ERROR(update->Run());
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef mark, db_->Prepare("UPDATE maps SET global_revision = ?2 WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(mark->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(mark->BindInt64(2, revision));
  return mark->Run();
}

absl::Status MapStore::WriteGlobalPoses(MapId map, const GlobalPoses& poses) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_ASSIGN_OR_RETURN(int64_t revision, Revision(map));
  if (revision != poses.revision) {
    return absl::FailedPreconditionError(
        absl::StrCat("map ", map, " changed while its global poses were computed (revision ",
                     poses.revision, ", now ", revision, "); they were not stored"));
  }
  PANOLOC_RETURN_IF_ERROR(WriteGlobalPosesInTransaction(map, poses, revision));
  return txn.Commit();
}

absl::Status MapStore::ClearGlobalPoses(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_.get()));
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  PANOLOC_RETURN_IF_ERROR(db_->Execute(absl::StrCat(
      "UPDATE nodes SET global_x_m = NULL, global_y_m = NULL, global_phi_rad = NULL, "
      "component_id = NULL WHERE map_id = ",
      map, "; UPDATE maps SET global_revision = NULL WHERE map_id = ", map, ";")));
  return txn.Commit();
}

absl::StatusOr<std::optional<GlobalPoses>> MapStore::LoadGlobalPosesInTransaction(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef head,
                           db_->Prepare("SELECT global_revision FROM maps WHERE map_id = ?1"));
  PANOLOC_RETURN_IF_ERROR(head->BindInt64(1, map));
  PANOLOC_ASSIGN_OR_RETURN(bool found, head->Step());
  if (!found) return absl::NotFoundError(absl::StrCat("map ", map, " not found"));
  if (head->ColumnIsNull(0)) return std::optional<GlobalPoses>();
  GlobalPoses poses;
  poses.revision = head->ColumnInt64(0);
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("SELECT node_id, global_x_m, global_y_m, global_phi_rad, component_id FROM "
                   "nodes WHERE map_id = ?1 ORDER BY node_id"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    const core::NodeId id = stmt->ColumnInt64(0);
    int present = 0;
    for (int k = 1; k <= 4; ++k) present += stmt->ColumnIsNull(k) ? 0 : 1;
    if (present == 0) continue;  // added after the optimisation
    if (present != 4) {
      return absl::DataLossError(
          absl::StrCat("map ", map, " node ", id, ": a global pose with missing values"));
    }
    GlobalPose g;
    g.pose = core::Pose2(stmt->ColumnDouble(1), stmt->ColumnDouble(2), stmt->ColumnDouble(3));
    g.component = stmt->ColumnInt64(4);
    if (!std::isfinite(g.pose.x()) || !std::isfinite(g.pose.y()) || g.component < 0) {
      return absl::DataLossError(
          absl::StrCat("map ", map, " node ", id, ": an invalid global pose"));
    }
    poses.nodes.emplace(id, g);
  }
  return std::optional<GlobalPoses>(std::move(poses));
}

absl::StatusOr<std::optional<GlobalPoses>> MapStore::LoadGlobalPoses(MapId map) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  PANOLOC_ASSIGN_OR_RETURN(std::optional<GlobalPoses> poses, LoadGlobalPosesInTransaction(map));
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return poses;
}

absl::StatusOr<StoredMap> MapStore::LoadStoredMap(MapId map, const LoadOptions& options) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  StoredMap stored;
  PANOLOC_ASSIGN_OR_RETURN(stored.graph, LoadMapInTransaction(map, options));
  PANOLOC_ASSIGN_OR_RETURN(stored.revision, Revision(map));
  PANOLOC_ASSIGN_OR_RETURN(stored.global, LoadGlobalPosesInTransaction(map));
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return stored;
}

absl::StatusOr<std::vector<core::NodeId>> MapStore::NodeIds(MapId map) {
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef stmt,
      db_->Prepare("SELECT node_id FROM nodes WHERE map_id = ?1 ORDER BY node_id"));
  PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
  std::vector<core::NodeId> ids;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    ids.push_back(stmt->ColumnInt64(0));
  }
  return ids;
}

absl::StatusOr<core::Node> MapStore::LoadNode(MapId map, core::NodeId id,
                                              const LoadOptions& options) {
  // One read transaction for a consistent snapshot of the node and its scans.
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  core::Node node;
  {
    PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt,
                             db_->Prepare(absl::StrCat(kSelectNode, " AND node_id = ?2")));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, id));
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) return absl::NotFoundError(absl::StrCat("map ", map, " node ", id, " not found"));
    node = ReadNodeRow(*stmt);
  }
  PANOLOC_ASSIGN_OR_RETURN(
      StatementRef scans,
      db_->Prepare("SELECT kind, data FROM scans WHERE map_id = ?1 AND node_id = ?2 AND "
                   "(kind = 0 OR ?3) ORDER BY kind"));
  PANOLOC_RETURN_IF_ERROR(scans->BindInt64(1, map));
  PANOLOC_RETURN_IF_ERROR(scans->BindInt64(2, id));
  PANOLOC_RETURN_IF_ERROR(scans->BindInt64(3, options.raw_scans ? 1 : 0));
  bool has_segments = false;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, scans->Step());
    if (!row) break;
    has_segments |= scans->ColumnInt64(0) == static_cast<int>(ScanKind::kSegments);
    PANOLOC_RETURN_IF_ERROR(ReadScanRow(*scans, 0, 1, map, node));
  }
  if (!has_segments) {
    return absl::DataLossError(absl::StrCat("map ", map, " node ", id, " has no scan"));
  }
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return node;
}

absl::StatusOr<core::GraphMap> MapStore::LoadMap(MapId map, const LoadOptions& options) {
  PANOLOC_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  PANOLOC_ASSIGN_OR_RETURN(core::GraphMap graph, LoadMapInTransaction(map, options));
  PANOLOC_RETURN_IF_ERROR(txn.Commit());
  return graph;
}

absl::StatusOr<core::GraphMap> MapStore::LoadMapInTransaction(MapId map,
                                                              const LoadOptions& options) {
  PANOLOC_RETURN_IF_ERROR(RequireMap(map));
  core::GraphMap graph;
  const auto corrupt = [map](const absl::Status& s, const std::string& what) {
    return absl::DataLossError(absl::StrCat("map ", map, " ", what, ": ", s.message()));
  };
  {
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef stmt,
        db_->Prepare("SELECT frame_id, label FROM frames WHERE map_id = ?1 ORDER BY frame_id"));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
    while (true) {
      PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
      if (!row) break;
      core::Frame frame{stmt->ColumnInt64(0), stmt->ColumnText(1)};
      if (absl::Status s = graph.AddFrame(frame).status(); !s.ok()) {
        return corrupt(s, absl::StrCat("frame ", frame.id));
      }
    }
  }
  {
    // Nodes with their scans, joined so that the scans stream in node order.
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef stmt,
        db_->Prepare("SELECT n.node_id, n.frame_id, n.x_m, n.y_m, n.phi_rad, n.c_xx, n.c_xy, "
                     "n.c_xphi, n.c_yy, n.c_yphi, n.c_phiphi, n.stamp_s, s.kind, s.data "
                     "FROM nodes n LEFT JOIN scans s ON s.map_id = n.map_id AND "
                     "s.node_id = n.node_id AND (s.kind = 0 OR ?2) WHERE n.map_id = ?1 "
                     "ORDER BY n.node_id, s.kind"));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(2, options.raw_scans ? 1 : 0));
    std::optional<core::Node> pending;
    bool pending_has_segments = false;
    const auto flush = [&]() -> absl::Status {
      if (!pending.has_value()) return absl::OkStatus();
      const core::NodeId id = pending->id;
      if (!pending_has_segments) {
        return absl::DataLossError(absl::StrCat("map ", map, " node ", id, " has no scan"));
      }
      if (absl::Status s = graph.AddNode(*std::move(pending)).status(); !s.ok()) {
        return corrupt(s, absl::StrCat("node ", id));
      }
      pending.reset();
      return absl::OkStatus();
    };
    while (true) {
      PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
      if (!row) break;
      const core::NodeId id = stmt->ColumnInt64(0);
      if (!pending.has_value() || pending->id != id) {
        PANOLOC_RETURN_IF_ERROR(flush());
        pending = ReadNodeRow(*stmt);
        pending_has_segments = false;
      }
      if (stmt->ColumnIsNull(12)) continue;
      pending_has_segments |= stmt->ColumnInt64(12) == static_cast<int>(ScanKind::kSegments);
      PANOLOC_RETURN_IF_ERROR(ReadScanRow(*stmt, 12, 13, map, *pending));
    }
    PANOLOC_RETURN_IF_ERROR(flush());
  }
  {
    // Waypoints first, keyed by edge.
    std::map<std::pair<core::NodeId, core::NodeId>, std::vector<Eigen::Vector2d>> waypoints;
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef wp,
        db_->Prepare("SELECT from_node, to_node, x_m, y_m FROM edge_waypoints WHERE map_id = ?1 "
                     "ORDER BY from_node, to_node, seq"));
    PANOLOC_RETURN_IF_ERROR(wp->BindInt64(1, map));
    while (true) {
      PANOLOC_ASSIGN_OR_RETURN(bool row, wp->Step());
      if (!row) break;
      waypoints[{wp->ColumnInt64(0), wp->ColumnInt64(1)}].emplace_back(wp->ColumnDouble(2),
                                                                       wp->ColumnDouble(3));
    }
    PANOLOC_ASSIGN_OR_RETURN(
        StatementRef stmt,
        db_->Prepare("SELECT from_node, to_node, kind, bearing_rad, directive, length_m, "
                     "measured_x_m, measured_y_m, measured_phi_rad, measured_c_xx, "
                     "measured_c_xy, measured_c_xphi, measured_c_yy, measured_c_yphi, "
                     "measured_c_phiphi FROM edges WHERE map_id = ?1 "
                     "ORDER BY from_node, to_node"));
    PANOLOC_RETURN_IF_ERROR(stmt->BindInt64(1, map));
    while (true) {
      PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
      if (!row) break;
      core::Edge edge;
      edge.from = stmt->ColumnInt64(0);
      edge.to = stmt->ColumnInt64(1);
      edge.attributes.kind = static_cast<core::EdgeKind>(stmt->ColumnInt64(2));
      edge.attributes.bearing_rad = stmt->ColumnDouble(3);
      edge.attributes.directive = static_cast<core::TopologicalDirective>(stmt->ColumnInt64(4));
      if (!stmt->ColumnIsNull(5)) edge.attributes.length_m = stmt->ColumnDouble(5);
      int measured_columns = 0;
      for (int k = 6; k < 15; ++k) measured_columns += stmt->ColumnIsNull(k) ? 0 : 1;
      if (measured_columns == 9) {
        const auto v = [&](int k) { return stmt->ColumnDouble(k); };
        core::MeasuredDisplacement m;
        m.T_from_to = core::Pose2(v(6), v(7), v(8));
        m.covariance << v(9), v(10), v(11),  //
            v(10), v(12), v(13),             //
            v(11), v(13), v(14);
        edge.attributes.measured = m;
      } else if (measured_columns != 0) {
        return corrupt(absl::DataLossError("a measured displacement with missing values"),
                       absl::StrCat("edge ", edge.from, " -> ", edge.to));
      }
      if (auto it = waypoints.find({edge.from, edge.to}); it != waypoints.end()) {
        edge.attributes.waypoints = std::move(it->second);
      }
      if (absl::Status s = graph.AddEdge(edge); !s.ok()) {
        return corrupt(s, absl::StrCat("edge ", edge.from, " -> ", edge.to));
      }
    }
  }
  return graph;
}

absl::Status MapStore::CheckIntegrity() {
  PANOLOC_ASSIGN_OR_RETURN(StatementRef stmt, db_->Prepare("PRAGMA integrity_check"));
  std::string report;
  while (true) {
    PANOLOC_ASSIGN_OR_RETURN(bool row, stmt->Step());
    if (!row) break;
    if (!report.empty()) report += "; ";
    report += stmt->ColumnText(0);
  }
  if (report != "ok") return absl::DataLossError(absl::StrCat("integrity_check: ", report));
  PANOLOC_ASSIGN_OR_RETURN(StatementRef fk, db_->Prepare("PRAGMA foreign_key_check"));
  PANOLOC_ASSIGN_OR_RETURN(bool violation, fk->Step());
  if (violation) {
    return absl::DataLossError(
        absl::StrCat("foreign_key_check: table ", fk->ColumnText(0), " row ", fk->ColumnInt64(1)));
  }
  return absl::OkStatus();
}

}  // namespace panoloc::storage

#include "storage/schema.h"

#include <iterator>
#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/status_macros.h"

namespace panoloc::storage {
namespace {

// Schema version 1. Never edit a released migration; append a new one.
constexpr char kSchemaV1[] = R"sql(
CREATE TABLE maps(
  map_id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  created_unix_s REAL NOT NULL
);
CREATE TABLE frames(
  map_id INTEGER NOT NULL REFERENCES maps(map_id) ON DELETE CASCADE,
  frame_id INTEGER NOT NULL,
  label TEXT NOT NULL DEFAULT '',
  PRIMARY KEY(map_id, frame_id)
);
CREATE TABLE nodes(
  map_id INTEGER NOT NULL,
  node_id INTEGER NOT NULL,
  frame_id INTEGER NOT NULL,
  x_m REAL NOT NULL,
  y_m REAL NOT NULL,
  phi_rad REAL NOT NULL,
  c_xx REAL NOT NULL,
  c_xy REAL NOT NULL,
  c_xphi REAL NOT NULL,
  c_yy REAL NOT NULL,
  c_yphi REAL NOT NULL,
  c_phiphi REAL NOT NULL,
  stamp_s REAL NOT NULL,
  PRIMARY KEY(map_id, node_id),
  FOREIGN KEY(map_id, frame_id) REFERENCES frames(map_id, frame_id) ON DELETE CASCADE
);
CREATE INDEX nodes_by_frame ON nodes(map_id, frame_id);
CREATE TABLE scans(
  map_id INTEGER NOT NULL,
  node_id INTEGER NOT NULL,
  kind INTEGER NOT NULL,
  format_version INTEGER NOT NULL,
  data BLOB NOT NULL,
  PRIMARY KEY(map_id, node_id, kind),
  FOREIGN KEY(map_id, node_id) REFERENCES nodes(map_id, node_id) ON DELETE CASCADE
);
CREATE TABLE edges(
  map_id INTEGER NOT NULL,
  from_node INTEGER NOT NULL,
  to_node INTEGER NOT NULL,
  kind INTEGER NOT NULL,
  bearing_rad REAL NOT NULL DEFAULT 0,
  directive INTEGER NOT NULL DEFAULT 0,
  length_m REAL,
  PRIMARY KEY(map_id, from_node, to_node),
  FOREIGN KEY(map_id, from_node) REFERENCES nodes(map_id, node_id) ON DELETE CASCADE,
  FOREIGN KEY(map_id, to_node) REFERENCES nodes(map_id, node_id) ON DELETE CASCADE
);
CREATE INDEX edges_by_target ON edges(map_id, to_node);
CREATE TABLE edge_waypoints(
  map_id INTEGER NOT NULL,
  from_node INTEGER NOT NULL,
  to_node INTEGER NOT NULL,
  seq INTEGER NOT NULL,
  x_m REAL NOT NULL,
  y_m REAL NOT NULL,
  PRIMARY KEY(map_id, from_node, to_node, seq),
  FOREIGN KEY(map_id, from_node, to_node) REFERENCES edges(map_id, from_node, to_node)
    ON DELETE CASCADE
);
)sql";

// Schema version 2: batch jobs (job_store.h). A job's scans are kept until it ends; its results
// are kept until the job is deleted.
constexpr char kSchemaV2[] = R"sql(
CREATE TABLE jobs(
  job_id INTEGER PRIMARY KEY,
  state INTEGER NOT NULL,
  mode INTEGER NOT NULL,
  map_name TEXT NOT NULL DEFAULT '',
  use_odometry INTEGER NOT NULL DEFAULT 0,
  created_unix_s REAL NOT NULL,
  finished_unix_s REAL,
  scans_total INTEGER NOT NULL,
  scans_done INTEGER NOT NULL DEFAULT 0,
  n_complete INTEGER NOT NULL DEFAULT 0,
  n_partial INTEGER NOT NULL DEFAULT 0,
  n_lost INTEGER NOT NULL DEFAULT 0,
  cancel_requested INTEGER NOT NULL DEFAULT 0,
  error TEXT NOT NULL DEFAULT ''
);
CREATE INDEX jobs_by_state ON jobs(state, job_id);
CREATE TABLE job_scans(
  job_id INTEGER NOT NULL REFERENCES jobs(job_id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,
  odom_x_m REAL,
  odom_y_m REAL,
  odom_phi_rad REAL,
  format_version INTEGER NOT NULL,
  data BLOB NOT NULL,
  PRIMARY KEY(job_id, seq)
);
CREATE TABLE job_results(
  job_id INTEGER NOT NULL REFERENCES jobs(job_id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,
  stamp_s REAL NOT NULL,
  status INTEGER NOT NULL,
  x_m REAL NOT NULL,
  y_m REAL NOT NULL,
  phi_rad REAL NOT NULL,
  c_xx REAL NOT NULL,
  c_xy REAL NOT NULL,
  c_xphi REAL NOT NULL,
  c_yy REAL NOT NULL,
  c_yphi REAL NOT NULL,
  c_phiphi REAL NOT NULL,
  frame_id INTEGER NOT NULL,
  node_id INTEGER NOT NULL,
  q REAL NOT NULL,
  ambiguous INTEGER NOT NULL,
  PRIMARY KEY(job_id, seq)
);
)sql";

// Schema version 3: the pose statuses PREDICTED and AMBIGUOUS (core::PoseStatus 3 and 4) get
// their own job counters; existing jobs keep their rows and count 0 of each (no earlier version
// could produce them). job_results.status holds the new values unchanged.
constexpr char kSchemaV3[] = R"sql(
ALTER TABLE jobs ADD COLUMN n_predicted INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN n_ambiguous INTEGER NOT NULL DEFAULT 0;
)sql";

// Schema version 4: an edge may carry the displacement the engine measured on the way
// (core::EdgeAttributes::measured): x, y, phi and the upper triangle of its covariance, all NULL
// on edges without one (every edge of an earlier version).
constexpr char kSchemaV4[] = R"sql(
ALTER TABLE edges ADD COLUMN measured_x_m REAL;
ALTER TABLE edges ADD COLUMN measured_y_m REAL;
ALTER TABLE edges ADD COLUMN measured_phi_rad REAL;
ALTER TABLE edges ADD COLUMN measured_c_xx REAL;
ALTER TABLE edges ADD COLUMN measured_c_xy REAL;
ALTER TABLE edges ADD COLUMN measured_c_xphi REAL;
ALTER TABLE edges ADD COLUMN measured_c_yy REAL;
ALTER TABLE edges ADD COLUMN measured_c_yphi REAL;
ALTER TABLE edges ADD COLUMN measured_c_phiphi REAL;
)sql";

// Schema version 5: global poses (core::CloseLoops, the server's OptimizeMap). A map has a
// revision that every write of its frames, nodes or edges increases, and global_revision, the
// revision its global poses were computed for (NULL: none); a node has its pose in its
// connected component and the component's number, all NULL when it has none (every node of an
// earlier version, and a node added after the optimisation).
constexpr char kSchemaV5[] = R"sql(
ALTER TABLE maps ADD COLUMN revision INTEGER NOT NULL DEFAULT 0;
ALTER TABLE maps ADD COLUMN global_revision INTEGER;
ALTER TABLE nodes ADD COLUMN global_x_m REAL;
ALTER TABLE nodes ADD COLUMN global_y_m REAL;
ALTER TABLE nodes ADD COLUMN global_phi_rad REAL;
ALTER TABLE nodes ADD COLUMN component_id INTEGER;
)sql";

struct Migration {
  int to_version;
  const char* sql;
};
// Ordered; kMigrations[i].to_version == i + 1.
constexpr Migration kMigrations[] = {
    {1, kSchemaV1},
    {2, kSchemaV2},
    {3, kSchemaV3},
    {4, kSchemaV4},
    {5, kSchemaV5},
};
static_assert(std::size(kMigrations) == kStoreSchemaVersion);

absl::Status Migrate(Database* db, int target_version) {
  PANOLOC_ASSIGN_OR_RETURN(int64_t app_id, db->QueryInt64("PRAGMA application_id"));
  PANOLOC_ASSIGN_OR_RETURN(int64_t version, db->QueryInt64("PRAGMA user_version"));
  if (app_id != 0 && app_id != kStoreApplicationId) {
    return absl::FailedPreconditionError(
        absl::StrCat(db->path(), " is not a panoloc map store (application_id ", app_id, ")"));
  }
  if (version > kStoreSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat(db->path(), " has schema version ", version,
                                                      ", newer than this build (", kStoreSchemaVersion,
                                                      ")"));
  }
  for (const Migration& m : kMigrations) {
    if (m.to_version <= version || m.to_version > target_version) continue;
    PANOLOC_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db));
    // Another process may have migrated between our read and our write lock.
    PANOLOC_ASSIGN_OR_RETURN(int64_t current, db->QueryInt64("PRAGMA user_version"));
    if (current >= m.to_version) {
      version = current;
      continue;  // txn rolls back (nothing written)
    }
    PANOLOC_RETURN_IF_ERROR(
        Annotate(db->Execute(m.sql), absl::StrCat("migration to version ", m.to_version)));
    PANOLOC_RETURN_IF_ERROR(
        db->Execute(absl::StrCat("PRAGMA user_version = ", m.to_version,
                                  "; PRAGMA application_id = ", kStoreApplicationId, ";")));
    PANOLOC_RETURN_IF_ERROR(txn.Commit());
    version = m.to_version;
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<Database>> OpenStoreDatabase(const std::string& path,
                                                            const DatabaseOptions& options) {
  PANOLOC_ASSIGN_OR_RETURN(std::unique_ptr<Database> db, Database::Open(path, options));
  PANOLOC_RETURN_IF_ERROR(Migrate(db.get(), kStoreSchemaVersion));
  return db;
}

absl::StatusOr<std::unique_ptr<Database>> OpenStoreDatabaseAtVersionForTesting(
    const std::string& path, int version, const DatabaseOptions& options) {
  if (version < 0 || version > kStoreSchemaVersion) {
    return absl::InvalidArgumentError(
        absl::StrCat("version: must be in [0, ", kStoreSchemaVersion, "], got ", version));
  }
  PANOLOC_ASSIGN_OR_RETURN(std::unique_ptr<Database> db, Database::Open(path, options));
  PANOLOC_RETURN_IF_ERROR(Migrate(db.get(), version));
  return db;
}

}  // namespace panoloc::storage

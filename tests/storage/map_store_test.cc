#include "storage/map_store.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <functional>
#include <thread>

#include "storage/scan_codec.h"
#include "storage/sqlite.h"
#include "tests/storage/test_util.h"

namespace panoloc::storage {
namespace {

using ::panoloc::storage::testing::MakeNode;
using ::panoloc::storage::testing::MakeRawScan;
using ::panoloc::storage::testing::TempDbPath;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

// Two frames: 0 = {0 (origin), 1, 2}, 1 = {3 (origin), 4}; edges of every kind.
core::GraphMap MakeGraph() {
  core::GraphMap graph;
  core::Node n0 = MakeNode(core::kNoNode, core::kNoFrame, 0, 0);
  n0.raw_scan = MakeRawScan(0);
  EXPECT_TRUE(graph.AddInitialNode(n0, core::Frame{core::kNoFrame, "hall"}).ok());
  EXPECT_TRUE(graph.AddNode(MakeNode(core::kNoNode, 0, 1.0, 1)).ok());
  EXPECT_TRUE(graph.AddNode(MakeNode(core::kNoNode, 0, 2.0, 2)).ok());
  EXPECT_TRUE(graph.AddInitialNode(MakeNode(core::kNoNode, core::kNoFrame, 0, 3)).ok());
  EXPECT_TRUE(graph.AddNode(MakeNode(core::kNoNode, 1, 3.0, 4)).ok());
  EXPECT_TRUE(graph.AddEdge({0, 1, {}}).ok());
  core::EdgeAttributes waypoints;
  waypoints.kind = core::EdgeKind::kWaypoints;
  waypoints.waypoints = {{0.5, 1.0}, {1.5, 1.0}};
  EXPECT_TRUE(graph.AddEdge({1, 2, waypoints}).ok());
  core::EdgeAttributes corridor;
  corridor.kind = core::EdgeKind::kTopological;
  corridor.bearing_rad = 1.25;
  corridor.directive = core::TopologicalDirective::kFollowWallLeft;
  corridor.length_m = 7.5;
  Eigen::Matrix3d way;
  way << 4e-2, 1e-3, 2e-4,  //
      1e-3, 9e-2, -3e-4,    //
      2e-4, -3e-4, 1e-3;
  corridor.measured = core::MeasuredDisplacement{core::Pose2(6.5, -1.25, 0.75), way};
  EXPECT_TRUE(graph.AddEdge({2, 3, corridor}).ok());
  EXPECT_TRUE(graph.AddEdge({3, 4, {}}).ok());
  EXPECT_TRUE(graph.AddEdge({4, 3, {}}).ok());
  return graph;
}

void ExpectSameGraph(const core::GraphMap& a, const core::GraphMap& b, bool with_raw) {
  ASSERT_EQ(a.NodeIds(), b.NodeIds());
  ASSERT_EQ(a.FrameIds(), b.FrameIds());
  for (core::FrameId f : a.FrameIds()) {
    EXPECT_EQ(a.FindFrame(f)->label, b.FindFrame(f)->label);
    EXPECT_EQ(*a.InitialNode(f), *b.InitialNode(f));
  }
  for (core::NodeId id : a.NodeIds()) {
    const core::Node& x = *a.FindNode(id);
    const core::Node& y = *b.FindNode(id);
    EXPECT_EQ(x.frame, y.frame);
    EXPECT_EQ(x.pose.translation(), y.pose.translation());
    EXPECT_EQ(x.pose.phi(), y.pose.phi());
    EXPECT_EQ(x.covariance, y.covariance);
    EXPECT_EQ(x.stamp_s, y.stamp_s);
    ASSERT_EQ(x.scan.size(), y.scan.size());
    for (int i = 0; i < x.scan.size(); ++i) {
      EXPECT_EQ(x.scan.segments[i].mean, y.scan.segments[i].mean);
      EXPECT_EQ(x.scan.segments[i].covariance, y.scan.segments[i].covariance);
    }
    if (with_raw) {
      ASSERT_EQ(x.raw_scan.has_value(), y.raw_scan.has_value()) << id;
      if (x.raw_scan) {
        EXPECT_EQ(x.raw_scan->ranges_m(), y.raw_scan->ranges_m());
      }
    }
  }
  const std::vector<core::Edge> ea = a.Edges(), eb = b.Edges();
  ASSERT_EQ(ea.size(), eb.size());
  for (size_t i = 0; i < ea.size(); ++i) {
    EXPECT_EQ(ea[i].from, eb[i].from);
    EXPECT_EQ(ea[i].to, eb[i].to);
    EXPECT_EQ(ea[i].attributes.kind, eb[i].attributes.kind);
    EXPECT_EQ(ea[i].attributes.waypoints, eb[i].attributes.waypoints);
    EXPECT_EQ(ea[i].attributes.bearing_rad, eb[i].attributes.bearing_rad);
    EXPECT_EQ(ea[i].attributes.directive, eb[i].attributes.directive);
    EXPECT_EQ(ea[i].attributes.length_m, eb[i].attributes.length_m);
    ASSERT_EQ(ea[i].attributes.measured.has_value(), eb[i].attributes.measured.has_value());
    if (ea[i].attributes.measured.has_value()) {
      const core::MeasuredDisplacement& x = *ea[i].attributes.measured;
      const core::MeasuredDisplacement& y = *eb[i].attributes.measured;
      EXPECT_EQ(x.T_from_to.translation(), y.T_from_to.translation());
      EXPECT_EQ(x.T_from_to.phi(), y.T_from_to.phi());
      EXPECT_EQ(x.covariance, y.covariance);
    }
  }
}

std::unique_ptr<MapStore> OpenStore(const std::string& path) {
  absl::StatusOr<std::unique_ptr<MapStore>> store = MapStore::Open(path);
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? *std::move(store) : nullptr;
}

TEST(MapStoreTest, CreatesVersionedSchemaInWalModeWithForeignKeys) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  Database& db = *store->database();
  EXPECT_EQ(*db.QueryInt64("PRAGMA user_version"), MapStore::kSchemaVersion);
  EXPECT_EQ(*db.QueryInt64("PRAGMA application_id"), 0x504C4F43);
  EXPECT_EQ(*db.QueryText("PRAGMA journal_mode"), "wal");
  EXPECT_EQ(*db.QueryInt64("PRAGMA foreign_keys"), 1);
  EXPECT_EQ(*db.QueryInt64("PRAGMA synchronous"), 2);  // FULL
  EXPECT_TRUE(store->CheckIntegrity().ok());
}

TEST(MapStoreTest, ReopeningDoesNotMigrateAgain) {
  const std::string path = TempDbPath("a");
  {
    std::unique_ptr<MapStore> store = OpenStore(path);
    ASSERT_TRUE(store->CreateMap("lab").ok());
  }
  std::unique_ptr<MapStore> store = OpenStore(path);
  ASSERT_NE(store, nullptr);
  EXPECT_TRUE(store->FindMap("lab").ok());
}

// A map file as a version-3 build left it (edges without a measured displacement) is migrated in
// place: its map loads unchanged, and a measured displacement written afterwards is kept.
TEST(MapStoreTest, MigratesVersion3MapInPlace) {
  const std::string path = TempDbPath("v3");
  const core::Node origin = MakeNode(0, 0, 0.0, 0);
  const core::Node next = MakeNode(1, 0, 1.0, 1);
  {
    absl::StatusOr<std::unique_ptr<Database>> db = OpenStoreDatabaseAtVersionForTesting(path, 3);
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_TRUE((*db)
                    ->Execute("INSERT INTO maps(map_id, name, created_unix_s) VALUES (1, 'lab', 5);"
                              "INSERT INTO frames(map_id, frame_id, label) VALUES (1, 0, 'hall');"
                              "INSERT INTO nodes VALUES (1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),"
                              "(1, 1, 0, 1.0, 0, 0, 1e-4, 0, 0, 1e-4, 0, 1e-6, 1.0);"
                              "INSERT INTO edges(map_id, from_node, to_node, kind, bearing_rad, "
                              "directive, length_m) VALUES (1, 0, 1, 0, 0, 0, NULL);")
                    .ok());
    for (const core::Node* node : {&origin, &next}) {
      absl::StatusOr<StatementRef> stmt = (*db)->Prepare(
          "INSERT INTO scans(map_id, node_id, kind, format_version, data) VALUES (1, ?1, 0, ?2, "
          "?3)");
      ASSERT_TRUE(stmt.ok()) << stmt.status();
      ASSERT_TRUE((*stmt)->BindInt64(1, node->id).ok());
      ASSERT_TRUE((*stmt)->BindInt64(2, kScanBlobVersion).ok());
      ASSERT_TRUE((*stmt)->BindBlob(3, EncodeSegmentScan(node->scan)).ok());
      ASSERT_TRUE((*stmt)->Run().ok());
    }
    // The version-3 table has no place for a measured displacement.
    EXPECT_FALSE((*db)->Execute("SELECT measured_x_m FROM edges").ok());
  }
  std::unique_ptr<MapStore> store = OpenStore(path);
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(*store->database()->QueryInt64("PRAGMA user_version"), kStoreSchemaVersion);
  absl::StatusOr<core::GraphMap> loaded = store->LoadMap(1);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_EQ(loaded->num_nodes(), 2);
  ASSERT_TRUE(loaded->HasEdge(0, 1));
  EXPECT_FALSE(loaded->FindEdge(0, 1)->attributes.measured.has_value());
  EXPECT_EQ(loaded->FindNode(1)->pose.x(), 1.0);
  ASSERT_EQ(loaded->FindNode(1)->scan.size(), next.scan.size());

  core::EdgeAttributes measured;
  measured.measured =
      core::MeasuredDisplacement{core::Pose2(1.0, 0.0, 0.0), 1e-4 * Eigen::Matrix3d::Identity()};
  ASSERT_TRUE(store->SaveEdge(1, core::Edge{0, 1, measured}).ok());
  absl::StatusOr<core::GraphMap> again = store->LoadMap(1);
  ASSERT_TRUE(again.ok()) << again.status();
  ASSERT_TRUE(again->FindEdge(0, 1)->attributes.measured.has_value());
  EXPECT_EQ(again->FindEdge(0, 1)->attributes.measured->covariance,
            1e-4 * Eigen::Matrix3d::Identity());
  // A row with only part of a measured displacement is corrupt.
  ASSERT_TRUE(store->database()->Execute("UPDATE edges SET measured_c_yy = NULL").ok());
  EXPECT_EQ(store->LoadMap(1).status().code(), absl::StatusCode::kDataLoss);
}

TEST(MapStoreTest, RefusesNewerSchemaAndForeignFiles) {
  const std::string path = TempDbPath("a");
  {
    std::unique_ptr<MapStore> store = OpenStore(path);
    ASSERT_TRUE(store->database()->Execute("PRAGMA user_version = 99").ok());
  }
  EXPECT_EQ(MapStore::Open(path).status().code(), absl::StatusCode::kFailedPrecondition);
  const std::string other = TempDbPath("b");
  {
    absl::StatusOr<std::unique_ptr<Database>> db = Database::Open(other);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Execute("PRAGMA application_id = 1234").ok());
  }
  EXPECT_EQ(MapStore::Open(other).status().code(), absl::StatusCode::kFailedPrecondition);
  MapStoreOptions missing;
  missing.database.create_if_missing = false;
  EXPECT_EQ(MapStore::Open(TempDbPath("c"), missing).status().code(), absl::StatusCode::kNotFound);
}

TEST(MapStoreTest, MapsAreNamedAndUnique) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  absl::StatusOr<MapId> lab = store->CreateMap("lab");
  ASSERT_TRUE(lab.ok()) << lab.status();
  EXPECT_EQ(store->CreateMap("lab").status().code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(store->CreateMap("").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store->FindMap("cellar").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(*store->FindOrCreateMap("lab"), *lab);
  absl::StatusOr<MapId> cellar = store->FindOrCreateMap("cellar");
  ASSERT_TRUE(cellar.ok());
  EXPECT_NE(*cellar, *lab);
  ASSERT_TRUE(store->SaveMap(*lab, MakeGraph()).ok());
  absl::StatusOr<std::vector<MapInfo>> maps = store->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 2u);
  EXPECT_EQ((*maps)[0].name, "lab");
  EXPECT_EQ((*maps)[0].num_frames, 2);
  EXPECT_EQ((*maps)[0].num_nodes, 5);
  EXPECT_EQ((*maps)[0].num_edges, 5);
  EXPECT_EQ((*maps)[1].num_nodes, 0);
  EXPECT_EQ(store->LoadMap(12345).status().code(), absl::StatusCode::kNotFound);
}

TEST(MapStoreTest, SavesLoadsAndContinuesAMap) {
  const std::string path = TempDbPath("a");
  const core::GraphMap original = MakeGraph();
  MapId map = -1;
  {
    std::unique_ptr<MapStore> store = OpenStore(path);
    map = *store->CreateMap("lab");
    ASSERT_TRUE(store->SaveMap(map, original).ok());
  }
  std::unique_ptr<MapStore> store = OpenStore(path);
  absl::StatusOr<core::GraphMap> loaded = store->LoadMap(map, {.raw_scans = true});
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ExpectSameGraph(original, *loaded, /*with_raw=*/true);
  absl::StatusOr<core::GraphMap> light = store->LoadMap(map);
  ASSERT_TRUE(light.ok());
  EXPECT_FALSE(light->FindNode(0)->raw_scan.has_value());

  // Continue: the next node gets the next id and is appended with its edge in one write.
  core::GraphMap graph = *std::move(loaded);
  absl::StatusOr<core::NodeId> id = graph.AddNode(MakeNode(core::kNoNode, 1, 4.0, 5));
  ASSERT_TRUE(id.ok());
  EXPECT_EQ(*id, 5);
  ASSERT_TRUE(graph.AddEdge({4, *id, {}}).ok());
  MapUpdate update;
  update.nodes.push_back(*graph.FindNode(*id));
  update.edges.push_back(*graph.FindEdge(4, *id));
  ASSERT_TRUE(store->Write(map, update).ok());
  absl::StatusOr<core::GraphMap> continued = store->LoadMap(map, {.raw_scans = true});
  ASSERT_TRUE(continued.ok()) << continued.status();
  ExpectSameGraph(graph, *continued, /*with_raw=*/true);
  EXPECT_THAT(*store->NodeIds(map), ElementsAre(0, 1, 2, 3, 4, 5));
  absl::StatusOr<core::Route> route = continued->ShortestRoute(0, 5);
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_THAT(route->nodes, ElementsAre(0, 1, 2, 3, 4, 5));
}

TEST(MapStoreTest, UpsertsRefinedNodesAndEdges) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  const MapId map = *store->CreateMap("lab");
  core::GraphMap graph = MakeGraph();
  ASSERT_TRUE(store->SaveMap(map, graph).ok());
  ASSERT_TRUE(graph.SetNodePose(2, core::Pose2(2.5, 0.5, 0.2), Eigen::Matrix3d::Identity()).ok());
  ASSERT_TRUE(graph.SetEdgeAttributes(0, 1, graph.FindEdge(1, 2)->attributes).ok());
  core::EdgeAttributes direct;
  ASSERT_TRUE(graph.SetEdgeAttributes(1, 2, direct).ok());
  core::Node without_raw = *graph.FindNode(0);
  without_raw.raw_scan.reset();
  ASSERT_TRUE(store->SaveNode(map, *graph.FindNode(2)).ok());
  ASSERT_TRUE(store->SaveEdge(map, *graph.FindEdge(0, 1)).ok());
  ASSERT_TRUE(store->SaveEdge(map, *graph.FindEdge(1, 2)).ok());
  absl::StatusOr<core::GraphMap> loaded = store->LoadMap(map, {.raw_scans = true});
  ASSERT_TRUE(loaded.ok());
  ExpectSameGraph(graph, *loaded, true);
  ASSERT_TRUE(store->SaveNode(map, without_raw).ok());
  EXPECT_FALSE(store->LoadNode(map, 0, {.raw_scans = true})->raw_scan.has_value());
}

TEST(MapStoreTest, AWriteIsAllOrNothing) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  const MapId map = *store->CreateMap("lab");
  ASSERT_TRUE(store->SaveMap(map, MakeGraph()).ok());
  MapUpdate update;
  update.nodes.push_back(MakeNode(10, 0, 5.0, 6));
  update.nodes.push_back(MakeNode(11, /*frame=*/7, 5.0, 6));  // no such frame
  const absl::Status status = store->Write(map, update);
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition) << status;
  EXPECT_THAT(status.message(), HasSubstr("node 11"));
  EXPECT_EQ(store->LoadNode(map, 10).status().code(), absl::StatusCode::kNotFound);
  update = {};
  update.edges.push_back({0, 42, {}});
  EXPECT_EQ(store->Write(map, update).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(store->Write(999, {}).code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store->CheckIntegrity().ok());
}

TEST(MapStoreTest, DeletingAMapCascades) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  const MapId map = *store->CreateMap("lab");
  ASSERT_TRUE(store->SaveMap(map, MakeGraph()).ok());
  ASSERT_TRUE(store->DeleteMap(map).ok());
  for (const char* table : {"frames", "nodes", "scans", "edges", "edge_waypoints"}) {
    EXPECT_EQ(*store->database()->QueryInt64(std::string("SELECT count(*) FROM ") + table), 0)
        << table;
  }
  EXPECT_EQ(store->DeleteMap(map).code(), absl::StatusCode::kNotFound);
}

// Rewrites the blob of one scans row through the raw SQLite API, as a disk fault would.
void RewriteBlob(Database& db, MapId map, core::NodeId node, ScanKind kind,
                 const std::function<void(std::vector<uint8_t>&)>& edit) {
  std::vector<uint8_t> blob;
  {
    absl::StatusOr<StatementRef> read =
        db.Prepare("SELECT data FROM scans WHERE map_id = ?1 AND node_id = ?2 AND kind = ?3");
    ASSERT_TRUE(read.ok());
    ASSERT_TRUE((*read)->BindInt64(1, map).ok());
    ASSERT_TRUE((*read)->BindInt64(2, node).ok());
    ASSERT_TRUE((*read)->BindInt64(3, static_cast<int>(kind)).ok());
    ASSERT_TRUE(*(*read)->Step());
    const std::span<const uint8_t> data = (*read)->ColumnBlob(0);
    blob.assign(data.begin(), data.end());
  }
  edit(blob);
  absl::StatusOr<StatementRef> write =
      db.Prepare("UPDATE scans SET data = ?4 WHERE map_id = ?1 AND node_id = ?2 AND kind = ?3");
  ASSERT_TRUE(write.ok());
  ASSERT_TRUE((*write)->BindInt64(1, map).ok());
  ASSERT_TRUE((*write)->BindInt64(2, node).ok());
  ASSERT_TRUE((*write)->BindInt64(3, static_cast<int>(kind)).ok());
  ASSERT_TRUE((*write)->BindBlob(4, blob).ok());
  ASSERT_TRUE((*write)->Run().ok());
  ASSERT_EQ(db.Changes(), 1);
}

class CorruptBlobTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = OpenStore(TempDbPath("a"));
    map_ = *store_->CreateMap("lab");
    core::GraphMap graph = MakeGraph();
    core::Node node17 = MakeNode(17, 0, 9.0, 7);
    node17.raw_scan = MakeRawScan(7);
    ASSERT_TRUE(graph.AddNode(node17).ok());
    ASSERT_TRUE(store_->SaveMap(map_, graph).ok());
  }

  std::unique_ptr<MapStore> store_;
  MapId map_ = -1;
};

TEST_F(CorruptBlobTest, FlippedByteIsDataLossNamingTheRow) {
  RewriteBlob(*store_->database(), map_, 17, ScanKind::kSegments,
              [](std::vector<uint8_t>& b) { b[b.size() / 2] ^= 0x10; });
  for (const absl::Status& status :
       {store_->LoadMap(map_).status(), store_->LoadNode(map_, 17).status()}) {
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
    EXPECT_THAT(status.message(), HasSubstr("node 17 scan blob: checksum mismatch"));
  }
  EXPECT_TRUE(store_->LoadNode(map_, 1).ok());  // the others are fine
}

TEST_F(CorruptBlobTest, TruncatedBlobIsDataLossNamingTheRow) {
  ASSERT_TRUE(store_->database()
                  ->Execute("UPDATE scans SET data = substr(data, 1, 40) WHERE node_id = 17 AND "
                            "kind = 0")
                  .ok());
  const absl::Status status = store_->LoadMap(map_).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  EXPECT_THAT(status.message(), HasSubstr("node 17 scan blob: truncated"));
  ASSERT_TRUE(store_->database()->Execute("UPDATE scans SET data = x'' WHERE node_id = 17").ok());
  EXPECT_EQ(store_->LoadMap(map_).status().code(), absl::StatusCode::kDataLoss);
}

TEST_F(CorruptBlobTest, CorruptRawScanOnlyMattersWhenRawScansAreLoaded) {
  RewriteBlob(*store_->database(), map_, 17, ScanKind::kRaw,
              [](std::vector<uint8_t>& b) { b.resize(b.size() - 3); });
  EXPECT_TRUE(store_->LoadMap(map_).ok());
  const absl::Status status = store_->LoadMap(map_, {.raw_scans = true}).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(status.message(), HasSubstr("node 17 raw scan blob"));
}

TEST_F(CorruptBlobTest, MissingScanRowIsDataLoss) {
  ASSERT_TRUE(store_->database()->Execute("DELETE FROM scans WHERE node_id = 17").ok());
  const absl::Status status = store_->LoadMap(map_).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(status.message(), HasSubstr("node 17 has no scan"));
}

// One writer appends nodes (one transaction each) while a reader on its own connection keeps
// loading the map: every snapshot the reader sees is a complete, valid graph that only grows.
TEST(MapStoreConcurrencyTest, ReadersSeeConsistentSnapshotsWhileOneWriterWrites) {
  const std::string path = TempDbPath("a");
  constexpr int kNodes = 150;
  MapId map = -1;
  {
    std::unique_ptr<MapStore> store = OpenStore(path);
    map = *store->CreateMap("lab");
  }
  std::atomic<bool> done = false;
  absl::Status writer_status;
  std::thread writer([&] {
    MapStoreOptions options;
    options.database.synchronous_full = false;  // keeps the test quick; WAL still atomic
    absl::StatusOr<std::unique_ptr<MapStore>> store = MapStore::Open(path, options);
    if (!store.ok()) {
      writer_status = store.status();
      done = true;
      return;
    }
    core::GraphMap graph;
    for (int i = 0; i < kNodes && writer_status.ok(); ++i) {
      MapUpdate update;
      if (i == 0) {
        graph.AddInitialNode(MakeNode(core::kNoNode, core::kNoFrame, 0, 0)).IgnoreError();
        update.frames.push_back(*graph.FindFrame(0));
      } else {
        graph.AddNode(MakeNode(core::kNoNode, 0, i, i)).IgnoreError();
        graph.AddEdge({i - 1, i, {}}).IgnoreError();
        update.edges.push_back(*graph.FindEdge(i - 1, i));
      }
      update.nodes.push_back(*graph.FindNode(i));
      writer_status = (*store)->Write(map, update);
    }
    done = true;
  });
  std::unique_ptr<MapStore> reader = OpenStore(path);
  int reads = 0;
  int last_count = 0;
  absl::Status reader_status;
  while (reader_status.ok()) {
    const bool finished = done.load();
    absl::StatusOr<core::GraphMap> graph = reader->LoadMap(map);
    if (!graph.ok()) {
      reader_status = graph.status();
      break;
    }
    ++reads;
    EXPECT_GE(graph->num_nodes(), last_count);
    EXPECT_EQ(graph->num_edges(), std::max(0, graph->num_nodes() - 1));
    last_count = graph->num_nodes();
    if (finished) break;
  }
  writer.join();
  EXPECT_TRUE(writer_status.ok()) << writer_status;
  EXPECT_TRUE(reader_status.ok()) << reader_status;
  EXPECT_EQ(last_count, kNodes);
  EXPECT_GT(reads, 1);
}

// Issue 18, item 7a: whoever writes (ImportMap, the engine), a scan that would make a reader's
// work unbounded is refused and nothing of the write is kept.
TEST(MapStoreTest, RefusesToStoreUnboundedScans) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  const MapId map = *store->CreateMap("lab");
  ASSERT_TRUE(store->SaveMap(map, MakeGraph()).ok());
  MapUpdate update;
  update.nodes.push_back(MakeNode(10, 0, 5.0, 6));
  update.nodes.back().scan.sensor.angular_resolution_rad = 1e-300;
  const absl::Status status = store->Write(map, update);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  EXPECT_THAT(status.message(), HasSubstr("node 10"));
  EXPECT_THAT(status.message(), HasSubstr("angular_resolution_rad"));
  EXPECT_EQ(store->LoadNode(map, 10).status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace panoloc::storage

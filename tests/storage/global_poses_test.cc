// Global poses in the map store (schema version 5): migration from version 4, round trip, the
// revision they are tied to, bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "storage/map_store.h"
#include "storage/scan_codec.h"
#include "storage/schema.h"
#include "storage/sqlite.h"
#include "tests/storage/test_util.h"

namespace panoloc::storage {
namespace {

using ::panoloc::storage::testing::MakeNode;
using ::panoloc::storage::testing::TempDbPath;

// Frames 0 = {0, 1} and 1 = {2, 3}, joined by an edge 1 -> 2.
core::GraphMap TwoFrames() {
  core::GraphMap graph;
  EXPECT_TRUE(graph.AddInitialNode(MakeNode(core::kNoNode, core::kNoFrame, 0, 0)).ok());
  EXPECT_TRUE(graph.AddNode(MakeNode(core::kNoNode, 0, 1.0, 1)).ok());
  EXPECT_TRUE(graph.AddInitialNode(MakeNode(core::kNoNode, core::kNoFrame, 0, 2)).ok());
  EXPECT_TRUE(graph.AddNode(MakeNode(core::kNoNode, 1, 2.0, 3)).ok());
  EXPECT_TRUE(graph.AddEdge({0, 1, {}}).ok());
  EXPECT_TRUE(graph.AddEdge({1, 2, {}}).ok());
  EXPECT_TRUE(graph.AddEdge({2, 3, {}}).ok());
  return graph;
}

// One component: frame 1 placed 5 m to the right of frame 0, turned by 0.5 rad.
GlobalPoses OneComponent(const core::GraphMap& graph, int64_t revision) {
  GlobalPoses poses;
  poses.revision = revision;
  const core::Pose2 T_0_1(5.0, 0.25, 0.5);
  for (core::NodeId id : graph.NodeIds()) {
    const core::Node& node = *graph.FindNode(id);
    poses.nodes[id] = GlobalPose{node.frame == 0 ? node.pose : T_0_1 * node.pose, 0};
  }
  return poses;
}

std::unique_ptr<MapStore> OpenStore(const std::string& path) {
  absl::StatusOr<std::unique_ptr<MapStore>> store = MapStore::Open(path);
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? std::move(*store) : nullptr;
}

TEST(GlobalPosesTest, MigratesVersion4MapInPlaceWithoutGlobalPoses) {
  const std::string path = TempDbPath("v4");
  const core::Node origin = MakeNode(0, 0, 0.0, 0);
  const core::Node next = MakeNode(1, 0, 1.0, 1);
  {
    // The rows as the version-4 code writes them (MapStore::WriteNode / WriteEdge of that
    // version): no revision, no global pose.
    absl::StatusOr<std::unique_ptr<Database>> db = OpenStoreDatabaseAtVersionForTesting(path, 4);
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_TRUE((*db)
                    ->Execute("INSERT INTO maps(map_id, name, created_unix_s) VALUES (1, 'lab', 5);"
                              "INSERT INTO frames(map_id, frame_id, label) VALUES (1, 0, 'hall');"
                              "INSERT INTO nodes VALUES (1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),"
                              "(1, 1, 0, 1.0, 0, 0, 1e-4, 0, 0, 1e-4, 0, 1e-6, 1.0);"
                              "INSERT INTO edges(map_id, from_node, to_node, kind, bearing_rad, "
                              "directive, length_m, measured_x_m, measured_y_m, "
                              "measured_phi_rad, measured_c_xx, measured_c_xy, measured_c_xphi, "
                              "measured_c_yy, measured_c_yphi, measured_c_phiphi) VALUES "
                              "(1, 0, 1, 0, 0, 0, NULL, 1, 0, 0, 1e-4, 0, 0, 1e-4, 0, 1e-6);")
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
    EXPECT_FALSE((*db)->Execute("SELECT global_x_m FROM nodes").ok());
    EXPECT_FALSE((*db)->Execute("SELECT revision FROM maps").ok());
  }
  std::unique_ptr<MapStore> store = OpenStore(path);
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(*store->database()->QueryInt64("PRAGMA user_version"), 5);
  absl::StatusOr<StoredMap> loaded = store->LoadStoredMap(1);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->graph.num_nodes(), 2);
  ASSERT_TRUE(loaded->graph.HasEdge(0, 1));
  EXPECT_TRUE(loaded->graph.FindEdge(0, 1)->attributes.measured.has_value());
  EXPECT_EQ(loaded->revision, 0);
  EXPECT_FALSE(loaded->global.has_value());
  absl::StatusOr<std::vector<MapInfo>> maps = store->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_FALSE((*maps)[0].has_global_poses());
  EXPECT_FALSE((*maps)[0].global_poses_stale());
  EXPECT_EQ((*maps)[0].num_components, 0);

  // The migrated map takes global poses.
  GlobalPoses poses = OneComponent(loaded->graph, loaded->revision);
  ASSERT_TRUE(store->WriteGlobalPoses(1, poses).ok());
  absl::StatusOr<std::optional<GlobalPoses>> again = store->LoadGlobalPoses(1);
  ASSERT_TRUE(again.ok()) << again.status();
  ASSERT_TRUE(again->has_value());
  EXPECT_EQ((*again)->nodes.size(), 2u);
  EXPECT_TRUE(store->CheckIntegrity().ok());
}

TEST(GlobalPosesTest, RoundTripTiedToTheRevision) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  const core::GraphMap graph = TwoFrames();
  absl::StatusOr<MapId> id = store->CreateMap("lab");
  ASSERT_TRUE(id.ok());
  EXPECT_EQ(*store->Revision(*id), 0);
  ASSERT_TRUE(store->SaveMap(*id, graph).ok());
  const int64_t revision = *store->Revision(*id);
  EXPECT_EQ(revision, 1);

  const GlobalPoses poses = OneComponent(graph, revision);
  ASSERT_TRUE(store->WriteGlobalPoses(*id, poses).ok());
  EXPECT_EQ(*store->Revision(*id), revision);  // storing global poses is not a map change
  absl::StatusOr<StoredMap> stored = store->LoadStoredMap(*id);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_TRUE(stored->global.has_value());
  EXPECT_FALSE(stored->global_stale());
  EXPECT_EQ(stored->global->revision, revision);
  ASSERT_EQ(stored->global->nodes.size(), 4u);
  for (const auto& [node, g] : poses.nodes) {
    const GlobalPose& back = stored->global->nodes.at(node);
    EXPECT_EQ(back.component, 0);
    // Bit-exact: SQLite REAL is binary64.
    EXPECT_EQ(back.pose.x(), g.pose.x());
    EXPECT_EQ(back.pose.y(), g.pose.y());
    EXPECT_EQ(back.pose.phi(), g.pose.phi());
  }
  absl::StatusOr<std::vector<MapInfo>> maps = store->ListMaps();
  ASSERT_TRUE(maps.ok());
  EXPECT_TRUE((*maps)[0].has_global_poses());
  EXPECT_FALSE((*maps)[0].global_poses_stale());
  EXPECT_EQ((*maps)[0].num_components, 1);

  // A node added afterwards: the map's revision moves on, the global poses are stale and the
  // new node has none.
  core::Node added = MakeNode(4, 1, 3.0, 4);
  ASSERT_TRUE(store->SaveNode(*id, added).ok());
  stored = store->LoadStoredMap(*id);
  ASSERT_TRUE(stored.ok());
  EXPECT_EQ(stored->revision, revision + 1);
  ASSERT_TRUE(stored->global.has_value());
  EXPECT_TRUE(stored->global_stale());
  EXPECT_EQ(stored->global->nodes.count(4), 0u);
  maps = store->ListMaps();
  EXPECT_TRUE((*maps)[0].global_poses_stale());

  // Poses computed for the old revision are refused now, and nothing is written.
  GlobalPoses old = poses;
  for (auto& [node, g] : old.nodes) g.component = 7;
  absl::Status refused = store->WriteGlobalPoses(*id, old);
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition) << refused;
  EXPECT_EQ((*store->LoadGlobalPoses(*id))->nodes.at(0).component, 0);

  ASSERT_TRUE(store->ClearGlobalPoses(*id).ok());
  EXPECT_FALSE(store->LoadGlobalPoses(*id)->has_value());
}

TEST(GlobalPosesTest, SaveMapWithGlobalPosesIsOneWriteAtItsRevision) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  const core::GraphMap graph = TwoFrames();
  absl::StatusOr<MapId> id = store->CreateMap("imported");
  ASSERT_TRUE(id.ok());
  GlobalPoses poses = OneComponent(graph, /*revision=*/123);  // ignored by SaveMap
  ASSERT_TRUE(store->SaveMap(*id, graph, poses).ok());
  absl::StatusOr<StoredMap> stored = store->LoadStoredMap(*id);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_TRUE(stored->global.has_value());
  EXPECT_FALSE(stored->global_stale());

  // A bad global pose fails the whole save: neither the nodes nor the poses are written.
  absl::StatusOr<MapId> other = store->CreateMap("bad");
  ASSERT_TRUE(other.ok());
  poses.nodes[3].pose = core::Pose2(std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0);
  EXPECT_EQ(store->SaveMap(*other, graph, poses).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(store->NodeIds(*other)->empty());
}

TEST(GlobalPosesTest, RefusesBadGlobalPoses) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  const core::GraphMap graph = TwoFrames();
  absl::StatusOr<MapId> id = store->CreateMap("lab");
  ASSERT_TRUE(id.ok());
  ASSERT_TRUE(store->SaveMap(*id, graph).ok());
  const GlobalPoses good = OneComponent(graph, *store->Revision(*id));

  const auto expect_refused = [&](GlobalPoses poses, absl::StatusCode code,
                                  const std::string& what) {
    absl::Status s = store->WriteGlobalPoses(*id, poses);
    EXPECT_EQ(s.code(), code) << what << ": " << s;
    EXPECT_FALSE(store->LoadGlobalPoses(*id)->has_value()) << what;
  };
  GlobalPoses poses = good;
  poses.nodes[1].pose = core::Pose2(std::numeric_limits<double>::infinity(), 0.0, 0.0);
  expect_refused(poses, absl::StatusCode::kInvalidArgument, "infinite x");
  poses = good;
  poses.nodes[1].pose = core::Pose2(0.0, 2e7, 0.0);
  expect_refused(poses, absl::StatusCode::kInvalidArgument, "y beyond kMaxCoordinateM");
  poses = good;
  poses.nodes[2].component = -1;
  expect_refused(poses, absl::StatusCode::kInvalidArgument, "negative component");
  poses = good;
  poses.nodes.erase(3);
  expect_refused(poses, absl::StatusCode::kInvalidArgument, "a node without one");
  poses = good;
  poses.nodes[99] = GlobalPose{};
  expect_refused(poses, absl::StatusCode::kInvalidArgument, "an unknown node");
  ASSERT_TRUE(store->WriteGlobalPoses(*id, good).ok());
}

TEST(GlobalPosesTest, UnknownMapIsNotFound) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(store->Revision(42).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->WriteGlobalPoses(42, GlobalPoses{}).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->LoadGlobalPoses(42).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->LoadStoredMap(42).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->ClearGlobalPoses(42).code(), absl::StatusCode::kNotFound);
}

TEST(GlobalPosesTest, PartialGlobalPoseRowIsDataLoss) {
  std::unique_ptr<MapStore> store = OpenStore(TempDbPath("a"));
  ASSERT_NE(store, nullptr);
  const core::GraphMap graph = TwoFrames();
  absl::StatusOr<MapId> id = store->CreateMap("lab");
  ASSERT_TRUE(id.ok());
  ASSERT_TRUE(store->SaveMap(*id, graph).ok());
  ASSERT_TRUE(store->WriteGlobalPoses(*id, OneComponent(graph, *store->Revision(*id))).ok());
  ASSERT_TRUE(
      store->database()->Execute("UPDATE nodes SET global_y_m = NULL WHERE node_id = 2").ok());
  EXPECT_EQ(store->LoadGlobalPoses(*id).status().code(), absl::StatusCode::kDataLoss);
}

}  // namespace
}  // namespace panoloc::storage

// OptimizeMap end to end: a map made by a batch MAPPING job (the real BatchRunner and engine)
// from the Radish Intel excerpt, optimised by the real CoreBackend behind the real gRPC server
// on a loopback port, its global poses read back through GetMap / ListNodes / GetNode and an
// export / import, and scored against the log's reference poses.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/loop_closure.h"
#include "core/loop_closure_presets.h"
#include "core/pose2.h"
#include "hw/carmen_log.h"
#include "server/batch_runner.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "storage/map_store.h"
#include "tools/eval_pairs.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;

const std::string kExcerpt = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = ::testing::TempDir() + "/panoloc_optimize_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

double Stamp(const google::protobuf::Timestamp& t) { return t.seconds() + 1e-9 * t.nanos(); }

core::Pose2 FromProto(const v1::Pose2D& p) { return core::Pose2(p.x_m(), p.y_m(), p.theta_rad()); }

// Bounds of the all-pairs errors of the optimised excerpt against the log's reference. Measured
// (Release, 2026-12-23, with the loop-closure pass of commit 6d77c1b): 351 pairs, mean 55.0 cm,
// max 142.0 cm, mean 0.74 deg (74.8 cm, 200.4 cm, 2.84 deg before that commit, the figures of
// panoloc-eval map --odometry raw on the same excerpt to the digit). Within each of the two
// frames MAPPING leaves, the pairs were within 14 cm on average; the measured link that joins
// them is off by about a metre, which the two verified loops do not fully correct. The bounds
// sit about a third above the measured figures: they catch a service path that loses what the
// pass gives (a wrong placement of a frame is metres and tens of degrees), while the exact
// check against an in-process CloseLoops below pins the plumbing. To be tightened as the pass
// improves (the lead engineer is changing it).
constexpr double kMeanTranslationBoundM = 0.75;
constexpr double kMaxTranslationBoundM = 2.0;
constexpr double kMeanRotationBoundRad = 1.5 * M_PI / 180.0;

double AngleError(double a) { return std::abs(std::remainder(a, 2.0 * M_PI)); }

// The excerpt's laser lines with the raw wheel odometry in their odometry fields: the FLASER
// odometry of a corrected log is the corrected pose (the reference itself), so it is replaced
// by the ODOM lines' increments chained as panoloc-eval's --odometry raw does
// (tools::ChainRawOdometry), and the ODOM lines are left out.
std::string RawOdometryLog() {
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(kExcerpt);
  EXPECT_TRUE(log.ok()) << log.status();
  if (!log.ok()) return "";
  // Every laser line of the excerpt is a keyframe with its odometry.
  EXPECT_EQ(tools::ChainRawOdometry(*log).chained.size(),
            tools::WithRawOdometry(*log).records.size());
  absl::StatusOr<std::string> text = hw::FormatCarmenLog(tools::WithRawOdometry(*log));
  EXPECT_TRUE(text.ok()) << text.status();
  return text.ok() ? *text : "";
}

struct Fixture {
  std::string db;
  std::unique_ptr<CoreBackend> backend;
  std::unique_ptr<BatchRunner> runner;
  std::unique_ptr<TestServer> server;

  Fixture() : db(TempDb()) {
    CoreBackendOptions options;
    options.db_path = db;
    absl::StatusOr<std::unique_ptr<CoreBackend>> made = CoreBackend::Create(options, nullptr);
    EXPECT_TRUE(made.ok()) << made.status();
    if (made.ok()) backend = std::move(*made);
    BatchRunnerOptions batch;
    batch.db_path = db;
    batch.num_workers = 1;
    batch.idle_poll = absl::Milliseconds(50);
    absl::StatusOr<std::unique_ptr<BatchRunner>> r = BatchRunner::Create(batch);
    EXPECT_TRUE(r.ok()) << r.status();
    if (r.ok()) runner = std::move(*r);
    if (backend == nullptr || runner == nullptr) return;
    runner->Start();
    server = std::make_unique<TestServer>(backend.get(), GrpcServerOptions{},
                                          client::ClientOptions{}, runner.get());
  }
  client::Client& client() { return *server->client; }

  // A MAPPING job of the excerpt into `map` with its raw odometry, waited for.
  void MapExcerpt(const std::string& map) {
    v1::JobHeader header;
    header.set_mode(v1::MODE_MAPPING);
    header.set_map_name(map);
    header.set_use_odometry(true);
    absl::StatusOr<v1::Job> job = client().SubmitLog(header, RawOdometryLog(), absl::Seconds(30));
    ASSERT_TRUE(job.ok()) << job.status();
    absl::Status s = client().StreamResults(job->id(), 0, absl::Seconds(120),
                                            [](const v1::PoseUpdate&) { return true; });
    ASSERT_TRUE(s.ok()) << s;
    absl::StatusOr<v1::Job> done = client().GetJob(job->id());
    ASSERT_TRUE(done.ok()) << done.status();
    ASSERT_EQ(done->state(), v1::JOB_STATE_DONE) << done->error();
  }
};

TEST(OptimizeMapEndToEndTest, GlobalPosesOfABatchMapAgreeWithTheReference) {
  Fixture f;
  ASSERT_NE(f.server, nullptr);
  ASSERT_NE(f.server->client, nullptr);
  f.MapExcerpt("intel");
  absl::StatusOr<v1::MapInfo> before = f.client().GetMap("intel");
  ASSERT_TRUE(before.ok()) << before.status();
  EXPECT_FALSE(before->has_global_poses());
  EXPECT_GT(before->revision(), 0);

  absl::StatusOr<v1::OptimizeMapResponse> r = f.client().OptimizeMap("intel", absl::Seconds(120));
  ASSERT_TRUE(r.ok()) << r.status();
  std::printf("optimize: %d nodes, %d frames -> %d components (largest %d), %d candidates, "
              "%d verified, %d accepted, %d switched off, %.2f s\n",
              r->nodes(), r->frames_before(), r->components_after(),
              r->largest_component_nodes(), r->loop_candidates(), r->loops_verified(),
              r->loops_accepted(), r->loops_switched_off(), r->time_s());
  EXPECT_EQ(r->nodes(), before->num_nodes());
  EXPECT_EQ(r->frames_before(), before->num_frames());
  EXPECT_TRUE(r->map().has_global_poses());
  EXPECT_FALSE(r->map().global_poses_stale());
  EXPECT_EQ(r->map().global_revision(), before->revision());
  EXPECT_EQ(r->map().num_components(), r->components_after());
  // The excerpt's 60 scans (about 9 m of corridor and a room) end in one component.
  EXPECT_EQ(r->components_after(), 1);
  EXPECT_EQ(r->largest_component_nodes(), r->nodes());

  // Every node has its global pose; the reference of a node is the logged pose of the scan
  // that made it (same stamp).
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(kExcerpt);
  ASSERT_TRUE(log.ok()) << log.status();
  std::vector<std::pair<double, core::Pose2>> reference;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    reference.emplace_back(laser->scan.stamp_s(), laser->laser_pose);
  }
  v1::ListNodesRequest list;
  list.set_map_name("intel");
  list.set_frame(-1);
  absl::StatusOr<std::vector<v1::Node>> nodes = f.client().ListNodes(list);
  ASSERT_TRUE(nodes.ok()) << nodes.status();
  ASSERT_EQ(static_cast<int>(nodes->size()), r->nodes());
  struct Scored {
    core::Pose2 global, reference;
    int64_t component;
  };
  std::vector<Scored> est_ref;
  for (const v1::Node& n : *nodes) {
    ASSERT_TRUE(n.has_global_pose()) << n.id();
    EXPECT_FALSE(n.global_pose_stale());
    EXPECT_EQ(n.component(), 0);
    const double stamp = Stamp(n.stamp());
    auto it = std::min_element(reference.begin(), reference.end(), [&](auto& a, auto& b) {
      return std::abs(a.first - stamp) < std::abs(b.first - stamp);
    });
    ASSERT_LT(std::abs(it->first - stamp), 1e-3) << "node " << n.id();
    est_ref.push_back(Scored{FromProto(n.global_pose()), it->second, n.component()});
  }
  // All node pairs of the component against the reference: D = X_i^-1 X_j.
  double sum_t = 0.0, max_t = 0.0, sum_r = 0.0, max_r = 0.0;
  int pairs = 0;
  for (size_t i = 0; i < est_ref.size(); ++i) {
    for (size_t j = i + 1; j < est_ref.size(); ++j) {
      if (est_ref[i].component != est_ref[j].component) continue;
      const core::Pose2 d_est = core::Pose2::Between(est_ref[i].global, est_ref[j].global);
      const core::Pose2 d_ref = core::Pose2::Between(est_ref[i].reference, est_ref[j].reference);
      const core::Pose2 e = core::Pose2::Between(d_ref, d_est);
      sum_t += e.translation().norm();
      max_t = std::max(max_t, e.translation().norm());
      sum_r += AngleError(e.phi());
      max_r = std::max(max_r, AngleError(e.phi()));
      ++pairs;
    }
  }
  ASSERT_GT(pairs, 0);
  std::printf("all %d pairs: mean %.1f cm (max %.1f cm), mean %.2f deg (max %.2f deg)\n", pairs,
              100.0 * sum_t / pairs, 100.0 * max_t, sum_r / pairs * 180.0 / M_PI,
              max_r * 180.0 / M_PI);
  // See kMeanTranslationBoundM for the measured figures.
  EXPECT_LT(sum_t / pairs, kMeanTranslationBoundM);
  EXPECT_LT(max_t, kMaxTranslationBoundM);
  EXPECT_LT(sum_r / pairs, kMeanRotationBoundRad);

  // The stored global poses are those of core::CloseLoops run in this process on the stored
  // map with the shared preset (nothing lost or reordered on the way).
  {
    absl::StatusOr<std::unique_ptr<storage::MapStore>> store = storage::MapStore::Open(f.db);
    ASSERT_TRUE(store.ok()) << store.status();
    storage::LoadOptions load;
    load.raw_scans = true;
    absl::StatusOr<core::GraphMap> stored = (*store)->LoadMap(*(*store)->FindMap("intel"), load);
    ASSERT_TRUE(stored.ok()) << stored.status();
    absl::StatusOr<core::GraphMap> with_points = core::RestoreScanPoints(*stored);
    ASSERT_TRUE(with_points.ok()) << with_points.status();
    const core::SensorInfo& sensor = with_points->FindNode(0)->scan.sensor;
    absl::StatusOr<core::LoopClosureResult> direct =
        core::CloseLoops(*with_points, core::LoopClosureOptionsForSensor(sensor));
    ASSERT_TRUE(direct.ok()) << direct.status();
    ASSERT_EQ(direct->global_poses.size(), nodes->size());
    for (const v1::Node& n : *nodes) {
      const core::Pose2& g = direct->global_poses.at(n.id());
      EXPECT_NEAR(n.global_pose().x_m(), g.x(), 1e-9) << n.id();
      EXPECT_NEAR(n.global_pose().y_m(), g.y(), 1e-9) << n.id();
      EXPECT_NEAR(n.global_pose().theta_rad(), g.phi(), 1e-9) << n.id();
      EXPECT_EQ(n.component(), direct->component.at(n.id()));
    }
  }

  // GetNode returns it too; the export carries it to an import.
  absl::StatusOr<v1::Node> node = f.client().GetNode("intel", nodes->back().id(), false);
  ASSERT_TRUE(node.ok()) << node.status();
  ASSERT_TRUE(node->has_global_pose());
  EXPECT_EQ(node->global_pose().x_m(), nodes->back().global_pose().x_m());
  absl::StatusOr<client::ExportedMap> exported = f.client().ExportMap("intel");
  ASSERT_TRUE(exported.ok()) << exported.status();
  absl::StatusOr<v1::MapInfo> imported = f.client().ImportMap("intel-copy", *exported);
  ASSERT_TRUE(imported.ok()) << imported.status();
  EXPECT_TRUE(imported->has_global_poses());
  EXPECT_FALSE(imported->global_poses_stale());
  list.set_map_name("intel-copy");
  absl::StatusOr<std::vector<v1::Node>> copies = f.client().ListNodes(list);
  ASSERT_TRUE(copies.ok()) << copies.status();
  ASSERT_EQ(copies->size(), nodes->size());
  for (size_t i = 0; i < copies->size(); ++i) {
    ASSERT_TRUE((*copies)[i].has_global_pose());
    EXPECT_EQ((*copies)[i].global_pose().x_m(), (*nodes)[i].global_pose().x_m());
    EXPECT_EQ((*copies)[i].global_pose().theta_rad(), (*nodes)[i].global_pose().theta_rad());
    EXPECT_EQ((*copies)[i].component(), (*nodes)[i].component());
  }

  // An archive in which one node lost its global pose (a half-optimised map) is refused,
  // naming the node, and nothing is imported; one with a non-finite global pose likewise.
  absl::StatusOr<v1::MapArchive> archive = DecodeMapArchive(exported->data);
  ASSERT_TRUE(archive.ok()) << archive.status();
  for (int variant = 0; variant < 2; ++variant) {
    v1::MapArchive damaged = *archive;
    if (variant == 0) {
      damaged.mutable_nodes(3)->clear_global_pose();
    } else {
      damaged.mutable_nodes(3)->mutable_global_pose()->set_x_m(std::nan(""));
    }
    absl::StatusOr<std::string> blob = EncodeMapArchive(damaged);
    ASSERT_TRUE(blob.ok()) << blob.status();
    client::ExportedMap bad = *exported;
    bad.data = *blob;
    absl::Status refused = f.client().ImportMap("half", bad).status();
    EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument) << refused;
    EXPECT_NE(refused.message().find("nodes[3].global_pose"), std::string::npos) << refused;
    EXPECT_EQ(f.client().GetMap("half").status().code(), absl::StatusCode::kNotFound);
  }
  // Without any global pose it imports as a map without them.
  {
    v1::MapArchive plain = *archive;
    for (v1::Node& n : *plain.mutable_nodes()) n.clear_global_pose();
    absl::StatusOr<std::string> blob = EncodeMapArchive(plain);
    ASSERT_TRUE(blob.ok()) << blob.status();
    client::ExportedMap bare = *exported;
    bare.data = *blob;
    absl::StatusOr<v1::MapInfo> info = f.client().ImportMap("plain", bare);
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_FALSE(info->has_global_poses());
  }

  // A map changed after the optimisation: its global poses are flagged stale, and the nodes
  // added since have none.
  f.MapExcerpt("intel");
  absl::StatusOr<v1::MapInfo> after = f.client().GetMap("intel");
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_GT(after->num_nodes(), before->num_nodes());
  EXPECT_TRUE(after->has_global_poses());
  EXPECT_TRUE(after->global_poses_stale());
  EXPECT_GT(after->revision(), after->global_revision());
  list.set_map_name("intel");
  nodes = f.client().ListNodes(list);
  ASSERT_TRUE(nodes.ok()) << nodes.status();
  int without = 0;
  for (const v1::Node& n : *nodes) {
    if (n.has_global_pose()) {
      EXPECT_TRUE(n.global_pose_stale());
    } else {
      ++without;
    }
  }
  EXPECT_EQ(without, after->num_nodes() - before->num_nodes());
  // Optimising again makes them current for every node.
  r = f.client().OptimizeMap("intel", absl::Seconds(120));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->map().global_poses_stale());
  EXPECT_EQ(r->nodes(), after->num_nodes());
}

TEST(OptimizeMapEndToEndTest, BadInputGetsTheRightCodes) {
  Fixture f;
  ASSERT_NE(f.server, nullptr);
  ASSERT_NE(f.server->client, nullptr);
  const auto code = [&](const std::string& name, absl::Duration d) {
    return f.client().OptimizeMap(name, d).status().code();
  };
  EXPECT_EQ(code("nowhere", absl::Seconds(10)), absl::StatusCode::kNotFound);
  EXPECT_EQ(code("", absl::Seconds(10)), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code(std::string(200, 'x'), absl::Seconds(10)), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(f.client().CreateMap("empty").ok());
  absl::Status empty = f.client().OptimizeMap("empty", absl::Seconds(10)).status();
  EXPECT_EQ(empty.code(), absl::StatusCode::kFailedPrecondition) << empty;
  // A deadline shorter than the pass: DEADLINE_EXCEEDED and nothing stored (the server checks
  // the deadline before it writes).
  f.MapExcerpt("intel");
  EXPECT_EQ(code("intel", absl::Milliseconds(5)), absl::StatusCode::kDeadlineExceeded);
  absl::SleepFor(absl::Seconds(3));  // the server's pass runs on and must not store
  absl::StatusOr<v1::MapInfo> info = f.client().GetMap("intel");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_FALSE(info->has_global_poses());
}

}  // namespace
}  // namespace panoloc::server

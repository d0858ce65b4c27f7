// Handler tests: the services over a real loopback channel against a fake Backend, so that each
// case controls exactly what the backend returns and what is published.

#include <atomic>
#include <chrono>
#include <map>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/synchronization/mutex.h"
#include "server/conversions.h"
#include "server/services.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

class FakeBackend final : public Backend {
 public:
  BackendStatus GetStatus() override {
    BackendStatus s;
    s.serving = true;
    s.mode = core::EngineMode::kMapping;
    return s;
  }
  FanOut<PoseRecord>& poses() override { return poses_; }
  absl::StatusOr<RelocalizeAnswer> Relocalize(const RelocalizeQuery& query) override {
    absl::MutexLock lock(&mu_);
    last_query_ = query;
    if (!query.map_name.empty() && !maps_.contains(query.map_name)) {
      return absl::NotFoundError("no map named '" + query.map_name + "'");
    }
    RelocalizeAnswer answer;
    answer.verified = true;
    answer.num_segments = 7;
    core::VerifiedRelocalizationHypothesis v;
    core::PoseHypothesis& h = v.hypothesis;
    h.node = 3;
    h.frame = 1;
    h.pose = core::Pose2(1.0, 2.0, 0.5);
    h.status = core::LocalizationStatus::kComplete;
    h.q = 9.5;
    v.evidence.score = 200.0;
    v.evidence.forward = {100, 90, 80, 2};
    v.evidence.backward = {110, 100, 90, 3};
    answer.result.hypotheses.push_back(v);
    answer.result.confidence = 0.99;
    answer.result.confident = true;
    answer.result.map_nodes = 3;
    answer.result.nodes_matched = 3;
    return answer;
  }
  absl::Status SetMode(core::EngineMode mode, const std::string& map_name) override {
    absl::MutexLock lock(&mu_);
    if (mode == core::EngineMode::kLocalizeOnly && !maps_.contains(map_name)) {
      return absl::NotFoundError("no map named '" + map_name + "'");
    }
    mode_ = mode;
    return absl::OkStatus();
  }
  absl::StatusOr<std::vector<storage::MapInfo>> ListMaps() override {
    absl::MutexLock lock(&mu_);
    std::vector<storage::MapInfo> out;
    for (const auto& [name, map] : maps_) out.push_back(Info(name, map));
    return out;
  }
  absl::StatusOr<storage::MapInfo> CreateMap(const std::string& name) override {
    absl::MutexLock lock(&mu_);
    if (maps_.contains(name)) return absl::AlreadyExistsError(name);
    maps_[name] = core::GraphMap();
    return Info(name, maps_[name]);
  }
  absl::Status DeleteMap(const std::string& name) override {
    absl::MutexLock lock(&mu_);
    if (maps_.erase(name) == 0) return absl::NotFoundError(name);
    return absl::OkStatus();
  }
  absl::StatusOr<storage::MapInfo> GetMap(const std::string& name) override {
    absl::MutexLock lock(&mu_);
    if (!maps_.contains(name)) return absl::NotFoundError(name);
    return Info(name, maps_[name]);
  }
  absl::StatusOr<core::GraphMap> LoadMap(const std::string& name, bool) override {
    absl::MutexLock lock(&mu_);
    if (!maps_.contains(name)) return absl::NotFoundError(name);
    return maps_[name];
  }
  absl::StatusOr<storage::MapInfo> ImportMap(const std::string& name,
                                             const core::GraphMap& map) override {
    absl::MutexLock lock(&mu_);
    if (maps_.contains(name)) return absl::AlreadyExistsError(name);
    maps_[name] = map;
    return Info(name, map);
  }
  absl::StatusOr<ScannerState> GetScanner() override {
    return absl::FailedPreconditionError("no scanner");
  }
  absl::StatusOr<ScannerState> ConfigureScanner(const hw::ScannerConfig&) override {
    return absl::FailedPreconditionError("no scanner");
  }
  FanOut<ScanRecord>& scans() override { return scans_; }

  void AddMap(const std::string& name, core::GraphMap map) {
    absl::MutexLock lock(&mu_);
    maps_[name] = std::move(map);
  }
  RelocalizeQuery last_query() {
    absl::MutexLock lock(&mu_);
    return last_query_;
  }

 private:
  static storage::MapInfo Info(const std::string& name, const core::GraphMap& map) {
    storage::MapInfo info;
    info.name = name;
    info.num_nodes = map.num_nodes();
    info.num_edges = map.num_edges();
    info.num_frames = map.num_frames();
    return info;
  }

  absl::Mutex mu_;
  std::map<std::string, core::GraphMap> maps_ ABSL_GUARDED_BY(mu_);
  core::EngineMode mode_ ABSL_GUARDED_BY(mu_) = core::EngineMode::kBestMatch;
  RelocalizeQuery last_query_ ABSL_GUARDED_BY(mu_);
  FanOut<PoseRecord> poses_;
  FanOut<ScanRecord> scans_;
};

core::GraphMap ThreeNodeMap() {
  core::GraphMap map;
  core::Node n;
  n.scan.sensor = core::SensorInfo{};
  const core::NodeId a = *map.AddInitialNode(n);
  n.frame = map.FindNode(a)->frame;
  n.pose = core::Pose2(2.0, 0.0, 0.0);
  const core::NodeId b = *map.AddNode(n);
  n.pose = core::Pose2(4.0, 0.0, 0.0);
  const core::NodeId c = *map.AddNode(n);
  EXPECT_TRUE(map.AddEdge({a, b, {}}).ok());
  EXPECT_TRUE(map.AddEdge({b, c, {}}).ok());
  return map;
}

v1::Scan ValidScan() {
  v1::Scan scan;
  scan.mutable_sensor()->set_field_of_view_rad(2 * M_PI);
  scan.mutable_sensor()->set_max_range_m(15.0);
  for (int u = 0; u < 90; ++u) {
    scan.add_ranges_m(2.0);
    scan.add_angles_rad(-M_PI + u * (2 * M_PI / 90));
  }
  return scan;
}

void WaitForSubscribers(Backend& backend, int n) {
  for (int i = 0; i < 500 && backend.poses().num_subscribers() < n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(backend.poses().num_subscribers(), n);
}

PoseRecord Pose(int64_t sequence) {
  PoseRecord r;
  r.scan_sequence = sequence;
  r.scan_stamp_s = 0.1 * sequence;
  r.estimate.status = core::PoseStatus::kComplete;
  r.estimate.pose = core::Pose2(0.01 * sequence, 0.0, 0.0);
  r.epoch = 1;
  return r;
}

class ServicesTest : public ::testing::Test {
 protected:
  FakeBackend backend_;
  TestServer server_{&backend_};
  client::Client& client() { return *server_.client; }
};

TEST_F(ServicesTest, RelocalizeConvertsTheRequestAndTheHypotheses) {
  backend_.AddMap("lab", ThreeNodeMap());
  v1::RelocalizeRequest request;
  request.set_map_name("lab");
  *request.mutable_scan() = ValidScan();
  request.set_max_hypotheses(3);
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(request);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->hypotheses_size(), 1);
  EXPECT_EQ(r->hypotheses(0).node(), 3);
  EXPECT_EQ(r->hypotheses(0).frame(), 1);
  EXPECT_DOUBLE_EQ(r->hypotheses(0).pose().y_m(), 2.0);
  EXPECT_EQ(r->hypotheses(0).status(), v1::POSE_STATUS_COMPLETE);
  EXPECT_EQ(r->hypotheses(0).covariance().values_size(), 9);
  // The evidence and the answer's verdict.
  const v1::Verification& v = r->hypotheses(0).verification();
  EXPECT_DOUBLE_EQ(v.score(), 200.0);
  EXPECT_EQ(v.inliers(), 170);
  EXPECT_EQ(v.visible_points(), 190);
  EXPECT_EQ(v.violations(), 5);
  EXPECT_DOUBLE_EQ(v.inlier_fraction(), 170.0 / 190.0);
  EXPECT_DOUBLE_EQ(v.relative_score(), 1.0);
  EXPECT_TRUE(r->verified());
  EXPECT_TRUE(r->confident());
  EXPECT_DOUBLE_EQ(r->confidence(), 0.99);
  EXPECT_EQ(r->status(), v1::POSE_STATUS_COMPLETE);
  EXPECT_EQ(r->num_segments(), 7);
  EXPECT_EQ(r->map_nodes(), 3);
  const RelocalizeQuery q = backend_.last_query();
  EXPECT_EQ(q.max_hypotheses, 3);
  ASSERT_TRUE(q.scan.has_value());
  EXPECT_EQ(q.scan->size(), 90);
  // The call's deadline and cancellation reach the backend as a check (not called here: it
  // reads the call's context, which ended with the call).
  EXPECT_TRUE(static_cast<bool>(q.check));
}

TEST_F(ServicesTest, RelocalizeRefusesBadInputNamingTheField) {
  v1::RelocalizeRequest none;
  EXPECT_EQ(client().Relocalize(none).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(client().Relocalize(none).status().message()), HasSubstr("input"));

  v1::RelocalizeRequest bad_scan;
  *bad_scan.mutable_scan() = ValidScan();
  bad_scan.mutable_scan()->add_ranges_m(1.0);
  absl::Status s = client().Relocalize(bad_scan).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("scan.angles_rad"));

  v1::RelocalizeRequest too_many;
  *too_many.mutable_scan() = ValidScan();
  too_many.set_max_hypotheses(1000);
  EXPECT_THAT(std::string(client().Relocalize(too_many).status().message()),
              HasSubstr("max_hypotheses"));

  v1::RelocalizeRequest bad_prior;
  *bad_prior.mutable_scan() = ValidScan();
  bad_prior.mutable_prior()->set_frame(0);
  bad_prior.mutable_prior()->mutable_covariance()->add_values(1.0);
  EXPECT_THAT(std::string(client().Relocalize(bad_prior).status().message()),
              HasSubstr("prior.covariance"));

  v1::RelocalizeRequest unknown_map;
  *unknown_map.mutable_scan() = ValidScan();
  unknown_map.set_map_name("nope");
  EXPECT_EQ(client().Relocalize(unknown_map).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(ServicesTest, SetModeValidatesModeAndMap) {
  EXPECT_THAT(std::string(client().SetMode(v1::MODE_UNSPECIFIED, "").status().message()),
              HasSubstr("mode"));
  absl::Status no_map = client().SetMode(v1::MODE_LOCALIZE_ONLY, "").status();
  EXPECT_EQ(no_map.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(no_map.message()), HasSubstr("map_name"));
  EXPECT_EQ(client().SetMode(v1::MODE_CHAINED, "lab").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client().SetMode(v1::MODE_LOCALIZE_ONLY, "nope").status().code(),
            absl::StatusCode::kNotFound);
  backend_.AddMap("lab", ThreeNodeMap());
  absl::StatusOr<v1::SetModeResponse> ok = client().SetMode(v1::MODE_LOCALIZE_ONLY, "lab");
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->mode(), v1::MODE_LOCALIZE_ONLY);
}

TEST_F(ServicesTest, MapQueriesAndTheirErrors) {
  backend_.AddMap("lab", ThreeNodeMap());
  v1::ListNodesRequest nodes;
  nodes.set_map_name("lab");
  nodes.set_frame(0);
  nodes.set_radius_m(2.5);
  nodes.set_x_m(4.0);
  absl::StatusOr<std::vector<v1::Node>> near = client().ListNodes(nodes);
  ASSERT_TRUE(near.ok()) << near.status();
  ASSERT_EQ(near->size(), 2u);
  EXPECT_EQ((*near)[0].id(), 2);  // nearest first

  nodes.set_radius_m(-1.0);
  EXPECT_THAT(std::string(client().ListNodes(nodes).status().message()), HasSubstr("radius_m"));
  nodes.set_radius_m(0.0);
  nodes.set_frame(9);
  EXPECT_EQ(client().ListNodes(nodes).status().code(), absl::StatusCode::kNotFound);

  EXPECT_EQ(client().GetNode("lab", 77, false).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client().GetNode("lab", -2, false).status().code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<std::vector<v1::Edge>> edges = client().ListEdges("lab", 1);
  ASSERT_TRUE(edges.ok());
  EXPECT_EQ(edges->size(), 2u);

  absl::StatusOr<v1::Route> route = client().FindRoute("lab", 0, 2, false);
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_THAT(route->nodes(), ::testing::ElementsAre(0, 1, 2));
  EXPECT_NEAR(route->length_m(), 4.0, 1e-9);
  EXPECT_EQ(client().FindRoute("lab", 2, 0, false).status().code(), absl::StatusCode::kNotFound);

  EXPECT_THAT(std::string(client().CreateMap("").status().message()), HasSubstr("name"));
  EXPECT_EQ(client().CreateMap(std::string(500, 'x')).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client().CreateMap("bad\nname").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client().CreateMap("lab").status().code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(client().DeleteMap("nope").code(), absl::StatusCode::kNotFound);
}

TEST_F(ServicesTest, ExportImportRoundTripAndUnknownVersionIsRefused) {
  backend_.AddMap("lab", ThreeNodeMap());
  absl::StatusOr<client::ExportedMap> exported = client().ExportMap("lab");
  ASSERT_TRUE(exported.ok()) << exported.status();
  EXPECT_EQ(exported->format_version, kMapArchiveVersion);
  absl::StatusOr<v1::MapInfo> imported = client().ImportMap("copy", *exported);
  ASSERT_TRUE(imported.ok()) << imported.status();
  EXPECT_EQ(imported->num_nodes(), 3);
  EXPECT_EQ(imported->num_edges(), 2);

  client::ExportedMap future = *exported;
  future.format_version = 99;
  absl::Status refused = client().ImportMap("future", future).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(refused.message()), HasSubstr("format_version"));

  client::ExportedMap garbage = *exported;
  garbage.data = "definitely not a map";
  EXPECT_EQ(client().ImportMap("garbage", garbage).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(client().GetMap("garbage").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client().ExportMap("nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(ServicesTest, ScannerCallsWithoutAScannerAreFailedPrecondition) {
  EXPECT_EQ(client().GetScannerInfo().status().code(), absl::StatusCode::kFailedPrecondition);
  v1::ConfigureRequest bad;
  bad.set_mirror_speed_rpm(-5.0);
  EXPECT_THAT(std::string(client().Configure(bad).status().message()),
              HasSubstr("mirror_speed_rpm"));
}

TEST_F(ServicesTest, StreamPosesRefusesAnAbsurdQueue) {
  absl::Status s = client().StreamPoses(absl::Seconds(5), 100000, [](const v1::PoseUpdate&) {
    return true;
  });
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("queue_size"));
}

TEST_F(ServicesTest, StalledSubscriberDoesNotBlockPublisherOrOthers) {
  constexpr int kPoses = 5000;
  // A subscriber that never reads: its stream stalls once the transport's window is full.
  grpc::ClientContext stalled_context;
  stalled_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  auto stub = v1::LocalizationService::NewStub(server_.channel);
  std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> stalled =
      stub->StreamPoses(&stalled_context, v1::StreamPosesRequest());
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(backend_, 1));

  std::atomic<int64_t> last_seen{-1};
  std::atomic<int> received{0};
  std::thread reader([&] {
    absl::Status s = client().StreamPoses(absl::Seconds(20), 8, [&](const v1::PoseUpdate& p) {
      last_seen = p.scan_sequence();
      ++received;
      return p.scan_sequence() < kPoses - 1;
    });
    EXPECT_TRUE(s.ok()) << s;
  });
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(backend_, 2));

  for (int i = 0; i < kPoses; ++i) backend_.poses().Publish(Pose(i));
  reader.join();
  // The newest pose always reaches the reading subscriber; the stalled one lost poses.
  EXPECT_EQ(last_seen.load(), kPoses - 1);
  EXPECT_GT(received.load(), 0);
  EXPECT_GT(backend_.poses().dropped(), 0);
  stalled_context.TryCancel();
  v1::PoseUpdate ignored;
  while (stalled->Read(&ignored)) {
  }
  EXPECT_EQ(stalled->Finish().error_code(), grpc::StatusCode::CANCELLED);
}

TEST_F(ServicesTest, ShutdownFinishesOpenStreams) {
  std::atomic<int> received{0};
  std::thread reader([&] {
    absl::Status s = client().StreamPoses(absl::Seconds(20), 0, [&](const v1::PoseUpdate&) {
      ++received;
      return true;
    });
    EXPECT_TRUE(s.ok()) << s;
  });
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(backend_, 1));
  backend_.poses().Publish(Pose(0));
  for (int i = 0; i < 500 && received.load() == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const auto start = std::chrono::steady_clock::now();
  server_.server->Shutdown();
  reader.join();
  EXPECT_EQ(received.load(), 1);
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
}

TEST(ListenAddressTest, OnlyLoopbackWithoutTls) {
  EXPECT_TRUE(ValidateListenAddress("127.0.0.1:50051", false).ok());
  EXPECT_TRUE(ValidateListenAddress("localhost:0", false).ok());
  EXPECT_TRUE(ValidateListenAddress("[::1]:50051", false).ok());
  EXPECT_EQ(ValidateListenAddress("0.0.0.0:50051", false).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(ValidateListenAddress("0.0.0.0:50051", true).ok());
  EXPECT_EQ(ValidateListenAddress("nonsense", false).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ValidateListenAddress("127.0.0.1:99999", false).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace panoloc::server

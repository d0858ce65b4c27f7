// End to end: the real CoreBackend (simulated scanner, segment extraction, engine, SQLite in a
// temporary file) behind the real gRPC server on a loopback port, driven by the client library.

#include <chrono>
#include <cstdio>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "server/conversions.h"
#include "server/core_backend.h"
#include "server/setup.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

constexpr char kScenario[] = "sim:lab_c_drive";
// The relocalized first scan is node 0's own scan: its pose is the frame's origin.
constexpr double kRelocalizationToleranceM = 0.05;

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path =
      ::testing::TempDir() + "/panoloc_e2e_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

std::unique_ptr<CoreBackend> MakeBackend(const std::string& db, core::EngineMode mode,
                                         const std::string& map, bool with_scanner = true) {
  ScannerSpecOptions scanner_options;
  scanner_options.real_time = false;  // as fast as computed: the test is bounded by scan count
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner =
      MakeScanner(with_scanner ? kScenario : "none", scanner_options);
  EXPECT_TRUE(scanner.ok()) << scanner.status();
  CoreBackendOptions options;
  options.db_path = db;
  options.engine.mode = mode;
  options.map_name = map;
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend =
      CoreBackend::Create(options, std::move(*scanner));
  EXPECT_TRUE(backend.ok()) << backend.status();
  return backend.ok() ? std::move(*backend) : nullptr;
}

void WaitForSubscribers(Backend& backend, int n) {
  for (int i = 0; i < 500 && backend.poses().num_subscribers() < n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(backend.poses().num_subscribers(), n);
}

// Collects `n` poses on a thread that subscribes before the pipeline starts.
class PoseCollector {
 public:
  PoseCollector(client::Client* client, int n) {
    thread_ = std::thread([this, client, n] {
      status_ = client->StreamPoses(absl::Seconds(60), 64, [this, n](const v1::PoseUpdate& p) {
        poses_.push_back(p);
        return static_cast<int>(poses_.size()) < n;
      });
    });
  }
  std::vector<v1::PoseUpdate> Join() {
    thread_.join();
    EXPECT_TRUE(status_.ok()) << status_;
    return poses_;
  }

 private:
  std::thread thread_;
  absl::Status status_;
  std::vector<v1::PoseUpdate> poses_;
};

v1::Scan FirstScanOfTheScenario() {
  ScannerSpecOptions options;
  options.real_time = false;
  std::unique_ptr<hw::Scanner> scanner = std::move(*MakeScanner(kScenario, options));
  EXPECT_TRUE(scanner->Open().ok());
  EXPECT_TRUE(scanner->Start().ok());
  absl::StatusOr<hw::ScanReading> reading = scanner->NextScan(absl::Seconds(10));
  EXPECT_TRUE(reading.ok()) << reading.status();
  v1::Scan out;
  ToProto(reading->scan, reading->sequence, &out);
  return out;
}

TEST(EndToEndTest, StreamsPosesFromTheSimulatedPipeline) {
  std::unique_ptr<CoreBackend> backend = MakeBackend(TempDb(), core::EngineMode::kBestMatch, "");
  ASSERT_NE(backend, nullptr);
  TestServer server(backend.get());
  PoseCollector collector(server.client.get(), 5);
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(*backend, 1));
  ASSERT_TRUE(backend->Start().ok());
  const std::vector<v1::PoseUpdate> poses = collector.Join();
  ASSERT_EQ(poses.size(), 5u);
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ(poses[i].scan_sequence(), static_cast<int64_t>(i)) << poses[i].DebugString();
    EXPECT_EQ(poses[i].covariance().values_size(), 9);
    EXPECT_EQ(poses[i].mode(), v1::MODE_BEST_MATCH);
    EXPECT_NE(poses[i].status(), v1::POSE_STATUS_UNSPECIFIED);
  }
  EXPECT_EQ(poses.front().status(), v1::POSE_STATUS_COMPLETE) << poses.front().DebugString();
  EXPECT_GE(poses.back().epoch(), 1);
  EXPECT_GT(poses.back().scan_stamp().seconds() + poses.back().scan_stamp().nanos(), 0);

  absl::StatusOr<v1::GetStatusResponse> status = server.client->GetStatus();
  ASSERT_TRUE(status.ok()) << status.status();
  EXPECT_TRUE(status->serving());
  EXPECT_GE(status->scans_processed(), 5);
  EXPECT_EQ(status->scanner_health(), "ok");
  server.server->Shutdown();
  backend->Stop();
}

// sim:SCENARIO@SENSOR renders the scenario with that sensor model; an unknown model is refused
// with InvalidArgument naming it.
TEST(MakeScannerTest, SimulatorTakesASensorModel) {
  ScannerSpecOptions options;
  options.real_time = false;
  absl::StatusOr<std::unique_ptr<hw::Scanner>> sick =
      MakeScanner("sim:lab_c_drive@sick-lms-1deg", options);
  ASSERT_TRUE(sick.ok()) << sick.status();
  ASSERT_TRUE((*sick)->Open().ok());
  ASSERT_TRUE((*sick)->Start().ok());
  absl::StatusOr<hw::ScanReading> reading = (*sick)->NextScan(absl::Seconds(10));
  ASSERT_TRUE(reading.ok()) << reading.status();
  EXPECT_EQ(reading->scan.size(), 181);
  EXPECT_NEAR(reading->scan.sensor().field_of_view_rad, 3.141592653589793, 1e-9);
  EXPECT_FALSE(reading->scan.IsPanoramic());

  absl::StatusOr<std::unique_ptr<hw::Scanner>> unknown =
      MakeScanner("sim:lab_c_drive@no-such-lidar", options);
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(unknown.status().message()), HasSubstr("no-such-lidar"));
}

// A replayed CARMEN log (a 180 degree SICK) in MAPPING: the live engine adapts its thresholds
// to the narrow sensor (CoreBackendOptions::adapt_to_sensor), as batch jobs do, so the real
// Intel excerpt maps with most scans localized (measured: 51 of 60 complete, 14 frames; with
// the panoramic thresholds 42 complete).
TEST(EndToEndTest, ReplayedSickLogMapsWithTheNarrowSensorPreset) {
  const auto run = [](bool adapt, const std::string& db) {
    ScannerSpecOptions scanner_options;
    scanner_options.real_time = false;
    absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner = MakeScanner(
        std::string("replay:") + PANOLOC_SOURCE_DIR + "/tests/data/intel-excerpt.log.gz",
        scanner_options);
    EXPECT_TRUE(scanner.ok()) << scanner.status();
    CoreBackendOptions options;
    options.db_path = db;
    options.engine.mode = core::EngineMode::kMapping;
    options.map_name = "intel";
    options.adapt_to_sensor = adapt;
    absl::StatusOr<std::unique_ptr<CoreBackend>> backend =
        CoreBackend::Create(options, std::move(*scanner));
    EXPECT_TRUE(backend.ok()) << backend.status();
    std::pair<int, int64_t> complete_and_frames{0, 0};
    if (!backend.ok()) return complete_and_frames;
    TestServer server(backend->get());
    PoseCollector collector(server.client.get(), 60);
    WaitForSubscribers(**backend, 1);
    EXPECT_TRUE((*backend)->Start().ok());
    const std::vector<v1::PoseUpdate> poses = collector.Join();
    EXPECT_EQ(poses.size(), 60u);
    for (const v1::PoseUpdate& p : poses) {
      complete_and_frames.first += p.status() == v1::POSE_STATUS_COMPLETE ? 1 : 0;
    }
    absl::StatusOr<v1::MapInfo> info = server.client->GetMap("intel");
    EXPECT_TRUE(info.ok()) << info.status();
    if (info.ok()) complete_and_frames.second = info->num_frames();
    server.server->Shutdown();
    (*backend)->Stop();
    return complete_and_frames;
  };
  const std::string db = TempDb();
  const std::string db_panoramic = db + ".panoramic.db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db_panoramic + suffix).c_str());
  const auto [complete, frames] = run(true, db);
  const auto [complete_panoramic, frames_panoramic] = run(false, db_panoramic);
  std::printf("replayed intel excerpt, live MAPPING: adapted %d of 60 complete, %lld frames; "
              "panoramic thresholds %d complete, %lld frames\n",
              complete, static_cast<long long>(frames), complete_panoramic,
              static_cast<long long>(frames_panoramic));
  // The engine on the same 60 scans (engine_real_logs_test): 50 complete, 14 frames.
  EXPECT_GE(complete, 45);
  EXPECT_LE(frames, 20);
  EXPECT_GT(complete, complete_panoramic);
}

TEST(EndToEndTest, MapsIntoSqliteAndRelocalizesAgainstTheStoredMap) {
  const std::string db = TempDb();
  std::unique_ptr<CoreBackend> backend = MakeBackend(db, core::EngineMode::kMapping, "lab");
  ASSERT_NE(backend, nullptr);
  TestServer server(backend.get());
  PoseCollector collector(server.client.get(), 6);
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(*backend, 1));
  ASSERT_TRUE(backend->Start().ok());
  collector.Join();

  absl::StatusOr<v1::MapInfo> lab = server.client->GetMap("lab");
  ASSERT_TRUE(lab.ok()) << lab.status();
  EXPECT_GE(lab->num_nodes(), 1);

  // The map in use cannot be deleted.
  EXPECT_EQ(server.client->DeleteMap("lab").code(), absl::StatusCode::kFailedPrecondition);

  v1::RelocalizeRequest request;
  request.set_map_name("lab");
  *request.mutable_scan() = FirstScanOfTheScenario();
  request.set_max_hypotheses(3);
  absl::StatusOr<v1::RelocalizeResponse> r = server.client->Relocalize(request);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_GE(r->hypotheses_size(), 1);
  const v1::Hypothesis& best = r->hypotheses(0);
  EXPECT_EQ(best.node(), 0) << r->DebugString();
  EXPECT_NEAR(best.pose().x_m(), 0.0, kRelocalizationToleranceM) << r->DebugString();
  EXPECT_NEAR(best.pose().y_m(), 0.0, kRelocalizationToleranceM) << r->DebugString();

  // Node queries over what the pipeline stored.
  v1::ListNodesRequest nodes;
  nodes.set_map_name("lab");
  nodes.set_frame(best.frame());
  absl::StatusOr<std::vector<v1::Node>> listed = server.client->ListNodes(nodes);
  ASSERT_TRUE(listed.ok()) << listed.status();
  EXPECT_FALSE(listed->empty());
  absl::StatusOr<v1::Node> node = server.client->GetNode("lab", 0, true);
  ASSERT_TRUE(node.ok()) << node.status();
  EXPECT_GT(node->segments().segments_size(), 0);

  server.server->Shutdown();
  backend->Stop();

  // The map survives a restart: localize-only against it from the same file.
  std::unique_ptr<CoreBackend> again =
      MakeBackend(db, core::EngineMode::kLocalizeOnly, "lab", /*with_scanner=*/false);
  ASSERT_NE(again, nullptr);
  EXPECT_GE(again->GetStatus().map_nodes, 1);
}

TEST(EndToEndTest, CreatesListsExportsAndImportsMaps) {
  std::unique_ptr<CoreBackend> backend =
      MakeBackend(TempDb(), core::EngineMode::kBestMatch, "", /*with_scanner=*/false);
  ASSERT_NE(backend, nullptr);
  ASSERT_TRUE(backend->Start().ok());
  TestServer server(backend.get());
  client::Client& client = *server.client;
  ASSERT_TRUE(client.CreateMap("first").ok());
  ASSERT_TRUE(client.CreateMap("second").ok());
  EXPECT_EQ(client.CreateMap("first").status().code(), absl::StatusCode::kAlreadyExists);
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client.ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 2u);
  EXPECT_EQ((*maps)[0].name(), "first");

  absl::StatusOr<client::ExportedMap> exported = client.ExportMap("first");
  ASSERT_TRUE(exported.ok()) << exported.status();
  absl::StatusOr<v1::MapInfo> copy = client.ImportMap("copy", *exported);
  ASSERT_TRUE(copy.ok()) << copy.status();
  client::ExportedMap unknown = *exported;
  unknown.format_version = kMapArchiveVersion + 1;
  EXPECT_EQ(client.ImportMap("v3", unknown).status().code(),
            absl::StatusCode::kFailedPrecondition);

  ASSERT_TRUE(client.DeleteMap("second").ok());
  EXPECT_EQ(client.GetMap("second").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client.ListMaps()->size(), 2u);
  server.server->Shutdown();
  backend->Stop();
}

TEST(EndToEndTest, BadInputGetsTheRightCodes) {
  std::unique_ptr<CoreBackend> backend =
      MakeBackend(TempDb(), core::EngineMode::kBestMatch, "", /*with_scanner=*/false);
  ASSERT_NE(backend, nullptr);
  ASSERT_TRUE(backend->Start().ok());
  TestServer server(backend.get());
  client::Client& client = *server.client;

  absl::Status s = client.CreateMap("").status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("name"));
  EXPECT_EQ(client.GetMap("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client.SetMode(v1::MODE_LOCALIZE_ONLY, "nope").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(client.SetMode(v1::MODE_LOCALIZE_ONLY, "").status().message()),
              HasSubstr("map_name"));
  EXPECT_EQ(client.GetScannerInfo().status().code(), absl::StatusCode::kFailedPrecondition);

  // Relocalization against the engine's empty map is refused as the wrong state.
  v1::RelocalizeRequest empty_map;
  *empty_map.mutable_scan() = FirstScanOfTheScenario();
  EXPECT_EQ(client.Relocalize(empty_map).status().code(), absl::StatusCode::kFailedPrecondition);

  v1::RelocalizeRequest bad = empty_map;
  bad.mutable_scan()->set_ranges_m(0, std::nan(""));
  bad.mutable_scan()->mutable_angles_rad()->RemoveLast();
  EXPECT_THAT(std::string(client.Relocalize(bad).status().message()),
              HasSubstr("scan.angles_rad"));
  v1::ListNodesRequest nodes;
  nodes.set_map_name("nope");
  EXPECT_EQ(client.ListNodes(nodes).status().code(), absl::StatusCode::kNotFound);
  nodes.set_radius_m(std::nan(""));
  EXPECT_EQ(client.ListNodes(nodes).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client.FindRoute("nope", 0, 1, false).status().code(), absl::StatusCode::kNotFound);

  // The server is still healthy after all of it.
  absl::StatusOr<v1::GetStatusResponse> status = client.GetStatus();
  ASSERT_TRUE(status.ok());
  EXPECT_TRUE(status->serving());
  server.server->Shutdown();
  backend->Stop();
}

TEST(EndToEndTest, ScannerInfoConfigureAndScanStream) {
  std::unique_ptr<CoreBackend> backend = MakeBackend(TempDb(), core::EngineMode::kBestMatch, "");
  ASSERT_NE(backend, nullptr);
  TestServer server(backend.get());
  std::vector<v1::ScanUpdate> updates;
  std::thread viewer([&] {
    v1::StreamScansRequest request;
    request.set_include_raw(true);
    request.set_include_segments(true);
    absl::Status s = server.client->StreamScans(request, absl::Seconds(60),
                                                [&](const v1::ScanUpdate& u) {
                                                  updates.push_back(u);
                                                  return updates.size() < 2;
                                                });
    EXPECT_TRUE(s.ok()) << s;
  });
  for (int i = 0; i < 500 && backend->scans().num_subscribers() < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(backend->scans().num_subscribers(), 1);
  ASSERT_TRUE(backend->Start().ok());
  viewer.join();
  ASSERT_EQ(updates.size(), 2u);
  EXPECT_GT(updates[0].scan().ranges_m_size(), 100);
  EXPECT_GT(updates[0].segments().segments_size(), 0);
  EXPECT_EQ(updates[1].scan().sequence(), 1);

  absl::StatusOr<v1::ScannerInfo> info = server.client->GetScannerInfo();
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_FALSE(info->model().empty());
  v1::ConfigureRequest too_fast;
  too_fast.set_mirror_speed_rpm(5000.0);
  EXPECT_EQ(server.client->Configure(too_fast).status().code(),
            absl::StatusCode::kInvalidArgument);
  v1::ConfigureRequest shorter;
  shorter.set_max_range_m(10.0);
  absl::StatusOr<v1::ScannerInfo> configured = server.client->Configure(shorter);
  ASSERT_TRUE(configured.ok()) << configured.status();
  EXPECT_DOUBLE_EQ(configured->config().max_range_m(), 10.0);
  EXPECT_DOUBLE_EQ(configured->config().mirror_speed_rpm(), info->config().mirror_speed_rpm());
  server.server->Shutdown();
  backend->Stop();
}

TEST(EndToEndTest, StalledSubscriberDoesNotStopOthers) {
  std::unique_ptr<CoreBackend> backend = MakeBackend(TempDb(), core::EngineMode::kChained, "");
  ASSERT_NE(backend, nullptr);
  TestServer server(backend.get());
  // Never read: with a queue of 1 it keeps only the newest pose.
  grpc::ClientContext stalled_context;
  stalled_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stub = v1::LocalizationService::NewStub(server.channel);
  v1::StreamPosesRequest one;
  one.set_queue_size(1);
  auto stalled = stub->StreamPoses(&stalled_context, one);
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(*backend, 1));
  PoseCollector collector(server.client.get(), 8);
  ASSERT_NO_FATAL_FAILURE(WaitForSubscribers(*backend, 2));
  ASSERT_TRUE(backend->Start().ok());
  const std::vector<v1::PoseUpdate> poses = collector.Join();
  ASSERT_EQ(poses.size(), 8u);
  EXPECT_EQ(poses.back().scan_sequence(), 7);
  stalled_context.TryCancel();
  v1::PoseUpdate ignored;
  while (stalled->Read(&ignored)) {
  }
  (void)stalled->Finish();
  server.server->Shutdown();
  backend->Stop();
}

}  // namespace
}  // namespace panoloc::server

// CoreBackend's published state: request paths that must not wait for matching answer over a
// real loopback channel while the engine is held as a matching step holds it.

#include <chrono>
#include <cstdio>
#include <thread>

#include <gtest/gtest.h>

#include "server/core_backend.h"
#include "server/setup.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = ::testing::TempDir() + "/panoloc_backend_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

std::unique_ptr<CoreBackend> MakeBackend(const std::string& db) {
  ScannerSpecOptions scanner_options;
  scanner_options.real_time = false;
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner =
      MakeScanner("sim:lab_c_drive", scanner_options);
  EXPECT_TRUE(scanner.ok()) << scanner.status();
  if (!scanner.ok()) return nullptr;
  CoreBackendOptions options;
  options.db_path = db;
  options.engine.mode = core::EngineMode::kBestMatch;
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend =
      CoreBackend::Create(options, std::move(*scanner));
  EXPECT_TRUE(backend.ok()) << backend.status();
  return backend.ok() ? std::move(*backend) : nullptr;
}

// While the test holds the engine (the pipeline cannot finish its step), GetStatus, the map
// queries and DeleteMap answer from published state and stored maps. Were they to take the
// engine's lock, they would run into the client's deadline (DEADLINE_EXCEEDED) instead.
TEST(CoreBackendTest, RequestsAnswerWhileTheEngineIsHeld) {
  std::unique_ptr<CoreBackend> backend = MakeBackend(TempDb());
  ASSERT_NE(backend, nullptr);
  TestServer server(backend.get());
  ASSERT_NE(server.client, nullptr);
  ASSERT_TRUE(server.client->CreateMap("stored").ok());
  ASSERT_TRUE(backend->Start().ok());
  for (int i = 0; i < 1000 && backend->GetStatus().scans_processed < 2; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_GE(backend->GetStatus().scans_processed, 2);

  {
    absl::MutexLock hold(&backend->engine_mutex_for_testing());
    absl::StatusOr<v1::GetStatusResponse> status = server.client->GetStatus();
    ASSERT_TRUE(status.ok()) << status.status();
    EXPECT_TRUE(status->serving());
    EXPECT_EQ(status->mode(), v1::MODE_BEST_MATCH);
    EXPECT_GE(status->scans_processed(), 2);
    EXPECT_TRUE(status->has_last_pose());
    EXPECT_EQ(status->scanner_health(), "ok");

    absl::StatusOr<std::vector<v1::MapInfo>> maps = server.client->ListMaps();
    ASSERT_TRUE(maps.ok()) << maps.status();
    EXPECT_EQ(maps->size(), 1u);
    EXPECT_TRUE(server.client->GetMap("stored").ok());
    v1::ListNodesRequest nodes;
    nodes.set_map_name("stored");
    nodes.set_frame(-1);  // every frame
    const absl::Status listed = server.client->ListNodes(nodes).status();
    EXPECT_TRUE(listed.ok()) << listed;
    EXPECT_TRUE(server.client->DeleteMap("stored").ok());
    // The pipeline is still held: no step finished meanwhile beyond the one that may have been
    // publishing when the lock was taken.
    absl::StatusOr<v1::GetStatusResponse> again = server.client->GetStatus();
    ASSERT_TRUE(again.ok()) << again.status();
    EXPECT_LE(again->scans_processed(), status->scans_processed() + 1);
  }
  // Released: the pipeline goes on.
  const int64_t held_at = backend->GetStatus().scans_processed;
  for (int i = 0; i < 1000 && backend->GetStatus().scans_processed <= held_at + 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_GT(backend->GetStatus().scans_processed, held_at + 1);
  server.server->Shutdown();
  backend->Stop();
  EXPECT_FALSE(backend->GetStatus().serving);
}

// SetMode publishes the mode and map it installs; GetStatus reports them at once.
TEST(CoreBackendTest, PublishesTheModeItInstalls) {
  CoreBackendOptions options;
  options.db_path = TempDb();
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
  ASSERT_TRUE(backend.ok()) << backend.status();
  EXPECT_EQ((*backend)->GetStatus().mode, core::EngineMode::kBestMatch);
  EXPECT_FALSE((*backend)->GetStatus().has_scanner);
  ASSERT_TRUE((*backend)->SetMode(core::EngineMode::kMapping, "lab").ok());
  BackendStatus status = (*backend)->GetStatus();
  EXPECT_EQ(status.mode, core::EngineMode::kMapping);
  EXPECT_EQ(status.map_name, "lab");
  EXPECT_EQ(status.map_nodes, 0);
  // The map in use cannot be deleted (read from the published state).
  EXPECT_EQ((*backend)->DeleteMap("lab").code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE((*backend)->SetMode(core::EngineMode::kChained, "").ok());
  status = (*backend)->GetStatus();
  EXPECT_EQ(status.mode, core::EngineMode::kChained);
  EXPECT_EQ(status.map_name, "");
  EXPECT_TRUE((*backend)->DeleteMap("lab").ok());
}

}  // namespace
}  // namespace panoloc::server

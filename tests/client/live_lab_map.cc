#include "tests/client/live_lab_map.h"

#include <chrono>
#include <thread>
#include <utility>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "server/setup.h"

namespace panoloc::cli_testing {

absl::StatusOr<LiveLabMap> MapTheLab(const std::string& db_path, int poses) {
  server::ScannerSpecOptions scanner_options;
  scanner_options.real_time = false;
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner =
      server::MakeScanner("sim:lab_c_drive", scanner_options);
  if (!scanner.ok()) return scanner.status();
  server::CoreBackendOptions options;
  options.db_path = db_path;
  options.engine.mode = core::EngineMode::kMapping;
  options.map_name = "lab";
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(options, std::move(*scanner));
  if (!backend.ok()) return backend.status();
  LiveLabMap out;
  out.backend = *std::move(backend);
  out.server = std::make_unique<server::TestServer>(out.backend.get());
  if (out.server->client == nullptr) return absl::InternalError("the test server did not start");
  absl::Status streamed;
  std::thread collector([&] {
    streamed = out.server->client->StreamPoses(absl::Seconds(60), 64, [&](const v1::PoseUpdate&) {
      return ++out.poses_received < poses;
    });
  });
  for (int i = 0; i < 500 && out.backend->poses().num_subscribers() < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const absl::Status started = out.backend->Start();
  collector.join();  // without a pipeline the stream ends at its 60 s

  out.backend->Stop();
  if (!started.ok()) return started;
  if (!streamed.ok()) return streamed;
  return out;
}

}  // namespace panoloc::cli_testing

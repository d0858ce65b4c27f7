#include "bench/loopback_service.h"

#include <cstdlib>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"

namespace panoloc::bench {

absl::StatusOr<LoopbackService> StartLoopbackService(std::string_view prefix) {
  LoopbackService s;
  std::string dir =
      (std::filesystem::temp_directory_path() / (std::string(prefix) + "_XXXXXX")).string();
  if (mkdtemp(dir.data()) == nullptr) {
    return absl::InternalError("cannot create a temporary directory");
  }
  s.dir = dir;
  const std::string db = (s.dir / "panoloc.db").string();
  server::CoreBackendOptions backend_options;
  backend_options.db_path = db;
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(backend_options, nullptr);
  if (!backend.ok()) return backend.status();
  s.backend = *std::move(backend);
  server::BatchRunnerOptions runner_options;
  runner_options.db_path = db;
  runner_options.num_workers = 1;
  runner_options.idle_poll = absl::Milliseconds(50);
  absl::StatusOr<std::unique_ptr<server::BatchRunner>> runner =
      server::BatchRunner::Create(runner_options);
  if (!runner.ok()) return runner.status();
  s.runner = *std::move(runner);
  s.runner->Start();
  server::GrpcServerOptions grpc_options;
  grpc_options.listen_address = "127.0.0.1:0";
  absl::StatusOr<std::unique_ptr<server::GrpcServer>> grpc_server =
      server::GrpcServer::Start(grpc_options, s.backend.get(), s.runner.get());
  if (!grpc_server.ok()) return grpc_server.status();
  s.grpc_server = *std::move(grpc_server);
  absl::StatusOr<std::unique_ptr<client::Client>> c =
      client::Client::Create(absl::StrCat("127.0.0.1:", s.grpc_server->port()));
  if (!c.ok()) return c.status();
  s.client = *std::move(c);
  return s;
}

}  // namespace panoloc::bench

#ifndef PANOLOC_BENCH_LOOPBACK_SERVICE_H_
#define PANOLOC_BENCH_LOOPBACK_SERVICE_H_

#include <filesystem>
#include <memory>
#include <string_view>

#include "absl/status/statusor.h"
#include "client/client.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"

namespace panoloc::bench {

// A service for the benchmarks that submit batch work: a CoreBackend without a scanner (maps
// only) on a new SQLite file in a new temporary directory, a batch runner with one worker (the
// throughput of one job) on the same file, the gRPC server on a loopback port and a client.
struct LoopbackService {
  std::filesystem::path dir;
  std::unique_ptr<server::CoreBackend> backend;
  std::unique_ptr<server::BatchRunner> runner;
  std::unique_ptr<server::GrpcServer> grpc_server;
  std::unique_ptr<client::Client> client;
};

// `prefix` names the temporary directory. The error of the first part that fails.
absl::StatusOr<LoopbackService> StartLoopbackService(std::string_view prefix);

}  // namespace panoloc::bench

#endif  // PANOLOC_BENCH_LOOPBACK_SERVICE_H_

// panoloc-server: the scanner, the localization pipeline and the map store behind gRPC.
//
//   panoloc-server --listen 127.0.0.1:50051 --db panoloc.db --scanner sim:lab_c_drive
//
// SIGTERM or SIGINT: streams finish after their queued writes, in-flight calls get the grace
// period, the pipeline stops, the database is closed, exit status 0.

#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <memory>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "server/grpc_server.h"
#include "server/setup.h"

ABSL_FLAG(std::string, listen, "127.0.0.1:50051",
          "host:port; without TLS only loopback unless --allow_insecure_remote");
ABSL_FLAG(bool, allow_insecure_remote, false, "allow a non-loopback --listen without TLS");
ABSL_FLAG(std::string, db, "panoloc.db", "SQLite file of the maps (created when absent)");
ABSL_FLAG(std::string, scanner, "none", "none | sim:SCENARIO | replay:FILE");
ABSL_FLAG(bool, real_time, true, "pace the scanner at its real rate");
ABSL_FLAG(double, replay_speed, 1.0, "replay: playback speed");
ABSL_FLAG(bool, replay_loop, false, "replay: start over at the end of the log");
ABSL_FLAG(std::string, mode, "best-match", "chained | best-match | mapping | localize-only");
ABSL_FLAG(std::string, map, "", "map to localize against (localize-only) or to build (mapping)");
ABSL_FLAG(int, workers, 4, "worker threads for requests");
ABSL_FLAG(double, start_delay, 0.0,
          "seconds between listening and starting the scanner, so that clients can subscribe "
          "before the first scan (demos, recordings)");
ABSL_FLAG(int, batch_workers, 2, "worker threads for batch jobs (BatchService)");
ABSL_FLAG(int, match_threads, 2,
          "threads that match one scan against its references (live engine, Relocalize); "
          "batch jobs use one each");
ABSL_FLAG(std::string, tls_cert, "", "TLS: server certificate chain (PEM)");
ABSL_FLAG(std::string, tls_key, "", "TLS: server private key (PEM)");
ABSL_FLAG(std::string, tls_client_ca, "", "TLS: CA of required client certificates (PEM)");
ABSL_FLAG(std::string, token_file, "",
          "bearer tokens, one 'TOKEN read-only|read-write' per line; empty: no authorization");

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "panoloc-server: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "panoloc-server --listen 127.0.0.1:50051 --db panoloc.db --scanner none|sim:SCENARIO|"
      "replay:FILE [--mode MODE --map NAME]");
  absl::ParseCommandLine(argc, argv);
  using namespace panoloc;  // NOLINT

  // Every thread inherits the blocked signals; main waits for them with sigwait.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<core::EngineMode> mode = server::ParseModeName(absl::GetFlag(FLAGS_mode));
  if (!mode.ok()) return Fail(std::string(mode.status().message()));
  server::ScannerSpecOptions scanner_options;
  scanner_options.real_time = absl::GetFlag(FLAGS_real_time);
  scanner_options.replay_speed = absl::GetFlag(FLAGS_replay_speed);
  scanner_options.replay_loop = absl::GetFlag(FLAGS_replay_loop);
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner =
      server::MakeScanner(absl::GetFlag(FLAGS_scanner), scanner_options);
  if (!scanner.ok()) return Fail(std::string(scanner.status().message()));

  server::CoreBackendOptions options;
  options.db_path = absl::GetFlag(FLAGS_db);
  options.engine.mode = *mode;
  const int match_threads = absl::GetFlag(FLAGS_match_threads);
  if (match_threads < 1) return Fail("--match_threads must be >= 1");
  options.engine.matcher.num_threads = match_threads;
  options.relocalization.matcher.num_threads = match_threads;
  options.map_name = absl::GetFlag(FLAGS_map);
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(options, std::move(*scanner));
  if (!backend.ok()) return Fail(std::string(backend.status().message()));

  server::BatchRunnerOptions batch_options;
  batch_options.db_path = options.db_path;
  batch_options.engine = options.engine;
  batch_options.engine.matcher.num_threads = 1;  // the workers already run side by side
  batch_options.extractor = options.extractor;
  batch_options.num_workers = absl::GetFlag(FLAGS_batch_workers);
  absl::StatusOr<std::unique_ptr<server::BatchRunner>> batch =
      server::BatchRunner::Create(batch_options);
  if (!batch.ok()) return Fail(std::string(batch.status().message()));

  server::GrpcServerOptions grpc_options;
  grpc_options.listen_address = absl::GetFlag(FLAGS_listen);
  grpc_options.allow_insecure_remote = absl::GetFlag(FLAGS_allow_insecure_remote);
  grpc_options.num_workers = absl::GetFlag(FLAGS_workers);
  grpc_options.tls_cert_file = absl::GetFlag(FLAGS_tls_cert);
  grpc_options.tls_key_file = absl::GetFlag(FLAGS_tls_key);
  grpc_options.tls_client_ca_file = absl::GetFlag(FLAGS_tls_client_ca);
  grpc_options.token_file = absl::GetFlag(FLAGS_token_file);
  absl::StatusOr<std::unique_ptr<server::GrpcServer>> grpc_server =
      server::GrpcServer::Start(grpc_options, backend->get(), batch->get());
  if (!grpc_server.ok()) return Fail(std::string(grpc_server.status().message()));
  (*batch)->Start();
  if (const double delay_s = absl::GetFlag(FLAGS_start_delay); delay_s > 0.0) {
    std::printf("panoloc-server: listening on port %d, scanner starts in %.1f s\n",
                (*grpc_server)->port(), delay_s);
    std::fflush(stdout);
    absl::SleepFor(absl::Seconds(delay_s));
  }
  if (absl::Status s = (*backend)->Start(); !s.ok()) {
    (*grpc_server)->Shutdown();
    return Fail(std::string(s.message()));
  }
  std::printf("panoloc-server: listening on port %d (scanner %s, mode %s, db %s)\n",
              (*grpc_server)->port(), absl::GetFlag(FLAGS_scanner).c_str(),
              server::ModeName(*mode).c_str(), options.db_path.c_str());
  std::fflush(stdout);

  int signal_number = 0;
  sigwait(&signals, &signal_number);
  std::printf("panoloc-server: signal %d, draining\n", signal_number);
  std::fflush(stdout);
  (*grpc_server)->Shutdown();
  (*backend)->Stop();
  // A running job stays RUNNING in the database and starts again with the next server.
  (*batch)->Stop();
  grpc_server->reset();
  backend->reset();
  batch->reset();
  std::printf("panoloc-server: stopped\n");
  return 0;
}

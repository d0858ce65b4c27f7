#ifndef PANOLOC_TESTS_CLIENT_LIVE_LAB_MAP_H_
#define PANOLOC_TESTS_CLIENT_LIVE_LAB_MAP_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::cli_testing {

// A live server that mapped the first poses of the simulated laboratory drive ("sim:lab_c_drive",
// not in real time) in MAPPING into the map "lab" on the SQLite file `db_path`, its pipeline
// stopped so that the stored map is final, behind a loopback gRPC server with a client (for the
// CLI's end-to-end tests).
struct LiveLabMap {
  std::unique_ptr<server::CoreBackend> backend;
  std::unique_ptr<server::TestServer> server;
  int poses_received = 0;
};

// Streams `poses` (>= 1) poses, then stops the pipeline. The error of the part that failed.
absl::StatusOr<LiveLabMap> MapTheLab(const std::string& db_path, int poses);

}  // namespace panoloc::cli_testing

#endif  // PANOLOC_TESTS_CLIENT_LIVE_LAB_MAP_H_

// `panoloc poses --tum/--jsonl` end to end: a CHAINED backend replays a recorded log over a
// loopback gRPC server, and the panoloc binary writes what it streams. A TUM trajectory holds the
// located poses only; the JSON lines hold every pose, LOST ones included.

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "server/core_backend.h"
#include "server/setup.h"
#include "tests/client/cli_testing.h"
#include "tests/server/test_server.h"

namespace panoloc::client {
namespace {

std::string TempPath(const std::string& suffix) {
  return cli_testing::TempPath("poses", suffix);
}

std::vector<std::string> Lines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) lines.push_back(line);
  }
  return lines;
}

// A FLASER line of 181 beams at 1 degree: a 4 m x 3 m room around the sensor at the origin, or
// with `no_returns` every beam at the 50 m maximum (nothing came back).
std::string FlaserLine(double stamp_s, bool no_returns) {
  std::vector<std::string> ranges;
  for (int i = 0; i < 181; ++i) {
    const double a = (i - 90) * 3.141592653589793 / 180.0;
    const double c = std::cos(a), s = std::sin(a);
    double r = 50.0;
    if (!no_returns) {
      r = 1e9;
      if (c > 1e-9) r = std::min(r, 2.0 / c);                   // wall at x = 2
      if (s > 1e-9) r = std::min(r, 1.5 / s);                   // wall at y = 1.5
      if (s < -1e-9) r = std::min(r, -1.0 / s);                 // wall at y = -1
    }
    ranges.push_back(absl::StrCat(r));
  }
  return absl::StrCat("FLASER 181 ", absl::StrJoin(ranges, " "), " 0 0 0 0 0 0 ", stamp_s,
                      " host ", stamp_s, "\n");
}

TEST(PosesTumEndToEndTest, TumHoldsOnlyLocatedPosesAndJsonLinesHoldThemAll) {
  // Two scans of the room, three of no returns (LOST in CHAINED), two of the room again.
  const std::string log = TempPath(".log");
  {
    std::ofstream out(log);
    const bool no_returns[] = {false, false, true, true, true, false, false};
    for (int k = 0; k < 7; ++k) out << FlaserLine(1.0 + 0.1 * k, no_returns[k]);
  }
  server::ScannerSpecOptions scanner_options;
  scanner_options.real_time = false;
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner =
      server::MakeScanner("replay:" + log, scanner_options);
  ASSERT_TRUE(scanner.ok()) << scanner.status();
  server::CoreBackendOptions options;
  options.db_path = TempPath(".db");
  options.engine.mode = core::EngineMode::kChained;
  absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
      server::CoreBackend::Create(options, std::move(*scanner));
  ASSERT_TRUE(backend.ok()) << backend.status();
  server::TestServer server(backend->get());
  ASSERT_NE(server.client, nullptr);

  const std::string tum = TempPath(".tum");
  const std::string jsonl = TempPath(".jsonl");
  const std::string address = absl::StrCat("127.0.0.1:", server.server->port());
  int exit_status = -1;
  std::thread cli([&] {
    const int status = std::system(absl::StrCat(PANOLOC_CLI, " poses --count 7 --duration 60 --quiet",
                                                " --tum ", tum, " --jsonl ", jsonl,
                                                " --server ", address)
                                       .c_str());
    exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  });
  for (int i = 0; i < 1000 && (*backend)->poses().num_subscribers() < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_GE((*backend)->poses().num_subscribers(), 1);
  ASSERT_TRUE((*backend)->Start().ok());
  cli.join();
  (*backend)->Stop();
  server.server->Shutdown();
  ASSERT_EQ(exit_status, 0);

  const std::vector<std::string> json_lines = Lines(jsonl);
  ASSERT_EQ(json_lines.size(), 7u);
  int lost = 0;
  for (const std::string& line : json_lines) {
    if (line.find("\"status\": \"LOST\"") != std::string::npos ||
        line.find("\"status\":\"LOST\"") != std::string::npos) {
      ++lost;
    }
  }
  EXPECT_GE(lost, 3) << absl::StrJoin(json_lines, "\n");
  const std::vector<std::string> tum_lines = Lines(tum);
  EXPECT_EQ(tum_lines.size(), json_lines.size() - lost) << absl::StrJoin(tum_lines, "\n");
}

}  // namespace
}  // namespace panoloc::client

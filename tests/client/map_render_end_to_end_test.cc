// `panoloc map render` end to end: the real CoreBackend maps the simulated laboratory into a
// SQLite file behind a loopback gRPC server, then the panoloc binary draws the stored map.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "tests/client/svg_test_util.h"
#include "tests/client/live_lab_map.h"
#include "tests/client/cli_testing.h"
#include "tests/server/test_server.h"

namespace panoloc::client {
namespace {

using cli_testing::RunCli;
using cli_testing::ReadAll;
std::string TempPath(const std::string& suffix) {
  return cli_testing::TempPath("render", suffix);
}

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

constexpr int kPosesToMap = 6;

// Runs the panoloc CLI with `args`; its exit status (-1 when it did not exit normally).

TEST(MapRenderEndToEndTest, RendersAMapBuiltOverALoopbackServer) {
  absl::StatusOr<cli_testing::LiveLabMap> live =
      cli_testing::MapTheLab(TempPath(".db"), kPosesToMap);
  ASSERT_TRUE(live.ok()) << live.status();
  server::TestServer& server = *live->server;
  ASSERT_EQ(live->poses_received, kPosesToMap);

  absl::StatusOr<v1::MapInfo> lab = server.client->GetMap("lab");
  ASSERT_TRUE(lab.ok()) << lab.status();
  ASSERT_GE(lab->num_nodes(), 1);

  const std::string address = absl::StrCat("127.0.0.1:", server.server->port());
  const std::string out = TempPath(".svg");
  ASSERT_EQ(RunCli(absl::StrCat("map render lab --out ", out, " --scans --server ", address)), 0);
  const std::string svg = ReadAll(out);
  EXPECT_EQ(XmlProblem(svg), "") << svg;
  EXPECT_EQ(CountOf(svg, "<circle class=\"node\""), lab->num_nodes());
  EXPECT_EQ(CountOf(svg, "<g class=\"frame\""), lab->num_frames());
  EXPECT_EQ(CountOf(svg, "class=\"edge\""), lab->num_edges());
  EXPECT_GT(CountOf(svg, "class=\"scan-segment\""), 0);
  EXPECT_THAT(svg, HasSubstr("<title>panoloc map lab</title>"));
  // Node 0 is the first frame's origin.
  EXPECT_NE(svg.find("id=\"node-0\""), std::string::npos);

  // Without --scans no segments; an unknown map fails with a non-zero exit status.
  ASSERT_EQ(RunCli(absl::StrCat("map render lab --out ", out, " --server ", address)), 0);
  EXPECT_EQ(CountOf(ReadAll(out), "class=\"scan-segment\""), 0);
  EXPECT_NE(
      RunCli(absl::StrCat("map render nowhere --out ", out, " --server ", address, " 2>/dev/null")),
      0);
  server.server->Shutdown();
}

}  // namespace
}  // namespace panoloc::client

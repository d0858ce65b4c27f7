// `panoloc map export` / `map import` end to end (issue 18, item 7f): a map built by the real
// CoreBackend from the simulated laboratory into a SQLite file, exported by the CLI; the file
// with a byte flipped, cut at a message boundary or cut to its header line imports nothing and
// the CLI exits non-zero with DATA_LOSS.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "server/conversions.h"
#include "tests/client/live_lab_map.h"
#include "tests/client/cli_testing.h"
#include "tests/server/test_server.h"

namespace panoloc::client {
namespace {

using cli_testing::RunCli;
using cli_testing::ReadAll;
using cli_testing::WriteAll;
std::string TempPath(const std::string& suffix) {
  return cli_testing::TempPath("archive", suffix);
}

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

constexpr int kPosesToMap = 6;

// Runs the panoloc CLI with `args`, its stderr into `err`; its exit status (-1 when it did not
// exit normally).

TEST(MapArchiveEndToEndTest, DamagedExportFilesImportNothing) {
  absl::StatusOr<cli_testing::LiveLabMap> live =
      cli_testing::MapTheLab(TempPath(".db"), kPosesToMap);
  ASSERT_TRUE(live.ok()) << live.status();
  server::TestServer& server = *live->server;
  absl::StatusOr<v1::MapInfo> lab = server.client->GetMap("lab");
  ASSERT_TRUE(lab.ok()) << lab.status();
  ASSERT_GE(lab->num_nodes(), 1);

  const std::string at = absl::StrCat(" --server 127.0.0.1:", server.server->port());
  const std::string file = TempPath(".plmap");
  const std::string err = TempPath(".err");
  ASSERT_EQ(RunCli(absl::StrCat("map export lab ", file, at), err), 0) << ReadAll(err);
  const std::string exported = ReadAll(file);
  const std::string header = absl::StrCat("PLMAP ", server::kMapArchiveVersion, "\n");
  ASSERT_EQ(exported.substr(0, header.size()), header);
  ASSERT_GT(exported.size(), header.size() + server::kMapArchiveTrailerBytes);
  ASSERT_EQ(RunCli(absl::StrCat("map import copy ", file, at), err), 0) << ReadAll(err);
  absl::StatusOr<v1::MapInfo> copy = server.client->GetMap("copy");
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_EQ(copy->num_nodes(), lab->num_nodes());
  EXPECT_EQ(copy->num_edges(), lab->num_edges());

  const std::string damaged = TempPath(".damaged");
  auto refused = [&](const std::string& bytes, const std::string& what) {
    WriteAll(damaged, bytes);
    const int code = RunCli(absl::StrCat("map import damaged ", damaged, at), err);
    EXPECT_NE(code, 0) << what << " imported";
    return absl::StrCat(what, ", exit status ", code, ": ", ReadAll(err));
  };
  // The header line alone (the hostile test's empty map with exit status 0).
  EXPECT_THAT(refused(header, "the header alone"), HasSubstr("DATA_LOSS"));
  // Cuts at the boundaries of the archive's top-level messages (frames, nodes, edges).
  const std::string body = exported.substr(header.size());
  v1::MapArchive archive;
  ASSERT_TRUE(archive.ParseFromString(body.substr(0, body.size() - server::kMapArchiveTrailerBytes)));
  std::vector<size_t> ends;
  v1::MapArchive head;
  for (int i = 0; i < archive.frames_size(); ++i) {
    *head.add_frames() = archive.frames(i);
    ends.push_back(head.ByteSizeLong());
  }
  for (int i = 0; i < archive.nodes_size(); ++i) {
    *head.add_nodes() = archive.nodes(i);
    ends.push_back(head.ByteSizeLong());
  }
  for (int i = 0; i < archive.edges_size(); ++i) {
    *head.add_edges() = archive.edges(i);
    ends.push_back(head.ByteSizeLong());
  }
  ASSERT_EQ(ends.back(), body.size() - server::kMapArchiveTrailerBytes);
  for (size_t cut : ends) {
    ASSERT_EQ(body.substr(0, cut), head.SerializeAsString().substr(0, cut));
    EXPECT_THAT(refused(header + body.substr(0, cut), absl::StrCat("a cut at ", cut)),
                HasSubstr("DATA_LOSS"));
  }
  // 120 single-byte flips spread over the file, as the hostile test made, and every byte of the
  // trailer.
  std::vector<size_t> positions;
  for (int k = 0; k < 120; ++k) positions.push_back(header.size() + k * (body.size() / 120));
  for (size_t i = exported.size() - server::kMapArchiveTrailerBytes; i < exported.size(); ++i) {
    positions.push_back(i);
  }
  for (size_t i : positions) {
    std::string flipped = exported;
    flipped[i] = static_cast<char>(static_cast<uint8_t>(flipped[i]) ^ 0x01u);
    EXPECT_THAT(refused(flipped, absl::StrCat("a flip of byte ", i)), HasSubstr("DATA_LOSS"));
  }
  // A damaged header line is refused too (by the CLI, or as an unknown format version).
  for (size_t i = 0; i < header.size(); ++i) {
    std::string flipped = exported;
    flipped[i] = static_cast<char>(static_cast<uint8_t>(flipped[i]) ^ 0x01u);
    refused(flipped, absl::StrCat("a flip of header byte ", i));
  }

  absl::StatusOr<std::vector<v1::MapInfo>> maps = server.client->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  EXPECT_EQ(maps->size(), 2u);  // lab and copy
  EXPECT_EQ(server.client->GetMap("damaged").status().code(), absl::StatusCode::kNotFound);
  server.server->Shutdown();
}

}  // namespace
}  // namespace panoloc::client

// `panoloc relocalize --log` end to end (issue 18, item 7i): a log with no laser line (empty,
// random bytes, only odometry, only comments) exited 0 and printed nothing; now the CLI exits
// non-zero and says what the log held instead. A log with a laser line still relocalizes against
// a map on a loopback server.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "tests/client/cli_testing.h"
#include "tests/server/test_server.h"

namespace panoloc::client {
namespace {

using cli_testing::ReadAll;
using cli_testing::WriteAll;
std::string TempPath(const std::string& suffix) {
  return cli_testing::TempPath("reloc_log", suffix);
}

using ::testing::HasSubstr;

// A FLASER line of 181 beams at 1 degree: a 4 m x 3 m room around the sensor at the origin.
std::string FlaserLine(double stamp_s) {
  std::vector<std::string> ranges;
  for (int i = 0; i < 181; ++i) {
    const double a = (i - 90) * M_PI / 180.0;
    const double c = std::cos(a), s = std::sin(a);
    double r = 1e9;
    if (c > 1e-9) r = std::min(r, 2.0 / c);    // wall at x = 2
    if (s > 1e-9) r = std::min(r, 1.5 / s);    // wall at y = 1.5
    if (s < -1e-9) r = std::min(r, -1.0 / s);  // wall at y = -1
    ranges.push_back(absl::StrCat(std::min(r, 40.0)));
  }
  return absl::StrCat("FLASER 181 ", absl::StrJoin(ranges, " "), " 0 0 0 0 0 0 ", stamp_s,
                      " host ", stamp_s, "\n");
}

class RelocalizeLogTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server::CoreBackendOptions options;
    options.db_path = TempPath(".db");
    absl::StatusOr<std::unique_ptr<server::CoreBackend>> backend =
        server::CoreBackend::Create(options, nullptr);
    ASSERT_TRUE(backend.ok()) << backend.status();
    backend_ = std::move(*backend);
    server_ = std::make_unique<server::TestServer>(backend_.get());
    ASSERT_NE(server_->client, nullptr);
    // A one-node map of the room.
    absl::StatusOr<hw::CarmenLog> log = hw::ParseCarmenLog(FlaserLine(1.0));
    ASSERT_TRUE(log.ok()) << log.status();
    absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(log->Scans().at(0));
    ASSERT_TRUE(segments.ok()) << segments.status();
    core::GraphMap map;
    core::Node node;
    node.scan = *segments;
    node.stamp_s = 1.0;
    ASSERT_TRUE(map.AddInitialNode(std::move(node)).ok());
    panoloc::v1::MapArchive archive;
    server::ToProto(map, &archive);
    absl::StatusOr<std::string> blob = server::EncodeMapArchive(archive);
    ASSERT_TRUE(blob.ok()) << blob.status();
    ExportedMap exported;
    exported.format_version = server::kMapArchiveVersion;
    exported.data = *blob;
    ASSERT_TRUE(server_->client->ImportMap("room", exported).ok());
  }
  void TearDown() override { server_.reset(); }

  // Runs `panoloc relocalize --map room --log LOG` on `log_bytes`: the exit status, with the
  // standard output and error in out_ and err_.
  int Relocalize(const std::string& log_bytes) {
    const std::string log = TempPath(".log");
    const std::string out = TempPath(".out");
    const std::string err = TempPath(".err");
    WriteAll(log, log_bytes);
    const int status = std::system(absl::StrCat(PANOLOC_CLI, " relocalize --map room --log ", log,
                                                " --server 127.0.0.1:", server_->server->port(),
                                                " >", out, " 2>", err)
                                       .c_str());
    out_ = ReadAll(out);
    err_ = ReadAll(err);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  std::unique_ptr<server::CoreBackend> backend_;
  std::unique_ptr<server::TestServer> server_;
  std::string out_;
  std::string err_;
};

TEST_F(RelocalizeLogTest, ALogWithALaserLineIsRelocalized) {
  ASSERT_EQ(Relocalize(FlaserLine(2.0)), 0) << err_;
  EXPECT_THAT(out_, HasSubstr("\"hypotheses\":"));
}

TEST_F(RelocalizeLogTest, AnEmptyLogFailsWithTheReason) {
  EXPECT_EQ(Relocalize(""), 1);
  EXPECT_THAT(err_, HasSubstr("the log is empty"));
  EXPECT_EQ(out_, "");
  EXPECT_EQ(Relocalize("\n\n  \n"), 1);
  EXPECT_THAT(err_, HasSubstr("the log is empty"));
}

TEST_F(RelocalizeLogTest, RandomBytesFailWithTheReason) {
  std::mt19937 random(18);
  std::string bytes;
  for (int i = 0; i < 4096; ++i) bytes.push_back(static_cast<char>(random() & 0xFFu));
  EXPECT_EQ(Relocalize(bytes), 1);
  EXPECT_THAT(err_, HasSubstr("INVALID_ARGUMENT"));
  EXPECT_THAT(err_, HasSubstr("no laser lines"));
  EXPECT_THAT(err_, HasSubstr("unknown types"));
  EXPECT_EQ(out_, "");
}

TEST_F(RelocalizeLogTest, ALaserlessLogFailsWithTheReason) {
  EXPECT_EQ(Relocalize("# odometry only\nODOM 0 0 0 0 0 0 1.0 host 1.0\n"
                       "ODOM 0.1 0 0 0 0 0 1.1 host 1.1\n"),
            1);
  EXPECT_THAT(err_, HasSubstr("no laser lines"));
  EXPECT_THAT(err_, HasSubstr("2 ODOM"));
  EXPECT_THAT(err_, HasSubstr("1 comments"));
  EXPECT_EQ(out_, "");
}

}  // namespace
}  // namespace panoloc::client

// Map archives (format 2) verify before anything is imported (issue 18, item 7f: with format 1,
// 102 of 120 single-byte flips of an export imported silently, a cut at a message boundary
// imported a partial map and a header-only file imported an empty map).

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "core/segment_extractor.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

core::Scan RoomScan(double width_m) {
  // A width_m x 4 m room seen from its centre, 180 samples.
  std::vector<double> ranges;
  for (int u = 0; u < 180; ++u) {
    const double a = -M_PI + u * (2 * M_PI / 180);
    ranges.push_back(std::min(0.5 * width_m / std::max(std::abs(std::cos(a)), 1e-9),
                              2.0 / std::max(std::abs(std::sin(a)), 1e-9)));
  }
  core::SensorInfo sensor;
  sensor.field_of_view_rad = 2 * M_PI;
  return *core::Scan::CreateUniform(sensor, ranges, -M_PI, 2 * M_PI / 180, {}, 3.5);
}

// Two frames, three nodes with scans (one with its raw scan), two edges.
core::GraphMap SmallMap() {
  core::GraphMap map;
  core::Node a;
  a.scan = *core::ExtractSegments(RoomScan(4.0));
  a.raw_scan = RoomScan(4.0);
  const core::NodeId first = *map.AddInitialNode(a, core::Frame{-1, "hall"});
  core::Node b;
  b.scan = *core::ExtractSegments(RoomScan(5.0));
  b.frame = map.FindNode(first)->frame;
  b.pose = core::Pose2(1.0, 0.5, 0.3);
  b.covariance = 0.01 * Eigen::Matrix3d::Identity();
  const core::NodeId second = *map.AddNode(b);
  core::Node c;
  c.scan = *core::ExtractSegments(RoomScan(6.0));
  const core::NodeId third = *map.AddInitialNode(c, core::Frame{-1, "lab"});
  core::Edge ab{first, second, {}};
  ab.attributes.length_m = 1.2;
  EXPECT_TRUE(map.AddEdge(ab).ok());
  EXPECT_TRUE(map.AddEdge({second, third, {}}).ok());
  return map;
}

v1::MapArchive SmallArchive() {
  v1::MapArchive archive;
  ToProto(SmallMap(), &archive);
  return archive;
}

std::string SmallBlob() {
  absl::StatusOr<std::string> blob = EncodeMapArchive(SmallArchive());
  EXPECT_TRUE(blob.ok()) << blob.status();
  return blob.ok() ? *blob : "";
}

// The offsets where the top-level messages (frames, nodes, edges) of a serialized MapArchive
// end, found by walking its wire format (every field of MapArchive is length-delimited).
std::vector<size_t> MessageBoundaries(const std::string& archive_bytes) {
  auto varint = [&](size_t* at) {
    uint64_t value = 0;
    for (int shift = 0; *at < archive_bytes.size(); shift += 7) {
      const uint8_t byte = static_cast<uint8_t>(archive_bytes[(*at)++]);
      value |= static_cast<uint64_t>(byte & 0x7Fu) << shift;
      if ((byte & 0x80u) == 0) break;
    }
    return value;
  };
  std::vector<size_t> ends;
  size_t at = 0;
  while (at < archive_bytes.size()) {
    const uint64_t tag = varint(&at);
    EXPECT_EQ(tag & 7u, 2u) << "a MapArchive field that is not length-delimited";
    at += varint(&at);
    ends.push_back(at);
  }
  EXPECT_EQ(at, archive_bytes.size());
  return ends;
}

TEST(MapArchiveTest, RoundTripKeepsTheMapAndEndsWithTheTrailer) {
  const v1::MapArchive archive = SmallArchive();
  const std::string blob = SmallBlob();
  ASSERT_EQ(blob.size(), archive.ByteSizeLong() + kMapArchiveTrailerBytes);
  EXPECT_EQ(blob.substr(blob.size() - kMapArchiveTrailerBytes, 8), "PLMAPEND");
  absl::StatusOr<v1::MapArchive> back = DecodeMapArchive(blob);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->SerializeAsString(), archive.SerializeAsString());
  absl::StatusOr<core::GraphMap> map = MapFromProto(*back);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->num_nodes(), 3);
  EXPECT_EQ(map->num_edges(), 2);
  // An empty map is a valid archive too (a trailer with zero counts), unlike an empty blob.
  absl::StatusOr<std::string> empty = EncodeMapArchive(v1::MapArchive());
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->size(), kMapArchiveTrailerBytes);
  EXPECT_TRUE(DecodeMapArchive(*empty).ok());
}

TEST(MapArchiveTest, EverySingleByteFlipIsDataLoss) {
  const std::string blob = SmallBlob();
  ASSERT_GT(blob.size(), 1000u);
  for (const uint8_t mask : {0x01, 0x10, 0x80, 0xFF}) {
    for (size_t i = 0; i < blob.size(); ++i) {
      std::string flipped = blob;
      flipped[i] = static_cast<char>(static_cast<uint8_t>(flipped[i]) ^ mask);
      const absl::Status status = DecodeMapArchive(flipped).status();
      ASSERT_EQ(status.code(), absl::StatusCode::kDataLoss)
          << "byte " << i << " of " << blob.size() << " ^ " << int{mask} << ": " << status;
    }
  }
}

TEST(MapArchiveTest, EveryCutIsDataLossAndSoIsAHeaderOnlyFile) {
  const std::string blob = SmallBlob();
  for (size_t n = 0; n < blob.size(); ++n) {
    const absl::Status status = DecodeMapArchive(std::string_view(blob).substr(0, n)).status();
    ASSERT_EQ(status.code(), absl::StatusCode::kDataLoss) << "cut at " << n << ": " << status;
  }
  EXPECT_THAT(std::string(DecodeMapArchive("").status().message()), HasSubstr("0 bytes"));
  // Bytes after the trailer: the trailer is no longer at the end.
  EXPECT_EQ(DecodeMapArchive(blob + "x").status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(DecodeMapArchive(blob + blob).status().code(), absl::StatusCode::kDataLoss);
}

// The partial maps the hostile test imported: the archive cut after a frame, node or edge, bare
// (as version 1 was) or with the trailer of the whole map, or the trailer recomputed for fewer
// bytes but the whole map's counts kept.
TEST(MapArchiveTest, CutsAtMessageBoundariesAreDataLoss) {
  const v1::MapArchive archive = SmallArchive();
  const std::string bytes = archive.SerializeAsString();
  const std::string blob = SmallBlob();
  const std::string trailer = blob.substr(bytes.size());
  const std::vector<size_t> ends = MessageBoundaries(bytes);
  ASSERT_EQ(ends.size(), 2u + 3u + 2u);
  for (size_t end : ends) {
    if (end == bytes.size()) continue;
    const std::string head = bytes.substr(0, end);
    EXPECT_EQ(DecodeMapArchive(head).status().code(), absl::StatusCode::kDataLoss) << end;
    EXPECT_EQ(DecodeMapArchive(head + trailer).status().code(), absl::StatusCode::kDataLoss)
        << end;
    // A version-1 reader would have taken `head` as a map of fewer elements.
    v1::MapArchive partial;
    ASSERT_TRUE(partial.ParseFromString(head));
  }
  // Messages dropped from the middle (the second node), the trailer rebuilt for the bytes that are
  // left but keeping the counts: the counts no longer match.
  v1::MapArchive without_node = archive;
  without_node.mutable_nodes()->DeleteSubrange(1, 1);
  absl::StatusOr<std::string> rebuilt = EncodeMapArchive(without_node);
  ASSERT_TRUE(rebuilt.ok());
  std::string forged = rebuilt->substr(0, rebuilt->size() - kMapArchiveTrailerBytes) + trailer;
  EXPECT_EQ(DecodeMapArchive(forged).status().code(), absl::StatusCode::kDataLoss);
}

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  // The process id too: test runs of other build directories share the temporary directory.
  const std::string path = absl::StrCat(::testing::TempDir(), "/panoloc_archive_", getpid(), "_",
                                        info->name(), ".db");
  for (const char* extra : {"", "-wal", "-shm"}) std::remove((path + extra).c_str());
  return path;
}

// Over a loopback server with a SQLite file: every single-byte flip of a real export and every
// cut at a message boundary is refused with DATA_LOSS, and nothing of them is stored; version 1
// is refused naming the version.
TEST(MapArchiveEndToEndTest, NoDamagedExportImports) {
  CoreBackendOptions options;
  options.db_path = TempDb();
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
  ASSERT_TRUE(backend.ok()) << backend.status();
  TestServer server(backend->get());
  ASSERT_NE(server.client, nullptr);
  client::Client& client = *server.client;

  client::ExportedMap seed;
  seed.format_version = kMapArchiveVersion;
  seed.data = SmallBlob();
  ASSERT_TRUE(client.ImportMap("hall", seed).ok());
  absl::StatusOr<client::ExportedMap> exported = client.ExportMap("hall");
  ASSERT_TRUE(exported.ok()) << exported.status();
  ASSERT_EQ(exported->format_version, kMapArchiveVersion);
  ASSERT_TRUE(DecodeMapArchive(exported->data).ok());
  absl::StatusOr<v1::MapInfo> copy = client.ImportMap("copy", *exported);
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_EQ(copy->num_nodes(), 3);
  EXPECT_EQ(copy->num_edges(), 2);
  EXPECT_EQ(copy->num_frames(), 2);

  const std::string& blob = exported->data;
  for (size_t i = 0; i < blob.size(); ++i) {
    client::ExportedMap flipped = *exported;
    flipped.data[i] = static_cast<char>(static_cast<uint8_t>(flipped.data[i]) ^ 0x01u);
    const absl::Status status = client.ImportMap("damaged", flipped).status();
    ASSERT_EQ(status.code(), absl::StatusCode::kDataLoss) << "byte " << i << ": " << status;
  }
  const size_t archive_bytes = blob.size() - kMapArchiveTrailerBytes;
  for (size_t end : MessageBoundaries(blob.substr(0, archive_bytes))) {
    client::ExportedMap cut = *exported;
    cut.data.resize(end);
    const absl::Status status = client.ImportMap("damaged", cut).status();
    ASSERT_EQ(status.code(), absl::StatusCode::kDataLoss) << "cut at " << end << ": " << status;
  }
  client::ExportedMap header_only = *exported;
  header_only.data.clear();
  EXPECT_EQ(client.ImportMap("damaged", header_only).status().code(),
            absl::StatusCode::kDataLoss);

  client::ExportedMap version1 = *exported;
  version1.format_version = kMapArchiveVersionUnverified;
  version1.data = blob.substr(0, archive_bytes);
  const absl::Status refused = client.ImportMap("old", version1).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(refused.message()), HasSubstr("format_version: 1"));
  EXPECT_THAT(std::string(refused.message()), HasSubstr("no checksum"));

  absl::StatusOr<std::vector<v1::MapInfo>> maps = client.ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 2u);  // hall and copy; nothing of the damaged ones
  server.server->Shutdown();
}

}  // namespace
}  // namespace panoloc::server

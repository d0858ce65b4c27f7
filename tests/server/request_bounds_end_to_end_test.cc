// Values no real request carries, over a real loopback channel (a server as `--scanner none`
// with a stored map, and the batch service): each is refused with INVALID_ARGUMENT naming the
// field before it reaches the engine. Regression tests of issue 18, items 7a (a sensor step of
// 3e-9 or 1e-300 rad spun a worker in the engine's per-segment noise loop for about 2 pi / step
// iterations) and 7g (a timestamp of 1e308 came back as INT64_MIN; a segment at a = 1e300 gave a
// hypothesis with an infinite covariance).

#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/segment_extractor.h"
#include "server/batch_runner.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "server/setup.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr char kMap[] = "lab";

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = ::testing::TempDir() + "/panoloc_bounds_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

// The first scan of the simulated laboratory drive.
core::Scan LabScan() {
  ScannerSpecOptions options;
  options.real_time = false;
  absl::StatusOr<std::unique_ptr<hw::Scanner>> scanner = MakeScanner("sim:lab_c_drive", options);
  EXPECT_TRUE(scanner.ok()) << scanner.status();
  EXPECT_TRUE((*scanner)->Open().ok());
  EXPECT_TRUE((*scanner)->Start().ok());
  absl::StatusOr<hw::ScanReading> reading = (*scanner)->NextScan(absl::Seconds(10));
  EXPECT_TRUE(reading.ok()) << reading.status();
  return reading->scan;
}

// A one-node map of the lab scan as an export archive.
v1::MapArchive LabArchive() {
  absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(LabScan(), {});
  EXPECT_TRUE(segments.ok()) << segments.status();
  core::GraphMap map;
  core::Node node;
  node.scan = *segments;
  node.stamp_s = segments->stamp_s;
  EXPECT_TRUE(map.AddInitialNode(std::move(node)).ok());
  v1::MapArchive archive;
  ToProto(map, &archive);
  return archive;
}

client::ExportedMap Exported(const v1::MapArchive& archive, const std::string& name) {
  client::ExportedMap out;
  out.format_version = kMapArchiveVersion;
  out.map_name = name;
  absl::StatusOr<std::string> blob = EncodeMapArchive(archive);
  EXPECT_TRUE(blob.ok()) << blob.status();
  out.data = blob.ok() ? *blob : "";
  return out;
}

// A server without a scanner holding the map kMap, with the batch service.
class RequestBoundsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string db = TempDb();
    CoreBackendOptions options;
    options.db_path = db;
    absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
    ASSERT_TRUE(backend.ok()) << backend.status();
    backend_ = std::move(*backend);
    BatchRunnerOptions batch;
    batch.db_path = db;
    batch.num_workers = 1;
    batch.idle_poll = absl::Milliseconds(50);
    absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(batch);
    ASSERT_TRUE(runner.ok()) << runner.status();
    runner_ = std::move(*runner);
    runner_->Start();
    server_ = std::make_unique<TestServer>(backend_.get(), GrpcServerOptions{},
                                           client::ClientOptions{}, runner_.get());
    ASSERT_NE(server_->client, nullptr);
    absl::StatusOr<v1::MapInfo> imported =
        server_->client->ImportMap(kMap, Exported(LabArchive(), kMap));
    ASSERT_TRUE(imported.ok()) << imported.status();
    absl::StatusOr<v1::Node> node = server_->client->GetNode(kMap, 0, /*include_scan=*/true);
    ASSERT_TRUE(node.ok()) << node.status();
    node_ = *node;
  }
  void TearDown() override {
    server_.reset();
    if (runner_ != nullptr) runner_->Stop();
  }

  client::Client& client() { return *server_->client; }

  // Relocalize with the stored node's own segments, changed by `change`.
  absl::Status RelocalizeSegments(const std::function<void(v1::SegmentScan&)>& change) {
    v1::RelocalizeRequest request;
    request.set_map_name(kMap);
    *request.mutable_segments() = node_.segments();
    change(*request.mutable_segments());
    return client().Relocalize(request).status();
  }
  absl::Status RelocalizeScan(const std::function<void(v1::Scan&)>& change) {
    v1::RelocalizeRequest request;
    request.set_map_name(kMap);
    ToProto(LabScan(), 0, request.mutable_scan());
    change(*request.mutable_scan());
    return client().Relocalize(request).status();
  }

  std::unique_ptr<CoreBackend> backend_;
  std::unique_ptr<BatchRunner> runner_;
  std::unique_ptr<TestServer> server_;
  v1::Node node_;
};

void ExpectInvalid(const absl::Status& status, const std::string& field) {
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  EXPECT_THAT(status.message(), HasSubstr(field)) << status;
}

TEST_F(RequestBoundsTest, TheStoredNodeItselfRelocalizes) {
  v1::RelocalizeRequest request;
  request.set_map_name(kMap);
  *request.mutable_segments() = node_.segments();
  absl::StatusOr<v1::RelocalizeResponse> response = client().Relocalize(request);
  ASSERT_TRUE(response.ok()) << response.status();
  ASSERT_GE(response->hypotheses_size(), 1);
  for (double v : response->hypotheses(0).covariance().values()) EXPECT_TRUE(std::isfinite(v));
}

// Item 7a: the reproduction (a node's segments with a tiny angular resolution) and its
// neighbours, as segments and as a raw scan.
TEST_F(RequestBoundsTest, RefusesSensorsThatWouldMakeTheWorkUnbounded) {
  for (double step : {3e-9, 1e-300, 1e-6, -1e-3, std::nan(""), HUGE_VAL}) {
    SCOPED_TRACE(step);
    ExpectInvalid(RelocalizeSegments([&](v1::SegmentScan& s) {
                    s.mutable_sensor()->set_angular_resolution_rad(step);
                  }),
                  "segments.sensor: sensor.angular_resolution_rad");
    ExpectInvalid(RelocalizeScan([&](v1::Scan& s) {
                    s.mutable_sensor()->set_angular_resolution_rad(step);
                  }),
                  "scan.sensor: sensor.angular_resolution_rad");
  }
  // More beams over the field of view than a scan may have samples.
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_sensor()->set_angular_resolution_rad(2e-5);
                }),
                "beams");
  for (double fov : {1e-300, 0.0, 7.0}) {
    ExpectInvalid(RelocalizeSegments([&](v1::SegmentScan& s) {
                    s.mutable_sensor()->set_field_of_view_rad(fov);
                    s.mutable_sensor()->set_angular_resolution_rad(0.0);
                  }),
                  "sensor.field_of_view_rad");
  }
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_sensor()->set_max_range_m(1e300);
                }),
                "sensor.max_range_m");
}

// The other knob of the same loop: a segment's sample run, and overlapping runs.
TEST_F(RequestBoundsTest, RefusesSegmentSampleRunsBeyondAScan) {
  ASSERT_GE(node_.segments().segments_size(), 2);
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_segments(0)->set_last_index(2000000000);
                }),
                "segments[0].last_index");
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_segments(1)->set_first_index(-1);
                }),
                "segments[1].first_index");
  // Every segment wrapping around the whole turn.
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  const v1::LineSegment proto = s.segments(0);
                  s.clear_segments();
                  s.clear_corners();
                  for (int i = 0; i < 100; ++i) {
                    v1::LineSegment* l = s.add_segments();
                    *l = proto;
                    l->set_first_index(1);
                    l->set_last_index(0);
                  }
                }),
                "sample runs");
}

// The same sensor planted in a map through ImportMap is refused, so it cannot reach the
// relocalization of other clients.
TEST_F(RequestBoundsTest, ImportMapRefusesTheSameSensors) {
  for (double step : {3e-9, 1e-300}) {
    v1::MapArchive archive = LabArchive();
    archive.mutable_nodes(0)->mutable_segments()->mutable_sensor()->set_angular_resolution_rad(
        step);
    const absl::Status status = client().ImportMap("planted", Exported(archive, "planted")).status();
    ExpectInvalid(status, "nodes[0].segments.sensor: sensor.angular_resolution_rad");
  }
  v1::MapArchive huge = LabArchive();
  huge.mutable_nodes(0)->mutable_segments()->mutable_segments(0)->set_a_m(1e300);
  ExpectInvalid(client().ImportMap("planted", Exported(huge, "planted")).status(),
                "nodes[0].segments: segments[0] lengths");
  v1::MapArchive far = LabArchive();
  far.mutable_nodes(0)->mutable_stamp()->set_seconds(INT64_MAX);
  ExpectInvalid(client().ImportMap("planted", Exported(far, "planted")).status(),
                "nodes[0].stamp.seconds");
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client().ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  EXPECT_EQ(maps->size(), 1u);  // nothing of "planted" was kept
}

// Item 7g: values beyond what the arithmetic or the wire can represent.
TEST_F(RequestBoundsTest, RefusesNonRepresentableValues) {
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_segments(0)->set_a_m(1e300);
                }),
                "segments: segments[0] lengths");
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_segments(0)->set_lambda1(1e300);
                }),
                "segments[0] variances");
  ExpectInvalid(RelocalizeSegments([](v1::SegmentScan& s) {
                  s.mutable_stamp()->set_seconds(INT64_MIN);
                }),
                "segments.stamp.seconds");
  ExpectInvalid(RelocalizeScan([](v1::Scan& s) { s.mutable_stamp()->set_nanos(-1); }),
                "scan.stamp.nanos");
  v1::RelocalizeRequest request;
  request.set_map_name(kMap);
  *request.mutable_segments() = node_.segments();
  v1::Prior* prior = request.mutable_prior();
  prior->mutable_pose()->set_x_m(1e300);
  for (int i = 0; i < 9; ++i) prior->mutable_covariance()->add_values(i % 4 == 0 ? 1.0 : 0.0);
  ExpectInvalid(client().Relocalize(request).status(), "prior.pose");
  prior->mutable_pose()->set_x_m(0.0);
  prior->mutable_covariance()->set_values(0, 1e300);
  ExpectInvalid(client().Relocalize(request).status(), "prior.covariance");
}

// Batch jobs: scans with such a sensor or stamp, and CARMEN logs carrying them.
TEST_F(RequestBoundsTest, BatchJobsRefuseTheSameValues) {
  v1::JobHeader header;
  header.set_mode(v1::MODE_BEST_MATCH);
  v1::Scan scan;
  ToProto(LabScan(), 0, &scan);
  v1::Scan tiny = scan;
  tiny.mutable_sensor()->set_angular_resolution_rad(3e-9);
  ExpectInvalid(client().SubmitScans(header, {scan, tiny}, absl::Seconds(30)).status(),
                "scan[1].sensor: sensor.angular_resolution_rad");
  v1::Scan late = scan;
  late.mutable_stamp()->set_seconds(INT64_MAX);
  ExpectInvalid(client().SubmitScans(header, {late}, absl::Seconds(30)).status(),
                "scan[0].stamp.seconds");

  // A ROBOTLASER1 line with a step of 3e-9 rad: skipped by the reader, and the upload says why.
  const std::string robotlaser =
      "ROBOTLASER1 0 -1.5708 3.14159 3e-09 80 0.01 0 3 1.0 1.0 1.0 0 "
      "0 0 0 0 0 0 0 0 0 0 0 1000.0 host 1000.0\n";
  ExpectInvalid(client().SubmitLog(header, robotlaser, absl::Seconds(30)).status(),
                "angular_resolution");
  // A FLASER line at t = 1e308 (it came back as -9223372036854775808).
  const std::string flaser = "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1e308 host 1e308\n";
  ExpectInvalid(client().SubmitLog(header, flaser, absl::Seconds(30)).status(),
                "carmen_log_chunk: laser scan 0 timestamp");
  absl::StatusOr<std::vector<v1::Job>> jobs = client().ListJobs();
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  EXPECT_TRUE(jobs->empty());
}

}  // namespace
}  // namespace panoloc::server

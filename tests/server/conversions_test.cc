#include "server/conversions.h"

#include <cmath>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/segment_extractor.h"

namespace panoloc::server {
namespace {

using ::testing::HasSubstr;

constexpr double kTolerance = 1e-9;

core::Scan SquareRoomScan() {
  // A 4 m x 4 m room seen from its centre, 360 samples.
  std::vector<double> ranges;
  for (int u = 0; u < 360; ++u) {
    const double a = -M_PI + u * (2 * M_PI / 360);
    ranges.push_back(2.0 / std::max(std::abs(std::cos(a)), std::abs(std::sin(a))));
  }
  core::SensorInfo sensor;
  sensor.field_of_view_rad = 2 * M_PI;
  return *core::Scan::CreateUniform(sensor, ranges, -M_PI, 2 * M_PI / 360, {}, 12.25);
}

TEST(ConversionsTest, StatusCodesMapOneToOne) {
  grpc::Status s = ToGrpcStatus(absl::NotFoundError("no map named 'x'"));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(s.error_message(), "no map named 'x'");
  EXPECT_EQ(ToGrpcStatus(absl::InvalidArgumentError("a")).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ToGrpcStatus(absl::FailedPreconditionError("a")).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
}

TEST(ConversionsTest, TimestampRoundTrip) {
  google::protobuf::Timestamp t;
  ToProto(1234.5678, &t);
  EXPECT_EQ(t.seconds(), 1234);
  EXPECT_NEAR(SecondsFromProto(t), 1234.5678, 1e-9);
}

TEST(ConversionsTest, ScanRoundTrip) {
  const core::Scan scan = SquareRoomScan();
  panoloc::v1::Scan proto;
  ToProto(scan, 7, &proto);
  absl::StatusOr<core::Scan> back = ScanFromProto(proto, "scan");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->ranges_m(), scan.ranges_m());
  EXPECT_EQ(back->angles_rad(), scan.angles_rad());
  EXPECT_NEAR(back->stamp_s(), 12.25, kTolerance);
}

TEST(ConversionsTest, BadScansNameTheField) {
  panoloc::v1::Scan proto;
  ToProto(SquareRoomScan(), 0, &proto);
  panoloc::v1::Scan missing_angle = proto;
  missing_angle.mutable_angles_rad()->RemoveLast();
  EXPECT_THAT(std::string(ScanFromProto(missing_angle, "scan").status().message()),
              HasSubstr("scan.angles_rad"));
  panoloc::v1::Scan no_sensor = proto;
  no_sensor.clear_sensor();
  EXPECT_THAT(std::string(ScanFromProto(no_sensor, "scan").status().message()),
              HasSubstr("scan.sensor"));
  panoloc::v1::Scan bad_amplitude = proto;
  for (int i = 0; i < proto.ranges_m_size(); ++i) bad_amplitude.add_amplitudes(300);
  EXPECT_EQ(ScanFromProto(bad_amplitude, "scan").status().code(),
            absl::StatusCode::kInvalidArgument);
  panoloc::v1::Scan descending = proto;
  descending.set_angles_rad(3, descending.angles_rad(1));
  EXPECT_EQ(ScanFromProto(descending, "scan").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ConversionsTest, SegmentScanRoundTripIsExactForWhatMatters) {
  absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(SquareRoomScan());
  ASSERT_TRUE(segments.ok());
  ASSERT_GE(segments->size(), 4);
  panoloc::v1::SegmentScan proto;
  ToProto(*segments, &proto);
  absl::StatusOr<core::SegmentScan> back = SegmentScanFromProto(proto, "segments");
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), segments->size());
  EXPECT_EQ(back->corners.size(), segments->corners.size());
  for (int i = 0; i < back->size(); ++i) {
    const core::LineSegment& a = segments->segments[i];
    const core::LineSegment& b = back->segments[i];
    EXPECT_EQ(a.a_m, b.a_m);
    EXPECT_EQ(a.alpha_rad, b.alpha_rad);
    EXPECT_EQ(a.num_points, b.num_points);
    EXPECT_TRUE(a.covariance == b.covariance);
    EXPECT_NEAR((a.v2 - b.v2).norm(), 0.0, 1e-9) << a.DebugString();
    EXPECT_NEAR((a.v1 - b.v1).norm(), 0.0, 1e-9) << a.DebugString();
  }
}

TEST(ConversionsTest, BadSegmentsAreRefused) {
  absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(SquareRoomScan());
  ASSERT_TRUE(segments.ok());
  panoloc::v1::SegmentScan proto;
  ToProto(*segments, &proto);
  panoloc::v1::SegmentScan few_points = proto;
  few_points.mutable_segments(1)->set_num_points(1);
  EXPECT_THAT(std::string(SegmentScanFromProto(few_points, "segments").status().message()),
              HasSubstr("segments.segments[1].num_points"));
  panoloc::v1::SegmentScan nan = proto;
  nan.mutable_segments(0)->set_a_m(NAN);
  EXPECT_EQ(SegmentScanFromProto(nan, "segments").status().code(),
            absl::StatusCode::kInvalidArgument);
  panoloc::v1::SegmentScan bad_corner = proto;
  bad_corner.add_corners()->set_first_segment(999);
  EXPECT_THAT(std::string(SegmentScanFromProto(bad_corner, "segments").status().message()),
              HasSubstr("corners"));
}

TEST(ConversionsTest, CovarianceNeedsNineSymmetricValues) {
  panoloc::v1::Covariance3 c;
  ToProto(Eigen::Matrix3d::Identity(), &c);
  ASSERT_TRUE(CovarianceFromProto(c, "prior.covariance").ok());
  c.set_values(1, 0.5);
  EXPECT_THAT(std::string(CovarianceFromProto(c, "prior.covariance").status().message()),
              HasSubstr("symmetric"));
  c.clear_values();
  EXPECT_THAT(std::string(CovarianceFromProto(c, "prior.covariance").status().message()),
              HasSubstr("prior.covariance"));
}

TEST(ConversionsTest, ModesAreValidated) {
  EXPECT_EQ(*ModeFromProto(panoloc::v1::MODE_MAPPING, "mode"), core::EngineMode::kMapping);
  EXPECT_EQ(ModeFromProto(panoloc::v1::MODE_UNSPECIFIED, "mode").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ModeFromProto(42, "mode").status().code(), absl::StatusCode::kInvalidArgument);
  for (core::EngineMode m : {core::EngineMode::kChained, core::EngineMode::kBestMatch,
                             core::EngineMode::kMapping, core::EngineMode::kLocalizeOnly}) {
    EXPECT_EQ(*ModeFromProto(ToProto(m), "mode"), m);
  }
}

TEST(ConversionsTest, MapArchiveRoundTrip) {
  absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(SquareRoomScan());
  ASSERT_TRUE(segments.ok());
  core::GraphMap map;
  core::Node a;
  a.scan = *segments;
  absl::StatusOr<core::NodeId> first = map.AddInitialNode(a, core::Frame{-1, "lab"});
  ASSERT_TRUE(first.ok());
  core::Node b = a;
  b.frame = map.FindNode(*first)->frame;
  b.pose = core::Pose2(1.0, 0.5, 0.3);
  b.covariance = 0.01 * Eigen::Matrix3d::Identity();
  absl::StatusOr<core::NodeId> second = map.AddNode(b);
  ASSERT_TRUE(second.ok());
  core::Edge edge{*first, *second, {}};
  edge.attributes.length_m = 1.2;
  ASSERT_TRUE(map.AddEdge(edge).ok());

  panoloc::v1::MapArchive archive;
  ToProto(map, &archive);
  absl::StatusOr<core::GraphMap> back = MapFromProto(archive);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->num_nodes(), 2);
  EXPECT_EQ(back->num_edges(), 1);
  EXPECT_EQ(back->FindFrame(b.frame)->label, "lab");
  EXPECT_NEAR(back->FindNode(*second)->pose.x(), 1.0, kTolerance);
  EXPECT_EQ(back->FindNode(*second)->scan.size(), segments->size());
  EXPECT_EQ(*back->FindEdge(*first, *second)->attributes.length_m, 1.2);

  panoloc::v1::MapArchive dangling = archive;
  dangling.mutable_edges(0)->set_to(77);
  EXPECT_THAT(std::string(MapFromProto(dangling).status().message()), HasSubstr("edges[0]"));
}

}  // namespace
}  // namespace panoloc::server

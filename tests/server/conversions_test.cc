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

// Issue 18, item 7g: 1e308 was cast to int64 (undefined; it came back as INT64_MIN).
TEST(ConversionsTest, TimestampsOutsideTheRangeAreClampedOutAndRefusedIn) {
  google::protobuf::Timestamp t;
  ToProto(1e308, &t);
  EXPECT_EQ(t.seconds(), kMaxTimestampSeconds);
  EXPECT_EQ(t.nanos(), 999999999);
  ToProto(-1e308, &t);
  EXPECT_EQ(t.seconds(), kMinTimestampSeconds);
  EXPECT_EQ(t.nanos(), 0);
  ToProto(std::nan(""), &t);
  EXPECT_EQ(t.seconds(), 0);
  ToProto(static_cast<double>(kMaxTimestampSeconds) + 0.9999999999, &t);
  EXPECT_EQ(t.seconds(), kMaxTimestampSeconds);
  EXPECT_LE(t.nanos(), 999999999);

  EXPECT_TRUE(ValidateStamp(1.7e9, "stamp").ok());
  for (double bad : {1e308, -1e308, static_cast<double>(kMaxTimestampSeconds) + 1.0, HUGE_VAL,
                     std::nan("")}) {
    const absl::Status status = ValidateStamp(bad, "log timestamp");
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(status.message(), HasSubstr("log timestamp")) << bad;
  }
  t.set_seconds(INT64_MAX);
  t.set_nanos(0);
  EXPECT_THAT(StampFromProto(t, "scan.stamp").status().message(),
              HasSubstr("scan.stamp.seconds"));
  t.set_seconds(kMaxTimestampSeconds);
  t.set_nanos(1000000000);
  EXPECT_THAT(StampFromProto(t, "scan.stamp").status().message(), HasSubstr("scan.stamp.nanos"));
  t.set_nanos(5);
  absl::StatusOr<double> stamp = StampFromProto(t, "scan.stamp");
  ASSERT_TRUE(stamp.ok()) << stamp.status();
  EXPECT_NEAR(*stamp, static_cast<double>(kMaxTimestampSeconds), 1e-3);
}

TEST(ConversionsTest, PosesAndCovariancesAreBounded) {
  panoloc::v1::Pose2D pose;
  pose.set_x_m(1e300);
  EXPECT_THAT(PoseFromProto(pose, "prior.pose").status().message(), HasSubstr("prior.pose"));
  pose.set_x_m(6.4e6);  // a UTM northing is fine
  EXPECT_TRUE(PoseFromProto(pose, "prior.pose").ok());
  panoloc::v1::Covariance3 covariance;
  for (int i = 0; i < 9; ++i) covariance.add_values(i % 4 == 0 ? 1e300 : 0.0);
  EXPECT_THAT(CovarianceFromProto(covariance, "prior.covariance").status().message(),
              HasSubstr("magnitude"));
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

constexpr core::PoseStatus kAllPoseStatuses[] = {
    core::PoseStatus::kComplete, core::PoseStatus::kPartial, core::PoseStatus::kLost,
    core::PoseStatus::kPredicted, core::PoseStatus::kAmbiguous};

TEST(ConversionsTest, EveryPoseStatusRoundTripsWithStableWireValues) {
  namespace v1 = panoloc::v1;
  // The wire values are fixed: the new statuses got new numbers, the old ones kept theirs.
  EXPECT_EQ(ToProto(core::PoseStatus::kComplete), v1::POSE_STATUS_COMPLETE);
  EXPECT_EQ(ToProto(core::PoseStatus::kPartial), v1::POSE_STATUS_PARTIAL);
  EXPECT_EQ(ToProto(core::PoseStatus::kLost), v1::POSE_STATUS_LOST);
  EXPECT_EQ(ToProto(core::PoseStatus::kPredicted), v1::POSE_STATUS_PREDICTED);
  EXPECT_EQ(ToProto(core::PoseStatus::kAmbiguous), v1::POSE_STATUS_AMBIGUOUS);
  EXPECT_EQ(v1::POSE_STATUS_COMPLETE, 1);
  EXPECT_EQ(v1::POSE_STATUS_PARTIAL, 2);
  EXPECT_EQ(v1::POSE_STATUS_LOST, 3);
  EXPECT_EQ(v1::POSE_STATUS_PREDICTED, 4);
  EXPECT_EQ(v1::POSE_STATUS_AMBIGUOUS, 5);
  for (core::PoseStatus status : kAllPoseStatuses) {
    absl::StatusOr<core::PoseStatus> back = PoseStatusFromProto(ToProto(status), "status");
    ASSERT_TRUE(back.ok()) << core::PoseStatusName(status) << ": " << back.status();
    EXPECT_EQ(*back, status) << core::PoseStatusName(status);
    // The proto enum's name ends in the core name.
    EXPECT_EQ(v1::PoseStatus_Name(ToProto(status)),
              std::string("POSE_STATUS_") + core::PoseStatusName(status));
  }
  const absl::Status unspecified =
      PoseStatusFromProto(v1::POSE_STATUS_UNSPECIFIED, "pose.status").status();
  EXPECT_EQ(unspecified.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(unspecified.message()), HasSubstr("pose.status"));
  EXPECT_EQ(PoseStatusFromProto(6, "status").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(PoseStatusFromProto(-1, "status").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConversionsTest, EveryPoseStatusReachesLivePosesAndBatchResults) {
  for (core::PoseStatus status : kAllPoseStatuses) {
    PoseRecord record;
    record.estimate.status = status;
    panoloc::v1::PoseUpdate live;
    ToProto(record, &live);
    EXPECT_EQ(*PoseStatusFromProto(live.status(), "status"), status);
    storage::JobResult result;
    result.status = status;
    panoloc::v1::PoseUpdate batch;
    ToProto(result, core::EngineMode::kBestMatch, &batch);
    EXPECT_EQ(*PoseStatusFromProto(batch.status(), "status"), status);
  }
}

TEST(ConversionsTest, PoseUpdateCarriesTheAlternatives) {
  PoseRecord record;
  record.estimate.status = core::PoseStatus::kAmbiguous;
  record.estimate.ambiguous = true;
  record.estimate.pose = core::Pose2(1.0, 2.0, 0.5);
  record.estimate.frame = 3;
  record.estimate.node = 11;
  for (int i = 0; i < 2; ++i) {
    core::PoseHypothesis h;
    h.node = 20 + i;
    h.frame = 3 + i;
    h.pose = core::Pose2(-1.0 - i, 4.0, -2.5 + i);
    h.covariance = (1e-4 * (i + 1)) * Eigen::Matrix3d::Identity();
    h.status = i == 0 ? core::LocalizationStatus::kComplete : core::LocalizationStatus::kPartial;
    h.q = 7.5 - i;
    h.similarity = 0.6 - 0.1 * i;
    record.estimate.alternatives.push_back(h);
  }
  panoloc::v1::PoseUpdate proto;
  ToProto(record, &proto);
  EXPECT_EQ(proto.status(), panoloc::v1::POSE_STATUS_AMBIGUOUS);
  EXPECT_TRUE(proto.ambiguous());
  ASSERT_EQ(proto.alternatives_size(), 2);
  for (int i = 0; i < 2; ++i) {
    const panoloc::v1::Hypothesis& a = proto.alternatives(i);
    const core::PoseHypothesis& h = record.estimate.alternatives[i];
    EXPECT_EQ(a.node(), h.node);
    EXPECT_EQ(a.frame(), h.frame);
    EXPECT_NEAR(a.pose().x_m(), h.pose.x(), kTolerance);
    EXPECT_NEAR(a.pose().y_m(), h.pose.y(), kTolerance);
    EXPECT_NEAR(a.pose().theta_rad(), h.pose.phi(), kTolerance);
    ASSERT_EQ(a.covariance().values_size(), 9);
    EXPECT_NEAR(a.covariance().values(0), h.covariance(0, 0), kTolerance);
    EXPECT_EQ(a.status(), ToProto(h.status));
    EXPECT_DOUBLE_EQ(a.q(), h.q);
    EXPECT_DOUBLE_EQ(a.similarity(), h.similarity);
  }
  EXPECT_EQ(proto.alternatives(1).status(), panoloc::v1::POSE_STATUS_PARTIAL);
  // Converting into a reused message replaces the alternatives.
  record.estimate.alternatives.pop_back();
  ToProto(record, &proto);
  EXPECT_EQ(proto.alternatives_size(), 1);
}

TEST(ConversionsTest, JobCountsIncludePredictedAndAmbiguous) {
  storage::JobInfo job;
  job.id = 4;
  job.scans_total = 20;
  job.scans_done = 15;
  job.complete = 5;
  job.partial = 4;
  job.lost = 3;
  job.predicted = 2;
  job.ambiguous = 1;
  panoloc::v1::Job proto;
  ToProto(job, &proto);
  EXPECT_EQ(proto.complete(), 5);
  EXPECT_EQ(proto.partial(), 4);
  EXPECT_EQ(proto.lost(), 3);
  EXPECT_EQ(proto.predicted(), 2);
  EXPECT_EQ(proto.ambiguous(), 1);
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
  Eigen::Matrix3d way;
  way << 4e-2, 1e-3, 2e-4,  //
      1e-3, 9e-2, -3e-4,    //
      2e-4, -3e-4, 1e-3;
  edge.attributes.measured = core::MeasuredDisplacement{core::Pose2(1.1, 0.4, 0.25), way};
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
  // The measured displacement of the edge survives the archive.
  const std::optional<core::MeasuredDisplacement>& measured =
      back->FindEdge(*first, *second)->attributes.measured;
  ASSERT_TRUE(measured.has_value());
  EXPECT_NEAR(measured->T_from_to.x(), 1.1, kTolerance);
  EXPECT_NEAR(measured->T_from_to.phi(), 0.25, kTolerance);
  EXPECT_LT((measured->covariance - way).cwiseAbs().maxCoeff(), 1e-15);
  // Half of one, or a covariance that is not positive definite, is refused with the field.
  panoloc::v1::MapArchive half = archive;
  half.mutable_edges(0)->clear_measured_covariance();
  EXPECT_EQ(MapFromProto(half).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(MapFromProto(half).status().message()), HasSubstr("edges[0].measured"));
  panoloc::v1::MapArchive singular = archive;
  for (int k = 0; k < singular.edges(0).measured_covariance().values_size(); ++k) {
    singular.mutable_edges(0)->mutable_measured_covariance()->set_values(k, 0.0);
  }
  EXPECT_EQ(MapFromProto(singular).status().code(), absl::StatusCode::kInvalidArgument);

  panoloc::v1::MapArchive dangling = archive;
  dangling.mutable_edges(0)->set_to(77);
  EXPECT_THAT(std::string(MapFromProto(dangling).status().message()), HasSubstr("edges[0]"));
}

}  // namespace
}  // namespace panoloc::server

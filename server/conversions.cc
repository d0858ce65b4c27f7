#include "server/conversions.h"

#include <Eigen/Eigenvalues>

#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "storage/scan_codec.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;

absl::Status Invalid(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

bool AllFinite(std::initializer_list<double> values) {
  for (double v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

// Finite and of magnitude at most `bound` (false for NaN).
bool AllWithin(std::initializer_list<double> values, double bound) {
  for (double v : values) {
    if (!(std::abs(v) <= bound)) return false;
  }
  return true;
}

constexpr double kMaxVariance = core::kMaxCoordinateM * core::kMaxCoordinateM;

}  // namespace

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()),
                      std::string(status.message()));
}

void ToProto(double stamp_s, google::protobuf::Timestamp* out) {
  if (std::isnan(stamp_s)) stamp_s = 0.0;
  if (stamp_s < static_cast<double>(kMinTimestampSeconds)) {
    out->set_seconds(kMinTimestampSeconds);
    out->set_nanos(0);
    return;
  }
  if (stamp_s >= static_cast<double>(kMaxTimestampSeconds) + 1.0) {
    out->set_seconds(kMaxTimestampSeconds);
    out->set_nanos(999999999);
    return;
  }
  double seconds = std::floor(stamp_s);
  int nanos = static_cast<int>(std::llround((stamp_s - seconds) * 1e9));
  if (nanos >= 1000000000) {
    seconds += 1.0;
    nanos -= 1000000000;
  }
  if (seconds > static_cast<double>(kMaxTimestampSeconds)) {
    seconds = static_cast<double>(kMaxTimestampSeconds);
    nanos = 999999999;
  }
  out->set_seconds(static_cast<int64_t>(seconds));
  out->set_nanos(nanos);
}

double SecondsFromProto(const google::protobuf::Timestamp& stamp) {
  return static_cast<double>(stamp.seconds()) + 1e-9 * stamp.nanos();
}

absl::StatusOr<double> StampFromProto(const google::protobuf::Timestamp& stamp,
                                      const std::string& field) {
  if (stamp.seconds() < kMinTimestampSeconds || stamp.seconds() > kMaxTimestampSeconds) {
    return Invalid(field + ".seconds",
                   absl::StrCat("must be in [", kMinTimestampSeconds, ", ", kMaxTimestampSeconds,
                                "] (years 1 to 9999), got ", stamp.seconds()));
  }
  if (stamp.nanos() < 0 || stamp.nanos() > 999999999) {
    return Invalid(field + ".nanos", absl::StrCat("must be in [0, 999999999], got ", stamp.nanos()));
  }
  return SecondsFromProto(stamp);
}

absl::Status ValidateStamp(double stamp_s, const std::string& field) {
  if (!(stamp_s >= static_cast<double>(kMinTimestampSeconds) &&
        stamp_s < static_cast<double>(kMaxTimestampSeconds) + 1.0)) {
    return Invalid(field, absl::StrCat("must be finite and within the years 1 to 9999 (",
                                       kMinTimestampSeconds, " to ", kMaxTimestampSeconds,
                                       " s since 1970), got ", absl::StrFormat("%g", stamp_s)));
  }
  return absl::OkStatus();
}

v1::Mode ToProto(core::EngineMode mode) {
  switch (mode) {
    case core::EngineMode::kChained:
      return v1::MODE_CHAINED;
    case core::EngineMode::kBestMatch:
      return v1::MODE_BEST_MATCH;
    case core::EngineMode::kMapping:
      return v1::MODE_MAPPING;
    case core::EngineMode::kLocalizeOnly:
      return v1::MODE_LOCALIZE_ONLY;
  }
  return v1::MODE_UNSPECIFIED;
}

absl::StatusOr<core::EngineMode> ModeFromProto(int mode, const std::string& field) {
  switch (mode) {
    case v1::MODE_CHAINED:
      return core::EngineMode::kChained;
    case v1::MODE_BEST_MATCH:
      return core::EngineMode::kBestMatch;
    case v1::MODE_MAPPING:
      return core::EngineMode::kMapping;
    case v1::MODE_LOCALIZE_ONLY:
      return core::EngineMode::kLocalizeOnly;
    default:
      return Invalid(field, absl::StrCat("unknown or unspecified mode ", mode));
  }
}

v1::PoseStatus ToProto(core::PoseStatus status) {
  switch (status) {
    case core::PoseStatus::kComplete:
      return v1::POSE_STATUS_COMPLETE;
    case core::PoseStatus::kPartial:
      return v1::POSE_STATUS_PARTIAL;
    case core::PoseStatus::kLost:
      return v1::POSE_STATUS_LOST;
    case core::PoseStatus::kPredicted:
      return v1::POSE_STATUS_PREDICTED;
    case core::PoseStatus::kAmbiguous:
      return v1::POSE_STATUS_AMBIGUOUS;
  }
  return v1::POSE_STATUS_UNSPECIFIED;
}

absl::StatusOr<core::PoseStatus> PoseStatusFromProto(int status, const std::string& field) {
  switch (status) {
    case v1::POSE_STATUS_COMPLETE:
      return core::PoseStatus::kComplete;
    case v1::POSE_STATUS_PARTIAL:
      return core::PoseStatus::kPartial;
    case v1::POSE_STATUS_LOST:
      return core::PoseStatus::kLost;
    case v1::POSE_STATUS_PREDICTED:
      return core::PoseStatus::kPredicted;
    case v1::POSE_STATUS_AMBIGUOUS:
      return core::PoseStatus::kAmbiguous;
    default:
      return Invalid(field, absl::StrCat("unknown or unspecified pose status ", status));
  }
}

v1::PoseStatus ToProto(core::LocalizationStatus status) {
  switch (status) {
    case core::LocalizationStatus::kComplete:
      return v1::POSE_STATUS_COMPLETE;
    case core::LocalizationStatus::kPartial:
      return v1::POSE_STATUS_PARTIAL;
    case core::LocalizationStatus::kFailed:
      return v1::POSE_STATUS_LOST;
  }
  return v1::POSE_STATUS_UNSPECIFIED;
}

void ToProto(const Eigen::Matrix3d& covariance, v1::Covariance3* out) {
  out->clear_values();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out->add_values(covariance(r, c));
  }
}

absl::StatusOr<Eigen::Matrix3d> CovarianceFromProto(const v1::Covariance3& covariance,
                                                    const std::string& field) {
  if (covariance.values_size() != 9) {
    return Invalid(field, absl::StrCat("needs 9 values (row-major 3x3), got ",
                                       covariance.values_size()));
  }
  Eigen::Matrix3d m;
  for (int i = 0; i < 9; ++i) {
    const double v = covariance.values(i);
    if (!std::isfinite(v)) return Invalid(field, "values must be finite");
    if (!(std::abs(v) <= kMaxVariance)) {
      return Invalid(field, absl::StrFormat("values must have magnitude <= %g, got %g",
                                            kMaxVariance, v));
    }
    m(i / 3, i % 3) = v;
  }
  for (int i = 0; i < 3; ++i) {
    if (m(i, i) < 0.0) return Invalid(field, "diagonal must be non-negative");
  }
  if (!m.isApprox(m.transpose(), 1e-9) && (m - m.transpose()).cwiseAbs().maxCoeff() > 1e-12) {
    return Invalid(field, "must be symmetric");
  }
  return m;
}

void ToProto(const core::Pose2& pose, v1::Pose2D* out) {
  out->set_x_m(pose.x());
  out->set_y_m(pose.y());
  out->set_theta_rad(pose.phi());
}

absl::StatusOr<core::Pose2> PoseFromProto(const v1::Pose2D& pose, const std::string& field) {
  if (!AllFinite({pose.x_m(), pose.y_m(), pose.theta_rad()})) {
    return Invalid(field, "x_m, y_m and theta_rad must be finite");
  }
  if (!AllWithin({pose.x_m(), pose.y_m()}, core::kMaxCoordinateM)) {
    return Invalid(field, absl::StrFormat("x_m and y_m must have magnitude <= %g, got %g, %g",
                                          core::kMaxCoordinateM, pose.x_m(), pose.y_m()));
  }
  return core::Pose2(pose.x_m(), pose.y_m(), pose.theta_rad());
}

absl::Status ValidatePose(const core::Pose2& pose, const std::string& field) {
  v1::Pose2D p;
  ToProto(pose, &p);
  return PoseFromProto(p, field).status();
}

void ToProto(const core::SensorInfo& sensor, v1::SensorInfo* out) {
  out->set_field_of_view_rad(sensor.field_of_view_rad);
  out->set_angular_resolution_rad(sensor.angular_resolution_rad);
  out->set_min_range_m(sensor.min_range_m);
  out->set_max_range_m(sensor.max_range_m);
}

namespace {

absl::StatusOr<core::SensorInfo> SensorFromProto(const v1::SensorInfo& s,
                                                 const std::string& field) {
  core::SensorInfo sensor;
  sensor.field_of_view_rad = s.field_of_view_rad();
  sensor.angular_resolution_rad = s.angular_resolution_rad();
  sensor.min_range_m = s.min_range_m();
  sensor.max_range_m = s.max_range_m();
  if (absl::Status st = core::Validate(sensor); !st.ok()) {
    return Invalid(field, std::string(st.message()));
  }
  return sensor;
}

}  // namespace

void ToProto(const core::Scan& scan, int64_t sequence, v1::Scan* out) {
  ToProto(scan.stamp_s(), out->mutable_stamp());
  ToProto(scan.sensor(), out->mutable_sensor());
  out->mutable_ranges_m()->Assign(scan.ranges_m().begin(), scan.ranges_m().end());
  out->mutable_angles_rad()->Assign(scan.angles_rad().begin(), scan.angles_rad().end());
  out->clear_amplitudes();
  for (uint8_t a : scan.amplitudes()) out->add_amplitudes(a);
  out->set_sequence(sequence);
}

absl::StatusOr<core::Scan> ScanFromProto(const v1::Scan& scan, const std::string& field) {
  if (!scan.has_sensor()) return Invalid(field + ".sensor", "required");
  absl::StatusOr<core::SensorInfo> sensor = SensorFromProto(scan.sensor(), field + ".sensor");
  if (!sensor.ok()) return sensor.status();
  if (scan.ranges_m_size() == 0) return Invalid(field + ".ranges_m", "empty scan");
  if (scan.ranges_m_size() > core::kMaxScanSamples) {
    return Invalid(field + ".ranges_m",
                   absl::StrCat("more than ", core::kMaxScanSamples, " samples"));
  }
  if (scan.angles_rad_size() != scan.ranges_m_size()) {
    return Invalid(field + ".angles_rad", "must have one angle per range");
  }
  if (scan.amplitudes_size() != 0 && scan.amplitudes_size() != scan.ranges_m_size()) {
    return Invalid(field + ".amplitudes", "must be empty or one per range");
  }
  std::vector<uint8_t> amplitudes;
  amplitudes.reserve(scan.amplitudes_size());
  for (uint32_t a : scan.amplitudes()) {
    if (a > 255) return Invalid(field + ".amplitudes", "values must be in [0, 255]");
    amplitudes.push_back(static_cast<uint8_t>(a));
  }
  absl::StatusOr<double> stamp = StampFromProto(scan.stamp(), field + ".stamp");
  if (!stamp.ok()) return stamp.status();
  absl::StatusOr<core::Scan> out = core::Scan::Create(
      *sensor, std::vector<double>(scan.ranges_m().begin(), scan.ranges_m().end()),
      std::vector<double>(scan.angles_rad().begin(), scan.angles_rad().end()),
      std::move(amplitudes), *stamp);
  if (!out.ok()) return Invalid(field, std::string(out.status().message()));
  return out;
}

void ToProto(const core::SegmentScan& scan, v1::SegmentScan* out) {
  ToProto(scan.stamp_s, out->mutable_stamp());
  ToProto(scan.sensor, out->mutable_sensor());
  out->set_cyclic(scan.cyclic);
  out->clear_segments();
  for (const core::LineSegment& s : scan.segments) {
    v1::LineSegment* p = out->add_segments();
    p->set_a_m(s.a_m);
    p->set_alpha_rad(s.alpha_rad);
    p->set_rho_s_rad(s.rho_s_rad);
    p->set_rho_e_rad(s.rho_e_rad);
    p->set_num_points(s.num_points);
    p->set_mean_x_m(s.mean.x());
    p->set_mean_y_m(s.mean.y());
    for (int i = 0; i < 4; ++i) p->add_covariance(s.covariance(i / 2, i % 2));
    p->set_lambda1(s.lambda1);
    p->set_lambda2(s.lambda2);
    p->set_start_x_m(s.start_point.x());
    p->set_start_y_m(s.start_point.y());
    p->set_end_x_m(s.end_point.x());
    p->set_end_y_m(s.end_point.y());
    p->set_first_index(s.first_index);
    p->set_last_index(s.last_index);
  }
  out->clear_corners();
  for (const core::Corner& c : scan.corners) {
    v1::Corner* p = out->add_corners();
    p->set_first_segment(c.first_segment);
    p->set_second_segment(c.second_segment);
    p->set_alpha_first_rad(c.alpha_first_rad);
    p->set_alpha_second_rad(c.alpha_second_rad);
    p->set_r_m(c.r_m);
    p->set_rho_rad(c.rho_rad);
    p->set_x_m(c.point.x());
    p->set_y_m(c.point.y());
  }
}

absl::StatusOr<core::SegmentScan> SegmentScanFromProto(const v1::SegmentScan& scan,
                                                       const std::string& field) {
  core::SegmentScan out;
  if (!scan.has_sensor()) return Invalid(field + ".sensor", "required");
  absl::StatusOr<core::SensorInfo> sensor = SensorFromProto(scan.sensor(), field + ".sensor");
  if (!sensor.ok()) return sensor.status();
  out.sensor = *sensor;
  out.cyclic = scan.cyclic();
  absl::StatusOr<double> stamp = StampFromProto(scan.stamp(), field + ".stamp");
  if (!stamp.ok()) return stamp.status();
  out.stamp_s = *stamp;
  if (scan.segments_size() > core::kMaxScanSamples) {
    return Invalid(field + ".segments", "too many segments");
  }
  double previous_rho_s = -INFINITY;
  for (int i = 0; i < scan.segments_size(); ++i) {
    const v1::LineSegment& p = scan.segments(i);
    const std::string name = absl::StrCat(field, ".segments[", i, "]");
    if (!AllFinite({p.a_m(), p.alpha_rad(), p.rho_s_rad(), p.rho_e_rad(), p.mean_x_m(),
                    p.mean_y_m(), p.lambda1(), p.lambda2(), p.start_x_m(), p.start_y_m(),
                    p.end_x_m(), p.end_y_m()})) {
      return Invalid(name, "values must be finite");
    }
    if (p.num_points() < 2) return Invalid(name + ".num_points", "must be >= 2");
    if (p.a_m() < 0.0) return Invalid(name + ".a_m", "must be >= 0");
    if (p.alpha_rad() < -M_PI || p.alpha_rad() >= M_PI) {
      return Invalid(name + ".alpha_rad", "must be in [-pi, pi)");
    }
    if (p.rho_e_rad() < p.rho_s_rad()) {
      return Invalid(name + ".rho_e_rad", "must be >= rho_s_rad");
    }
    if (p.rho_s_rad() < previous_rho_s) {
      return Invalid(name + ".rho_s_rad", "segments must be sorted by rho_s_rad");
    }
    previous_rho_s = p.rho_s_rad();
    if (!(p.lambda1() >= p.lambda2() && p.lambda2() >= 0.0)) {
      return Invalid(name, "needs lambda1 >= lambda2 >= 0");
    }
    if (p.covariance_size() != 4) return Invalid(name + ".covariance", "needs 4 values");
    core::LineSegment s;
    s.a_m = p.a_m();
    s.alpha_rad = p.alpha_rad();
    s.rho_s_rad = p.rho_s_rad();
    s.rho_e_rad = p.rho_e_rad();
    s.num_points = p.num_points();
    s.mean = Eigen::Vector2d(p.mean_x_m(), p.mean_y_m());
    for (int k = 0; k < 4; ++k) {
      if (!std::isfinite(p.covariance(k))) {
        return Invalid(name + ".covariance", "values must be finite");
      }
      s.covariance(k / 2, k % 2) = p.covariance(k);
    }
    s.lambda1 = p.lambda1();
    s.lambda2 = p.lambda2();
    // (4.10): the normal points away from the sensor, the direction counter-clockwise.
    s.v2 = Eigen::Vector2d(std::cos(s.alpha_rad), std::sin(s.alpha_rad));
    s.v1 = Eigen::Vector2d(-s.v2.y(), s.v2.x());
    s.start_point = Eigen::Vector2d(p.start_x_m(), p.start_y_m());
    s.end_point = Eigen::Vector2d(p.end_x_m(), p.end_y_m());
    s.first_index = p.first_index();
    s.last_index = p.last_index();
    out.segments.push_back(s);
  }
  for (int i = 0; i < scan.corners_size(); ++i) {
    const v1::Corner& p = scan.corners(i);
    const std::string name = absl::StrCat(field, ".corners[", i, "]");
    if (p.first_segment() < 0 || p.first_segment() >= out.size() || p.second_segment() < 0 ||
        p.second_segment() >= out.size()) {
      return Invalid(name, "segment index out of range");
    }
    if (!AllFinite({p.alpha_first_rad(), p.alpha_second_rad(), p.r_m(), p.rho_rad(), p.x_m(),
                    p.y_m()})) {
      return Invalid(name, "values must be finite");
    }
    core::Corner c;
    c.first_segment = p.first_segment();
    c.second_segment = p.second_segment();
    c.alpha_first_rad = p.alpha_first_rad();
    c.alpha_second_rad = p.alpha_second_rad();
    c.r_m = p.r_m();
    c.rho_rad = p.rho_rad();
    c.point = Eigen::Vector2d(p.x_m(), p.y_m());
    out.corners.push_back(c);
  }
  // Bounded values (a_m = 1e300 gave an infinite covariance), sample indices and work.
  if (absl::Status st = core::Validate(out); !st.ok()) {
    return Invalid(field, std::string(st.message()));
  }
  return out;
}

void ToProto(const PoseRecord& record, v1::PoseUpdate* out) {
  const core::PoseEstimate& e = record.estimate;
  out->set_scan_sequence(record.scan_sequence);
  ToProto(record.scan_stamp_s, out->mutable_scan_stamp());
  out->set_status(ToProto(e.status));
  ToProto(e.pose, out->mutable_pose());
  ToProto(e.covariance, out->mutable_covariance());
  out->set_well_determined_direction_x(record.well_determined_direction.x());
  out->set_well_determined_direction_y(record.well_determined_direction.y());
  out->set_well_determined_sigma_m(record.well_determined_sigma_m);
  out->set_frame(e.frame);
  out->set_node(e.node);
  out->set_q(e.q);
  out->set_ambiguous(e.ambiguous);
  const int64_t latency_ns = absl::ToInt64Nanoseconds(record.latency);
  out->mutable_latency()->set_seconds(latency_ns / 1000000000);
  out->mutable_latency()->set_nanos(static_cast<int32_t>(latency_ns % 1000000000));
  out->set_epoch(record.epoch);
  out->set_mode(ToProto(record.mode));
  if (record.arrival != absl::UnixEpoch()) {
    ToProto(absl::ToDoubleSeconds(record.arrival - absl::UnixEpoch()), out->mutable_arrival());
  }
  if (record.odometry.has_value()) {
    ToProto(*record.odometry, out->mutable_odometry());
  }
  if (record.truth.has_value()) {
    ToProto(*record.truth, out->mutable_truth());
  }
  out->clear_alternatives();
  for (const core::PoseHypothesis& h : e.alternatives) ToProto(h, out->add_alternatives());
}

void ToProto(const core::PoseHypothesis& h, v1::Hypothesis* out) {
  out->set_node(h.node);
  out->set_frame(h.frame);
  ToProto(h.pose, out->mutable_pose());
  ToProto(h.covariance, out->mutable_covariance());
  out->set_status(ToProto(h.status));
  out->set_q(h.q);
  out->set_similarity(h.similarity);
}

void ToProto(const storage::MapInfo& info, v1::MapInfo* out) {
  out->set_name(info.name);
  out->set_id(info.id);
  ToProto(info.created_unix_s, out->mutable_created());
  out->set_num_frames(info.num_frames);
  out->set_num_nodes(info.num_nodes);
  out->set_num_edges(info.num_edges);
  GlobalPosesToProto(info, out);
}

void ToProto(const core::Node& node, bool include_scan, v1::Node* out) {
  out->set_id(node.id);
  out->set_frame(node.frame);
  ToProto(node.pose, out->mutable_pose());
  ToProto(node.covariance, out->mutable_covariance());
  ToProto(node.stamp_s, out->mutable_stamp());
  out->set_num_segments(node.scan.size());
  if (include_scan) {
    ToProto(node.scan, out->mutable_segments());
    if (node.raw_scan.has_value()) ToProto(*node.raw_scan, 0, out->mutable_raw_scan());
  }
}

void ToProto(const core::Edge& edge, v1::Edge* out) {
  out->set_from(edge.from);
  out->set_to(edge.to);
  const core::EdgeAttributes& a = edge.attributes;
  out->set_kind(static_cast<v1::EdgeKind>(static_cast<int>(a.kind)));
  for (const Eigen::Vector2d& w : a.waypoints) {
    v1::Point2D* p = out->add_waypoints();
    p->set_x_m(w.x());
    p->set_y_m(w.y());
  }
  out->set_bearing_rad(a.bearing_rad);
  out->set_directive(static_cast<v1::TopologicalDirective>(static_cast<int>(a.directive)));
  out->set_has_length(a.length_m.has_value());
  out->set_length_m(a.length_m.value_or(0.0));
  if (a.measured.has_value()) {
    ToProto(a.measured->T_from_to, out->mutable_measured());
    ToProto(a.measured->covariance, out->mutable_measured_covariance());
  }
}

absl::StatusOr<core::Edge> EdgeFromProto(const v1::Edge& edge, const std::string& field) {
  core::Edge out;
  out.from = edge.from();
  out.to = edge.to();
  if (edge.kind() < v1::EDGE_KIND_DIRECT || edge.kind() > v1::EDGE_KIND_TOPOLOGICAL) {
    return Invalid(field + ".kind", "unknown edge kind");
  }
  if (edge.directive() < v1::DIRECTIVE_NONE || edge.directive() > v1::DIRECTIVE_GO_STRAIGHT) {
    return Invalid(field + ".directive", "unknown directive");
  }
  core::EdgeAttributes& a = out.attributes;
  a.kind = static_cast<core::EdgeKind>(static_cast<int>(edge.kind()));
  for (const v1::Point2D& p : edge.waypoints()) {
    if (!AllWithin({p.x_m(), p.y_m()}, core::kMaxCoordinateM)) {
      return Invalid(field + ".waypoints",
                     absl::StrFormat("must be finite with magnitude <= %g", core::kMaxCoordinateM));
    }
    a.waypoints.emplace_back(p.x_m(), p.y_m());
  }
  a.bearing_rad = edge.bearing_rad();
  a.directive = static_cast<core::TopologicalDirective>(static_cast<int>(edge.directive()));
  if (edge.has_length()) a.length_m = edge.length_m();
  if (edge.has_measured() != edge.has_measured_covariance()) {
    return Invalid(field + ".measured", "needs both the displacement and its covariance");
  }
  if (edge.has_measured()) {
    absl::StatusOr<core::Pose2> pose = PoseFromProto(edge.measured(), field + ".measured");
    if (!pose.ok()) return pose.status();
    absl::StatusOr<Eigen::Matrix3d> covariance =
        CovarianceFromProto(edge.measured_covariance(), field + ".measured_covariance");
    if (!covariance.ok()) return covariance.status();
    a.measured = core::MeasuredDisplacement{*pose, *covariance};
  }
  if (absl::Status st = core::Validate(a); !st.ok()) {
    return Invalid(field, std::string(st.message()));
  }
  return out;
}

void ToProto(const core::Route& route, v1::Route* out) {
  for (core::NodeId n : route.nodes) out->add_nodes(n);
  for (const core::RouteStep& step : route.steps) {
    v1::RouteStep* p = out->add_steps();
    ToProto(step.edge, p->mutable_edge());
    p->set_reversed(step.reversed);
    p->set_length_m(step.length_m);
  }
  out->set_length_m(route.length_m);
}

void ToProto(const core::GraphMap& map, v1::MapArchive* out) {
  for (core::FrameId id : map.FrameIds()) {
    v1::Frame* f = out->add_frames();
    f->set_id(id);
    f->set_label(map.FindFrame(id)->label);
  }
  for (core::NodeId id : map.NodeIds()) ToProto(*map.FindNode(id), true, out->add_nodes());
  for (const core::Edge& e : map.Edges()) ToProto(e, out->add_edges());
}

namespace {

constexpr char kTrailerMagic[] = "PLMAPEND";
constexpr size_t kTrailerMagicBytes = 8;
// The trailer without its own checksum.
constexpr size_t kTrailerCoveredBytes = kMapArchiveTrailerBytes - 4;

uint32_t Crc32Of(std::string_view bytes) {
  return storage::Crc32({reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()});
}

void PutLittleEndian(uint64_t value, int bytes, std::string* out) {
  for (int i = 0; i < bytes; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xFFu));
}

uint64_t GetLittleEndian(std::string_view bytes, size_t offset, int n) {
  uint64_t value = 0;
  for (int i = 0; i < n; ++i) {
    value |= static_cast<uint64_t>(static_cast<uint8_t>(bytes[offset + i])) << (8 * i);
  }
  return value;
}

absl::Status Lost(const std::string& what) {
  return absl::DataLossError(absl::StrCat("map archive: ", what));
}

}  // namespace

absl::StatusOr<std::string> EncodeMapArchive(const v1::MapArchive& archive) {
  std::string blob;
  if (!archive.SerializeToString(&blob)) {
    return absl::InvalidArgumentError("map archive: cannot be serialized");
  }
  const size_t archive_bytes = blob.size();
  const uint32_t archive_crc = Crc32Of(blob);
  std::string trailer(kTrailerMagic, kTrailerMagicBytes);
  PutLittleEndian(kMapArchiveVersion, 4, &trailer);
  PutLittleEndian(archive_crc, 4, &trailer);
  PutLittleEndian(archive_bytes, 8, &trailer);
  PutLittleEndian(static_cast<uint64_t>(archive.frames_size()), 8, &trailer);
  PutLittleEndian(static_cast<uint64_t>(archive.nodes_size()), 8, &trailer);
  PutLittleEndian(static_cast<uint64_t>(archive.edges_size()), 8, &trailer);
  PutLittleEndian(Crc32Of(trailer), 4, &trailer);
  blob += trailer;
  return blob;
}

absl::StatusOr<v1::MapArchive> DecodeMapArchive(std::string_view blob) {
  if (blob.size() < kMapArchiveTrailerBytes) {
    return Lost(absl::StrCat(blob.size(), " bytes, shorter than its ", kMapArchiveTrailerBytes,
                             "-byte trailer (cut, empty, or not a version ", kMapArchiveVersion,
                             " archive)"));
  }
  const std::string_view trailer = blob.substr(blob.size() - kMapArchiveTrailerBytes);
  const std::string_view body = blob.substr(0, blob.size() - kMapArchiveTrailerBytes);
  if (trailer.substr(0, kTrailerMagicBytes) != std::string_view(kTrailerMagic, kTrailerMagicBytes)) {
    return Lost(absl::StrCat("no trailer at the end (cut, extended, or not a version ",
                             kMapArchiveVersion, " archive)"));
  }
  if (Crc32Of(trailer.substr(0, kTrailerCoveredBytes)) !=
      GetLittleEndian(trailer, kTrailerCoveredBytes, 4)) {
    return Lost("trailer checksum mismatch");
  }
  const uint64_t version = GetLittleEndian(trailer, 8, 4);
  const uint64_t archive_crc = GetLittleEndian(trailer, 12, 4);
  const uint64_t archive_bytes = GetLittleEndian(trailer, 16, 8);
  const uint64_t frames = GetLittleEndian(trailer, 24, 8);
  const uint64_t nodes = GetLittleEndian(trailer, 32, 8);
  const uint64_t edges = GetLittleEndian(trailer, 40, 8);
  if (version != kMapArchiveVersion) {
    return Lost(absl::StrCat("the trailer says format version ", version, ", the header ",
                             kMapArchiveVersion));
  }
  if (archive_bytes != body.size()) {
    return Lost(absl::StrCat("the trailer counts ", archive_bytes, " bytes of map, found ",
                             body.size(), " (cut or extended)"));
  }
  if (Crc32Of(body) != archive_crc) return Lost("checksum mismatch (the map bytes were changed)");
  v1::MapArchive archive;
  if (!archive.ParseFromArray(body.data(), static_cast<int>(body.size()))) {
    return Lost("the map bytes do not parse although their checksum matches");
  }
  const uint64_t got[] = {static_cast<uint64_t>(archive.frames_size()),
                          static_cast<uint64_t>(archive.nodes_size()),
                          static_cast<uint64_t>(archive.edges_size())};
  if (got[0] != frames || got[1] != nodes || got[2] != edges) {
    return Lost(absl::StrCat("the trailer counts ", frames, " frames, ", nodes, " nodes and ",
                             edges, " edges, the map has ", got[0], ", ", got[1], " and ",
                             got[2]));
  }
  return archive;
}

absl::StatusOr<core::GraphMap> MapFromProto(const v1::MapArchive& archive) {
  core::GraphMap map;
  for (int i = 0; i < archive.frames_size(); ++i) {
    const v1::Frame& f = archive.frames(i);
    core::Frame frame;
    frame.id = f.id();
    frame.label = f.label();
    if (frame.id < 0) return Invalid(absl::StrCat("frames[", i, "].id"), "must be >= 0");
    if (absl::StatusOr<core::FrameId> s = map.AddFrame(frame); !s.ok()) {
      return Invalid(absl::StrCat("frames[", i, "]"), std::string(s.status().message()));
    }
  }
  for (int i = 0; i < archive.nodes_size(); ++i) {
    const v1::Node& p = archive.nodes(i);
    const std::string name = absl::StrCat("nodes[", i, "]");
    if (p.id() < 0) return Invalid(name + ".id", "must be >= 0");
    core::Node node;
    node.id = p.id();
    node.frame = p.frame();
    absl::StatusOr<core::Pose2> pose = PoseFromProto(p.pose(), name + ".pose");
    if (!pose.ok()) return pose.status();
    node.pose = *pose;
    absl::StatusOr<Eigen::Matrix3d> cov = CovarianceFromProto(p.covariance(), name + ".covariance");
    if (!cov.ok()) return cov.status();
    node.covariance = *cov;
    absl::StatusOr<double> stamp = StampFromProto(p.stamp(), name + ".stamp");
    if (!stamp.ok()) return stamp.status();
    node.stamp_s = *stamp;
    absl::StatusOr<core::SegmentScan> scan = SegmentScanFromProto(p.segments(), name + ".segments");
    if (!scan.ok()) return scan.status();
    node.scan = std::move(*scan);
    if (p.has_raw_scan()) {
      absl::StatusOr<core::Scan> raw = ScanFromProto(p.raw_scan(), name + ".raw_scan");
      if (!raw.ok()) return raw.status();
      node.raw_scan = std::move(*raw);
    }
    if (absl::StatusOr<core::NodeId> s = map.AddNode(std::move(node)); !s.ok()) {
      return Invalid(name, std::string(s.status().message()));
    }
  }
  for (int i = 0; i < archive.edges_size(); ++i) {
    const std::string name = absl::StrCat("edges[", i, "]");
    absl::StatusOr<core::Edge> edge = EdgeFromProto(archive.edges(i), name);
    if (!edge.ok()) return edge.status();
    if (absl::Status s = map.AddEdge(*edge); !s.ok()) {
      return Invalid(name, std::string(s.message()));
    }
  }
  return map;
}

void ToProto(const ScannerState& state, v1::ScannerInfo* out) {
  out->set_model(state.info.model);
  out->set_source(state.info.source);
  out->set_field_of_view_rad(state.info.field_of_view_rad);
  out->set_samples_per_revolution(state.info.samples_per_revolution);
  out->set_health(hw::HealthStateName(state.health.state));
  out->set_reason(state.health.reason);
  v1::ScannerConfig* c = out->mutable_config();
  c->set_sampling_rate_hz(state.config.sampling_rate_hz);
  c->set_mirror_speed_rpm(state.config.mirror_speed_rpm);
  c->set_max_range_m(state.config.max_range_m);
  c->set_laser_on(state.config.laser_on);
}

v1::JobState ToProto(storage::JobState state) {
  switch (state) {
    case storage::JobState::kQueued:
      return v1::JOB_STATE_QUEUED;
    case storage::JobState::kRunning:
      return v1::JOB_STATE_RUNNING;
    case storage::JobState::kDone:
      return v1::JOB_STATE_DONE;
    case storage::JobState::kFailed:
      return v1::JOB_STATE_FAILED;
    case storage::JobState::kCancelled:
      return v1::JOB_STATE_CANCELLED;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

void ToProto(const storage::JobInfo& job, v1::Job* out) {
  out->set_id(job.id);
  out->set_state(ToProto(job.state));
  out->mutable_header()->set_mode(ToProto(job.spec.mode));
  out->mutable_header()->set_map_name(job.spec.map_name);
  out->mutable_header()->set_use_odometry(job.spec.use_odometry);
  out->set_scans_total(job.scans_total);
  out->set_scans_done(job.scans_done);
  out->set_complete(job.complete);
  out->set_partial(job.partial);
  out->set_lost(job.lost);
  out->set_predicted(job.predicted);
  out->set_ambiguous(job.ambiguous);
  ToProto(job.created_unix_s, out->mutable_created());
  if (job.finished_unix_s.has_value()) ToProto(*job.finished_unix_s, out->mutable_finished());
  out->set_cancel_requested(job.cancel_requested);
  out->set_error(job.error);
}

void ToProto(const storage::JobResult& result, core::EngineMode mode, v1::PoseUpdate* out) {
  out->set_scan_sequence(result.seq);
  ToProto(result.stamp_s, out->mutable_scan_stamp());
  out->set_status(ToProto(result.status));
  ToProto(result.pose, out->mutable_pose());
  ToProto(result.covariance, out->mutable_covariance());
  if (result.status == core::PoseStatus::kPartial) {
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eigen(
        result.covariance.topLeftCorner<2, 2>());
    out->set_well_determined_direction_x(eigen.eigenvectors()(0, 0));
    out->set_well_determined_direction_y(eigen.eigenvectors()(1, 0));
    out->set_well_determined_sigma_m(std::sqrt(std::max(0.0, eigen.eigenvalues()(0))));
  }
  out->set_frame(result.frame);
  out->set_node(result.node);
  out->set_q(result.q);
  out->set_ambiguous(result.ambiguous);
  out->set_mode(ToProto(mode));
}

void ToProto(const storage::GlobalPose& global, bool stale, v1::Node* out) {
  ToProto(global.pose, out->mutable_global_pose());
  out->set_component(global.component);
  out->set_global_pose_stale(stale);
}

void GlobalPosesToProto(const storage::MapInfo& info, v1::MapInfo* out) {
  out->set_revision(info.revision);
  out->set_has_global_poses(info.has_global_poses());
  out->set_global_revision(info.global_revision.value_or(0));
  out->set_global_poses_stale(info.global_poses_stale());
  out->set_num_components(info.num_components);
}

void GlobalPosesToProto(const storage::StoredMap& map, v1::MapArchive* out) {
  if (!map.global.has_value() || map.global_stale()) return;
  for (v1::Node& node : *out->mutable_nodes()) {
    auto it = map.global->nodes.find(node.id());
    if (it != map.global->nodes.end()) ToProto(it->second, false, &node);
  }
}

absl::StatusOr<std::optional<storage::GlobalPoses>> GlobalPosesFromProto(
    const v1::MapArchive& archive) {
  storage::GlobalPoses poses;
  int with = 0;
  for (int i = 0; i < archive.nodes_size(); ++i) {
    with += archive.nodes(i).has_global_pose() ? 1 : 0;
  }
  if (with == 0) return std::optional<storage::GlobalPoses>();
  for (int i = 0; i < archive.nodes_size(); ++i) {
    const v1::Node& p = archive.nodes(i);
    const std::string name = absl::StrCat("nodes[", i, "]");
    if (!p.has_global_pose()) {
      return Invalid(name + ".global_pose",
                     absl::StrCat("absent while ", with, " of ", archive.nodes_size(),
                                  " nodes have one (all or none)"));
    }
    absl::StatusOr<core::Pose2> pose = PoseFromProto(p.global_pose(), name + ".global_pose");
    if (!pose.ok()) return pose.status();
    if (p.component() < 0) return Invalid(name + ".component", "must be >= 0");
    poses.nodes[p.id()] = storage::GlobalPose{*pose, p.component()};
  }
  return std::optional<storage::GlobalPoses>(std::move(poses));
}

}  // namespace panoloc::server

#ifndef PANOLOC_SERVER_CONVERSIONS_H_
#define PANOLOC_SERVER_CONVERSIONS_H_

#include <string>

#include <grpcpp/support/status.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/scan.h"
#include "panoloc/v1/batch.pb.h"
#include "panoloc/v1/localization.pb.h"
#include "panoloc/v1/map.pb.h"
#include "panoloc/v1/scanner.pb.h"
#include "panoloc/v1/types.pb.h"
#include "server/backend.h"
#include "storage/job_store.h"
#include "storage/map_store.h"

// The one place that converts between the wire types (panoloc.v1) and core, and between
// absl::Status and grpc::Status. Conversions from the wire validate everything a client can get
// wrong and return InvalidArgument naming the field (`field` is the path of the message, e.g.
// "scan"), so nothing a client sends reaches a core CHECK.

namespace panoloc::server {

// The only absl::Status -> grpc::Status conversion (codes map one to one).
grpc::Status ToGrpcStatus(const absl::Status& status);

void ToProto(double stamp_s, google::protobuf::Timestamp* out);
double SecondsFromProto(const google::protobuf::Timestamp& stamp);

panoloc::v1::Mode ToProto(core::EngineMode mode);
// InvalidArgument naming `field` for MODE_UNSPECIFIED and unknown values.
absl::StatusOr<core::EngineMode> ModeFromProto(int mode, const std::string& field);
panoloc::v1::PoseStatus ToProto(core::PoseStatus status);
// The inverse of ToProto(core::PoseStatus); InvalidArgument naming `field` for
// POSE_STATUS_UNSPECIFIED and unknown values.
absl::StatusOr<core::PoseStatus> PoseStatusFromProto(int status, const std::string& field);
panoloc::v1::PoseStatus ToProto(core::LocalizationStatus status);

void ToProto(const Eigen::Matrix3d& covariance, panoloc::v1::Covariance3* out);
// 9 finite values forming a symmetric matrix with a non-negative diagonal.
absl::StatusOr<Eigen::Matrix3d> CovarianceFromProto(const panoloc::v1::Covariance3& covariance,
                                                    const std::string& field);
void ToProto(const core::Pose2& pose, panoloc::v1::Pose2D* out);
absl::StatusOr<core::Pose2> PoseFromProto(const panoloc::v1::Pose2D& pose,
                                          const std::string& field);

void ToProto(const core::SensorInfo& sensor, panoloc::v1::SensorInfo* out);
void ToProto(const core::Scan& scan, int64_t sequence, panoloc::v1::Scan* out);
absl::StatusOr<core::Scan> ScanFromProto(const panoloc::v1::Scan& scan, const std::string& field);
void ToProto(const core::SegmentScan& scan, panoloc::v1::SegmentScan* out);
absl::StatusOr<core::SegmentScan> SegmentScanFromProto(const panoloc::v1::SegmentScan& scan,
                                                       const std::string& field);

// Every field of the record, with the estimate's alternatives as PoseUpdate.alternatives.
void ToProto(const PoseRecord& record, panoloc::v1::PoseUpdate* out);
void ToProto(const core::PoseHypothesis& hypothesis, panoloc::v1::Hypothesis* out);

void ToProto(const storage::MapInfo& info, panoloc::v1::MapInfo* out);
void ToProto(const core::Node& node, bool include_scan, panoloc::v1::Node* out);
void ToProto(const core::Edge& edge, panoloc::v1::Edge* out);
absl::StatusOr<core::Edge> EdgeFromProto(const panoloc::v1::Edge& edge, const std::string& field);
void ToProto(const core::Route& route, panoloc::v1::Route* out);

// Format version 1 of ExportMap / ImportMap.
inline constexpr uint32_t kMapArchiveVersion = 1;
void ToProto(const core::GraphMap& map, panoloc::v1::MapArchive* out);
// InvalidArgument naming the offending element for anything that does not form a valid map.
absl::StatusOr<core::GraphMap> MapFromProto(const panoloc::v1::MapArchive& archive);

void ToProto(const ScannerState& state, panoloc::v1::ScannerInfo* out);

panoloc::v1::JobState ToProto(storage::JobState state);
void ToProto(const storage::JobInfo& job, panoloc::v1::Job* out);
// One batch result as the pose record of its scan; for PARTIAL the well-determined direction is
// the minor axis of the translational covariance.
void ToProto(const storage::JobResult& result, core::EngineMode mode, panoloc::v1::PoseUpdate* out);

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_CONVERSIONS_H_

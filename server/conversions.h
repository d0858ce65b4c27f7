#ifndef PANOLOC_SERVER_CONVERSIONS_H_
#define PANOLOC_SERVER_CONVERSIONS_H_

#include <optional>
#include <string>
#include <string_view>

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

// google.protobuf.Timestamp's range: 0001-01-01T00:00:00Z to 9999-12-31T23:59:59.999999999Z.
inline constexpr int64_t kMinTimestampSeconds = -62135596800;
inline constexpr int64_t kMaxTimestampSeconds = 253402300799;

// Total: a stamp outside the Timestamp range (or not finite) is clamped to it (0 for NaN), never
// cast out of range. Inputs are checked with ValidateStamp before they get this far.
void ToProto(double stamp_s, google::protobuf::Timestamp* out);
// Unchecked (for outputs of this server); requests go through StampFromProto.
double SecondsFromProto(const google::protobuf::Timestamp& stamp);
// InvalidArgument naming `field` unless seconds are in [kMinTimestampSeconds,
// kMaxTimestampSeconds] and nanos in [0, 1e9).
absl::StatusOr<double> StampFromProto(const google::protobuf::Timestamp& stamp,
                                      const std::string& field);
// InvalidArgument naming `field` unless `stamp_s` is finite and within the Timestamp range, so
// that it can be sent back (stamps of uploaded CARMEN logs).
absl::Status ValidateStamp(double stamp_s, const std::string& field);

panoloc::v1::Mode ToProto(core::EngineMode mode);
// InvalidArgument naming `field` for MODE_UNSPECIFIED and unknown values.
absl::StatusOr<core::EngineMode> ModeFromProto(int mode, const std::string& field);
panoloc::v1::PoseStatus ToProto(core::PoseStatus status);
// The inverse of ToProto(core::PoseStatus); InvalidArgument naming `field` for
// POSE_STATUS_UNSPECIFIED and unknown values.
absl::StatusOr<core::PoseStatus> PoseStatusFromProto(int status, const std::string& field);
panoloc::v1::PoseStatus ToProto(core::LocalizationStatus status);

void ToProto(const Eigen::Matrix3d& covariance, panoloc::v1::Covariance3* out);
// 9 finite values within core::kMaxCoordinateM^2 forming a symmetric matrix with a
// non-negative diagonal.
absl::StatusOr<Eigen::Matrix3d> CovarianceFromProto(const panoloc::v1::Covariance3& covariance,
                                                    const std::string& field);
void ToProto(const core::Pose2& pose, panoloc::v1::Pose2D* out);
// x_m and y_m finite within core::kMaxCoordinateM, theta_rad finite.
absl::StatusOr<core::Pose2> PoseFromProto(const panoloc::v1::Pose2D& pose,
                                          const std::string& field);
// The same bounds for a pose that did not come from the wire (a CARMEN log's odometry).
absl::Status ValidatePose(const core::Pose2& pose, const std::string& field);

void ToProto(const core::SensorInfo& sensor, panoloc::v1::SensorInfo* out);
void ToProto(const core::Scan& scan, int64_t sequence, panoloc::v1::Scan* out);
// The sensor must pass core::Validate(SensorInfo) (resolution, field of view, ranges bounded),
// the stamp StampFromProto.
absl::StatusOr<core::Scan> ScanFromProto(const panoloc::v1::Scan& scan, const std::string& field);
void ToProto(const core::SegmentScan& scan, panoloc::v1::SegmentScan* out);
// The wire invariants of LineSegment (a_m >= 0, alpha in [-pi, pi), sorted, ...) and then
// core::Validate(SegmentScan) (bounded values, indices and work).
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

// Format version 2 of ExportMap / ImportMap: the blob (MapChunk.data concatenated) is the
// serialized MapArchive followed by a trailer of kMapArchiveTrailerBytes, little-endian:
//   "PLMAPEND" (8 bytes), u32 format version (2), u32 CRC-32 of the archive bytes,
//   u64 archive bytes, u64 frames, u64 nodes, u64 edges, u32 CRC-32 of the 48 trailer bytes before.
// Version 1 (the bare MapArchive) had no checksum: a flipped byte or a cut at a message boundary
// still parsed as a map, so it is refused (kMapArchiveVersionUnverified).
inline constexpr uint32_t kMapArchiveVersion = 2;
inline constexpr uint32_t kMapArchiveVersionUnverified = 1;
inline constexpr size_t kMapArchiveTrailerBytes = 52;
void ToProto(const core::GraphMap& map, panoloc::v1::MapArchive* out);
// The archive, serialized, with its trailer. InvalidArgument if it cannot be serialized.
absl::StatusOr<std::string> EncodeMapArchive(const panoloc::v1::MapArchive& archive);
// The archive of a blob that verifies: DataLoss naming what does not (shorter than the trailer,
// no trailer, a checksum, the byte count or a count that does not match, unparseable), for
// anything cut, extended or changed.
absl::StatusOr<panoloc::v1::MapArchive> DecodeMapArchive(std::string_view blob);
// InvalidArgument naming the offending element for anything that does not form a valid map.
absl::StatusOr<core::GraphMap> MapFromProto(const panoloc::v1::MapArchive& archive);

// Global poses (OptimizeMap, schema version 5). A node's global pose, component and whether
// the map changed since they were computed.
void ToProto(const storage::GlobalPose& global, bool stale, panoloc::v1::Node* out);
// Revision, global poses and components of a map.
void GlobalPosesToProto(const storage::MapInfo& info, panoloc::v1::MapInfo* out);
// The global poses of an archive's nodes into it (fresh ones only: a stale set is not
// exported, the imported map would take it as current).
void GlobalPosesToProto(const storage::StoredMap& map, panoloc::v1::MapArchive* out);
// The global poses an archive's nodes carry: absent when none does; InvalidArgument naming the
// node when only some do (a half-optimised map), for a pose out of bounds (PoseFromProto) or a
// negative component. The revision is left 0 (SaveMap stores them for the new map's revision).
absl::StatusOr<std::optional<storage::GlobalPoses>> GlobalPosesFromProto(
    const panoloc::v1::MapArchive& archive);

void ToProto(const ScannerState& state, panoloc::v1::ScannerInfo* out);

panoloc::v1::JobState ToProto(storage::JobState state);
void ToProto(const storage::JobInfo& job, panoloc::v1::Job* out);
// One batch result as the pose record of its scan; for PARTIAL the well-determined direction is
// the minor axis of the translational covariance.
void ToProto(const storage::JobResult& result, core::EngineMode mode, panoloc::v1::PoseUpdate* out);

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_CONVERSIONS_H_

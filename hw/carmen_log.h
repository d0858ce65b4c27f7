#ifndef PANOLOC_HW_CARMEN_LOG_H_
#define PANOLOC_HW_CARMEN_LOG_H_

#include <cstdint>
#include <map>
#include <numbers>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose2.h"
#include "core/scan.h"

// Reading and writing recorded laser logs in the CARMEN text format (one message a line, fields
// separated by spaces), as used by the Radish data sets in /work/shared/data/radish.

namespace panoloc::hw {

// The message type of a laser line. On-disk names in the comments; values are never renumbered.
enum class LaserKind : int {
  kFlaser = 0,       // "FLASER": old front laser, ranges and two poses, no geometry.
  kRlaser = 1,       // "RLASER": old rear laser, same layout as FLASER.
  kRobotLaser1 = 2,  // "ROBOTLASER1": geometry, remissions, poses and robot state.
  kRobotLaser2 = 3,  // "ROBOTLASER2".
  kRawLaser1 = 4,    // "RAWLASER1": geometry and remissions, no poses.
  kRawLaser2 = 5,    // "RAWLASER2".
  kRawLaser3 = 6,    // "RAWLASER3".
  kRawLaser4 = 7,    // "RAWLASER4".
};

// "FLASER", "ROBOTLASER1", ...
std::string_view LaserKindName(LaserKind kind);

// CARMEN's carmen_laser_laser_type_t values, as logged in LaserConfig::laser_type.
inline constexpr int kCarmenSickLms = 0;
inline constexpr int kCarmenSickPls = 1;
inline constexpr int kCarmenHokuyoUrg = 2;
inline constexpr int kCarmenSimulatedLaser = 3;
// CARMEN's carmen_laser_remission_type_t values, as logged in LaserConfig::remission_mode.
inline constexpr int kCarmenRemissionNone = 0;
inline constexpr int kCarmenRemissionDirect = 1;      // raw intensity; amplitude = clamp(round(v))
inline constexpr int kCarmenRemissionNormalized = 2;  // in [0, 1]; amplitude = round(255 v)

// The scanner geometry of a laser line, exactly as logged by ROBOTLASER / RAWLASER lines (these
// raw values are what is written back). FLASER / RLASER lines log none of it: the reader fills in
// what it assumed (SICK LMS, the options' start angle and field of view, the beam increment it
// chose, the options' max range, no remissions), and the writer ignores it.
struct LaserConfig {
  int laser_type = kCarmenSickLms;
  double start_angle_rad = -std::numbers::pi / 2.0;
  double field_of_view_rad = std::numbers::pi;
  double angular_resolution_rad = std::numbers::pi / 180.0;
  double maximum_range_m = 0.0;
  double accuracy_m = 0.0;
  int remission_mode = kCarmenRemissionNone;
};

// One laser line of any kind. The scan holds the ranges (all of them, in file order, as read),
// the beam angles derived from the geometry, validity flags for the range limits, and its stamp
// is timestamp_s. Fields a kind does not log are zero / identity.
struct LaserRecord {
  LaserKind kind = LaserKind::kFlaser;
  core::Scan scan;
  LaserConfig config;
  // Remission values as logged (ROBOTLASER / RAWLASER; often empty). When there is one per beam
  // and the mode is not "none", the scan also carries them as 8-bit amplitudes.
  std::vector<double> remissions;
  // Pose of the laser in the world (FLASER "x y theta", ROBOTLASER "laser_pose"). Identity for
  // RAWLASER lines. Note that core::Pose2 wraps theta into [-pi, pi).
  core::Pose2 laser_pose;
  // Pose of the robot by odometry (FLASER "odom_x odom_y odom_theta", ROBOTLASER "robot_pose").
  // In the Radish "corrected" logs both poses are the SLAM-corrected pose.
  core::Pose2 odom_pose;
  // ROBOTLASER only: translational velocity, m/s; rotational velocity, rad/s; safety distances, m;
  // turn axis, m.
  double tv_mps = 0.0;
  double rv_radps = 0.0;
  double forward_safety_dist_m = 0.0;
  double side_safety_dist_m = 0.0;
  double turn_axis_m = 0.0;
  // Time of the measurement, seconds (clock of `host`), and time the logger received it.
  double timestamp_s = 0.0;
  std::string host;
  double logger_timestamp_s = 0.0;
};

// "ODOM x y theta tv rv accel timestamp host logger_timestamp".
struct OdometryRecord {
  core::Pose2 pose;  // odometry pose x, y (m), theta (rad, wrapped into [-pi, pi))
  double tv_mps = 0.0;
  double rv_radps = 0.0;
  double accel_mps2 = 0.0;
  double timestamp_s = 0.0;
  std::string host;
  double logger_timestamp_s = 0.0;
};

// "TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta timestamp host logger_timestamp"
// (simulator ground truth).
struct TruePoseRecord {
  core::Pose2 true_pose;
  core::Pose2 odom_pose;
  double timestamp_s = 0.0;
  std::string host;
  double logger_timestamp_s = 0.0;
};

// A PARAM line. Three layouts exist and each is written back as it was read:
//   PARAM name value                               (neither stamp nor host)
//   PARAM name value host logger_timestamp         (intel, aces: "nohost 0")
//   PARAM name value timestamp host logger_timestamp  (freiburg)
// `value` is one token, kept as text.
struct ParamRecord {
  enum class Layout : int { kBare = 0, kHostOnly = 1, kFull = 2 };
  std::string name;
  std::string value;
  Layout layout = Layout::kFull;
  double timestamp_s = 0.0;         // kFull only
  std::string host;                 // kHostOnly and kFull
  double logger_timestamp_s = 0.0;  // kHostOnly and kFull
};

using CarmenRecord = std::variant<LaserRecord, OdometryRecord, TruePoseRecord, ParamRecord>;

// What the reader saw. Reasons for skipped lines are a fixed small set: "token_count",
// "bad_number", "non_finite", "out_of_range", "bad_scan".
struct CarmenReadStats {
  int64_t lines = 0;          // lines in the input, including comments and empty ones
  int64_t comment_lines = 0;  // first non-blank character '#'
  int64_t empty_lines = 0;    // blank
  int64_t records = 0;        // lines that became a record
  std::map<std::string, int64_t> records_by_type;  // {"FLASER": 910, "ODOM": 14541, ...}
  int64_t unknown_type_lines = 0;  // lines of a message type this reader does not know
  // Per unknown type ("NEFF", "SYNC", ...). At most kMaxDistinctUnknownTypes names are kept (each
  // cut to 64 characters); the total above counts all of them.
  std::map<std::string, int64_t> unknown_types;
  int64_t skipped_lines = 0;  // malformed lines skipped (lenient mode only)
  std::map<std::string, int64_t> skipped_by_reason;
  // "line 12: FLASER: ..." for the first CarmenReadOptions::max_recorded_skips skipped lines.
  std::vector<std::string> skipped_messages;
};

inline constexpr int kMaxDistinctUnknownTypes = 100;

// A parsed log: every record in file order. Thread-compatible value type.
struct CarmenLog {
  std::vector<CarmenRecord> records;
  CarmenReadStats stats;

  // Pointers to the records of one type, in file order; valid while `records` is unchanged.
  // E.g. `for (const LaserRecord* laser : log.RecordsOf<LaserRecord>())`.
  template <typename Record>
  std::vector<const Record*> RecordsOf() const {
    std::vector<const Record*> out;
    for (const CarmenRecord& record : records) {
      if (const Record* r = std::get_if<Record>(&record)) out.push_back(r);
    }
    return out;
  }
  // Copies of the scans of the laser records of `kind`, in file order.
  std::vector<core::Scan> Scans(LaserKind kind = LaserKind::kFlaser) const;
};

struct CarmenReadOptions {
  // A malformed line (wrong token count, a field that is not a number, a non-finite pose, an
  // impossible geometry) fails the whole read with InvalidArgument naming its 1-based line number
  // when true; when false it is counted in CarmenReadStats and skipped. Default strict: the logs
  // we use are clean, and a silently shortened log would skew every evaluation made on it.
  // Unknown message types, comments and empty lines are never errors.
  bool strict = true;

  // FLASER / RLASER lines carry ranges only. Their beams are spread uniformly over
  // old_laser_field_of_view_rad starting at old_laser_start_angle_rad; with n beams the increment
  // is fov / (n - 1) for odd n (a SICK in 180 degree mode measures both ends: 181 beams at 1 deg,
  // 361 at 0.5 deg) and fov / n for even n (one end beam dropped: 180 at 1 deg, 360 at 0.5 deg,
  // as in the Radish logs), and always fov / n when the field of view is a full turn.
  // Angle of the first beam, radians, finite. The Radish front SICK starts at -90 degrees.
  double old_laser_start_angle_rad = -std::numbers::pi / 2.0;
  // Field of view, radians, in (0, 2*pi]. The Radish front SICK covers 180 degrees.
  double old_laser_field_of_view_rad = std::numbers::pi;

  // Readings at or below this range are invalid samples, metres, >= 0.
  double min_range_m = 0.0;
  // Readings at or beyond this range are invalid samples ("no return"), metres, > min_range_m.
  // Applies to FLASER / RLASER, and to ROBOTLASER / RAWLASER lines whose own maximum_range is not
  // a usable value (not finite or not above min_range_m). 50 m because the Radish logs mark "no
  // return" with 81.83 m (intel), 81.91 m (freiburg) and 50 m (aces), while their largest real
  // readings are 25.4 m, 36.6 m and 49.9 m.
  double max_range_m = 50.0;

  // How many "line N: ..." messages of skipped lines to keep in the stats, >= 0.
  int max_recorded_skips = 20;
  // ReadCarmenLog refuses (ResourceExhausted) input that is larger than this once decompressed,
  // bytes, > 0. Guards against decompression bombs.
  int64_t max_input_bytes = int64_t{1} << 30;
};

absl::Status Validate(const CarmenReadOptions& options);

// Parses CARMEN log text (lines separated by '\n', an optional '\r' before it is ignored).
// InvalidArgument for invalid options, and in strict mode for the first malformed line: "line 7:
// FLASER: field 3 (range) is not a number: 'x'" (lines count from 1, fields from 0 at the message
// type).
absl::StatusOr<CarmenLog> ParseCarmenLog(std::string_view text,
                                         const CarmenReadOptions& options = {});

// Reads and parses a log file: gzip-compressed (recognised by its magic bytes 1f 8b, whatever the
// file is called) or plain text. NotFound / PermissionDenied / Unavailable when the file cannot be
// opened or read, DataLoss for a corrupt or truncated gzip stream, ResourceExhausted beyond
// options.max_input_bytes, else as ParseCarmenLog.
absl::StatusOr<CarmenLog> ReadCarmenLog(const std::string& path,
                                        const CarmenReadOptions& options = {});

// Log bytes as received over the network: gunzipped when they start with the gzip magic bytes
// 1f 8b (several concatenated gzip members are read in turn), returned as they are otherwise.
// DataLoss for a corrupt or truncated gzip stream, ResourceExhausted beyond `max_bytes` once
// decompressed.
absl::StatusOr<std::string> DecompressLogBytes(std::string data, int64_t max_bytes);

// Formats one record as a CARMEN line (without the newline). Numbers are written in their
// shortest form that reads back to the same double, so with the same read options
// ParseCarmenLog(FormatCarmenLog(log)) gives back every record field for field. FLASER / RLASER
// write only the ranges: their angles come back from the read options. ROBOTLASER / RAWLASER
// write `config` and `remissions` as stored and the ranges of `scan`. InvalidArgument for a
// record that could not be read back: a host, PARAM name or value that is empty or contains
// whitespace, a non-finite number other than a range or remission, an empty scan.
absl::StatusOr<std::string> FormatCarmenRecord(const CarmenRecord& record);

// All records, one line each, each line ending in '\n'. The stats are not written.
absl::StatusOr<std::string> FormatCarmenLog(const CarmenLog& log);

// Writes FormatCarmenLog(log) to `path`, gzip-compressed when the path ends in ".gz". Errors as
// FormatCarmenLog, or the I/O error.
absl::Status WriteCarmenLog(const CarmenLog& log, const std::string& path);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_CARMEN_LOG_H_

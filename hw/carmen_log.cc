#include "hw/carmen_log.h"

#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <optional>
#include <system_error>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/string_view.h"

namespace panoloc::hw {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
// A logged field of view this close to 2*pi is a full turn. CARMEN writes it with %f as 6.283185,
// 3e-7 short of 2*pi; 1e-3 rad (0.06 deg) is far below any real beam increment.
constexpr double kFullTurnToleranceRad = 1e-3;
// Longest token quoted in an error message.
constexpr size_t kMaxQuotedToken = 32;
// Longest unknown message type name kept in the stats.
constexpr size_t kMaxUnknownTypeName = 64;
// Chunk size for file I/O.
constexpr size_t kIoChunkBytes = size_t{1} << 20;

// Reasons for a malformed line, the keys of CarmenReadStats::skipped_by_reason.
constexpr char kReasonTokenCount[] = "token_count";
constexpr char kReasonBadNumber[] = "bad_number";
constexpr char kReasonNonFinite[] = "non_finite";
constexpr char kReasonOutOfRange[] = "out_of_range";
constexpr char kReasonBadScan[] = "bad_scan";

struct LineError {
  const char* reason = "";
  std::string message;
};

std::string Quote(absl::string_view token) {
  if (token.size() <= kMaxQuotedToken) return absl::StrCat("'", absl::CHexEscape(token), "'");
  return absl::StrCat("'", absl::CHexEscape(token.substr(0, kMaxQuotedToken)), "...'");
}

bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f' || c == '\n';
}

void Tokenize(absl::string_view line, std::vector<absl::string_view>* tokens) {
  tokens->clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && IsSpace(line[i])) ++i;
    if (i == line.size()) break;
    const size_t begin = i;
    while (i < line.size() && !IsSpace(line[i])) ++i;
    tokens->push_back(line.substr(begin, i - begin));
  }
}

// Reads the tokens of one line of a known message type; the first failure is kept in error().
class FieldReader {
 public:
  FieldReader(absl::string_view type, const std::vector<absl::string_view>& tokens)
      : type_(type), tokens_(tokens) {}

  size_t size() const { return tokens_.size(); }
  absl::string_view token(size_t i) const { return tokens_[i]; }
  const LineError& error() const { return error_; }

  bool Fail(const char* reason, std::string message) {
    error_.reason = reason;
    error_.message = absl::StrCat(type_, ": ", message);
    return false;
  }

  bool ExpectSize(size_t expected, absl::string_view layout) {
    if (tokens_.size() == expected) return true;
    return Fail(kReasonTokenCount, absl::StrFormat("expected %d fields (%s), got %d", expected,
                                                   layout, tokens_.size()));
  }

  // Any double, including nan and inf.
  bool AnyDouble(size_t i, absl::string_view what, double* out) {
    const absl::string_view t = tokens_[i];
    const std::from_chars_result r = std::from_chars(t.data(), t.data() + t.size(), *out);
    if (r.ec == std::errc() && r.ptr == t.data() + t.size()) return true;
    // from_chars refuses a leading '+', which strtod (and so CARMEN) accepts.
    if (t.size() > 1 && t[0] == '+' && t[1] != '-' && t[1] != '+') {
      const std::from_chars_result r2 = std::from_chars(t.data() + 1, t.data() + t.size(), *out);
      if (r2.ec == std::errc() && r2.ptr == t.data() + t.size()) return true;
    }
    return Fail(kReasonBadNumber,
                absl::StrFormat("field %d (%s) is not a number: %s", i, what, Quote(t)));
  }

  bool FiniteDouble(size_t i, absl::string_view what, double* out) {
    if (!AnyDouble(i, what, out)) return false;
    if (std::isfinite(*out)) return true;
    return Fail(kReasonNonFinite,
                absl::StrFormat("field %d (%s) is not finite: %s", i, what, Quote(tokens_[i])));
  }

  bool Int(size_t i, absl::string_view what, int64_t lo, int64_t hi, int64_t* out) {
    const absl::string_view t = tokens_[i];
    const std::from_chars_result r = std::from_chars(t.data(), t.data() + t.size(), *out);
    if (r.ec != std::errc() || r.ptr != t.data() + t.size()) {
      if (r.ec == std::errc::result_out_of_range && r.ptr == t.data() + t.size()) {
        return Fail(kReasonOutOfRange, absl::StrFormat("field %d (%s) %s is out of range [%d, %d]",
                                                       i, what, Quote(t), lo, hi));
      }
      return Fail(kReasonBadNumber,
                  absl::StrFormat("field %d (%s) is not an integer: %s", i, what, Quote(t)));
    }
    if (*out < lo || *out > hi) {
      return Fail(kReasonOutOfRange, absl::StrFormat("field %d (%s) %d is out of range [%d, %d]", i,
                                                     what, *out, lo, hi));
    }
    return true;
  }

  bool Pose(size_t i, absl::string_view what, core::Pose2* out) {
    double x, y, theta;
    if (!FiniteDouble(i, what, &x) || !FiniteDouble(i + 1, what, &y) ||
        !FiniteDouble(i + 2, what, &theta)) {
      return false;
    }
    *out = core::Pose2(x, y, theta);
    return true;
  }

 private:
  absl::string_view type_;
  const std::vector<absl::string_view>& tokens_;
  LineError error_;
};

std::optional<LaserKind> LaserKindFromName(absl::string_view name) {
  if (name == "FLASER") return LaserKind::kFlaser;
  if (name == "RLASER") return LaserKind::kRlaser;
  if (name == "ROBOTLASER1") return LaserKind::kRobotLaser1;
  if (name == "ROBOTLASER2") return LaserKind::kRobotLaser2;
  if (name == "RAWLASER1") return LaserKind::kRawLaser1;
  if (name == "RAWLASER2") return LaserKind::kRawLaser2;
  if (name == "RAWLASER3") return LaserKind::kRawLaser3;
  if (name == "RAWLASER4") return LaserKind::kRawLaser4;
  return std::nullopt;
}

bool IsOldLaser(LaserKind kind) { return kind == LaserKind::kFlaser || kind == LaserKind::kRlaser; }

bool IsRobotLaser(LaserKind kind) {
  return kind == LaserKind::kRobotLaser1 || kind == LaserKind::kRobotLaser2;
}

// The beam increment of an old-style laser line; see CarmenReadOptions.
double OldLaserIncrement(double fov_rad, int64_t n) {
  if (n <= 1) return fov_rad;
  if (fov_rad >= kTwoPi - kFullTurnToleranceRad) return fov_rad / static_cast<double>(n);
  if (n % 2 == 1) return fov_rad / static_cast<double>(n - 1);
  return fov_rad / static_cast<double>(n);
}

uint8_t RemissionToAmplitude(double remission, int mode) {
  const double v = mode == kCarmenRemissionNormalized ? remission * 255.0 : remission;
  if (!std::isfinite(v)) return 0;
  return static_cast<uint8_t>(std::clamp(std::round(v), 0.0, 255.0));
}

// FLASER n r_0 .. r_{n-1} x y theta odom_x odom_y odom_theta timestamp host logger_timestamp
bool ParseOldLaser(LaserKind kind, FieldReader& f, const CarmenReadOptions& options,
                   LaserRecord* out) {
  if (f.size() < 2) return f.Fail(kReasonTokenCount, "no reading count");
  int64_t n;
  if (!f.Int(1, "num_readings", 1, core::kMaxScanSamples, &n)) return false;
  if (!f.ExpectSize(static_cast<size_t>(n) + 11,
                    absl::StrFormat("%d readings, 6 pose values, timestamp, host, logger "
                                    "timestamp",
                                    n))) {
    return false;
  }
  std::vector<double> ranges(static_cast<size_t>(n));
  for (int64_t u = 0; u < n; ++u) {
    if (!f.AnyDouble(2 + u, "range", &ranges[u])) return false;
  }
  const size_t p = 2 + static_cast<size_t>(n);
  if (!f.Pose(p, "laser pose", &out->laser_pose) || !f.Pose(p + 3, "odom pose", &out->odom_pose) ||
      !f.FiniteDouble(p + 6, "timestamp", &out->timestamp_s) ||
      !f.FiniteDouble(p + 8, "logger timestamp", &out->logger_timestamp_s)) {
    return false;
  }
  out->host = std::string(f.token(p + 7));

  const double increment = OldLaserIncrement(options.old_laser_field_of_view_rad, n);
  core::SensorInfo sensor;
  sensor.field_of_view_rad = options.old_laser_field_of_view_rad;
  sensor.angular_resolution_rad = increment;
  sensor.min_range_m = options.min_range_m;
  sensor.max_range_m = options.max_range_m;
  absl::StatusOr<core::Scan> scan =
      core::Scan::CreateUniform(sensor, std::move(ranges), options.old_laser_start_angle_rad,
                                increment, {}, out->timestamp_s);
  if (!scan.ok()) return f.Fail(kReasonBadScan, std::string(scan.status().message()));
  out->kind = kind;
  out->scan = *std::move(scan);
  out->config = LaserConfig{.laser_type = kCarmenSickLms,
                            .start_angle_rad = options.old_laser_start_angle_rad,
                            .field_of_view_rad = options.old_laser_field_of_view_rad,
                            .angular_resolution_rad = increment,
                            .maximum_range_m = options.max_range_m,
                            .accuracy_m = 0.0,
                            .remission_mode = kCarmenRemissionNone};
  return true;
}

// ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
//   remission_mode num_readings [range_readings] num_remissions [remission values] laser_pose_x
//   laser_pose_y laser_pose_theta robot_pose_x robot_pose_y robot_pose_theta laser_tv laser_rv
//   forward_safety_dist side_safty_dist turn_axis timestamp hostname logger_timestamp
// RAWLASER1 is the same without the poses and the robot state (laser_pose_x .. turn_axis).
bool ParseNewLaser(LaserKind kind, FieldReader& f, const CarmenReadOptions& options,
                   LaserRecord* out) {
  const bool robot = IsRobotLaser(kind);
  if (f.size() < 9) {
    return f.Fail(
        kReasonTokenCount,
        absl::StrFormat("expected at least 9 fields up to num_readings, got %d", f.size()));
  }
  int64_t laser_type, remission_mode, n;
  LaserConfig& c = out->config;
  if (!f.Int(1, "laser_type", std::numeric_limits<int>::min(), std::numeric_limits<int>::max(),
             &laser_type) ||
      !f.FiniteDouble(2, "start_angle", &c.start_angle_rad) ||
      !f.FiniteDouble(3, "field_of_view", &c.field_of_view_rad) ||
      !f.FiniteDouble(4, "angular_resolution", &c.angular_resolution_rad) ||
      !f.FiniteDouble(5, "maximum_range", &c.maximum_range_m) ||
      !f.FiniteDouble(6, "accuracy", &c.accuracy_m) ||
      !f.Int(7, "remission_mode", std::numeric_limits<int>::min(), std::numeric_limits<int>::max(),
             &remission_mode) ||
      !f.Int(8, "num_readings", 1, core::kMaxScanSamples, &n)) {
    return false;
  }
  c.laser_type = static_cast<int>(laser_type);
  c.remission_mode = static_cast<int>(remission_mode);
  const size_t remission_count_index = 9 + static_cast<size_t>(n);
  if (f.size() <= remission_count_index) {
    return f.Fail(kReasonTokenCount,
                  absl::StrFormat("%d readings and num_remissions need %d fields, got %d", n,
                                  remission_count_index + 1, f.size()));
  }
  int64_t m;
  if (!f.Int(remission_count_index, "num_remissions", 0, core::kMaxScanSamples, &m)) return false;
  const size_t tail = robot ? 14 : 3;
  if (!f.ExpectSize(
          remission_count_index + 1 + static_cast<size_t>(m) + tail,
          absl::StrFormat("%d readings, %d remissions, %s", n, m,
                          robot ? "poses, robot state, timestamps, host" : "timestamps, host"))) {
    return false;
  }
  std::vector<double> ranges(static_cast<size_t>(n));
  for (int64_t u = 0; u < n; ++u) {
    if (!f.AnyDouble(9 + u, "range", &ranges[u])) return false;
  }
  out->remissions.resize(static_cast<size_t>(m));
  for (int64_t u = 0; u < m; ++u) {
    if (!f.AnyDouble(remission_count_index + 1 + u, "remission", &out->remissions[u])) {
      return false;
    }
  }
  size_t p = remission_count_index + 1 + static_cast<size_t>(m);
  if (robot) {
    if (!f.Pose(p, "laser pose", &out->laser_pose) ||
        !f.Pose(p + 3, "robot pose", &out->odom_pose) ||
        !f.FiniteDouble(p + 6, "tv", &out->tv_mps) ||
        !f.FiniteDouble(p + 7, "rv", &out->rv_radps) ||
        !f.FiniteDouble(p + 8, "forward_safety_dist", &out->forward_safety_dist_m) ||
        !f.FiniteDouble(p + 9, "side_safety_dist", &out->side_safety_dist_m) ||
        !f.FiniteDouble(p + 10, "turn_axis", &out->turn_axis_m)) {
      return false;
    }
    p += 11;
  }
  if (!f.FiniteDouble(p, "timestamp", &out->timestamp_s) ||
      !f.FiniteDouble(p + 2, "logger timestamp", &out->logger_timestamp_s)) {
    return false;
  }
  out->host = std::string(f.token(p + 1));

  // Geometry. CARMEN puts beam u at start_angle + u * angular_resolution. A full turn gets
  // exactly 2*pi / n per beam instead: the logged resolution is rounded (%f) and the n beams must
  // span less than 2*pi (core::Scan).
  if (c.field_of_view_rad <= 0.0 || c.field_of_view_rad > kTwoPi + kFullTurnToleranceRad) {
    return f.Fail(kReasonOutOfRange,
                  absl::StrFormat("field_of_view %g rad is not in (0, 2*pi]", c.field_of_view_rad));
  }
  if (c.angular_resolution_rad <= 0.0) {
    return f.Fail(kReasonOutOfRange, absl::StrFormat("angular_resolution %g rad is not positive",
                                                     c.angular_resolution_rad));
  }
  const bool full_turn = c.field_of_view_rad >= kTwoPi - kFullTurnToleranceRad;
  const double increment = full_turn ? kTwoPi / static_cast<double>(n) : c.angular_resolution_rad;
  core::SensorInfo sensor;
  sensor.field_of_view_rad = full_turn ? kTwoPi : c.field_of_view_rad;
  sensor.angular_resolution_rad = increment;
  sensor.min_range_m = options.min_range_m;
  sensor.max_range_m =
      c.maximum_range_m > options.min_range_m ? c.maximum_range_m : options.max_range_m;
  std::vector<uint8_t> amplitudes;
  if (m == n && (c.remission_mode == kCarmenRemissionDirect ||
                 c.remission_mode == kCarmenRemissionNormalized)) {
    amplitudes.resize(static_cast<size_t>(n));
    for (int64_t u = 0; u < n; ++u) {
      amplitudes[u] = RemissionToAmplitude(out->remissions[u], c.remission_mode);
    }
  }
  absl::StatusOr<core::Scan> scan =
      core::Scan::CreateUniform(sensor, std::move(ranges), c.start_angle_rad, increment,
                                std::move(amplitudes), out->timestamp_s);
  if (!scan.ok()) return f.Fail(kReasonBadScan, std::string(scan.status().message()));
  out->kind = kind;
  out->scan = *std::move(scan);
  return true;
}

// ODOM x y theta tv rv accel timestamp hostname logger_timestamp
bool ParseOdometry(FieldReader& f, OdometryRecord* out) {
  if (!f.ExpectSize(10, "x y theta tv rv accel timestamp host logger_timestamp")) return false;
  if (!f.Pose(1, "pose", &out->pose) || !f.FiniteDouble(4, "tv", &out->tv_mps) ||
      !f.FiniteDouble(5, "rv", &out->rv_radps) || !f.FiniteDouble(6, "accel", &out->accel_mps2) ||
      !f.FiniteDouble(7, "timestamp", &out->timestamp_s) ||
      !f.FiniteDouble(9, "logger timestamp", &out->logger_timestamp_s)) {
    return false;
  }
  out->host = std::string(f.token(8));
  return true;
}

// TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta timestamp hostname logger_timestamp
bool ParseTruePose(FieldReader& f, TruePoseRecord* out) {
  if (!f.ExpectSize(10, "true pose, odom pose, timestamp, host, logger_timestamp")) return false;
  if (!f.Pose(1, "true pose", &out->true_pose) || !f.Pose(4, "odom pose", &out->odom_pose) ||
      !f.FiniteDouble(7, "timestamp", &out->timestamp_s) ||
      !f.FiniteDouble(9, "logger timestamp", &out->logger_timestamp_s)) {
    return false;
  }
  out->host = std::string(f.token(8));
  return true;
}

bool ParseParam(FieldReader& f, ParamRecord* out) {
  switch (f.size()) {
    case 3:
      out->layout = ParamRecord::Layout::kBare;
      break;
    case 5:
      out->layout = ParamRecord::Layout::kHostOnly;
      if (!f.FiniteDouble(4, "logger timestamp", &out->logger_timestamp_s)) return false;
      out->host = std::string(f.token(3));
      break;
    case 6:
      out->layout = ParamRecord::Layout::kFull;
      if (!f.FiniteDouble(3, "timestamp", &out->timestamp_s) ||
          !f.FiniteDouble(5, "logger timestamp", &out->logger_timestamp_s)) {
        return false;
      }
      out->host = std::string(f.token(4));
      break;
    default:
      return f.Fail(kReasonTokenCount,
                    absl::StrFormat("expected 3, 5 or 6 fields (name value [[timestamp] host "
                                    "logger_timestamp]), got %d",
                                    f.size()));
  }
  out->name = std::string(f.token(1));
  out->value = std::string(f.token(2));
  return true;
}

// Parses one line of a known type; nullopt when `type` is not one this reader knows.
std::optional<bool> ParseKnownLine(absl::string_view type, FieldReader& f,
                                   const CarmenReadOptions& options, CarmenRecord* out) {
  if (const std::optional<LaserKind> kind = LaserKindFromName(type)) {
    LaserRecord laser;
    const bool ok = IsOldLaser(*kind) ? ParseOldLaser(*kind, f, options, &laser)
                                      : ParseNewLaser(*kind, f, options, &laser);
    if (ok) *out = std::move(laser);
    return ok;
  }
  if (type == "ODOM") {
    OdometryRecord odom;
    const bool ok = ParseOdometry(f, &odom);
    if (ok) *out = std::move(odom);
    return ok;
  }
  if (type == "TRUEPOS") {
    TruePoseRecord truth;
    const bool ok = ParseTruePose(f, &truth);
    if (ok) *out = std::move(truth);
    return ok;
  }
  if (type == "PARAM") {
    ParamRecord param;
    const bool ok = ParseParam(f, &param);
    if (ok) *out = std::move(param);
    return ok;
  }
  return std::nullopt;
}

// ----- Formatting.

void AppendDouble(double v, std::string* out) {
  char buf[64];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

void AppendInt(int64_t v, std::string* out) {
  char buf[32];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

class LineWriter {
 public:
  explicit LineWriter(absl::string_view type) : line_(type) {}

  void Any(double v) {
    line_.push_back(' ');
    AppendDouble(v, &line_);
  }
  void Finite(double v, absl::string_view what) {
    if (!std::isfinite(v) && error_.empty()) error_ = absl::StrCat(what, " is not finite");
    Any(v);
  }
  void Int(int64_t v) {
    line_.push_back(' ');
    AppendInt(v, &line_);
  }
  void Pose(const core::Pose2& pose, absl::string_view what) {
    Finite(pose.x(), what);
    Finite(pose.y(), what);
    Finite(pose.phi(), what);
  }
  void Token(absl::string_view token, absl::string_view what) {
    if (error_.empty()) {
      if (token.empty()) {
        error_ = absl::StrCat(what, " is empty");
      } else if (std::any_of(token.begin(), token.end(), IsSpace)) {
        error_ = absl::StrCat(what, " ", Quote(token), " contains whitespace");
      }
    }
    line_.push_back(' ');
    line_.append(token.data(), token.size());
  }

  absl::StatusOr<std::string> Finish(absl::string_view type) && {
    if (!error_.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("cannot write ", type, " record: ", error_));
    }
    return std::move(line_);
  }

 private:
  std::string line_;
  std::string error_;
};

absl::StatusOr<std::string> FormatLaser(const LaserRecord& r) {
  const std::string_view kind_name = LaserKindName(r.kind);
  const absl::string_view type(kind_name.data(), kind_name.size());
  if (type.empty()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("cannot write laser record of unknown kind %d", static_cast<int>(r.kind)));
  }
  if (r.scan.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot write ", type, " record: empty scan"));
  }
  LineWriter w(type);
  if (IsOldLaser(r.kind)) {
    w.Int(r.scan.size());
    for (double range : r.scan.ranges_m()) w.Any(range);
    w.Pose(r.laser_pose, "laser pose");
    w.Pose(r.odom_pose, "odom pose");
  } else {
    const LaserConfig& c = r.config;
    w.Int(c.laser_type);
    w.Finite(c.start_angle_rad, "start_angle");
    w.Finite(c.field_of_view_rad, "field_of_view");
    w.Finite(c.angular_resolution_rad, "angular_resolution");
    w.Finite(c.maximum_range_m, "maximum_range");
    w.Finite(c.accuracy_m, "accuracy");
    w.Int(c.remission_mode);
    w.Int(r.scan.size());
    for (double range : r.scan.ranges_m()) w.Any(range);
    w.Int(static_cast<int64_t>(r.remissions.size()));
    for (double remission : r.remissions) w.Any(remission);
    if (IsRobotLaser(r.kind)) {
      w.Pose(r.laser_pose, "laser pose");
      w.Pose(r.odom_pose, "robot pose");
      w.Finite(r.tv_mps, "tv");
      w.Finite(r.rv_radps, "rv");
      w.Finite(r.forward_safety_dist_m, "forward_safety_dist");
      w.Finite(r.side_safety_dist_m, "side_safety_dist");
      w.Finite(r.turn_axis_m, "turn_axis");
    }
  }
  w.Finite(r.timestamp_s, "timestamp");
  w.Token(r.host, "host");
  w.Finite(r.logger_timestamp_s, "logger timestamp");
  return std::move(w).Finish(type);
}

absl::StatusOr<std::string> FormatOdometry(const OdometryRecord& r) {
  LineWriter w("ODOM");
  w.Pose(r.pose, "pose");
  w.Finite(r.tv_mps, "tv");
  w.Finite(r.rv_radps, "rv");
  w.Finite(r.accel_mps2, "accel");
  w.Finite(r.timestamp_s, "timestamp");
  w.Token(r.host, "host");
  w.Finite(r.logger_timestamp_s, "logger timestamp");
  return std::move(w).Finish("ODOM");
}

absl::StatusOr<std::string> FormatTruePose(const TruePoseRecord& r) {
  LineWriter w("TRUEPOS");
  w.Pose(r.true_pose, "true pose");
  w.Pose(r.odom_pose, "odom pose");
  w.Finite(r.timestamp_s, "timestamp");
  w.Token(r.host, "host");
  w.Finite(r.logger_timestamp_s, "logger timestamp");
  return std::move(w).Finish("TRUEPOS");
}

absl::StatusOr<std::string> FormatParam(const ParamRecord& r) {
  LineWriter w("PARAM");
  w.Token(r.name, "name");
  w.Token(r.value, "value");
  switch (r.layout) {
    case ParamRecord::Layout::kBare:
      break;
    case ParamRecord::Layout::kHostOnly:
      w.Token(r.host, "host");
      w.Finite(r.logger_timestamp_s, "logger timestamp");
      break;
    case ParamRecord::Layout::kFull:
      w.Finite(r.timestamp_s, "timestamp");
      w.Token(r.host, "host");
      w.Finite(r.logger_timestamp_s, "logger timestamp");
      break;
    default:
      return absl::InvalidArgumentError(absl::StrFormat(
          "cannot write PARAM record: unknown layout %d", static_cast<int>(r.layout)));
  }
  return std::move(w).Finish("PARAM");
}

// ----- File I/O.

// Closes a FILE* on scope exit.
struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using UniqueFile = std::unique_ptr<std::FILE, FileCloser>;

absl::Status TooLarge(const std::string& path, int64_t limit) {
  return absl::ResourceExhaustedError(absl::StrFormat(
      "'%s' is larger than max_input_bytes = %d bytes once decompressed", path, limit));
}

absl::StatusOr<std::string> ReadGzip(const std::string& path, int64_t max_bytes) {
  gzFile gz = gzopen(path.c_str(), "rb");
  if (gz == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot open '", path, "' for reading"));
  }
  gzbuffer(gz, 1 << 17);
  std::string data;
  absl::Status status;
  while (true) {
    const size_t old_size = data.size();
    data.resize(old_size + kIoChunkBytes);
    const int n = gzread(gz, data.data() + old_size, static_cast<unsigned>(kIoChunkBytes));
    if (n < 0) {
      int code;
      const char* message = gzerror(gz, &code);
      status =
          code == Z_ERRNO
              ? absl::ErrnoToStatus(errno, absl::StrCat("cannot read '", path, "'"))
              : absl::DataLossError(absl::StrCat("corrupt gzip data in '", path, "': ", message));
      data.resize(old_size);
      break;
    }
    data.resize(old_size + static_cast<size_t>(n));
    if (static_cast<int64_t>(data.size()) > max_bytes) {
      status = TooLarge(path, max_bytes);
      break;
    }
    if (n == 0) {
      // End of input. A stream cut short ends without its trailer: zlib then reports
      // Z_BUF_ERROR ("unexpected end of file").
      int code;
      const char* message = gzerror(gz, &code);
      if (code != Z_OK) {
        status = absl::DataLossError(
            absl::StrCat("truncated or corrupt gzip data in '", path, "': ", message));
      }
      break;
    }
  }
  gzclose(gz);
  if (!status.ok()) return status;
  return data;
}

absl::StatusOr<std::string> ReadFile(const std::string& path, int64_t max_bytes) {
  UniqueFile file(std::fopen(path.c_str(), "rb"));
  if (file == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot open '", path, "' for reading"));
  }
  unsigned char magic[2] = {0, 0};
  const size_t got = std::fread(magic, 1, 2, file.get());
  if (got < 2 && std::ferror(file.get())) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot read '", path, "'"));
  }
  if (got == 2 && magic[0] == 0x1f && magic[1] == 0x8b) {
    file.reset();
    return ReadGzip(path, max_bytes);
  }
  std::string data(reinterpret_cast<const char*>(magic), got);
  while (!std::feof(file.get())) {
    const size_t old_size = data.size();
    data.resize(old_size + kIoChunkBytes);
    const size_t n = std::fread(data.data() + old_size, 1, kIoChunkBytes, file.get());
    data.resize(old_size + n);
    if (std::ferror(file.get())) {
      return absl::ErrnoToStatus(errno, absl::StrCat("cannot read '", path, "'"));
    }
    if (static_cast<int64_t>(data.size()) > max_bytes) return TooLarge(path, max_bytes);
    if (n == 0) break;
  }
  if (static_cast<int64_t>(data.size()) > max_bytes) return TooLarge(path, max_bytes);
  return data;
}

absl::Status WriteGzip(absl::string_view data, const std::string& path) {
  gzFile gz = gzopen(path.c_str(), "wb");
  if (gz == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot open '", path, "' for writing"));
  }
  absl::Status status;
  for (size_t offset = 0; offset < data.size(); offset += kIoChunkBytes) {
    const size_t n = std::min(kIoChunkBytes, data.size() - offset);
    if (gzwrite(gz, data.data() + offset, static_cast<unsigned>(n)) != static_cast<int>(n)) {
      int code;
      const char* message = gzerror(gz, &code);
      status =
          code == Z_ERRNO
              ? absl::ErrnoToStatus(errno, absl::StrCat("cannot write '", path, "'"))
              : absl::InternalError(absl::StrCat("gzip error writing '", path, "': ", message));
      break;
    }
  }
  const int close_code = gzclose(gz);
  if (status.ok() && close_code != Z_OK) {
    status =
        close_code == Z_ERRNO
            ? absl::ErrnoToStatus(errno, absl::StrCat("cannot write '", path, "'"))
            : absl::InternalError(absl::StrFormat("gzip error %d closing '%s'", close_code, path));
  }
  return status;
}

absl::Status WritePlain(absl::string_view data, const std::string& path) {
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot open '", path, "' for writing"));
  }
  const size_t written = std::fwrite(data.data(), 1, data.size(), file);
  const int write_errno = errno;
  const int close_result = std::fclose(file);
  if (written != data.size()) {
    return absl::ErrnoToStatus(write_errno, absl::StrCat("cannot write '", path, "'"));
  }
  if (close_result != 0) {
    return absl::ErrnoToStatus(errno, absl::StrCat("cannot write '", path, "'"));
  }
  return absl::OkStatus();
}

}  // namespace

std::string_view LaserKindName(LaserKind kind) {
  switch (kind) {
    case LaserKind::kFlaser:
      return "FLASER";
    case LaserKind::kRlaser:
      return "RLASER";
    case LaserKind::kRobotLaser1:
      return "ROBOTLASER1";
    case LaserKind::kRobotLaser2:
      return "ROBOTLASER2";
    case LaserKind::kRawLaser1:
      return "RAWLASER1";
    case LaserKind::kRawLaser2:
      return "RAWLASER2";
    case LaserKind::kRawLaser3:
      return "RAWLASER3";
    case LaserKind::kRawLaser4:
      return "RAWLASER4";
  }
  return "";
}

std::vector<core::Scan> CarmenLog::Scans(LaserKind kind) const {
  std::vector<core::Scan> scans;
  for (const CarmenRecord& record : records) {
    const LaserRecord* laser = std::get_if<LaserRecord>(&record);
    if (laser != nullptr && laser->kind == kind) scans.push_back(laser->scan);
  }
  return scans;
}

absl::Status Validate(const CarmenReadOptions& options) {
  if (!std::isfinite(options.old_laser_start_angle_rad)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "old_laser_start_angle_rad must be finite, got %g", options.old_laser_start_angle_rad));
  }
  if (!std::isfinite(options.old_laser_field_of_view_rad) ||
      options.old_laser_field_of_view_rad <= 0.0 || options.old_laser_field_of_view_rad > kTwoPi) {
    return absl::InvalidArgumentError(
        absl::StrFormat("old_laser_field_of_view_rad must be in (0, 2*pi], got %g",
                        options.old_laser_field_of_view_rad));
  }
  if (!std::isfinite(options.min_range_m) || options.min_range_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("min_range_m must be finite and >= 0, got %g", options.min_range_m));
  }
  if (!std::isfinite(options.max_range_m) || options.max_range_m <= options.min_range_m) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_range_m must be finite and > min_range_m (%g), got %g",
                        options.min_range_m, options.max_range_m));
  }
  if (options.max_recorded_skips < 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_recorded_skips must be >= 0, got %d", options.max_recorded_skips));
  }
  if (options.max_input_bytes <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_input_bytes must be > 0, got %d", options.max_input_bytes));
  }
  return absl::OkStatus();
}

absl::StatusOr<CarmenLog> ParseCarmenLog(std::string_view std_text,
                                         const CarmenReadOptions& options) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  const absl::string_view text(std_text.data(), std_text.size());
  CarmenLog log;
  CarmenReadStats& stats = log.stats;
  std::vector<absl::string_view> tokens;
  size_t begin = 0;
  while (begin < text.size()) {
    size_t end = text.find('\n', begin);
    if (end == absl::string_view::npos) end = text.size();
    const absl::string_view line = text.substr(begin, end - begin);
    begin = end + 1;
    ++stats.lines;

    Tokenize(line, &tokens);
    if (tokens.empty()) {
      ++stats.empty_lines;
      continue;
    }
    if (tokens.front().front() == '#') {
      ++stats.comment_lines;
      continue;
    }
    const absl::string_view type = tokens.front();
    FieldReader fields(type, tokens);
    CarmenRecord record;
    const std::optional<bool> parsed = ParseKnownLine(type, fields, options, &record);
    if (!parsed.has_value()) {
      ++stats.unknown_type_lines;
      const std::string name(type.substr(0, kMaxUnknownTypeName));
      auto it = stats.unknown_types.find(name);
      if (it != stats.unknown_types.end()) {
        ++it->second;
      } else if (stats.unknown_types.size() < static_cast<size_t>(kMaxDistinctUnknownTypes)) {
        stats.unknown_types.emplace(name, 1);
      }
      continue;
    }
    if (!*parsed) {
      const LineError& error = fields.error();
      std::string message = absl::StrFormat("line %d: %s", stats.lines, error.message);
      if (options.strict) return absl::InvalidArgumentError(message);
      ++stats.skipped_lines;
      ++stats.skipped_by_reason[error.reason];
      if (stats.skipped_messages.size() < static_cast<size_t>(options.max_recorded_skips)) {
        stats.skipped_messages.push_back(std::move(message));
      }
      continue;
    }
    ++stats.records;
    ++stats.records_by_type[std::string(type)];
    log.records.push_back(std::move(record));
  }
  return log;
}

absl::StatusOr<CarmenLog> ReadCarmenLog(const std::string& path, const CarmenReadOptions& options) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  absl::StatusOr<std::string> text = ReadFile(path, options.max_input_bytes);
  if (!text.ok()) return text.status();
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(*text, options);
  if (!log.ok()) {
    return absl::Status(log.status().code(), absl::StrCat(path, ": ", log.status().message()));
  }
  return log;
}

absl::StatusOr<std::string> DecompressLogBytes(std::string data, int64_t max_bytes) {
  const bool gzip = data.size() >= 2 && static_cast<unsigned char>(data[0]) == 0x1f &&
                    static_cast<unsigned char>(data[1]) == 0x8b;
  if (!gzip) {
    if (static_cast<int64_t>(data.size()) > max_bytes) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the log is larger than ", max_bytes, " bytes"));
    }
    return data;
  }
  z_stream z{};
  // 15 + 16: a gzip wrapper is expected.
  if (inflateInit2(&z, 15 + 16) != Z_OK) return absl::InternalError("inflateInit2 failed");
  std::string out;
  size_t in_offset = 0;
  absl::Status status;
  while (true) {
    const size_t remaining = data.size() - in_offset;
    z.next_in = reinterpret_cast<Bytef*>(data.data() + in_offset);
    z.avail_in = static_cast<uInt>(std::min<size_t>(remaining, size_t{1} << 30));
    const size_t before_in = z.avail_in;
    const size_t old_size = out.size();
    out.resize(old_size + kIoChunkBytes);
    z.next_out = reinterpret_cast<Bytef*>(out.data() + old_size);
    z.avail_out = static_cast<uInt>(kIoChunkBytes);
    const int rc = inflate(&z, Z_NO_FLUSH);
    const bool output_room_left = z.avail_out > 0;
    out.resize(old_size + (kIoChunkBytes - z.avail_out));
    in_offset += before_in - z.avail_in;
    if (static_cast<int64_t>(out.size()) > max_bytes) {
      status = absl::ResourceExhaustedError(
          absl::StrCat("the log is larger than ", max_bytes, " bytes once decompressed"));
      break;
    }
    if (rc == Z_STREAM_END) {
      if (in_offset == data.size()) break;
      inflateReset(&z);  // another gzip member follows
      continue;
    }
    if (rc == Z_OK && !(output_room_left && in_offset == data.size())) continue;
    status = rc == Z_OK || rc == Z_BUF_ERROR
                 ? absl::DataLossError("truncated gzip data")
                 : absl::DataLossError(absl::StrCat(
                       "corrupt gzip data: ", z.msg != nullptr ? z.msg : "inflate failed"));
    break;
  }
  inflateEnd(&z);
  if (!status.ok()) return status;
  return out;
}

absl::StatusOr<std::string> FormatCarmenRecord(const CarmenRecord& record) {
  if (const auto* laser = std::get_if<LaserRecord>(&record)) return FormatLaser(*laser);
  if (const auto* odom = std::get_if<OdometryRecord>(&record)) return FormatOdometry(*odom);
  if (const auto* truth = std::get_if<TruePoseRecord>(&record)) return FormatTruePose(*truth);
  return FormatParam(std::get<ParamRecord>(record));
}

absl::StatusOr<std::string> FormatCarmenLog(const CarmenLog& log) {
  std::string text;
  for (size_t i = 0; i < log.records.size(); ++i) {
    absl::StatusOr<std::string> line = FormatCarmenRecord(log.records[i]);
    if (!line.ok()) {
      return absl::Status(line.status().code(),
                          absl::StrFormat("record %d: %s", i, line.status().message()));
    }
    text.append(*line);
    text.push_back('\n');
  }
  return text;
}

absl::Status WriteCarmenLog(const CarmenLog& log, const std::string& path) {
  absl::StatusOr<std::string> text = FormatCarmenLog(log);
  if (!text.ok()) return text.status();
  return absl::EndsWith(path, ".gz") ? WriteGzip(*text, path) : WritePlain(*text, path);
}

}  // namespace panoloc::hw

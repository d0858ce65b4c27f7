#include "hw/carmen_log.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"

namespace panoloc::hw {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
// Angles are start + u * increment in double arithmetic; comparisons against closed forms.
constexpr double kAngleTol = 1e-12;

std::string ExcerptPath(const std::string& name) {
  return std::string(PANOLOC_SOURCE_DIR "/tests/data/") + name;
}

std::string DataDir() {
  if (const char* env = std::getenv("PANOLOC_DATA_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return PANOLOC_SOURCE_DIR "/../shared/data";
}

// A path private to the running test: ctest runs tests (and the parameters of one test) in
// parallel processes, which must not share a file.
std::string TempPath(const std::string& name) {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string test =
      info == nullptr ? "none" : absl::StrCat(info->test_suite_name(), "_", info->name());
  for (char& c : test) {
    if (c == '/') c = '_';
  }
  return (std::filesystem::path(::testing::TempDir()) /
          absl::StrCat("carmen_log_test_", ::getpid(), "_", test, "_", name))
      .string();
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

// The decompressed text of a gzip file, read with zlib directly (independent of the reader).
std::string Gunzip(const std::string& path) {
  gzFile gz = gzopen(path.c_str(), "rb");
  std::string text;
  if (gz == nullptr) return text;
  char buf[65536];
  int n;
  while ((n = gzread(gz, buf, sizeof(buf))) > 0) text.append(buf, n);
  gzclose(gz);
  return text;
}

CarmenReadOptions Lenient() {
  CarmenReadOptions options;
  options.strict = false;
  return options;
}

// ----- Field-by-field comparison. Doubles must be identical (NaN equals NaN).

bool Same(double a, double b) { return (std::isnan(a) && std::isnan(b)) || a == b; }

void Check(bool ok, const std::string& what, std::vector<std::string>* diffs) {
  if (!ok) diffs->push_back(what);
}

void ComparePose(const core::Pose2& a, const core::Pose2& b, const std::string& what,
                 std::vector<std::string>* d) {
  if (!Same(a.x(), b.x()) || !Same(a.y(), b.y()) || !Same(a.phi(), b.phi())) {
    d->push_back(absl::StrCat(what, " ", a.DebugString(), " vs ", b.DebugString()));
  }
}

void CompareScan(const core::Scan& a, const core::Scan& b, std::vector<std::string>* d) {
  Check(a.size() == b.size(), absl::StrCat("scan size ", a.size(), " vs ", b.size()), d);
  if (a.size() != b.size()) return;
  for (int u = 0; u < a.size(); ++u) {
    if (!Same(a.range_m(u), b.range_m(u))) d->push_back(absl::StrCat("range ", u));
    if (!Same(a.angle_rad(u), b.angle_rad(u))) d->push_back(absl::StrCat("angle ", u));
    if (a.valid(u) != b.valid(u)) d->push_back(absl::StrCat("valid ", u));
  }
  Check(a.amplitudes() == b.amplitudes(), "amplitudes", d);
  Check(a.num_valid() == b.num_valid(), "num_valid", d);
  Check(Same(a.stamp_s(), b.stamp_s()), "stamp", d);
  const core::SensorInfo& sa = a.sensor();
  const core::SensorInfo& sb = b.sensor();
  Check(Same(sa.field_of_view_rad, sb.field_of_view_rad) &&
            Same(sa.angular_resolution_rad, sb.angular_resolution_rad) &&
            Same(sa.min_range_m, sb.min_range_m) && Same(sa.max_range_m, sb.max_range_m),
        "sensor", d);
}

void CompareRecords(const CarmenRecord& ra, const CarmenRecord& rb, std::vector<std::string>* d) {
  Check(ra.index() == rb.index(), "record type", d);
  if (ra.index() != rb.index()) return;
  if (const auto* a = std::get_if<LaserRecord>(&ra)) {
    const auto& b = std::get<LaserRecord>(rb);
    Check(a->kind == b.kind, "kind", d);
    CompareScan(a->scan, b.scan, d);
    const LaserConfig& ca = a->config;
    const LaserConfig& cb = b.config;
    Check(ca.laser_type == cb.laser_type && Same(ca.start_angle_rad, cb.start_angle_rad) &&
              Same(ca.field_of_view_rad, cb.field_of_view_rad) &&
              Same(ca.angular_resolution_rad, cb.angular_resolution_rad) &&
              Same(ca.maximum_range_m, cb.maximum_range_m) && Same(ca.accuracy_m, cb.accuracy_m) &&
              ca.remission_mode == cb.remission_mode,
          "config", d);
    Check(a->remissions.size() == b.remissions.size(), "remission count", d);
    for (size_t i = 0; i < a->remissions.size() && i < b.remissions.size(); ++i) {
      if (!Same(a->remissions[i], b.remissions[i])) d->push_back(absl::StrCat("remission ", i));
    }
    ComparePose(a->laser_pose, b.laser_pose, "laser_pose", d);
    ComparePose(a->odom_pose, b.odom_pose, "odom_pose", d);
    Check(Same(a->tv_mps, b.tv_mps) && Same(a->rv_radps, b.rv_radps) &&
              Same(a->forward_safety_dist_m, b.forward_safety_dist_m) &&
              Same(a->side_safety_dist_m, b.side_safety_dist_m) &&
              Same(a->turn_axis_m, b.turn_axis_m),
          "robot state", d);
    Check(Same(a->timestamp_s, b.timestamp_s) && a->host == b.host &&
              Same(a->logger_timestamp_s, b.logger_timestamp_s),
          "stamps/host", d);
  } else if (const auto* a = std::get_if<OdometryRecord>(&ra)) {
    const auto& b = std::get<OdometryRecord>(rb);
    ComparePose(a->pose, b.pose, "pose", d);
    Check(Same(a->tv_mps, b.tv_mps) && Same(a->rv_radps, b.rv_radps) &&
              Same(a->accel_mps2, b.accel_mps2),
          "velocities", d);
    Check(Same(a->timestamp_s, b.timestamp_s) && a->host == b.host &&
              Same(a->logger_timestamp_s, b.logger_timestamp_s),
          "stamps/host", d);
  } else if (const auto* a = std::get_if<TruePoseRecord>(&ra)) {
    const auto& b = std::get<TruePoseRecord>(rb);
    ComparePose(a->true_pose, b.true_pose, "true_pose", d);
    ComparePose(a->odom_pose, b.odom_pose, "odom_pose", d);
    Check(Same(a->timestamp_s, b.timestamp_s) && a->host == b.host &&
              Same(a->logger_timestamp_s, b.logger_timestamp_s),
          "stamps/host", d);
  } else {
    const auto& a2 = std::get<ParamRecord>(ra);
    const auto& b = std::get<ParamRecord>(rb);
    Check(a2.name == b.name && a2.value == b.value && a2.layout == b.layout &&
              Same(a2.timestamp_s, b.timestamp_s) && a2.host == b.host &&
              Same(a2.logger_timestamp_s, b.logger_timestamp_s),
          absl::StrCat("param ", a2.name, " vs ", b.name), d);
  }
}

// Empty when both logs hold the same records; else the first differences.
std::string LogDiff(const CarmenLog& a, const CarmenLog& b) {
  if (a.records.size() != b.records.size()) {
    return absl::StrCat("record counts ", a.records.size(), " vs ", b.records.size());
  }
  for (size_t i = 0; i < a.records.size(); ++i) {
    std::vector<std::string> diffs;
    CompareRecords(a.records[i], b.records[i], &diffs);
    if (!diffs.empty()) {
      diffs.resize(std::min<size_t>(diffs.size(), 5));
      return absl::StrCat("record ", i, ": ", absl::StrJoin(diffs, "; "));
    }
  }
  return "";
}

// Formats, reparses with the same options and checks every field came back.
void ExpectRoundTrip(const CarmenLog& log, const CarmenReadOptions& options = {}) {
  absl::StatusOr<std::string> text = FormatCarmenLog(log);
  ASSERT_TRUE(text.ok()) << text.status();
  absl::StatusOr<CarmenLog> back = ParseCarmenLog(*text, options);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(LogDiff(log, *back), "");
  absl::StatusOr<std::string> again = FormatCarmenLog(*back);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(*again, *text);
}

// Every digit of a double, so test lines carry exactly the values the test states.
std::string Num(double v) { return absl::StrFormat("%.17g", v); }

// A ROBOTLASER1 line with `n` readings 1.0, 1.01, ... over the given geometry.
std::string RobotLaserLine(double start, double fov, double res, int n, int remission_mode,
                           const std::vector<double>& remissions) {
  std::vector<std::string> f = {"ROBOTLASER1",  "0",    Num(start), Num(fov),
                                Num(res),       "81.9", "0.01",     absl::StrCat(remission_mode),
                                absl::StrCat(n)};
  for (int u = 0; u < n; ++u) f.push_back(Num(1.0 + 0.01 * u));
  f.push_back(absl::StrCat(remissions.size()));
  for (double r : remissions) f.push_back(Num(r));
  for (const char* s : {"1.5", "-2.25", "0.5", "1.4", "-2.2", "0.45", "0.3", "-0.1", "0.6", "0.35",
                        "0.2", "1071078718.462", "merci", "1071078718.463"}) {
    f.push_back(s);
  }
  return absl::StrJoin(f, " ");
}

// ----- Options.

TEST(CarmenReadOptionsTest, DefaultsArePinned) {
  const CarmenReadOptions options;
  EXPECT_TRUE(options.strict);
  EXPECT_DOUBLE_EQ(options.old_laser_start_angle_rad, -kPi / 2.0);
  EXPECT_DOUBLE_EQ(options.old_laser_field_of_view_rad, kPi);
  EXPECT_DOUBLE_EQ(options.min_range_m, 0.0);
  EXPECT_DOUBLE_EQ(options.max_range_m, 50.0);
  EXPECT_EQ(options.max_recorded_skips, 20);
  EXPECT_EQ(options.max_input_bytes, int64_t{1} << 30);
  EXPECT_TRUE(Validate(options).ok());
}

TEST(CarmenReadOptionsTest, ValidateRefusesBadValues) {
  std::vector<CarmenReadOptions> bad(7);
  bad[0].old_laser_start_angle_rad = std::nan("");
  bad[1].old_laser_field_of_view_rad = 0.0;
  bad[2].old_laser_field_of_view_rad = 7.0;
  bad[3].min_range_m = -1.0;
  bad[4].max_range_m = 0.0;
  bad[5].max_recorded_skips = -1;
  bad[6].max_input_bytes = 0;
  for (size_t i = 0; i < bad.size(); ++i) {
    EXPECT_EQ(Validate(bad[i]).code(), absl::StatusCode::kInvalidArgument) << "case " << i;
    EXPECT_EQ(ParseCarmenLog("", bad[i]).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

// ----- The Radish excerpts in tests/data.

struct ExcerptCase {
  std::string file;
  int lines;
  int flaser;
  int odom;
  int param;
  int beams;
  // First FLASER line: first and last range, laser pose x, timestamp.
  double first_range;
  double last_range;
  double pose_x;
  double timestamp;
};

class RadishExcerptTest : public ::testing::TestWithParam<ExcerptCase> {};

TEST_P(RadishExcerptTest, ParsesWithExpectedCountsAndGeometry) {
  const ExcerptCase& c = GetParam();
  absl::StatusOr<CarmenLog> log = ReadCarmenLog(ExcerptPath(c.file));
  ASSERT_TRUE(log.ok()) << log.status();
  const CarmenReadStats& stats = log->stats;
  EXPECT_EQ(stats.lines, c.lines);
  EXPECT_EQ(stats.comment_lines, 2);
  EXPECT_EQ(stats.empty_lines, 0);
  EXPECT_EQ(stats.skipped_lines, 0);
  EXPECT_EQ(stats.records, c.flaser + c.odom + c.param);
  EXPECT_EQ(stats.records_by_type.at("FLASER"), c.flaser);
  EXPECT_EQ(stats.records_by_type.at("ODOM"), c.odom);
  EXPECT_EQ(stats.records_by_type.at("PARAM"), c.param);
  EXPECT_EQ(stats.unknown_type_lines, c.flaser - 1);
  EXPECT_EQ(stats.unknown_types.at("NEFF"), c.flaser - 1);
  EXPECT_EQ(log->records.size(), static_cast<size_t>(stats.records));
  ASSERT_TRUE(std::holds_alternative<ParamRecord>(log->records.front()));

  const std::vector<const LaserRecord*> lasers = log->RecordsOf<LaserRecord>();
  ASSERT_EQ(lasers.size(), static_cast<size_t>(c.flaser));
  const double increment = kPi / c.beams;  // 1 deg for 180 beams, 0.5 deg for 360
  for (const LaserRecord* laser : lasers) {
    const core::Scan& scan = laser->scan;
    EXPECT_EQ(laser->kind, LaserKind::kFlaser);
    ASSERT_EQ(scan.size(), c.beams);
    EXPECT_NEAR(scan.angle_rad(0), -kPi / 2.0, kAngleTol);
    EXPECT_NEAR(scan.angle_rad(1) - scan.angle_rad(0), increment, kAngleTol);
    EXPECT_NEAR(scan.angle_rad(c.beams - 1), kPi / 2.0 - increment, kAngleTol);
    EXPECT_DOUBLE_EQ(scan.sensor().field_of_view_rad, kPi);
    EXPECT_DOUBLE_EQ(scan.sensor().angular_resolution_rad, increment);
    EXPECT_FALSE(scan.IsPanoramic());
    EXPECT_EQ(scan.stamp_s(), laser->timestamp_s);
    EXPECT_EQ(laser->host, "pippo");
    EXPECT_DOUBLE_EQ(laser->config.angular_resolution_rad, increment);
  }
  const LaserRecord& first = *lasers.front();
  EXPECT_DOUBLE_EQ(first.scan.range_m(0), c.first_range);
  EXPECT_DOUBLE_EQ(first.scan.range_m(c.beams - 1), c.last_range);
  EXPECT_DOUBLE_EQ(first.laser_pose.x(), c.pose_x);
  EXPECT_DOUBLE_EQ(first.odom_pose.x(), c.pose_x);  // corrected logs: both poses are the same
  EXPECT_DOUBLE_EQ(first.timestamp_s, c.timestamp);
  EXPECT_DOUBLE_EQ(first.logger_timestamp_s, c.timestamp);
  EXPECT_EQ(log->Scans().size(), static_cast<size_t>(c.flaser));
  EXPECT_TRUE(log->Scans(LaserKind::kRlaser).empty());
}

TEST_P(RadishExcerptTest, RangesAreFiniteAndNoReturnReadingsAreInvalid) {
  const ExcerptCase& c = GetParam();
  absl::StatusOr<CarmenLog> log = ReadCarmenLog(ExcerptPath(c.file));
  ASSERT_TRUE(log.ok()) << log.status();
  int no_return = 0;
  for (const LaserRecord* laser : log->RecordsOf<LaserRecord>()) {
    const core::Scan& scan = laser->scan;
    EXPECT_GT(scan.num_valid(), scan.size() / 4) << scan.DebugString();
    for (int u = 0; u < scan.size(); ++u) {
      const double r = scan.range_m(u);
      ASSERT_TRUE(std::isfinite(r));
      ASSERT_GT(r, 0.0);
      // The logs mark "no return" with ~81.9 m (intel, freiburg) or 50 m (aces).
      const bool marked_no_return = r >= 50.0;
      EXPECT_EQ(scan.valid(u), !marked_no_return) << "range " << r;
      no_return += marked_no_return ? 1 : 0;
    }
  }
  EXPECT_GT(no_return, 0);
}

TEST_P(RadishExcerptTest, RoundTripIsLossless) {
  absl::StatusOr<CarmenLog> log = ReadCarmenLog(ExcerptPath(GetParam().file));
  ASSERT_TRUE(log.ok()) << log.status();
  ExpectRoundTrip(*log);
}

TEST_P(RadishExcerptTest, GzipIsDetectedByMagicNotByName) {
  const std::string gz_path = ExcerptPath(GetParam().file);
  absl::StatusOr<CarmenLog> from_gz = ReadCarmenLog(gz_path);
  ASSERT_TRUE(from_gz.ok()) << from_gz.status();

  // The same gzip bytes under a plain name.
  const std::string disguised = TempPath("disguised_gzip.txt");
  WriteBytes(disguised, ReadBytes(gz_path));
  absl::StatusOr<CarmenLog> from_disguised = ReadCarmenLog(disguised);
  ASSERT_TRUE(from_disguised.ok()) << from_disguised.status();
  EXPECT_EQ(LogDiff(*from_gz, *from_disguised), "");

  // The decompressed text under a .gz name.
  const std::string text = Gunzip(gz_path);
  ASSERT_FALSE(text.empty());
  const std::string plain_named_gz = TempPath("plain_text.log.gz");
  WriteBytes(plain_named_gz, text);
  absl::StatusOr<CarmenLog> from_plain = ReadCarmenLog(plain_named_gz);
  ASSERT_TRUE(from_plain.ok()) << from_plain.status();
  EXPECT_EQ(LogDiff(*from_gz, *from_plain), "");
  EXPECT_EQ(from_plain->stats.lines, from_gz->stats.lines);

  absl::StatusOr<CarmenLog> parsed = ParseCarmenLog(text);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(LogDiff(*from_gz, *parsed), "");
}

INSTANTIATE_TEST_SUITE_P(Excerpts, RadishExcerptTest,
                         ::testing::Values(ExcerptCase{"intel-excerpt.log.gz", 1362, 60, 1239, 2,
                                                       180, 1.09, 1.23, 0.600266, 32.9068},
                                           ExcerptCase{"aces-excerpt.log.gz", 1348, 60, 1223, 4,
                                                       180, 6.66, 1.64, 0.89706, 21.0199},
                                           ExcerptCase{"freiburg-079-excerpt.log.gz", 433, 60, 125,
                                                       187, 360, 1.65, 1.0, 0.00123601, 0.227623}),
                         [](const ::testing::TestParamInfo<ExcerptCase>& info) {
                           return info.param.file.substr(0, info.param.file.find('-'));
                         });

TEST(CarmenLogTest, ParamLayoutsOfTheRadishLogsAreKept) {
  absl::StatusOr<CarmenLog> intel = ReadCarmenLog(ExcerptPath("intel-excerpt.log.gz"));
  ASSERT_TRUE(intel.ok()) << intel.status();
  const ParamRecord& bare = std::get<ParamRecord>(intel->records[0]);
  EXPECT_EQ(bare.name, "robot_frontlaser_offset");
  EXPECT_EQ(bare.value, "0.0");
  EXPECT_EQ(bare.layout, ParamRecord::Layout::kHostOnly);
  EXPECT_EQ(bare.host, "nohost");
  EXPECT_EQ(bare.logger_timestamp_s, 0.0);

  absl::StatusOr<CarmenLog> freiburg = ReadCarmenLog(ExcerptPath("freiburg-079-excerpt.log.gz"));
  ASSERT_TRUE(freiburg.ok()) << freiburg.status();
  const ParamRecord& full = std::get<ParamRecord>(freiburg->records[0]);
  EXPECT_EQ(full.name, "robot_allow_rear_motion");
  EXPECT_EQ(full.value, "off");
  EXPECT_EQ(full.layout, ParamRecord::Layout::kFull);
  EXPECT_DOUBLE_EQ(full.timestamp_s, 1071078718.462310);
  EXPECT_EQ(full.host, "merci");
  EXPECT_DOUBLE_EQ(full.logger_timestamp_s, 1071078718.462309);
}

// ----- Every full log in the shared data directory.

struct ReadmeFacts {
  int keyframes;
  int beams;
  int odom;
  int param;
  int no_return_readings;  // counted with zcat | awk: readings >= 50 m
};

TEST(CarmenLogFullDataTest, EveryLogInTheDataDirectoryParsesStrictly) {
  const std::filesystem::path dir = DataDir();
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    GTEST_SKIP() << "data directory " << dir
                 << " is absent; set PANOLOC_DATA_DIR to the directory holding radish/";
  }
  // The README of radish/ (keyframes, beams); the other counts read off the files.
  const std::map<std::string, ReadmeFacts> readme = {
      {"intel-corrected.log.gz", {910, 180, 14541, 2, 4172}},
      {"aces-corrected.log.gz", {440, 180, 7814, 4, 620}},
      {"freiburg-079-corrected.log.gz", {4791, 360, 9725, 187, 36004}},
  };
  int logs = 0;
  int known = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_regular_file() || !(name.ends_with(".log") || name.ends_with(".log.gz"))) {
      continue;
    }
    ++logs;
    SCOPED_TRACE(entry.path().string());
    absl::StatusOr<CarmenLog> log = ReadCarmenLog(entry.path().string());
    ASSERT_TRUE(log.ok()) << log.status();
    EXPECT_EQ(log->stats.skipped_lines, 0);
    EXPECT_GT(log->stats.records, 0);
    const auto it = readme.find(name);
    if (it == readme.end()) continue;
    ++known;
    const ReadmeFacts& facts = it->second;
    EXPECT_EQ(log->stats.records_by_type["FLASER"], facts.keyframes);
    EXPECT_EQ(log->stats.records_by_type["ODOM"], facts.odom);
    EXPECT_EQ(log->stats.records_by_type["PARAM"], facts.param);
    EXPECT_EQ(log->stats.unknown_types["NEFF"], facts.keyframes);
    int invalid = 0;
    for (const LaserRecord* laser : log->RecordsOf<LaserRecord>()) {
      ASSERT_EQ(laser->scan.size(), facts.beams);
      invalid += laser->scan.size() - laser->scan.num_valid();
    }
    EXPECT_EQ(invalid, facts.no_return_readings);
    ExpectRoundTrip(*log);
  }
  if (logs == 0) GTEST_SKIP() << "no *.log or *.log.gz files under " << dir;
  if (std::filesystem::is_directory(dir / "radish", ec)) {
    EXPECT_EQ(known, 3);
  }
}

// ----- Old-style laser geometry.

std::string FlaserLine(int n, const std::string& type = "FLASER") {
  std::vector<std::string> f = {type, absl::StrCat(n)};
  for (int u = 0; u < n; ++u) f.push_back("2.5");
  for (const char* s : {"1", "2", "0.5", "1", "2", "0.5", "10.25", "host", "10.5"}) f.push_back(s);
  return absl::StrJoin(f, " ");
}

TEST(CarmenLogTest, OldLaserIncrementFollowsTheBeamCountRule) {
  struct Case {
    int n;
    double increment;
    double last;
  };
  for (const Case& c : {Case{180, 1.0 * kDeg, 89.0 * kDeg}, Case{181, 1.0 * kDeg, 90.0 * kDeg},
                        Case{360, 0.5 * kDeg, 89.5 * kDeg}, Case{361, 0.5 * kDeg, 90.0 * kDeg},
                        Case{1, kPi, -90.0 * kDeg}}) {
    absl::StatusOr<CarmenLog> log = ParseCarmenLog(FlaserLine(c.n));
    ASSERT_TRUE(log.ok()) << log.status();
    const core::Scan& scan = std::get<LaserRecord>(log->records[0]).scan;
    ASSERT_EQ(scan.size(), c.n);
    EXPECT_NEAR(scan.angle_rad(0), -kPi / 2.0, kAngleTol) << c.n;
    EXPECT_NEAR(scan.angle_rad(c.n - 1), c.last, kAngleTol) << c.n;
    EXPECT_NEAR(scan.sensor().angular_resolution_rad, c.increment, kAngleTol) << c.n;
  }
}

TEST(CarmenLogTest, OldLaserGeometryIsConfigurable) {
  CarmenReadOptions options;
  options.old_laser_start_angle_rad = -kPi;
  options.old_laser_field_of_view_rad = 2.0 * kPi;
  options.max_range_m = 2.0;
  for (int n : {360, 361}) {
    absl::StatusOr<CarmenLog> log = ParseCarmenLog(FlaserLine(n, "RLASER"), options);
    ASSERT_TRUE(log.ok()) << log.status();
    const LaserRecord& laser = std::get<LaserRecord>(log->records[0]);
    EXPECT_EQ(laser.kind, LaserKind::kRlaser);
    EXPECT_TRUE(laser.scan.IsPanoramic());
    EXPECT_NEAR(laser.scan.angle_rad(0), -kPi, kAngleTol);
    // A full turn never repeats its first beam: 2*pi / n for odd n too.
    EXPECT_NEAR(laser.scan.angle_rad(1) - laser.scan.angle_rad(0), 2.0 * kPi / n, kAngleTol);
    EXPECT_EQ(laser.scan.num_valid(), 0);  // 2.5 m readings at a 2 m max range
    ExpectRoundTrip(*log, options);
  }
}

TEST(CarmenLogTest, NonFiniteRangesAreInvalidSamplesNotErrors) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog("FLASER 4 1.5 nan inf -inf 0 0 0 0 0 0 1 h 1\n");
  ASSERT_TRUE(log.ok()) << log.status();
  const core::Scan& scan = std::get<LaserRecord>(log->records[0]).scan;
  EXPECT_EQ(scan.num_valid(), 1);
  EXPECT_TRUE(std::isnan(scan.range_m(1)));
  ExpectRoundTrip(*log);
}

// ----- ROBOTLASER1 and RAWLASER1.

TEST(CarmenLogTest, RobotLaserWithFullTurnIsPanoramic) {
  std::vector<double> remissions(360);
  for (int u = 0; u < 360; ++u) remissions[u] = u / 359.0;
  // CARMEN writes these with %f: 2*pi as 6.283185 and 1 deg as 0.017453.
  const std::string line =
      RobotLaserLine(-3.141593, 6.283185, 0.017453, 360, kCarmenRemissionNormalized, remissions);
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(line);
  ASSERT_TRUE(log.ok()) << log.status();
  const LaserRecord& laser = std::get<LaserRecord>(log->records[0]);
  EXPECT_EQ(laser.kind, LaserKind::kRobotLaser1);
  const core::Scan& scan = laser.scan;
  ASSERT_EQ(scan.size(), 360);
  EXPECT_TRUE(scan.IsPanoramic());
  EXPECT_DOUBLE_EQ(scan.sensor().field_of_view_rad, 2.0 * kPi);
  EXPECT_NEAR(scan.angle_rad(1) - scan.angle_rad(0), 2.0 * kPi / 360.0, kAngleTol);
  EXPECT_LT(scan.angle_rad(359) - scan.angle_rad(0), 2.0 * kPi);
  EXPECT_DOUBLE_EQ(scan.angle_rad(0), -3.141593);
  EXPECT_DOUBLE_EQ(scan.sensor().max_range_m, 81.9);  // the logged maximum_range
  // Raw config as logged.
  EXPECT_EQ(laser.config.laser_type, kCarmenSickLms);
  EXPECT_DOUBLE_EQ(laser.config.field_of_view_rad, 6.283185);
  EXPECT_DOUBLE_EQ(laser.config.angular_resolution_rad, 0.017453);
  EXPECT_DOUBLE_EQ(laser.config.accuracy_m, 0.01);
  EXPECT_EQ(laser.config.remission_mode, kCarmenRemissionNormalized);
  // Remissions: raw doubles and 8-bit amplitudes.
  ASSERT_EQ(laser.remissions.size(), 360u);
  EXPECT_DOUBLE_EQ(laser.remissions[359], 1.0);
  ASSERT_TRUE(scan.has_amplitudes());
  EXPECT_EQ(scan.amplitude(0), 0);
  EXPECT_EQ(scan.amplitude(359), 255);
  // Poses and robot state.
  EXPECT_DOUBLE_EQ(laser.laser_pose.x(), 1.5);
  EXPECT_DOUBLE_EQ(laser.laser_pose.phi(), 0.5);
  EXPECT_DOUBLE_EQ(laser.odom_pose.y(), -2.2);
  EXPECT_DOUBLE_EQ(laser.tv_mps, 0.3);
  EXPECT_DOUBLE_EQ(laser.rv_radps, -0.1);
  EXPECT_DOUBLE_EQ(laser.forward_safety_dist_m, 0.6);
  EXPECT_DOUBLE_EQ(laser.side_safety_dist_m, 0.35);
  EXPECT_DOUBLE_EQ(laser.turn_axis_m, 0.2);
  EXPECT_DOUBLE_EQ(laser.timestamp_s, 1071078718.462);
  EXPECT_EQ(laser.host, "merci");
  EXPECT_DOUBLE_EQ(laser.logger_timestamp_s, 1071078718.463);
  ExpectRoundTrip(*log);
}

TEST(CarmenLogTest, RobotLaserUsesTheLoggedResolutionBelowAFullTurn) {
  const std::string line = RobotLaserLine(-1.5708, 3.1416, 0.0087266, 361, 0, {});
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(line);
  ASSERT_TRUE(log.ok()) << log.status();
  const core::Scan& scan = std::get<LaserRecord>(log->records[0]).scan;
  EXPECT_FALSE(scan.IsPanoramic());
  EXPECT_FALSE(scan.has_amplitudes());
  EXPECT_DOUBLE_EQ(scan.angle_rad(0), -1.5708);
  EXPECT_NEAR(scan.angle_rad(360), -1.5708 + 360 * 0.0087266, kAngleTol);
}

TEST(CarmenLogTest, RawLaserAndDirectRemissions) {
  const std::string line =
      "RAWLASER1 2 -2.0944 4.18879 0.0061359 5.6 0.03 1 3 0.5 5.6 1.2 3 12.4 300 -5 "
      "7.5 urg 7.6\n";
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(line);
  ASSERT_TRUE(log.ok()) << log.status();
  const LaserRecord& laser = std::get<LaserRecord>(log->records[0]);
  EXPECT_EQ(laser.kind, LaserKind::kRawLaser1);
  EXPECT_EQ(laser.config.laser_type, kCarmenHokuyoUrg);
  EXPECT_EQ(laser.scan.num_valid(), 2);  // 5.6 is at the logged 5.6 m maximum
  ASSERT_TRUE(laser.scan.has_amplitudes());
  EXPECT_EQ(laser.scan.amplitudes(), (std::vector<uint8_t>{12, 255, 0}));
  EXPECT_EQ(laser.laser_pose.x(), 0.0);
  EXPECT_EQ(laser.host, "urg");
  ExpectRoundTrip(*log);
}

// ----- Mixed records, files.

constexpr char kMixedLog[] =
    "# a comment\n"
    "\n"
    "PARAM robot_use_laser on\n"
    "PARAM robot_frontlaser_offset 0.0 nohost 0\n"
    "PARAM laser_front_laser_type LMS 1071078718.467667 merci 1071078718.467666\n"
    "ODOM 1.25 -3.5 3.0 0.2 -0.05 0.01 1.5 pippo 1.5000001\n"
    "TRUEPOS 1.2 -3.4 -3.1 1.25 -3.5 3.0 1.6 sim 1.6\n"
    "NEFF 30\n"
    "FLASER 3 1.5 81.83 0.25 0.1 0.2 0.3 0.1 0.2 0.3 1.7 pippo 1.7\r\n"
    "SYNC whatever\n"
    "ODOM 1.3 -3.5 3.1 0.2 -0.05 0.01 1.8 pippo 1.8";

TEST(CarmenLogTest, ParsesAllRecordTypesInFileOrder) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(kMixedLog);
  ASSERT_TRUE(log.ok()) << log.status();
  const CarmenReadStats& stats = log->stats;
  EXPECT_EQ(stats.lines, 11);
  EXPECT_EQ(stats.comment_lines, 1);
  EXPECT_EQ(stats.empty_lines, 1);
  EXPECT_EQ(stats.records, 7);
  EXPECT_EQ(stats.unknown_type_lines, 2);
  EXPECT_EQ(stats.unknown_types, (std::map<std::string, int64_t>{{"NEFF", 1}, {"SYNC", 1}}));
  ASSERT_EQ(log->records.size(), 7u);
  EXPECT_EQ(std::get<ParamRecord>(log->records[0]).layout, ParamRecord::Layout::kBare);
  EXPECT_EQ(std::get<ParamRecord>(log->records[1]).layout, ParamRecord::Layout::kHostOnly);
  EXPECT_EQ(std::get<ParamRecord>(log->records[2]).layout, ParamRecord::Layout::kFull);
  const OdometryRecord& odom = std::get<OdometryRecord>(log->records[3]);
  EXPECT_DOUBLE_EQ(odom.pose.x(), 1.25);
  EXPECT_DOUBLE_EQ(odom.pose.phi(), 3.0);
  EXPECT_DOUBLE_EQ(odom.tv_mps, 0.2);
  EXPECT_DOUBLE_EQ(odom.rv_radps, -0.05);
  EXPECT_DOUBLE_EQ(odom.accel_mps2, 0.01);
  EXPECT_DOUBLE_EQ(odom.logger_timestamp_s, 1.5000001);
  const TruePoseRecord& truth = std::get<TruePoseRecord>(log->records[4]);
  EXPECT_DOUBLE_EQ(truth.true_pose.phi(), -3.1);
  EXPECT_DOUBLE_EQ(truth.odom_pose.y(), -3.5);
  EXPECT_EQ(truth.host, "sim");
  const LaserRecord& laser = std::get<LaserRecord>(log->records[5]);
  EXPECT_EQ(laser.host, "pippo");  // the '\r' of a CRLF line is not part of the host
  EXPECT_EQ(laser.scan.num_valid(), 2);
  EXPECT_FALSE(laser.scan.valid(1));
  EXPECT_EQ(log->RecordsOf<OdometryRecord>().size(), 2u);
  ExpectRoundTrip(*log);
}

TEST(CarmenLogTest, WritesAndReadsBackPlainAndGzipFiles) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(absl::StrCat(
      kMixedLog, "\n",
      RobotLaserLine(-kPi, 2.0 * kPi, 2.0 * kPi / 8.0, 8, 1, {1, 2, 3, 4, 5, 6, 7, 8})));
  ASSERT_TRUE(log.ok()) << log.status();
  for (const std::string name : {"written.log", "written.log.gz"}) {
    const std::string path = TempPath(name);
    ASSERT_TRUE(WriteCarmenLog(*log, path).ok());
    const std::string bytes = ReadBytes(path);
    ASSERT_GE(bytes.size(), 2u);
    const bool gzip = bytes[0] == '\x1f' && bytes[1] == '\x8b';
    EXPECT_EQ(gzip, name.ends_with(".gz")) << name;
    absl::StatusOr<CarmenLog> back = ReadCarmenLog(path);
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(LogDiff(*log, *back), "") << name;
  }
}

TEST(CarmenLogTest, FileErrors) {
  EXPECT_EQ(ReadCarmenLog(TempPath("does_not_exist.log")).status().code(),
            absl::StatusCode::kNotFound);

  // A gzip stream cut short.
  const std::string gz = ReadBytes(ExcerptPath("intel-excerpt.log.gz"));
  const std::string truncated = TempPath("truncated.log.gz");
  WriteBytes(truncated, gz.substr(0, gz.size() / 2));
  EXPECT_EQ(ReadCarmenLog(truncated).status().code(), absl::StatusCode::kDataLoss);

  // Gzip magic followed by garbage.
  const std::string corrupt = TempPath("corrupt.log");
  WriteBytes(corrupt, std::string("\x1f\x8b\x08\x00garbage garbage garbage", 27));
  EXPECT_EQ(ReadCarmenLog(corrupt).status().code(), absl::StatusCode::kDataLoss);

  // Size limits, compressed and plain.
  CarmenReadOptions small;
  small.max_input_bytes = 1000;
  EXPECT_EQ(ReadCarmenLog(ExcerptPath("intel-excerpt.log.gz"), small).status().code(),
            absl::StatusCode::kResourceExhausted);
  const std::string plain = TempPath("plain.log");
  WriteBytes(plain, Gunzip(ExcerptPath("intel-excerpt.log.gz")));
  EXPECT_EQ(ReadCarmenLog(plain, small).status().code(), absl::StatusCode::kResourceExhausted);

  // Empty and one-byte files are plain text.
  const std::string empty = TempPath("empty.log");
  WriteBytes(empty, "");
  absl::StatusOr<CarmenLog> log = ReadCarmenLog(empty);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->stats.lines, 0);
  WriteBytes(empty, "\x1f");
  EXPECT_TRUE(ReadCarmenLog(empty).ok());

  // Strict parse errors name the file and the line.
  const std::string bad = TempPath("bad.log");
  WriteBytes(bad, "ODOM 1 2 3\n");
  absl::Status status = ReadCarmenLog(bad).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()), HasSubstr("bad.log: line 1: ODOM"));

  EXPECT_FALSE(WriteCarmenLog(*ParseCarmenLog(kMixedLog), "/nonexistent_dir/x.log").ok());
}

TEST(CarmenLogTest, FormatRefusesRecordsThatWouldNotReadBack) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(kMixedLog);
  ASSERT_TRUE(log.ok()) << log.status();
  {
    CarmenLog copy = *log;
    std::get<OdometryRecord>(copy.records[3]).host = "two words";
    absl::Status status = FormatCarmenLog(copy).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(status.message()), HasSubstr("record 3"));
    EXPECT_EQ(WriteCarmenLog(copy, TempPath("refused.log")).code(),
              absl::StatusCode::kInvalidArgument);
  }
  {
    CarmenLog copy = *log;
    std::get<ParamRecord>(copy.records[0]).value = "";
    EXPECT_EQ(FormatCarmenLog(copy).status().code(), absl::StatusCode::kInvalidArgument);
  }
  {
    CarmenLog copy = *log;
    std::get<TruePoseRecord>(copy.records[4]).timestamp_s = std::nan("");
    EXPECT_EQ(FormatCarmenLog(copy).status().code(), absl::StatusCode::kInvalidArgument);
  }
  EXPECT_EQ(FormatCarmenRecord(LaserRecord{}).status().code(), absl::StatusCode::kInvalidArgument);
}

// ----- Malformed lines.

struct MalformedCase {
  std::string name;
  std::string line;
  std::string reason;
  std::string message;  // part of the error message
};

class MalformedLineTest : public ::testing::TestWithParam<MalformedCase> {};

std::string Surround(const std::string& bad_line) {
  return absl::StrCat("# header\nODOM 0 0 0 0 0 0 1 h 1\n", bad_line, "\nODOM 0 0 0 0 0 0 2 h 2\n");
}

TEST_P(MalformedLineTest, StrictModeNamesTheLine) {
  const MalformedCase& c = GetParam();
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(Surround(c.line));
  ASSERT_FALSE(log.ok());
  EXPECT_EQ(log.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(log.status().message()), StartsWith("line 3: "));
  EXPECT_THAT(std::string(log.status().message()), HasSubstr(c.message));
}

TEST_P(MalformedLineTest, LenientModeCountsAndSkips) {
  const MalformedCase& c = GetParam();
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(Surround(c.line), Lenient());
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->records.size(), 2u);
  EXPECT_EQ(log->stats.lines, 4);
  EXPECT_EQ(log->stats.skipped_lines, 1);
  EXPECT_EQ(log->stats.skipped_by_reason, (std::map<std::string, int64_t>{{c.reason, 1}}));
  ASSERT_EQ(log->stats.skipped_messages.size(), 1u);
  EXPECT_THAT(log->stats.skipped_messages[0], StartsWith("line 3: "));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, MalformedLineTest,
    ::testing::Values(
        MalformedCase{"FlaserMissingRange", "FLASER 3 1 2 0 0 0 0 0 0 1 h 1", "token_count",
                      "FLASER: expected 14 fields"},
        MalformedCase{"FlaserExtraToken", "FLASER 1 1 0 0 0 0 0 0 1 h 1 extra", "token_count",
                      "expected 12 fields"},
        MalformedCase{"FlaserNoCount", "FLASER", "token_count", "no reading count"},
        MalformedCase{"FlaserCountNotANumber", "FLASER abc 1 2", "bad_number",
                      "num_readings) is not an integer: 'abc'"},
        MalformedCase{"FlaserZeroReadings", "FLASER 0 0 0 0 0 0 0 1 h 1", "out_of_range",
                      "out of range"},
        MalformedCase{"FlaserNegativeCount", "FLASER -5 1 2", "out_of_range", "out of range"},
        MalformedCase{"FlaserHugeCount", "FLASER 99999999999999999999999 1", "out_of_range",
                      "out of range"},
        MalformedCase{"FlaserTooManyReadings", "FLASER 100001 1 2 3", "out_of_range",
                      "out of range"},
        MalformedCase{"FlaserBadRange", "FLASER 2 1 x 0 0 0 0 0 0 1 h 1", "bad_number",
                      "field 3 (range) is not a number: 'x'"},
        MalformedCase{"FlaserNanPose", "FLASER 1 1 nan 0 0 0 0 0 1 h 1", "non_finite",
                      "laser pose) is not finite"},
        MalformedCase{"FlaserBadTimestamp", "FLASER 1 1 0 0 0 0 0 0 1.2.3 h 1", "bad_number",
                      "timestamp"},
        MalformedCase{"OdomTooShort", "ODOM 1 2 3", "token_count", "ODOM: expected 10 fields"},
        MalformedCase{"OdomInfiniteStamp", "ODOM 0 0 0 0 0 0 inf h 1", "non_finite", "timestamp"},
        MalformedCase{"OdomHexGarbage", "ODOM 0x10 0 0 0 0 0 1 h 1", "bad_number", "'0x10'"},
        MalformedCase{"TrueposExtraToken", "TRUEPOS 0 0 0 0 0 0 1 h 1 2", "token_count",
                      "TRUEPOS: expected 10 fields"},
        MalformedCase{"ParamFourTokens", "PARAM a b c", "token_count", "PARAM: expected 3, 5"},
        MalformedCase{"ParamBadStamp", "PARAM a b nohost x", "bad_number", "logger timestamp"},
        MalformedCase{"RobotLaserTooShort", "ROBOTLASER1 0 -1.57 3.14", "token_count",
                      "at least 9 fields"},
        MalformedCase{"RobotLaserFovTooLarge", RobotLaserLine(-1.0, 7.0, 0.01, 3, 0, {}),
                      "out_of_range", "field_of_view 7 rad"},
        MalformedCase{"RobotLaserZeroResolution", RobotLaserLine(-1.0, 3.0, 0.0, 3, 0, {}),
                      "out_of_range", "angular_resolution 0"},
        MalformedCase{"RobotLaserSpansMoreThanATurn", RobotLaserLine(-1.0, 3.0, 0.1, 70, 0, {}),
                      "bad_scan", "2*pi"},
        MalformedCase{"RobotLaserRemissionCountMissing", "ROBOTLASER1 0 -1 3 0.1 80 0 0 2 1 1",
                      "token_count", "num_remissions need 12 fields"},
        MalformedCase{"RobotLaserRemissionCountWrong",
                      RobotLaserLine(-1.0, 3.0, 0.1, 3, 0, {1.0}) + " 1", "token_count",
                      "3 readings, 1 remissions"},
        MalformedCase{"RawLaserMissingHost", "RAWLASER1 0 -1 3 0.1 80 0 0 1 1 0 5 6", "token_count",
                      "expected 14 fields"}),
    [](const ::testing::TestParamInfo<MalformedCase>& info) { return info.param.name; });

TEST(CarmenLogTest, LenientModeKeepsABoundedNumberOfSkipMessages) {
  std::string text;
  for (int i = 0; i < 50; ++i) text += "ODOM 1\n";
  CarmenReadOptions options = Lenient();
  options.max_recorded_skips = 3;
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(text, options);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->stats.skipped_lines, 50);
  EXPECT_EQ(log->stats.skipped_messages.size(), 3u);
  EXPECT_EQ(log->stats.skipped_messages[2].substr(0, 8), "line 3: ");
}

TEST(CarmenLogTest, UnknownTypesAreCountedWithBoundedDetail) {
  std::string text;
  for (int i = 0; i < 300; ++i) text += absl::StrCat("TYPE", i, " 1 2 3\n");
  text += std::string(1000, 'X') + "\n";
  absl::StatusOr<CarmenLog> log = ParseCarmenLog(text);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->stats.unknown_type_lines, 301);
  EXPECT_EQ(log->stats.unknown_types.size(), static_cast<size_t>(kMaxDistinctUnknownTypes));
  EXPECT_TRUE(log->records.empty());
}

// ----- Never crash: truncations of real lines and seeded garbage.

TEST(CarmenLogTest, EveryTruncationOfRealLinesIsHandled) {
  const std::string text = Gunzip(ExcerptPath("freiburg-079-excerpt.log.gz"));
  std::vector<std::string> lines;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (absl::StartsWith(line, "FLASER") && lines.empty()) lines.emplace_back(line);
  }
  std::vector<double> remissions(181, 0.5);
  lines.push_back(RobotLaserLine(-kPi / 2, kPi, kDeg, 181, 2, remissions));
  lines.push_back("RAWLASER1 0 -1 3 0.1 80 0 0 2 1 1 0 5 host 6");
  lines.push_back("TRUEPOS 1 2 3 4 5 6 7 h 8");
  lines.push_back("PARAM a b 1 h 2");
  for (const std::string& line : lines) {
    ASSERT_TRUE(ParseCarmenLog(line).ok()) << line.substr(0, 40);
    for (size_t cut = 0; cut < line.size(); ++cut) {
      const std::string prefix = line.substr(0, cut);
      absl::StatusOr<CarmenLog> strict = ParseCarmenLog(prefix);
      if (!strict.ok()) {
        EXPECT_EQ(strict.status().code(), absl::StatusCode::kInvalidArgument);
      }
      absl::StatusOr<CarmenLog> lenient = ParseCarmenLog(prefix, Lenient());
      ASSERT_TRUE(lenient.ok()) << lenient.status();
      EXPECT_EQ(lenient->stats.records + lenient->stats.skipped_lines +
                    lenient->stats.unknown_type_lines + lenient->stats.empty_lines,
                lenient->stats.lines);
    }
  }
}

TEST(CarmenLogTest, SeededGarbageNeverCrashes) {
  const std::vector<std::string> vocabulary = {"FLASER",
                                               "RLASER",
                                               "ROBOTLASER1",
                                               "RAWLASER2",
                                               "ODOM",
                                               "TRUEPOS",
                                               "PARAM",
                                               "#",
                                               "0",
                                               "1",
                                               "2",
                                               "3",
                                               "-1",
                                               "180",
                                               "360",
                                               "100000",
                                               "99999999999999999999",
                                               "nan",
                                               "-nan",
                                               "inf",
                                               "-inf",
                                               "1e308",
                                               "1e999",
                                               "-0",
                                               "0.5",
                                               "3.14159",
                                               "6.283185",
                                               "x",
                                               "host",
                                               "",
                                               std::string("\0\xff\x1f\x8b", 4),
                                               "\t",
                                               "+1",
                                               "--1",
                                               "1e",
                                               "."};
  std::mt19937 rng(20240611);
  std::uniform_int_distribution<size_t> pick(0, vocabulary.size() - 1);
  std::uniform_int_distribution<int> length(0, 40);
  std::string text;
  for (int i = 0; i < 3000; ++i) {
    const int n = length(rng);
    for (int t = 0; t < n; ++t) {
      text += vocabulary[pick(rng)];
      text += ' ';
    }
    text += '\n';
  }
  // Random bytes too.
  std::uniform_int_distribution<int> byte(0, 255);
  for (int i = 0; i < 20000; ++i) text += static_cast<char>(byte(rng));

  absl::StatusOr<CarmenLog> lenient = ParseCarmenLog(text, Lenient());
  ASSERT_TRUE(lenient.ok()) << lenient.status();
  EXPECT_GT(lenient->stats.skipped_lines, 0);
  absl::StatusOr<CarmenLog> strict = ParseCarmenLog(text);
  if (!strict.ok()) {
    EXPECT_EQ(strict.status().code(), absl::StatusCode::kInvalidArgument);
  }
  // Whatever was accepted writes and reads back.
  ExpectRoundTrip(*lenient);
}

TEST(CarmenLogTest, LeadingPlusIsAcceptedLikeStrtod) {
  absl::StatusOr<CarmenLog> log = ParseCarmenLog("ODOM +1 2 3 4 5 6 7 h 8");
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_DOUBLE_EQ(std::get<OdometryRecord>(log->records[0]).pose.x(), 1.0);
}

std::string FileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string Gzip(const std::string& text) {
  z_stream z{};
  EXPECT_EQ(deflateInit2(&z, Z_DEFAULT_COMPRESSION, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY),
            Z_OK);
  std::string out(deflateBound(&z, text.size()) + 64, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(text.data()));
  z.avail_in = static_cast<uInt>(text.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&z, Z_FINISH), Z_STREAM_END);
  out.resize(out.size() - z.avail_out);
  deflateEnd(&z);
  return out;
}

TEST(DecompressLogBytesTest, GunzipsWhatReadCarmenLogReads) {
  const std::string gz = FileBytes(ExcerptPath("intel-excerpt.log.gz"));
  ASSERT_GT(gz.size(), 2u);
  absl::StatusOr<std::string> text = DecompressLogBytes(gz, int64_t{1} << 30);
  ASSERT_TRUE(text.ok()) << text.status();
  absl::StatusOr<CarmenLog> from_bytes = ParseCarmenLog(*text);
  absl::StatusOr<CarmenLog> from_file = ReadCarmenLog(ExcerptPath("intel-excerpt.log.gz"));
  ASSERT_TRUE(from_bytes.ok() && from_file.ok());
  EXPECT_EQ(*FormatCarmenLog(*from_bytes), *FormatCarmenLog(*from_file));
}

TEST(DecompressLogBytesTest, PlainTextPassesAndMembersConcatenate) {
  EXPECT_EQ(*DecompressLogBytes("ODOM 1 2 3 0 0 0 5 h 5\n", 1000), "ODOM 1 2 3 0 0 0 5 h 5\n");
  const std::string two = Gzip("first\n") + Gzip("second\n");
  EXPECT_EQ(*DecompressLogBytes(two, 1000), "first\nsecond\n");
  // Larger than one output chunk.
  const std::string big(3 << 20, 'x');
  EXPECT_EQ(*DecompressLogBytes(Gzip(big), int64_t{1} << 30), big);
}

TEST(DecompressLogBytesTest, TruncatedCorruptAndOversizedInputIsRefused) {
  const std::string gz = Gzip(std::string(100000, 'a') + "\n");
  for (size_t cut : {size_t{3}, size_t{10}, gz.size() / 2, gz.size() - 1}) {
    absl::StatusOr<std::string> r = DecompressLogBytes(gz.substr(0, cut), 1 << 20);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kDataLoss) << cut;
  }
  std::string corrupt = gz;
  corrupt[gz.size() - 6] ^= 0x55;  // the CRC-32 of the trailer
  EXPECT_EQ(DecompressLogBytes(corrupt, 1 << 20).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(DecompressLogBytes(gz, 1000).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(DecompressLogBytes(std::string(2000, 'a'), 1000).status().code(),
            absl::StatusCode::kResourceExhausted);
}

}  // namespace
}  // namespace panoloc::hw

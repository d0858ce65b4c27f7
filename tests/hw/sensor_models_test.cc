#include "hw/sensor_models.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <variant>
#include <vector>

#include "hw/carmen_log.h"
#include "hw/scenario.h"
#include "hw/sim_recording.h"
#include "hw/sim_scanner.h"

namespace panoloc::hw {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kAngleTolerance = 1e-9;
// Relative tolerance of a simulated standard deviation against the model's.
constexpr double kSigmaTolerance = 0.12;

// Standing at the origin, one scan per scan period.
SimScanner StandingScanner(const PolygonWorld& world, const SensorModel& model, uint64_t seed = 7,
                           const core::Pose2& pose = {}) {
  SimScannerOptions options;
  options.sensor = model;
  options.plrf.seed = seed;
  return SimScanner(Scene{world, {}}, Drive::Standing(pose, 0.0, 0.0), options);
}

std::vector<core::Scan> TakeScans(SimScanner& scanner, int count) {
  EXPECT_TRUE(scanner.Open().ok());
  EXPECT_TRUE(scanner.Start().ok());
  std::vector<core::Scan> scans;
  for (int i = 0; i < count; ++i) {
    absl::StatusOr<ScanReading> r = scanner.NextScan(absl::ZeroDuration());
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) break;
    scans.push_back(r->scan);
  }
  return scans;
}

// A closed white 48-gon of radius 5 m around the origin.
PolygonWorld Room() {
  PolygonWorld world;
  world.AddCircle({0.0, 0.0}, 5.0, 48, Surface{});
  return world;
}

// A long wall perpendicular to the x axis at x = d.
PolygonWorld FlatWall(double d, Surface surface = {}) {
  PolygonWorld world;
  world.AddWall({d, -200.0}, {d, 200.0}, surface);
  return world;
}

SensorModel Model(const std::string& name) {
  absl::StatusOr<SensorModel> model = FindSensorModel(name);
  EXPECT_TRUE(model.ok()) << model.status();
  return model.ok() ? *model : SensorModel{};
}

TEST(SensorModelsTest, RegistryNamesEveryModelInOrder) {
  EXPECT_THAT(SensorModelNames(),
              ElementsAre("plrf", "sick-lms-1deg", "sick-lms-0.5deg", "hokuyo-ust", "rplidar"));
  for (const std::string& name : SensorModelNames()) {
    const SensorModel model = Model(name);
    EXPECT_EQ(model.name, name);
    EXPECT_FALSE(model.description.empty()) << name;
    EXPECT_TRUE(Validate(model).ok()) << Validate(model);
    EXPECT_TRUE(core::Validate(model.sensor_info()).ok()) << name;
  }
}

TEST(SensorModelsTest, DefaultIsThePlrf) {
  const SensorModel plrf = Model("plrf");
  const SensorModel defaults;
  EXPECT_TRUE(plrf.is_plrf);
  EXPECT_TRUE(defaults.is_plrf);
  EXPECT_EQ(defaults.name, kPlrfSensorName);
  EXPECT_EQ(defaults.num_samples, plrf.num_samples);
  EXPECT_DOUBLE_EQ(defaults.field_of_view_rad, 2.0 * std::numbers::pi);
  EXPECT_DOUBLE_EQ(defaults.max_range_m, 15.0);
  EXPECT_TRUE(SimScannerOptions{}.sensor.is_plrf);
}

TEST(SensorModelsTest, UnknownNameIsInvalidArgumentNamingIt) {
  absl::StatusOr<SensorModel> model = FindSensorModel("velodyne-hdl64");
  EXPECT_TRUE(absl::IsInvalidArgument(model.status()));
  EXPECT_THAT(std::string(model.status().message()), HasSubstr("'velodyne-hdl64'"));
  EXPECT_THAT(std::string(model.status().message()), HasSubstr("sick-lms-1deg"));
}

TEST(SensorModelsTest, ValidateRefusesInconsistentGeometry) {
  SensorModel model = Model("sick-lms-1deg");
  model.num_samples = 180;  // 181 beams cover 180 degrees at 1 degree
  EXPECT_THAT(std::string(Validate(model).message()), HasSubstr("do not cover"));
  model = Model("hokuyo-ust");
  model.sweep_fraction = 0.0;
  EXPECT_TRUE(absl::IsInvalidArgument(Validate(model)));
  SimScannerOptions options;
  options.sensor = model;
  EXPECT_TRUE(absl::IsInvalidArgument(Validate(options)));
}

struct GeometryCase {
  const char* name;
  int samples;
  double fov_deg;         // SensorInfo::field_of_view_rad
  double resolution_deg;  // SensorInfo::angular_resolution_rad
  double first_deg;       // angle of the first beam
  double span_deg;        // last beam angle - first beam angle
  double max_range_m;
  double scan_rate_hz;
};

class SensorGeometryTest : public ::testing::TestWithParam<GeometryCase> {};

TEST_P(SensorGeometryTest, ScansHaveTheModelsBeamsAndSensorInfo) {
  const GeometryCase c = GetParam();
  const SensorModel model = Model(c.name);
  EXPECT_EQ(model.num_samples, c.samples);
  EXPECT_DOUBLE_EQ(model.scan_rate_hz, c.scan_rate_hz);
  SimScanner scanner = StandingScanner(Room(), model);
  const std::vector<core::Scan> scans = TakeScans(scanner, 3);
  ASSERT_EQ(scans.size(), 3u);
  for (size_t k = 0; k < scans.size(); ++k) {
    const core::Scan& scan = scans[k];
    ASSERT_EQ(scan.size(), c.samples) << scan.DebugString();
    EXPECT_NEAR(scan.angle_rad(0), c.first_deg * kDeg, kAngleTolerance);
    EXPECT_NEAR(scan.angle_rad(scan.size() - 1) - scan.angle_rad(0), c.span_deg * kDeg, 1e-6);
    EXPECT_NEAR(scan.sensor().field_of_view_rad, c.fov_deg * kDeg, 1e-9);
    EXPECT_NEAR(scan.sensor().angular_resolution_rad, c.resolution_deg * kDeg, 1e-9);
    EXPECT_DOUBLE_EQ(scan.sensor().max_range_m, c.max_range_m);
    EXPECT_EQ(scan.IsPanoramic(), c.fov_deg >= 360.0);
    EXPECT_NEAR(scan.stamp_s(), k / c.scan_rate_hz, 1e-9);
    // A 5 m white room: everything is in reach, apart from rare dropouts.
    EXPECT_GE(scan.num_valid(), 0.97 * c.samples) << scan.DebugString();
    for (int u = 0; u < scan.size(); ++u) {
      if (!scan.valid(u)) continue;
      EXPECT_NEAR(scan.range_m(u), 5.0, 0.3) << c.name << " u=" << u;
    }
  }
  const DeviceInfo info = scanner.device_info();
  EXPECT_DOUBLE_EQ(info.field_of_view_rad, c.fov_deg * kDeg);
  EXPECT_DOUBLE_EQ(info.samples_per_revolution, c.samples);
  EXPECT_DOUBLE_EQ(info.max_range_m, c.max_range_m);
}

INSTANTIATE_TEST_SUITE_P(
    Models, SensorGeometryTest,
    ::testing::Values(GeometryCase{"sick-lms-1deg", 181, 180, 1.0, -90, 180, 80.0, 75.0},
                      GeometryCase{"sick-lms-0.5deg", 361, 180, 0.5, -90, 180, 80.0, 37.5},
                      GeometryCase{"hokuyo-ust", 1081, 270, 0.25, -135, 270, 30.0, 40.0},
                      GeometryCase{"rplidar", 400, 360, 0.9, -180, 359.1, 12.0, 10.0}),
    [](const ::testing::TestParamInfo<GeometryCase>& info) {
      std::string name = info.param.name;
      for (char& ch : name) {
        if (ch == '-' || ch == '.') ch = '_';
      }
      return name;
    });

TEST(SensorModelsTest, PlrfModelRendersTheUnchangedPanoramicScan) {
  SimScanner scanner = StandingScanner(Room(), Model("plrf"));
  const std::vector<core::Scan> scans = TakeScans(scanner, 2);
  ASSERT_EQ(scans.size(), 2u);
  for (const core::Scan& scan : scans) {
    // N_nu is the floor or ceiling of 2343.75, spread by the mirror speed jitter.
    EXPECT_NEAR(scan.size(), 2343.75, 3.0) << scan.DebugString();
    EXPECT_DOUBLE_EQ(scan.sensor().field_of_view_rad, 2.0 * std::numbers::pi);
    EXPECT_DOUBLE_EQ(scan.sensor().max_range_m, 15.0);
  }
  // The same scans as a scanner that never heard of sensor models.
  SimScannerOptions plain;
  plain.plrf.seed = 7;
  SimScanner reference(Scene{Room(), {}}, Drive::Standing({}, 0.0, 0.0), plain);
  const std::vector<core::Scan> expected = TakeScans(reference, 2);
  ASSERT_EQ(expected.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(scans[k].ranges_m(), expected[k].ranges_m());
    EXPECT_EQ(scans[k].angles_rad(), expected[k].angles_rad());
  }
}

class SensorNoiseTest : public ::testing::TestWithParam<const char*> {};

// Standing 4 m in front of a white wall: the beams within 10 degrees of the normal read the true
// range 4 / cos(angle) plus noise of the model's effective sigma (Gaussian and quantization).
TEST_P(SensorNoiseTest, RangeNoiseMatchesTheModel) {
  SensorModel model = Model(GetParam());
  model.dropout_probability = 0.0;
  constexpr double kWallM = 4.0;
  SimScanner scanner = StandingScanner(FlatWall(kWallM), model, /*seed=*/11);
  const std::vector<core::Scan> scans = TakeScans(scanner, 60);
  double sum = 0.0, sum2 = 0.0;
  int n = 0;
  for (const core::Scan& scan : scans) {
    for (int u = 0; u < scan.size(); ++u) {
      const double a = scan.angle_rad(u);
      if (std::abs(a) > 10.0 * kDeg) continue;
      ASSERT_TRUE(scan.valid(u)) << GetParam() << " u=" << u;
      const double e = scan.range_m(u) - kWallM / std::cos(a);
      sum += e;
      sum2 += e * e;
      ++n;
    }
  }
  ASSERT_GT(n, 1000);
  const double mean = sum / n;
  const double sigma = std::sqrt(sum2 / n - mean * mean);
  const double expected = model.EffectiveRangeSigma(kWallM);
  EXPECT_NEAR(sigma, expected, kSigmaTolerance * expected) << GetParam();
  EXPECT_LT(std::abs(mean), 4.0 * expected / std::sqrt(n) + 1e-4) << GetParam();
}

INSTANTIATE_TEST_SUITE_P(Models, SensorNoiseTest,
                         ::testing::Values("sick-lms-1deg", "sick-lms-0.5deg", "hokuyo-ust",
                                           "rplidar"),
                         [](const ::testing::TestParamInfo<const char*>& info) {
                           std::string name = info.param;
                           for (char& ch : name) {
                             if (ch == '-' || ch == '.') ch = '_';
                           }
                           return name;
                         });

TEST(SensorModelsTest, RplidarNoiseGrowsWithRange) {
  const SensorModel model = Model("rplidar");
  EXPECT_NEAR(model.RangeSigma(1.0), std::hypot(0.0005, 0.01), 1e-12);
  EXPECT_NEAR(model.RangeSigma(10.0), std::hypot(0.0005, 0.1), 1e-12);
  EXPECT_NEAR(Model("hokuyo-ust").RangeSigma(10.0), 0.015, 1e-12);
}

TEST(SensorModelsTest, WallBeyondMaxRangeGivesInvalidSamples) {
  for (const std::string& name : SensorModelNames()) {
    const SensorModel model = Model(name);
    SimScanner far = StandingScanner(FlatWall(model.max_range_m + 1.0), model);
    const std::vector<core::Scan> scans = TakeScans(far, 2);
    ASSERT_EQ(scans.size(), 2u) << name;
    for (const core::Scan& scan : scans) {
      EXPECT_EQ(scan.num_valid(), 0) << name << ": " << scan.DebugString();
    }
    // The same wall inside the range is seen (a white wall is within reach of every model).
    SimScanner near = StandingScanner(FlatWall(0.5 * model.max_range_m), model);
    const std::vector<core::Scan> seen = TakeScans(near, 1);
    ASSERT_EQ(seen.size(), 1u);
    EXPECT_GT(seen[0].num_valid(), 0) << name;
  }
}

TEST(SensorModelsTest, DarkSurfacesAreSeenLessFar) {
  // SICK LMS291: 30 m on 10 % reflectivity, 80 m at most; a 5 % black wall is seen to 21 m.
  const SensorModel sick = Model("sick-lms-1deg");
  EXPECT_NEAR(sick.Reach(0.1, 1.0), 30.0, 1e-12);
  EXPECT_NEAR(sick.Reach(0.85, 1.0), 80.0, 1e-12);
  const Surface black{SurfaceKind::kDiffuse, 0.05, 0.0};
  SimScanner white_wall = StandingScanner(FlatWall(25.0), sick);
  SimScanner black_wall = StandingScanner(FlatWall(25.0, black), sick);
  const core::Scan white = TakeScans(white_wall, 1).at(0);
  const core::Scan dark = TakeScans(black_wall, 1).at(0);
  const int front = 90;  // the beam at 0 degrees
  EXPECT_NEAR(white.angle_rad(front), 0.0, kAngleTolerance);
  EXPECT_TRUE(white.valid(front));
  EXPECT_NEAR(white.range_m(front), 25.0, 0.05);
  EXPECT_FALSE(dark.valid(front));
  EXPECT_EQ(black_wall.last_outcomes()[front], SampleOutcome::kTooWeak);
}

TEST(SensorModelsTest, SeedsMakeScansReproducible) {
  const SensorModel model = Model("hokuyo-ust");
  SimScanner a = StandingScanner(Room(), model, 3);
  SimScanner b = StandingScanner(Room(), model, 3);
  SimScanner c = StandingScanner(Room(), model, 4);
  const core::Scan sa = TakeScans(a, 1).at(0);
  EXPECT_EQ(sa.ranges_m(), TakeScans(b, 1).at(0).ranges_m());
  EXPECT_NE(sa.ranges_m(), TakeScans(c, 1).at(0).ranges_m());
}

TEST(SensorModelsTest, ConfigureLowersTheRangeWithinTheModelsLimit) {
  SimScanner scanner = StandingScanner(FlatWall(20.0), Model("sick-lms-1deg"));
  ASSERT_TRUE(scanner.Open().ok());
  ScannerConfig config = scanner.config();
  EXPECT_DOUBLE_EQ(config.max_range_m, 80.0);
  EXPECT_DOUBLE_EQ(config.sampling_rate_hz, 181 * 75.0);
  config.max_range_m = 81.0;
  EXPECT_TRUE(absl::IsInvalidArgument(scanner.Configure(config)));
  config.max_range_m = 10.0;
  ASSERT_TRUE(scanner.Configure(config).ok());
  ASSERT_TRUE(scanner.Start().ok());
  absl::StatusOr<ScanReading> r = scanner.NextScan(absl::ZeroDuration());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_DOUBLE_EQ(r->scan.sensor().max_range_m, 10.0);
  EXPECT_EQ(r->scan.num_valid(), 0);
  config.laser_on = false;
  config.max_range_m = 80.0;
  ASSERT_TRUE(scanner.Configure(config).ok());
  EXPECT_EQ(scanner.health().state, HealthState::kDegraded);
  r = scanner.NextScan(absl::ZeroDuration());
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->scan.num_valid(), 0);
  EXPECT_EQ(scanner.last_outcomes()[90], SampleOutcome::kLaserOff);
}

TEST(SensorModelsTest, RecordingCarriesTheModelIntoTheLog) {
  absl::StatusOr<Path> path = ParsePath("start 0 0 0\nscan 3\n");
  ASSERT_TRUE(path.ok()) << path.status();
  RecordingOptions options;
  options.scanner.sensor = Model("sick-lms-0.5deg");
  absl::StatusOr<Recording> rec = RecordScenario(Scene{Room(), {}}, *path, options);
  ASSERT_TRUE(rec.ok()) << rec.status();
  EXPECT_EQ(rec->num_scans, 3);
  absl::StatusOr<std::string> text = FormatCarmenLog(rec->log);
  ASSERT_TRUE(text.ok());
  EXPECT_THAT(*text, HasSubstr("PARAM panoloc_sim_sensor sick-lms-0.5deg"));
  absl::StatusOr<CarmenLog> back = ParseCarmenLog(*text);
  ASSERT_TRUE(back.ok()) << back.status();
  int lasers = 0;
  for (const CarmenRecord& record : back->records) {
    const auto* laser = std::get_if<LaserRecord>(&record);
    if (laser == nullptr) continue;
    ++lasers;
    EXPECT_EQ(laser->config.laser_type, kCarmenSickLms);
    EXPECT_EQ(laser->scan.size(), 361);
    EXPECT_NEAR(laser->scan.sensor().field_of_view_rad, std::numbers::pi, 1e-9);
    EXPECT_NEAR(laser->scan.sensor().angular_resolution_rad, 0.5 * kDeg, 1e-9);
    EXPECT_DOUBLE_EQ(laser->scan.sensor().max_range_m, 80.0);
    EXPECT_DOUBLE_EQ(laser->config.accuracy_m, 0.01);
  }
  EXPECT_EQ(lasers, 3);
}

}  // namespace
}  // namespace panoloc::hw

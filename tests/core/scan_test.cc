#include "core/scan.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace panoloc::core {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;

SensorInfo SickSensor() {
  SensorInfo sensor;
  sensor.field_of_view_rad = kPi;
  sensor.angular_resolution_rad = kPi / 180.0;
  sensor.max_range_m = 80.0;
  return sensor;
}

TEST(ScanTest, KeepsSamplesAndConvertsToCartesian) {
  absl::StatusOr<Scan> scan =
      Scan::Create(SickSensor(), {1.0, 2.0, 3.0}, {-kPi / 2.0, 0.0, kPi / 2.0}, {10, 20, 30}, 5.5);
  ASSERT_TRUE(scan.ok()) << scan.status();
  EXPECT_EQ(scan->size(), 3);
  EXPECT_EQ(scan->num_valid(), 3);
  EXPECT_TRUE(scan->has_amplitudes());
  EXPECT_EQ(scan->amplitude(2), 30);
  EXPECT_DOUBLE_EQ(scan->stamp_s(), 5.5);
  EXPECT_NEAR(scan->Point(0).x(), 0.0, 1e-12);
  EXPECT_NEAR(scan->Point(0).y(), -1.0, 1e-12);
  EXPECT_NEAR(scan->Point(1).x(), 2.0, 1e-12);
  EXPECT_NEAR(scan->Point(2).y(), 3.0, 1e-12);
  EXPECT_FALSE(scan->IsPanoramic());
}

TEST(ScanTest, BadRangesBecomeInvalidSamples) {
  SensorInfo sensor = SickSensor();
  sensor.min_range_m = 0.05;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  absl::StatusOr<Scan> scan = Scan::CreateUniform(
      sensor, {1.0, nan, inf, -1.0, 0.0, 0.01, 80.0, 120.0, 2.0}, -kPi / 2.0, kPi / 180.0);
  ASSERT_TRUE(scan.ok()) << scan.status();
  EXPECT_EQ(scan->num_valid(), 2);
  EXPECT_TRUE(scan->valid(0));
  for (int u = 1; u < 8; ++u) EXPECT_FALSE(scan->valid(u)) << "sample " << u;
  EXPECT_TRUE(scan->valid(8));
  std::vector<int> indices;
  EXPECT_EQ(scan->ValidPoints(&indices).size(), 2u);
  EXPECT_THAT(indices, ::testing::ElementsAre(0, 8));
}

TEST(ScanTest, RefusesEmptyScan) {
  absl::StatusOr<Scan> scan = Scan::Create(SickSensor(), {}, {});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("no samples"));
}

TEST(ScanTest, RefusesMismatchedLengths) {
  absl::StatusOr<Scan> scan = Scan::Create(SickSensor(), {1.0, 2.0}, {0.0});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("2 ranges but 1 angles"));
  scan = Scan::Create(SickSensor(), {1.0, 2.0}, {0.0, 0.1}, {7});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("amplitudes"));
}

TEST(ScanTest, RefusesNonAscendingAngles) {
  absl::StatusOr<Scan> scan = Scan::Create(SickSensor(), {1.0, 2.0, 3.0}, {0.0, 0.2, 0.2});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("strictly ascending"));
  EXPECT_THAT(scan.status().message(), HasSubstr("angle[2]"));
  scan = Scan::Create(SickSensor(), {1.0, 2.0}, {0.5, 0.1});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ScanTest, RefusesNonFiniteAnglesAndStamp) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  absl::StatusOr<Scan> scan = Scan::Create(SickSensor(), {1.0, 2.0}, {0.0, nan});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("angle[1] is not finite"));
  scan = Scan::Create(SickSensor(), {1.0}, {0.0}, {}, nan);
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("stamp"));
  scan = Scan::CreateUniform(SickSensor(), {1.0}, 0.0, -0.1);
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ScanTest, RefusesAbsurdSize) {
  std::vector<double> ranges(kMaxScanSamples + 1, 1.0);
  absl::StatusOr<Scan> scan = Scan::CreateUniform(SickSensor(), ranges, -1.0, 1e-6);
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("more than the limit"));
}

TEST(ScanTest, RefusesFullTurnOrMore) {
  absl::StatusOr<Scan> scan = Scan::Create(SickSensor(), {1.0, 1.0}, {-kPi, kPi});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("2*pi"));
}

TEST(ScanTest, RefusesInvalidSensorInfo) {
  SensorInfo sensor = SickSensor();
  sensor.max_range_m = -1.0;
  absl::StatusOr<Scan> scan = Scan::Create(sensor, {1.0}, {0.0});
  EXPECT_EQ(scan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scan.status().message(), HasSubstr("max_range_m"));
  sensor = SickSensor();
  sensor.field_of_view_rad = 7.0;
  EXPECT_THAT(Validate(sensor).message(), HasSubstr("field_of_view_rad"));
}

TEST(SensorInfoTest, PanoramicMeansNearlyFullTurn) {
  SensorInfo sensor;
  EXPECT_TRUE(sensor.IsPanoramic());  // the default PLRF: 350 degrees
  sensor.field_of_view_rad = 270.0 * kPi / 180.0;
  EXPECT_FALSE(sensor.IsPanoramic());
  EXPECT_TRUE(Validate(SensorInfo{}).ok());
}

// The bounds that keep per-beam work finite (issue 18, item 7a: a step of 3e-9 rad spun the
// engine's noise model for about 2 pi / step iterations per segment).
TEST(SensorInfoTest, IsBoundedBelowAndAbove) {
  for (double step : {3e-9, 1e-300, 1e-6, -0.01, 4.0, std::nan(""), HUGE_VAL}) {
    SensorInfo sensor = SickSensor();
    sensor.angular_resolution_rad = step;
    const absl::Status status = Validate(sensor);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << step;
    EXPECT_THAT(status.message(), HasSubstr("angular_resolution_rad")) << step;
  }
  SensorInfo sensor = SickSensor();
  sensor.angular_resolution_rad = 0.0;  // unknown
  EXPECT_TRUE(Validate(sensor).ok());
  sensor.field_of_view_rad = 2.0 * kPi;
  sensor.angular_resolution_rad = 2.0 * kPi / kMaxScanSamples;
  EXPECT_TRUE(Validate(sensor).ok());
  sensor.angular_resolution_rad = 2.0 * kPi / (2 * kMaxScanSamples);
  EXPECT_THAT(Validate(sensor).message(), HasSubstr("beams"));
  sensor = SickSensor();
  sensor.field_of_view_rad = 1e-300;
  EXPECT_THAT(Validate(sensor).message(), HasSubstr("field_of_view_rad"));
  sensor = SickSensor();
  sensor.max_range_m = 1e300;
  EXPECT_THAT(Validate(sensor).message(), HasSubstr("max_range_m"));
  sensor.max_range_m = kMaxSensorRangeM;
  EXPECT_TRUE(Validate(sensor).ok());
}

}  // namespace
}  // namespace panoloc::core

#include "core/filters.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "core/pose2.h"
#include "core/scan.h"

namespace panoloc::core {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Tolerance for a point to lie on a scene segment (exact ray casting, double rounding only).
constexpr double kOnSegmentTol = 1e-6;
// Geometric margin around the analytic shadow boundaries, which are sampled at finite density.
constexpr double kShadowMargin = 0.05;

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

struct Segment {
  Eigen::Vector2d a;
  Eigen::Vector2d b;
};

std::vector<Segment> Rectangle(double x_min, double y_min, double x_max, double y_max) {
  const Eigen::Vector2d p0(x_min, y_min), p1(x_max, y_min), p2(x_max, y_max), p3(x_min, y_max);
  return {{p0, p1}, {p1, p2}, {p2, p3}, {p3, p0}};
}

// Distance from the origin along the ray at `angle_rad` to the nearest segment; +inf if none.
double CastRay(const std::vector<Segment>& world, double angle_rad) {
  const Eigen::Vector2d dir(std::cos(angle_rad), std::sin(angle_rad));
  double best = kInf;
  for (const Segment& seg : world) {
    const Eigen::Vector2d e = seg.b - seg.a;
    const double denom = Cross(dir, e);
    if (std::abs(denom) < 1e-15) continue;
    const double t = Cross(seg.a, e) / denom;    // along the ray
    const double s = Cross(seg.a, dir) / denom;  // along the segment
    if (t > 0.0 && s >= 0.0 && s <= 1.0) best = std::min(best, t);
  }
  return best;
}

SensorInfo PanoramicSensor(int num_samples) {
  SensorInfo sensor;
  sensor.field_of_view_rad = 2.0 * kPi;
  sensor.angular_resolution_rad = 2.0 * kPi / num_samples;
  sensor.max_range_m = 15.0;
  return sensor;
}

SensorInfo LinearSensor() {
  SensorInfo sensor;
  sensor.field_of_view_rad = kPi;
  sensor.angular_resolution_rad = kPi / 180.0;
  sensor.max_range_m = 15.0;
  return sensor;
}

// A full-circle scan from the origin of A, the density of the PLRF of figure 3.2.
Scan PanoramicScanOf(const std::vector<Segment>& world, int num_samples = 2344) {
  const double increment = 2.0 * kPi / num_samples;
  std::vector<double> ranges(num_samples);
  for (int u = 0; u < num_samples; ++u) ranges[u] = CastRay(world, -kPi + u * increment);
  absl::StatusOr<Scan> scan =
      Scan::CreateUniform(PanoramicSensor(num_samples), ranges, -kPi, increment, {}, 12.5);
  EXPECT_TRUE(scan.ok()) << scan.status();
  return *scan;
}

bool Near(double a, double b) { return std::abs(a - b) < kOnSegmentTol; }

// ---------------------------------------------------------------------------------------------
// Options.

TEST(FilterOptionsTest, DefaultsArePinned) {
  EXPECT_EQ(MedianFilterOptions().window, 5);
  EXPECT_DOUBLE_EQ(ReductionFilterOptions().radius_m, 0.02);
  EXPECT_DOUBLE_EQ(ProjectionFilterOptions().max_surface_gap_m, 0.25);
  EXPECT_DOUBLE_EQ(ProjectionFilterOptions().occlusion_tolerance_m, 0.05);
  EXPECT_TRUE(Validate(MedianFilterOptions()).ok());
  EXPECT_TRUE(Validate(ReductionFilterOptions()).ok());
  EXPECT_TRUE(Validate(ProjectionFilterOptions()).ok());
}

TEST(FilterOptionsTest, MedianFilterRejectsEvenOrTooSmallWindowNamingTheField) {
  for (const int window : {-3, 0, 1, 2, 4, 10}) {
    MedianFilterOptions options;
    options.window = window;
    const absl::Status status = Validate(options);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << window;
    EXPECT_THAT(status.message(), HasSubstr("MedianFilterOptions.window")) << window;
  }
  MedianFilterOptions options;
  options.window = 3;
  EXPECT_TRUE(Validate(options).ok());

  options.window = 4;
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {1.0, 1.0, 1.0}, 0.0, 0.01);
  absl::StatusOr<Scan> filtered = MedianFilter(scan, options);
  EXPECT_EQ(filtered.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(filtered.status().message(), HasSubstr("window"));
}

TEST(FilterOptionsTest, ReductionFilterRejectsNonPositiveRadiusNamingTheField) {
  for (const double radius : {0.0, -0.01, kNaN, kInf}) {
    ReductionFilterOptions options;
    options.radius_m = radius;
    const absl::Status status = Validate(options);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << radius;
    EXPECT_THAT(status.message(), HasSubstr("ReductionFilterOptions.radius_m")) << radius;
  }
  ReductionFilterOptions options;
  options.radius_m = 0.0;
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {1.0, 1.0, 1.0}, 0.0, 0.01);
  EXPECT_EQ(ReductionFilter(scan, options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(FilterOptionsTest, ProjectionFilterRejectsBadGapOrToleranceNamingTheField) {
  for (const double gap : {0.0, -1.0, kNaN, kInf}) {
    ProjectionFilterOptions options;
    options.max_surface_gap_m = gap;
    const absl::Status status = Validate(options);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << gap;
    EXPECT_THAT(status.message(), HasSubstr("ProjectionFilterOptions.max_surface_gap_m")) << gap;
  }
  for (const double tolerance : {-0.001, kNaN, kInf}) {
    ProjectionFilterOptions options;
    options.occlusion_tolerance_m = tolerance;
    const absl::Status status = Validate(options);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << tolerance;
    EXPECT_THAT(status.message(), HasSubstr("ProjectionFilterOptions.occlusion_tolerance_m"))
        << tolerance;
  }
  ProjectionFilterOptions options;
  options.occlusion_tolerance_m = 0.0;  // Zero tolerance is allowed.
  EXPECT_TRUE(Validate(options).ok());
  options.max_surface_gap_m = -1.0;
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {1.0, 1.0, 1.0}, 0.0, 0.01);
  EXPECT_EQ(ProjectionFilter(scan, Pose2(), options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// ---------------------------------------------------------------------------------------------
// Median filter (4.3.1).

TEST(MedianFilterTest, RemovesIsolatedOutliersFromACircle) {
  constexpr int kN = 360;
  std::vector<double> ranges(kN, 3.0);
  // Isolated spikes, too far (specular) and too near (mixed pixel); 0 and kN - 1 are neighbours
  // across the seam of the panoramic scan, a pair still outvoted in a window of five.
  ranges[0] = 5.0;
  ranges[kN - 1] = 6.0;
  ranges[90] = 1.5;
  ranges[200] = 9.0;
  const Scan scan =
      *Scan::CreateUniform(PanoramicSensor(kN), ranges, -kPi, 2.0 * kPi / kN, {}, 7.0);
  absl::StatusOr<Scan> filtered = MedianFilter(scan);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  ASSERT_EQ(filtered->size(), kN);
  EXPECT_EQ(filtered->num_valid(), kN);
  EXPECT_DOUBLE_EQ(filtered->stamp_s(), 7.0);
  for (int u = 0; u < kN; ++u) {
    EXPECT_DOUBLE_EQ(filtered->range_m(u), 3.0) << "sample " << u;
    EXPECT_DOUBLE_EQ(filtered->angle_rad(u), scan.angle_rad(u)) << "sample " << u;
  }
}

// A wall at x = 2 m seen by a linear scanner over +-30 degrees, one beam per degree.
std::vector<double> WallRanges() {
  std::vector<double> ranges;
  for (int deg = -30; deg <= 30; ++deg) ranges.push_back(2.0 / std::cos(deg * kPi / 180.0));
  return ranges;
}

TEST(MedianFilterTest, LeavesACleanWallNearlyUnchanged) {
  const std::vector<double> truth = WallRanges();
  const Scan scan = *Scan::CreateUniform(LinearSensor(), truth, -kPi / 6.0, kPi / 180.0);
  absl::StatusOr<Scan> filtered = MedianFilter(scan);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  const int n = scan.size();
  // Inside, the median moves a sample by at most the curvature of the range profile around its
  // minimum, 2 (1/cos(1 deg) - 1) = 0.3 mm.
  constexpr double kInteriorTol = 1e-3;
  for (int u = 1; u + 1 < n; ++u) {
    EXPECT_NEAR(filtered->range_m(u), truth[u], kInteriorTol) << "sample " << u;
  }
  // The truncated windows at the two ends are one-sided; there the result is the neighbour's.
  EXPECT_DOUBLE_EQ(filtered->range_m(0), truth[1]);
  EXPECT_DOUBLE_EQ(filtered->range_m(n - 1), truth[n - 2]);
}

TEST(MedianFilterTest, RemovesSpikesFromANoisyWall) {
  const std::vector<double> truth = WallRanges();
  std::mt19937 rng(42);
  constexpr double kSigma = 0.001;  // about the PLRF noise of section 3.2
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<double> measured = truth;
  for (double& r : measured) r += noise(rng);
  for (const int u : {5, 17, 30, 44, 55}) measured[u] += (u % 2 == 0 ? 1.5 : -0.8);
  const Scan scan = *Scan::CreateUniform(LinearSensor(), measured, -kPi / 6.0, kPi / 180.0);
  absl::StatusOr<Scan> filtered = MedianFilter(scan);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  // A spike in the window shifts the median by at most one rank, i.e. to a neighbour's range on
  // this sloped profile; a surviving spike of 0.8 m or more would be far outside that.
  for (int u = 1; u + 1 < scan.size(); ++u) {
    const double step =
        std::max(std::abs(truth[u + 1] - truth[u]), std::abs(truth[u] - truth[u - 1]));
    EXPECT_NEAR(filtered->range_m(u), truth[u], step + 5.0 * kSigma) << "sample " << u;
  }
}

TEST(MedianFilterTest, WindowWrapsAroundForPanoramicScansOnly) {
  constexpr int kN = 36;
  std::vector<double> ranges(kN, 3.0);
  // Samples kN-2, kN-1 and 0 form one object across the seam.
  ranges[kN - 2] = ranges[kN - 1] = ranges[0] = 5.0;
  const double increment = 2.0 * kPi / kN;

  const Scan panoramic = *Scan::CreateUniform(PanoramicSensor(kN), ranges, -kPi, increment);
  ASSERT_TRUE(panoramic.IsPanoramic());
  absl::StatusOr<Scan> cyclic = MedianFilter(panoramic);
  ASSERT_TRUE(cyclic.ok()) << cyclic.status();
  // Window {kN-2, kN-1, 0, 1, 2} = {5, 5, 5, 3, 3}: the object survives.
  EXPECT_DOUBLE_EQ(cyclic->range_m(0), 5.0);
  EXPECT_DOUBLE_EQ(cyclic->range_m(kN - 1), 5.0);

  SensorInfo linear_sensor = PanoramicSensor(kN);
  linear_sensor.field_of_view_rad = kPi;
  const Scan linear = *Scan::CreateUniform(linear_sensor, ranges, -kPi, increment);
  ASSERT_FALSE(linear.IsPanoramic());
  absl::StatusOr<Scan> truncated = MedianFilter(linear);
  ASSERT_TRUE(truncated.ok()) << truncated.status();
  // Truncated window {0, 1, 2} = {5, 3, 3}: sample 0 looks like an outlier.
  EXPECT_DOUBLE_EQ(truncated->range_m(0), 3.0);
}

TEST(MedianFilterTest, InvalidSamplesStayInvalidAndDoNotVote) {
  std::vector<double> ranges = {3.0, 3.0, kNaN, 9.0, 20.0, 3.0, 3.0, 3.0};  // 20 > max range
  const std::vector<uint8_t> amplitudes = {1, 2, 3, 4, 5, 6, 7, 8};
  const Scan scan = *Scan::CreateUniform(LinearSensor(), ranges, 0.0, kPi / 180.0, amplitudes, 1.0);
  ASSERT_EQ(scan.num_valid(), 6);
  absl::StatusOr<Scan> filtered = MedianFilter(scan);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  EXPECT_EQ(filtered->num_valid(), 6);
  EXPECT_FALSE(filtered->valid(2));
  EXPECT_TRUE(std::isnan(filtered->range_m(2)));
  EXPECT_FALSE(filtered->valid(4));
  EXPECT_DOUBLE_EQ(filtered->range_m(4), 20.0);
  // Window of sample 3 is {3, 3, NaN, 9, 20}: the valid votes {3, 3, 9} give 3.
  EXPECT_DOUBLE_EQ(filtered->range_m(3), 3.0);
  EXPECT_EQ(filtered->amplitudes(), amplitudes);
  EXPECT_EQ(filtered->angles_rad(), scan.angles_rad());
}

TEST(MedianFilterTest, EvenWindowKeepsAMeasuredRangeAtAStepEdge) {
  // With the last sample invalid, samples 1 and 2 see the votes {2, 2, 4, 4}; the result is the
  // middle value nearer the sample's own range, never the phantom 3 between the surfaces.
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {2.0, 2.0, 4.0, 4.0, kNaN}, 0.0, 0.01);
  absl::StatusOr<Scan> filtered = MedianFilter(scan);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  EXPECT_DOUBLE_EQ(filtered->range_m(0), 2.0);
  EXPECT_DOUBLE_EQ(filtered->range_m(1), 2.0);
  EXPECT_DOUBLE_EQ(filtered->range_m(2), 4.0);
  EXPECT_DOUBLE_EQ(filtered->range_m(3), 4.0);
}

TEST(MedianFilterTest, WindowWiderThanAPanoramicScanUsesEachSampleOnce) {
  const Scan scan =
      *Scan::CreateUniform(PanoramicSensor(3), {1.0, 2.0, 9.0}, -kPi, 2.0 * kPi / 3.0);
  MedianFilterOptions options;
  options.window = 7;
  absl::StatusOr<Scan> filtered = MedianFilter(scan, options);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  for (int u = 0; u < 3; ++u) EXPECT_DOUBLE_EQ(filtered->range_m(u), 2.0) << "sample " << u;
}

// ---------------------------------------------------------------------------------------------
// Reduction filter (4.3.2).

// A wall y = 2 m from x = +1 m to x = -1 m (ascending angle) sampled every 1 mm.
Scan DenseWallScan() {
  std::vector<double> ranges, angles;
  for (int k = 0; k <= 2000; ++k) {
    const double x = 1.0 - 0.001 * k;
    ranges.push_back(std::hypot(x, 2.0));
    angles.push_back(std::atan2(2.0, x));
  }
  return *Scan::Create(LinearSensor(), ranges, angles, {}, 3.0);
}

TEST(ReductionFilterTest, KeepsAtMostOnePointPerRadiusOnADenseWall) {
  const Scan scan = DenseWallScan();
  ReductionFilterOptions options;
  options.radius_m = 0.05;
  std::vector<int> seeds;
  absl::StatusOr<Scan> reduced = ReductionFilter(scan, options, &seeds);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  EXPECT_DOUBLE_EQ(reduced->stamp_s(), 3.0);
  EXPECT_DOUBLE_EQ(reduced->sensor().field_of_view_rad, scan.sensor().field_of_view_rad);
  EXPECT_EQ(reduced->num_valid(), reduced->size());
  ASSERT_EQ(static_cast<int>(seeds.size()), reduced->size());

  // 2 m of wall at one point per 5 cm.
  constexpr double kLength = 2.0;
  EXPECT_NEAR(reduced->size(), kLength / options.radius_m, 2.0);
  // The last group is cut short by the end of the wall, so its mean sits closer to the one before.
  const int n = reduced->size();
  for (int g = 1; g + 1 < n; ++g) {
    EXPECT_GE((reduced->Point(g) - reduced->Point(g - 1)).norm(), 0.9 * options.radius_m)
        << "groups " << g - 1 << " and " << g;
  }
  EXPECT_GE((reduced->Point(n - 1) - reduced->Point(n - 2)).norm(), 0.5 * options.radius_m);
  // The groups are the consecutive runs starting at their seeds: every member lies within R of
  // its seed, and each seed lies farther than R from the previous one.
  EXPECT_EQ(seeds.front(), 0);
  for (int u = 0; u < scan.size(); ++u) {
    const int g =
        static_cast<int>(std::upper_bound(seeds.begin(), seeds.end(), u) - seeds.begin()) - 1;
    EXPECT_LE((scan.Point(u) - scan.Point(seeds[g])).norm(), options.radius_m + 1e-12)
        << "sample " << u;
  }
  for (size_t g = 1; g < seeds.size(); ++g) {
    EXPECT_GT((scan.Point(seeds[g]) - scan.Point(seeds[g - 1])).norm(), options.radius_m);
  }
  // The means stay on the wall.
  for (int g = 0; g < reduced->size(); ++g) {
    EXPECT_NEAR(reduced->Point(g).y(), 2.0, 1e-9) << "group " << g;
  }
}

TEST(ReductionFilterTest, LeavesPointsSparserThanTheRadiusUnchanged) {
  std::vector<double> ranges;
  for (int u = 0; u < 20; ++u) ranges.push_back(2.0 + 0.1 * (u % 3));
  const double increment = 0.05;  // >= 10 cm between neighbours at 2 m
  const Scan scan = *Scan::CreateUniform(LinearSensor(), ranges, -0.5, increment);
  absl::StatusOr<Scan> reduced = ReductionFilter(scan);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  ASSERT_EQ(reduced->size(), scan.size());
  for (int u = 0; u < scan.size(); ++u) {
    EXPECT_NEAR(reduced->range_m(u), scan.range_m(u), 1e-12) << "sample " << u;
    EXPECT_NEAR(reduced->angle_rad(u), scan.angle_rad(u), 1e-12) << "sample " << u;
  }
}

TEST(ReductionFilterTest, ReplacesAGroupByItsMeanWithRoundedMeanAmplitude) {
  const Scan scan = *Scan::Create(LinearSensor(), {1.0, 1.0, 1.0, 3.0}, {0.0, 0.001, 0.002, 0.5},
                                  {10, 11, 11, 7});
  absl::StatusOr<Scan> reduced = ReductionFilter(scan);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  ASSERT_EQ(reduced->size(), 2);
  const Eigen::Vector2d mean = (scan.Point(0) + scan.Point(1) + scan.Point(2)) / 3.0;
  EXPECT_NEAR((reduced->Point(0) - mean).norm(), 0.0, 1e-12);
  EXPECT_NEAR(reduced->angle_rad(0), 0.001, 1e-9);
  EXPECT_EQ(reduced->amplitude(0), 11);  // round(32 / 3)
  EXPECT_EQ(reduced->amplitude(1), 7);
  EXPECT_DOUBLE_EQ(reduced->range_m(1), 3.0);
}

TEST(ReductionFilterTest, SkipsInvalidSamplesAndGroupsAcrossThem) {
  const Scan scan = *Scan::Create(LinearSensor(), {1.0, kNaN, 1.0, 0.0, 1.0, 2.0},
                                  {0.0, 0.001, 0.002, 0.003, 0.004, 0.3});
  std::vector<int> seeds;
  absl::StatusOr<Scan> reduced = ReductionFilter(scan, {}, &seeds);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  ASSERT_EQ(reduced->size(), 2);
  EXPECT_EQ(reduced->num_valid(), 2);
  EXPECT_THAT(seeds, ::testing::ElementsAre(0, 5));
  EXPECT_NEAR(reduced->angle_rad(0), 0.002, 1e-9);
}

TEST(ReductionFilterTest, KeepsTheInputAngleConventionAcrossPi) {
  // A rear-facing linear scanner with angles in [pi/2, 3pi/2]: a group around pi must come out
  // near pi, not near -pi, or the result would not be ascending.
  const Scan scan = *Scan::Create(LinearSensor(), {1.0, 1.0, 1.0, 2.0, 2.0},
                                  {kPi / 2.0, kPi - 0.001, kPi + 0.001, kPi + 0.5, 1.5 * kPi});
  absl::StatusOr<Scan> reduced = ReductionFilter(scan);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  ASSERT_EQ(reduced->size(), 4);
  EXPECT_NEAR(reduced->angle_rad(1), kPi, 1e-9);
  EXPECT_DOUBLE_EQ(reduced->angle_rad(3), 1.5 * kPi);
}

TEST(ReductionFilterTest, ThinsAPanoramicRoomScanToMeanSpacingOfAboutTheRadius) {
  const Scan scan = PanoramicScanOf(Rectangle(-1.5, -1.0, 2.0, 1.2));
  const ReductionFilterOptions options;  // R = 2 cm, PLRF spacing 2 to 6 mm in this room
  absl::StatusOr<Scan> reduced = ReductionFilter(scan, options);
  ASSERT_TRUE(reduced.ok()) << reduced.status();
  // Consecutive means lie R plus one point spacing (at most 1 cm here) apart.
  constexpr double kPerimeter = 2.0 * (3.5 + 2.2);
  constexpr double kMaxPointSpacing = 0.01;
  EXPECT_LT(reduced->size(), scan.num_valid() / 3);
  EXPECT_LE(reduced->size(), kPerimeter / options.radius_m);
  EXPECT_GE(reduced->size(), kPerimeter / (options.radius_m + kMaxPointSpacing));
  EXPECT_TRUE(reduced->IsPanoramic());
}

// ---------------------------------------------------------------------------------------------
// Degenerate inputs: every filter is total.

TEST(FiltersTest, DegenerateScansNeverFail) {
  std::vector<Scan> scans;
  scans.push_back(Scan());
  scans.push_back(*Scan::CreateUniform(PanoramicSensor(4), {kNaN, 0.0, 30.0, -1.0}, -kPi, 1.0));
  scans.push_back(*Scan::CreateUniform(LinearSensor(), {2.0}, 0.3, 0.01, {9}, 4.0));
  scans.push_back(*Scan::CreateUniform(PanoramicSensor(2), {2.0, 2.0}, -kPi, kPi));
  // A cluster of points around the sensor itself: the group mean falls on the sensor.
  std::vector<double> tiny(8, 0.01);
  scans.push_back(*Scan::CreateUniform(PanoramicSensor(8), tiny, -kPi, kPi / 4.0));
  ReductionFilterOptions big_radius;
  big_radius.radius_m = 0.05;
  for (const Scan& scan : scans) {
    SCOPED_TRACE(scan.DebugString());
    absl::StatusOr<Scan> median = MedianFilter(scan);
    ASSERT_TRUE(median.ok()) << median.status();
    EXPECT_EQ(median->size(), scan.size());
    EXPECT_EQ(median->num_valid(), scan.num_valid());
    for (const ReductionFilterOptions& options : {ReductionFilterOptions(), big_radius}) {
      absl::StatusOr<Scan> reduced = ReductionFilter(scan, options);
      ASSERT_TRUE(reduced.ok()) << reduced.status();
      EXPECT_GE(reduced->size(), 1);
      EXPECT_LE(reduced->num_valid(), scan.num_valid());
    }
    for (const Pose2& T_a_b : {Pose2(), Pose2(0.5, -0.2, 2.0), Pose2(2.0, 0.0, 0.0)}) {
      absl::StatusOr<Scan> projected = ProjectionFilter(scan, T_a_b);
      ASSERT_TRUE(projected.ok()) << projected.status();
      EXPECT_GE(projected->size(), 1);
      EXPECT_LE(projected->num_valid(), scan.num_valid());
    }
  }
}

TEST(FiltersTest, ScanWithoutValidPointsGivesOneNoReturnSampleWithSensorAndStamp) {
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {kNaN, 99.0}, 0.0, 0.1, {1, 2}, 8.0);
  for (const absl::StatusOr<Scan>& result :
       {ReductionFilter(scan), ProjectionFilter(scan, Pose2(1.0, 0.0, 0.0))}) {
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_EQ(result->size(), 1);
    EXPECT_EQ(result->num_valid(), 0);
    EXPECT_DOUBLE_EQ(result->stamp_s(), 8.0);
    EXPECT_DOUBLE_EQ(result->sensor().field_of_view_rad, kPi);
    EXPECT_TRUE(result->has_amplitudes());
  }
}

// ---------------------------------------------------------------------------------------------
// Projection filter (4.3.3).

TEST(ProjectionFilterTest, KeepsEveryPointWhenProjectedOntoItsOwnPosition) {
  std::vector<Segment> world = Rectangle(-5.0, -4.0, 5.0, 4.0);
  for (const Segment& seg : Rectangle(1.0, 1.0, 1.5, 1.4)) world.push_back(seg);
  const Scan scan = PanoramicScanOf(world);
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, Pose2());
  ASSERT_TRUE(projected.ok()) << projected.status();
  ASSERT_EQ(projected->size(), scan.num_valid());
  EXPECT_DOUBLE_EQ(projected->stamp_s(), scan.stamp_s());
  for (int u = 0; u < scan.size(); ++u) {
    EXPECT_NEAR(projected->range_m(u), scan.range_m(u), 1e-9) << "sample " << u;
    EXPECT_NEAR(projected->angle_rad(u), scan.angle_rad(u), 1e-9) << "sample " << u;
  }
}

TEST(ProjectionFilterTest, ExpressesKeptPointsInFrameB) {
  const Scan scan = *Scan::CreateUniform(LinearSensor(), {1.0}, 0.0, 0.01, {42}, 2.0);
  // B half a metre ahead of A, facing A's left: the point (1, 0) of A is at (0, -0.5) in B.
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, Pose2(0.5, 0.0, kPi / 2.0));
  ASSERT_TRUE(projected.ok()) << projected.status();
  ASSERT_EQ(projected->size(), 1);
  EXPECT_NEAR(projected->range_m(0), 0.5, 1e-12);
  EXPECT_NEAR(projected->angle_rad(0), -kPi / 2.0, 1e-12);
  EXPECT_EQ(projected->amplitude(0), 42);
}

TEST(ProjectionFilterTest, DropsPointsOutOfRangeFromB) {
  // Ranges 14 m and 5 m; B two metres behind A puts the first at 16 m, beyond max_range_m.
  const Scan scan = *Scan::Create(LinearSensor(), {14.0, 5.0}, {-0.01, 0.6});
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, Pose2(-2.0, 0.0, 0.0));
  ASSERT_TRUE(projected.ok()) << projected.status();
  ASSERT_EQ(projected->size(), 1);
  EXPECT_NEAR(projected->Point(0).x(), 5.0 * std::cos(0.6) + 2.0, 1e-12);
}

// Room [-5, 5] x [-4, 4] with a thin free-standing wall x = 2, |y| <= 1, scanned at the origin A.
// B = (3.5, 0) stands behind the wall. From B the wall is seen from behind, and it screens the
// whole left wall plus the top and bottom walls for x <= -2.5 (rays from B through (2, +-1)).
TEST(ProjectionFilterTest, RemovesAWallSeenFromBehindAndThePointsItScreens) {
  std::vector<Segment> world = Rectangle(-5.0, -4.0, 5.0, 4.0);
  world.push_back({Eigen::Vector2d(2.0, -1.0), Eigen::Vector2d(2.0, 1.0)});
  const Scan scan = PanoramicScanOf(world);
  const Pose2 T_a_b(3.5, 0.0, 0.7);
  const Eigen::Vector2d b = T_a_b.translation();
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, T_a_b);
  ASSERT_TRUE(projected.ok()) << projected.status();
  EXPECT_DOUBLE_EQ(projected->stamp_s(), scan.stamp_s());
  EXPECT_EQ(projected->num_valid(), projected->size());

  // The free-standing wall as A sampled it.
  const std::vector<Eigen::Vector2d> points = scan.ValidPoints();
  double wall_y_min = kInf, wall_y_max = -kInf;
  int num_wall = 0;
  for (const Eigen::Vector2d& p : points) {
    if (!Near(p.x(), 2.0)) continue;
    ++num_wall;
    wall_y_min = std::min(wall_y_min, p.y());
    wall_y_max = std::max(wall_y_max, p.y());
  }
  ASSERT_GT(num_wall, 300);

  // Expected: every room point whose ray from B does not cross the sampled wall.
  std::vector<Eigen::Vector2d> expected;
  int num_left = 0, num_far_top_bottom_visible = 0;
  for (const Eigen::Vector2d& p : points) {
    if (Near(p.x(), 2.0)) continue;
    if (Near(p.x(), -5.0)) ++num_left;
    if (p.x() < 2.0) {
      const double t = (b.x() - 2.0) / (b.x() - p.x());
      const double y_cross = b.y() + t * (p.y() - b.y());
      if (y_cross >= wall_y_min && y_cross <= wall_y_max) continue;
    }
    expected.push_back(p);
    if ((Near(p.y(), 4.0) || Near(p.y(), -4.0)) && p.x() > -2.5 + kShadowMargin) {
      ++num_far_top_bottom_visible;
    }
  }
  ASSERT_GT(num_left, 100);
  EXPECT_EQ(projected->size(), static_cast<int>(expected.size()));

  int num_top_bottom_kept = 0;
  for (int u = 0; u < projected->size(); ++u) {
    const Eigen::Vector2d p_a = T_a_b * projected->Point(u);
    SCOPED_TRACE(::testing::Message() << "kept point (" << p_a.x() << ", " << p_a.y() << ")");
    EXPECT_FALSE(Near(p_a.x(), 2.0)) << "seen from behind";
    EXPECT_FALSE(Near(p_a.x(), -5.0)) << "screened by the free-standing wall";
    if (Near(p_a.y(), 4.0) || Near(p_a.y(), -4.0)) {
      EXPECT_GT(p_a.x(), -2.5 - kShadowMargin) << "screened by the free-standing wall";
      if (p_a.x() > -2.5 + kShadowMargin) ++num_top_bottom_kept;
    }
    double nearest = kInf;
    for (const Eigen::Vector2d& e : expected) nearest = std::min(nearest, (e - p_a).norm());
    EXPECT_LT(nearest, 1e-9);
  }
  EXPECT_EQ(num_top_bottom_kept, num_far_top_bottom_visible);
}

// Room [-5, 5] x [-4, 4] with a pillar [2, 2.6] x [1, 1.6]; A at the origin sees its faces x = 2
// and y = 1. From B = (3.5, -0.5) the face x = 2 is seen from behind while the face y = 1 faces B.
// The two faces span the angles 121 to 135 degrees from B (corners (2.6, 1) and (2, 1)), which
// screens the top wall for -1.0 <= x <= 0.8. The pillar's faces that A never saw screen nothing.
TEST(ProjectionFilterTest, RemovesThePillarsBackFacingSideAndTheWallBehindIt) {
  std::vector<Segment> world = Rectangle(-5.0, -4.0, 5.0, 4.0);
  for (const Segment& seg : Rectangle(2.0, 1.0, 2.6, 1.6)) world.push_back(seg);
  const Scan scan = PanoramicScanOf(world);
  const Pose2 T_a_b(3.5, -0.5, -1.0);
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, T_a_b);
  ASSERT_TRUE(projected.ok()) << projected.status();

  auto on_back_face = [](const Eigen::Vector2d& p) {
    return Near(p.x(), 2.0) && p.y() >= 1.0 - kOnSegmentTol && p.y() <= 1.6 + kOnSegmentTol;
  };
  auto on_front_face = [](const Eigen::Vector2d& p) {
    return Near(p.y(), 1.0) && p.x() >= 2.0 - kOnSegmentTol && p.x() <= 2.6 + kOnSegmentTol;
  };
  auto on_top_wall = [](const Eigen::Vector2d& p) { return Near(p.y(), 4.0); };
  constexpr double kShadowLeft = -1.0, kShadowRight = 0.8;
  auto in_shadow = [&](const Eigen::Vector2d& p) {
    return on_top_wall(p) && p.x() > kShadowLeft + kShadowMargin &&
           p.x() < kShadowRight - kShadowMargin;
  };
  auto near_shadow = [&](const Eigen::Vector2d& p) {
    return on_top_wall(p) && p.x() > kShadowLeft - kShadowMargin &&
           p.x() < kShadowRight + kShadowMargin;
  };

  const std::vector<Eigen::Vector2d> points = scan.ValidPoints();
  int num_back = 0, num_front = 0, num_must_keep = 0;
  for (const Eigen::Vector2d& p : points) {
    if (on_back_face(p)) {
      ++num_back;
    } else if (on_front_face(p)) {
      ++num_front;
      ++num_must_keep;
    } else if (!near_shadow(p)) {
      ++num_must_keep;  // Nothing stands between B and any other room point.
    }
  }
  ASSERT_GT(num_back, 50);
  ASSERT_GT(num_front, 20);

  int kept_back = 0, kept_front = 0, kept_must_keep = 0, kept_in_shadow = 0;
  for (int u = 0; u < projected->size(); ++u) {
    const Eigen::Vector2d p = T_a_b * projected->Point(u);
    if (on_back_face(p)) {
      ++kept_back;
      // Only the silhouette point next to the corner (2, 1) may stay.
      EXPECT_LT((p - Eigen::Vector2d(2.0, 1.0)).norm(), 0.02) << p.transpose();
    } else if (on_front_face(p)) {
      ++kept_front;
      ++kept_must_keep;
    } else if (in_shadow(p)) {
      ++kept_in_shadow;
    } else if (!near_shadow(p)) {
      ++kept_must_keep;
    }
  }
  EXPECT_LE(kept_back, 1);
  EXPECT_EQ(kept_front, num_front);
  EXPECT_EQ(kept_in_shadow, 0);
  EXPECT_EQ(kept_must_keep, num_must_keep);
}

// A convex corner pointing at A: face 1 from (2, -1) to the apex (1.5, 0), face 2 on to (2, 1).
// From B = (1, -2) face 1 is seen from the front and face 2 from behind; the apex, on B's
// silhouette, belongs to both and stays.
TEST(ProjectionFilterTest, KeepsTheSilhouettePointOfAConvexCorner) {
  std::vector<double> ranges, angles;
  auto add = [&](const Eigen::Vector2d& p) {
    ranges.push_back(p.norm());
    angles.push_back(std::atan2(p.y(), p.x()));
  };
  for (int k = 0; k <= 10; ++k) add(Eigen::Vector2d(2.0 - 0.05 * k, -1.0 + 0.1 * k));  // face 1
  for (int k = 1; k <= 10; ++k) add(Eigen::Vector2d(1.5 + 0.05 * k, 0.1 * k));         // face 2
  const Scan scan = *Scan::Create(LinearSensor(), ranges, angles);
  const Pose2 T_a_b(1.0, -2.0, 0.4);
  absl::StatusOr<Scan> projected = ProjectionFilter(scan, T_a_b);
  ASSERT_TRUE(projected.ok()) << projected.status();
  ASSERT_EQ(projected->size(), 11);
  for (int u = 0; u < projected->size(); ++u) {
    const Eigen::Vector2d p = T_a_b * projected->Point(u);
    EXPECT_NEAR(2.0 * p.x() + p.y(), 3.0, 1e-9) << "not on face 1: " << p.transpose();
  }
}

TEST(ProjectionFilterTest, OutputIsSortedWithinTheInputAngleWindow) {
  std::vector<Segment> world = Rectangle(-5.0, -4.0, 5.0, 4.0);
  for (const Segment& seg : Rectangle(2.0, 1.0, 2.6, 1.6)) world.push_back(seg);
  const Scan scan = PanoramicScanOf(world, 720);
  const double centre = 0.5 * (scan.angle_rad(0) + scan.angle_rad(scan.size() - 1));
  for (const Pose2& T_a_b : {Pose2(1.0, 2.0, 3.0), Pose2(-3.0, -1.0, -2.5)}) {
    absl::StatusOr<Scan> projected = ProjectionFilter(scan, T_a_b);
    ASSERT_TRUE(projected.ok()) << projected.status();
    EXPECT_GT(projected->size(), scan.num_valid() / 2) << T_a_b;
    EXPECT_GE(projected->angle_rad(0), centre - kPi) << T_a_b;
    EXPECT_LT(projected->angle_rad(projected->size() - 1), centre + kPi) << T_a_b;
    EXPECT_TRUE(std::is_sorted(projected->angles_rad().begin(), projected->angles_rad().end()));
  }
}

}  // namespace
}  // namespace panoloc::core

#include "core/segment_extractor.h"

#include <cmath>
#include <iostream>
#include <numbers>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/pose2.h"
#include "hw/polygon_world.h"

namespace panoloc::core {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = std::numbers::pi;
constexpr double kDistanceTolM = 0.01;                 // the issue: a within 1 cm
constexpr double kAngleTolRad = 0.5 * kPi / 180.0;     // alpha within 0.5 degrees
constexpr double kCornerTolM = 0.02;                   // corners within 2 cm
constexpr double kNoiseSigmaM = 0.005;                 // 5 mm range noise
constexpr int kMinHitsForWall = 30;
constexpr double kLongWallM = 1.0;

// The true Hesse parameters of a wall seen from a sensor pose.
struct TrueLine {
  double a_m;
  double alpha_rad;
};

TrueLine WallInSensorFrame(const hw::Wall& wall, const Pose2& T_world_sensor) {
  const Pose2 T_sensor_world = T_world_sensor.inverse();
  const Eigen::Vector2d p = T_sensor_world * wall.start;
  const Eigen::Vector2d q = T_sensor_world * wall.end;
  const Eigen::Vector2d d = (q - p).normalized();
  Eigen::Vector2d n(-d.y(), d.x());
  double a = n.dot(p);
  if (a < 0.0) {
    n = -n;
    a = -a;
  }
  return {a, std::atan2(n.y(), n.x())};
}

// The wall hit by each ray of `options` (-1 for none).
std::vector<int> WallPerRay(const hw::PolygonWorld& world, const Pose2& pose,
                            const hw::RenderOptions& options) {
  std::vector<int> wall_of_ray(options.num_samples, -1);
  const bool full = options.field_of_view_rad >= 2.0 * kPi - 1e-12;
  const double step = full ? options.field_of_view_rad / options.num_samples
                           : options.field_of_view_rad / (options.num_samples - 1);
  for (int u = 0; u < options.num_samples; ++u) {
    world.CastRay(pose.translation(), pose.phi() + options.start_angle_rad + u * step,
                  options.max_range_m, &wall_of_ray[u]);
  }
  return wall_of_ray;
}

// A visible piece of a wall: consecutive rays [first, first + count) (modulo the number of rays
// for a panoramic scan) that all hit it. An occluder in front of a wall cuts it into pieces.
struct VisiblePiece {
  int wall;
  int first;
  int count;
};

std::vector<VisiblePiece> VisiblePieces(const std::vector<int>& wall_of_ray, bool cyclic) {
  const int n = static_cast<int>(wall_of_ray.size());
  int start = 0;
  if (cyclic) {
    // Begin at a change of wall so that no piece wraps past the end.
    while (start < n && wall_of_ray[start] == wall_of_ray[(start + n - 1) % n]) ++start;
    if (start == n) start = 0;
  }
  std::vector<VisiblePiece> pieces;
  for (int k = 0; k < n; ++k) {
    const int u = (start + k) % n;
    const int w = wall_of_ray[u];
    if (!pieces.empty() && pieces.back().wall == w && k > 0) {
      ++pieces.back().count;
    } else {
      pieces.push_back({w, u, 1});
    }
  }
  std::erase_if(pieces, [](const VisiblePiece& p) { return p.wall < 0; });
  return pieces;
}

// Where ray u of `options` hits the world, in the sensor frame.
Eigen::Vector2d HitPoint(const hw::PolygonWorld& world, const Pose2& pose,
                         const hw::RenderOptions& options, int u) {
  const bool full = options.field_of_view_rad >= 2.0 * kPi - 1e-12;
  const double step = full ? options.field_of_view_rad / options.num_samples
                           : options.field_of_view_rad / (options.num_samples - 1);
  const double angle = options.start_angle_rad + u * step;
  const double r = world.CastRay(pose.translation(), pose.phi() + angle, options.max_range_m);
  return r * Eigen::Vector2d(std::cos(angle), std::sin(angle));
}

bool SegmentCoversRay(const LineSegment& seg, int ray, int n) {
  const int span = (seg.last_index - seg.first_index + n) % n;
  return (ray - seg.first_index + n) % n <= span;
}

// Checks that every visible wall piece hit by enough rays yields exactly one segment with the
// wall's line, and that no other segment lies on that stretch.
void ExpectOneSegmentPerWall(const hw::PolygonWorld& world, const Pose2& pose,
                             const hw::RenderOptions& render, const SegmentScan& segments) {
  const std::vector<int> wall_of_ray = WallPerRay(world, pose, render);
  const int n = render.num_samples;
  for (const VisiblePiece& piece : VisiblePieces(wall_of_ray, segments.cyclic)) {
    if (piece.count < kMinHitsForWall) continue;
    const TrueLine truth = WallInSensorFrame(world.walls()[piece.wall], pose);
    const int middle_ray = (piece.first + piece.count / 2) % n;
    // The tolerances hold for walls of a metre or more. A shorter piece cannot be fitted
    // that well from 5 mm noise (sigma_alpha ~ sigma sqrt(12 / M) / L), so it gets four times its
    // predicted standard deviation instead, when that is larger.
    const Eigen::Vector2d hit_first = HitPoint(world, pose, render, piece.first);
    const Eigen::Vector2d hit_last = HitPoint(world, pose, render, (piece.first + piece.count - 1) % n);
    const double length = (hit_last - hit_first).norm();
    double angle_tol = kAngleTolRad;
    double distance_tol = kDistanceTolM;
    if (length < kLongWallM) {
      const double sigma_alpha = kNoiseSigmaM * std::sqrt(12.0 / piece.count) / length;
      const double along = std::abs(Eigen::Vector2d(-std::sin(truth.alpha_rad),
                                                    std::cos(truth.alpha_rad))
                                        .dot(0.5 * (hit_first + hit_last)));
      angle_tol = std::max(angle_tol, 4.0 * sigma_alpha);
      distance_tol = std::max(distance_tol,
                              4.0 * (kNoiseSigmaM / std::sqrt(piece.count) + along * sigma_alpha));
    }
    int matches = 0;
    int covering = 0;
    for (const LineSegment& seg : segments.segments) {
      const bool on_piece = SegmentCoversRay(seg, piece.first, n) ||
                            SegmentCoversRay(seg, middle_ray, n) ||
                            SegmentCoversRay(seg, (piece.first + piece.count - 1) % n, n);
      if (!on_piece) continue;
      const double d_alpha = std::abs(NormalizeAngle(seg.alpha_rad - truth.alpha_rad));
      const double d_a = std::abs(seg.a_m - truth.a_m);
      if (d_alpha < 5.0 * kPi / 180.0 && d_a < 0.1) ++covering;
      if (d_alpha < angle_tol && d_a < distance_tol) ++matches;
    }
    if (matches != 1) {
      for (const LineSegment& seg : segments.segments) {
        if (SegmentCoversRay(seg, middle_ray, n)) std::cerr << "  covering " << seg.DebugString() << "\n";
      }
    }
    EXPECT_EQ(matches, 1) << "wall " << piece.wall << " piece of " << piece.count
                          << " rays from ray " << piece.first << ", true a=" << truth.a_m
                          << " alpha=" << truth.alpha_rad << " from " << pose.DebugString()
                          << "\n" << segments.DebugString();
    EXPECT_EQ(covering, 1) << "wall " << piece.wall << " piece from ray " << piece.first
                           << " was split or duplicated";
  }
}

hw::RenderOptions Panoramic(int samples) {
  hw::RenderOptions options;
  options.num_samples = samples;
  options.range_noise_sigma_m = kNoiseSigmaM;
  return options;
}

hw::RenderOptions FrontLaser(double fov_deg, int samples) {
  hw::RenderOptions options;
  options.num_samples = samples;
  options.field_of_view_rad = fov_deg * kPi / 180.0;
  options.start_angle_rad = -options.field_of_view_rad / 2.0;
  options.range_noise_sigma_m = kNoiseSigmaM;
  return options;
}

SegmentScan Extract(const hw::PolygonWorld& world, const Pose2& pose,
                    const hw::RenderOptions& render, uint64_t seed,
                    const SegmentExtractorOptions& options = {}) {
  std::mt19937_64 rng(seed);
  absl::StatusOr<Scan> scan = hw::RenderScan(world, pose, render, rng);
  EXPECT_TRUE(scan.ok()) << scan.status();
  absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan, options);
  EXPECT_TRUE(segments.ok()) << segments.status();
  return *segments;
}

TEST(SegmentExtractorTest, OptionDefaultsAreTheThesisValues) {
  const SegmentExtractorOptions options;
  EXPECT_DOUBLE_EQ(options.d_perp_m, 0.05);
  EXPECT_DOUBLE_EQ(options.d_par_m, 0.25);
  EXPECT_EQ(options.min_points, 6);
  EXPECT_EQ(options.num_groups, 4);
  EXPECT_NEAR(options.corner_min_angle_rad, 30.0 * kPi / 180.0, 1e-12);
  EXPECT_DOUBLE_EQ(options.corner_max_gap_m, 0.3);
  EXPECT_TRUE(Validate(options).ok());
}

TEST(SegmentExtractorTest, RejectsInvalidOptionsNamingTheField) {
  SegmentExtractorOptions options;
  options.d_perp_m = 0.0;
  EXPECT_THAT(Validate(options).message(), HasSubstr("d_perp_m"));
  options = {};
  options.d_par_m = std::nan("");
  EXPECT_THAT(Validate(options).message(), HasSubstr("d_par_m"));
  options = {};
  options.min_points = 1;
  EXPECT_THAT(Validate(options).message(), HasSubstr("min_points"));
  options = {};
  options.num_groups = 11;
  EXPECT_THAT(Validate(options).message(), HasSubstr("num_groups"));
  options = {};
  options.corner_min_angle_rad = 2.0;
  EXPECT_THAT(Validate(options).message(), HasSubstr("corner_min_angle_rad"));
  absl::StatusOr<Scan> scan = Scan::Create(SensorInfo{}, {1.0}, {0.0});
  ASSERT_TRUE(scan.ok());
  EXPECT_EQ(ExtractSegments(*scan, options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SegmentExtractorTest, SquareRoomGivesOneSegmentPerWall) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 6.0, 6.0);
  for (int trial = 0; trial < 20; ++trial) {
    std::mt19937_64 pose_rng(100 + trial);
    std::uniform_real_distribution<double> xy(1.0, 5.0);
    std::uniform_real_distribution<double> phi(-kPi, kPi);
    const Pose2 pose(xy(pose_rng), xy(pose_rng), phi(pose_rng));
    for (int samples : {456, 2344}) {
      const hw::RenderOptions render = Panoramic(samples);
      const SegmentScan segments = Extract(world, pose, render, 7 + trial);
      EXPECT_TRUE(segments.cyclic);
      EXPECT_EQ(segments.size(), 4) << segments.DebugString() << " at " << pose;
      ExpectOneSegmentPerWall(world, pose, render, segments);
    }
  }
}

TEST(SegmentExtractorTest, SegmentsAreOrderedByAngle) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 7.0, 4.0);
  world.AddRectangle(2.0, 1.5, 2.6, 2.1);  // a pillar
  const Pose2 pose(4.5, 2.0, 2.0);
  const SegmentScan segments = Extract(world, pose, Panoramic(2344), 3);
  ASSERT_GE(segments.size(), 5);
  for (int i = 0; i < segments.size(); ++i) {
    const LineSegment& seg = segments.segments[i];
    EXPECT_LT(seg.rho_s_rad, seg.rho_e_rad) << seg.DebugString();
    EXPECT_GE(seg.rho_s_rad, -kPi - 1e-9);
    EXPECT_GE(seg.num_points, SegmentExtractorOptions{}.min_points);
    if (i + 1 < segments.size()) {
      // (4.2): rho_s,i < rho_e,i < rho_s,(i+1).
      EXPECT_LT(seg.rho_e_rad, segments.segments[i + 1].rho_s_rad + 1e-9)
          << seg.DebugString() << " then " << segments.segments[i + 1].DebugString();
    }
  }
}

TEST(SegmentExtractorTest, LCornerSeenByFrontLaser) {
  hw::PolygonWorld world;
  world.AddPolyline({{4.0, -3.0}, {4.0, 2.0}, {-1.0, 2.0}}, /*closed=*/false);
  const Pose2 pose(0.0, 0.0, 0.3);
  const hw::RenderOptions render = FrontLaser(180.0, 181);
  const SegmentScan segments = Extract(world, pose, render, 11);
  EXPECT_FALSE(segments.cyclic);
  ExpectOneSegmentPerWall(world, pose, render, segments);
  ASSERT_EQ(segments.corners.size(), 1u) << segments.DebugString();
  const Eigen::Vector2d truth = pose.inverse() * Eigen::Vector2d(4.0, 2.0);
  EXPECT_LT((segments.corners[0].point - truth).norm(), kCornerTolM)
      << segments.corners[0].DebugString();
}

TEST(SegmentExtractorTest, CornerRangeAndAngleFollowEquation413) {
  hw::PolygonWorld world;
  world.AddRectangle(-2.0, -3.0, 5.0, 2.5);
  const Pose2 pose(0.3, -0.4, 0.7);
  const SegmentScan segments = Extract(world, pose, Panoramic(2344), 5);
  ASSERT_EQ(segments.corners.size(), 4u) << segments.DebugString();
  for (const Corner& c : segments.corners) {
    const LineSegment& si = segments.segments[c.first_segment];
    const LineSegment& sj = segments.segments[c.second_segment];
    // (4.13): r = sqrt(a_i^2 + a_j^2 - 2 a_i a_j cos(dalpha)) / |sin(dalpha)|.
    const double d_alpha = sj.alpha_rad - si.alpha_rad;
    const double r = std::sqrt(si.a_m * si.a_m + sj.a_m * sj.a_m -
                               2.0 * si.a_m * sj.a_m * std::cos(d_alpha)) /
                     std::abs(std::sin(d_alpha));
    EXPECT_NEAR(c.r_m, r, 1e-9) << c.DebugString();
    // tan(rho) of (4.13), compared as a direction to avoid the quadrant ambiguity.
    const double num = sj.a_m * std::cos(si.alpha_rad) - si.a_m * std::cos(sj.alpha_rad);
    const double den = si.a_m * std::sin(sj.alpha_rad) - sj.a_m * std::sin(si.alpha_rad);
    EXPECT_NEAR(std::abs(std::sin(c.rho_rad) * den - std::cos(c.rho_rad) * num), 0.0,
                1e-9 * (std::abs(num) + std::abs(den)));
    // And the corner is one of the true room corners.
    double best = 1e9;
    for (const Eigen::Vector2d& corner_world : {Eigen::Vector2d(-2.0, -3.0), Eigen::Vector2d(5.0, -3.0),
                                                Eigen::Vector2d(5.0, 2.5), Eigen::Vector2d(-2.0, 2.5)}) {
      best = std::min(best, (pose.inverse() * corner_world - c.point).norm());
    }
    EXPECT_LT(best, kCornerTolM) << c.DebugString();
  }
}

TEST(SegmentExtractorTest, CorridorWallsAreSingleSegments) {
  // A 2.2 m wide, 30 m long corridor seen by a 270 degree scanner.
  hw::PolygonWorld world;
  world.AddWall({-15.0, -1.1}, {15.0, -1.1});
  world.AddWall({-15.0, 1.1}, {15.0, 1.1});
  const Pose2 pose(0.5, 0.2, 0.05);
  hw::RenderOptions render = FrontLaser(270.0, 1081);
  const SegmentScan segments = Extract(world, pose, render, 13);
  ExpectOneSegmentPerWall(world, pose, render, segments);
  EXPECT_EQ(segments.size(), 2) << segments.DebugString();
  EXPECT_TRUE(segments.corners.empty());
}

TEST(SegmentExtractorTest, ClutteredRoomWallsAreFound) {
  const hw::PolygonWorld world = hw::MakeFurnishedRoom();
  for (int trial = 0; trial < 20; ++trial) {
    std::mt19937_64 pose_rng(500 + trial);
    std::uniform_real_distribution<double> x(2.5, 5.5), y(2.5, 3.8), phi(-kPi, kPi);
    const Pose2 pose(x(pose_rng), y(pose_rng), phi(pose_rng));
    for (int samples : {456, 2344}) {
      const hw::RenderOptions render = Panoramic(samples);
      ExpectOneSegmentPerWall(world, pose, render, Extract(world, pose, render, 900 + trial));
    }
  }
}

TEST(SegmentExtractorTest, WallAcrossGroupBoundariesIsNotSplit) {
  // One long wall spanning all ten groups of a front laser scan.
  hw::PolygonWorld world;
  world.AddWall({3.0, -20.0}, {3.0, 20.0});
  const Pose2 pose(0.0, 0.0, 0.0);
  const hw::RenderOptions render = FrontLaser(140.0, 801);
  SegmentExtractorOptions options;
  options.num_groups = 10;
  const SegmentScan segments = Extract(world, pose, render, 17, options);
  ASSERT_EQ(segments.size(), 1) << segments.DebugString();
  EXPECT_NEAR(segments.segments[0].a_m, 3.0, kDistanceTolM);
  EXPECT_NEAR(segments.segments[0].alpha_rad, 0.0, kAngleTolRad);
  EXPECT_EQ(segments.segments[0].num_points, 801);
}

TEST(SegmentExtractorTest, PanoramicWallAcrossTheSeamIsOneSegment) {
  // A closed room where every gap is small: the seam of the cyclic scan falls somewhere on a wall
  // and must be merged away. The wall behind the sensor straddles angle +-pi.
  hw::PolygonWorld world;
  world.AddRectangle(-1.0, -2.0, 3.0, 2.0);
  const Pose2 pose(0.0, 0.0, 0.0);
  const hw::RenderOptions render = Panoramic(2344);
  const SegmentScan segments = Extract(world, pose, render, 19);
  EXPECT_EQ(segments.size(), 4) << segments.DebugString();
  ExpectOneSegmentPerWall(world, pose, render, segments);
}

TEST(SegmentExtractorTest, ParallelGapSplitsCollinearWalls) {
  // Two collinear walls with a 1 m door between them: d_par splits them.
  hw::PolygonWorld world;
  world.AddWall({2.0, -4.0}, {2.0, -0.5});
  world.AddWall({2.0, 0.5}, {2.0, 4.0});
  const SegmentScan segments = Extract(world, Pose2(), FrontLaser(180.0, 361), 23);
  EXPECT_EQ(segments.size(), 2) << segments.DebugString();
}

TEST(SegmentExtractorTest, NoValidSamplesGivesNoSegments) {
  SensorInfo sensor;
  absl::StatusOr<Scan> scan = Scan::CreateUniform(sensor, std::vector<double>(100, 100.0),
                                                  -kPi, 2.0 * kPi / 100.0);
  ASSERT_TRUE(scan.ok());
  absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
  ASSERT_TRUE(segments.ok());
  EXPECT_EQ(segments->size(), 0);
  EXPECT_TRUE(segments->corners.empty());
  // A handful of points, fewer than min_points.
  scan = Scan::Create(sensor, {1.0, 1.0, 1.0}, {0.0, 0.01, 0.02});
  ASSERT_TRUE(scan.ok());
  segments = ExtractSegments(*scan);
  ASSERT_TRUE(segments.ok());
  EXPECT_EQ(segments->size(), 0);
}

TEST(SegmentExtractorTest, RandomGarbageNeverCrashes) {
  std::mt19937_64 rng(29);
  std::uniform_real_distribution<double> range(-1.0, 20.0);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<double> ranges(1 + trial * 40);
    for (double& r : ranges) r = range(rng);
    SensorInfo sensor;
    sensor.field_of_view_rad = trial % 2 == 0 ? 2.0 * kPi : kPi;
    absl::StatusOr<Scan> scan = Scan::CreateUniform(
        sensor, ranges, -kPi / 2.0, sensor.field_of_view_rad / (ranges.size() + 1));
    ASSERT_TRUE(scan.ok()) << scan.status();
    absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
    ASSERT_TRUE(segments.ok());
    for (const LineSegment& seg : segments->segments) {
      EXPECT_TRUE(std::isfinite(seg.a_m) && std::isfinite(seg.alpha_rad));
      EXPECT_LE(seg.rho_s_rad, seg.rho_e_rad);
    }
  }
}

}  // namespace
}  // namespace panoloc::core

#include "core/place_signature.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/segment_extractor.h"
#include "hw/polygon_world.h"

namespace panoloc::core {
namespace {

constexpr double kPi = 3.141592653589793;
constexpr double kDeg = kPi / 180.0;
constexpr uint64_t kSeed = 11;
// A rigid motion of the segments changes the signature only by rounding.
constexpr double kRigidTolerance = 1e-9;
// Measured over the poses below: the same room re-scanned from another place scores at least
// 0.81 (occlusions and splits change which walls are seen and how long); the corridor 0.38 and
// the hall 0.31 against it.
constexpr double kMinSameRoomScore = 0.7;

SegmentScan Shoot(const hw::PolygonWorld& world, const Pose2& T_world_sensor,
                  std::mt19937_64& rng) {
  absl::StatusOr<Scan> scan = hw::RenderScan(world, T_world_sensor, {}, rng);
  EXPECT_TRUE(scan.ok()) << scan.status();
  if (!scan.ok()) return {};
  absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
  EXPECT_TRUE(segments.ok()) << segments.status();
  return segments.ok() ? *segments : SegmentScan{};
}

// A 2.2 m wide corridor with a side door and a 12 m x 9 m hall with two pillars: other places
// whose walls are as rectilinear as the room's.
hw::PolygonWorld MakeCorridor() {
  hw::PolygonWorld world;
  world.AddPolyline({{0.0, 0.0},
                     {14.0, 0.0},
                     {14.0, 2.2},
                     {6.0, 2.2},
                     {6.0, 3.2},
                     {5.0, 3.2},
                     {5.0, 2.2},
                     {0.0, 2.2}},
                    /*closed=*/true);
  return world;
}

hw::PolygonWorld MakeHall() {
  hw::PolygonWorld world;
  world.AddPolyline({{0.0, 0.0}, {12.0, 0.0}, {12.0, 9.0}, {0.0, 9.0}}, /*closed=*/true);
  world.AddRectangle(3.0, 3.0, 3.6, 3.6);
  world.AddRectangle(8.0, 5.0, 8.6, 5.6);
  return world;
}

TEST(PlaceSignatureOptionsTest, DefaultsArePinnedAndValid) {
  PlaceSignatureOptions o;
  EXPECT_EQ(o.min_segment_length_m, 0.15);
  EXPECT_NEAR(o.parallel_tolerance_rad, 10.0 * kDeg, 1e-12);
  EXPECT_EQ(o.min_separation_m, 0.1);
  EXPECT_EQ(o.separation_bin_m, 0.25);
  EXPECT_EQ(o.num_separation_bins, 48);
  EXPECT_EQ(o.num_angle_bins, 18);
  EXPECT_NEAR(o.length_bin_factor, std::sqrt(2.0), 1e-12);
  EXPECT_EQ(o.num_length_bins, 12);
  EXPECT_EQ(o.separation_weight, 0.5);
  EXPECT_EQ(o.angle_weight, 0.3);
  EXPECT_EQ(o.length_weight, 0.2);
  EXPECT_TRUE(Validate(o).ok());
  PlaceSignatureOptions bad = o;
  bad.parallel_tolerance_rad = 0.0;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.separation_bin_m = std::nan("");
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.num_angle_bins = 0;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.separation_weight = bad.angle_weight = bad.length_weight = 0.0;
  EXPECT_FALSE(Validate(bad).ok());
  bad = o;
  bad.length_bin_factor = 1.0;
  EXPECT_FALSE(Validate(bad).ok());
}

TEST(PlaceSignatureTest, IsInvariantToARigidMotionOfTheSensor) {
  std::mt19937_64 rng(kSeed);
  const hw::PolygonWorld room = hw::MakeFurnishedRoom();
  const SegmentScan scan = Shoot(room, Pose2(3.0, 3.0, 0.2), rng);
  ASSERT_GE(scan.size(), 8);
  const PlaceSignature reference = ComputePlaceSignature(scan);
  EXPECT_GE(reference.num_segments, 4);
  std::uniform_real_distribution<double> shift(-5.0, 5.0), turn(-kPi, kPi);
  for (int trial = 0; trial < 20; ++trial) {
    const Pose2 T_new_old(shift(rng), shift(rng), turn(rng));
    SegmentScan moved = scan;
    for (LineSegment& l : moved.segments) l = TransformSegment(l, T_new_old);
    const double score = PlaceSignatureScore(reference, ComputePlaceSignature(moved));
    EXPECT_NEAR(score, 1.0, kRigidTolerance) << T_new_old;
  }
}

TEST(PlaceSignatureTest, SameRoomFromAnotherPoseScoresAboveOtherPlaces) {
  std::mt19937_64 rng(kSeed);
  const hw::PolygonWorld room = hw::MakeFurnishedRoom();
  const PlaceSignature reference = ComputePlaceSignature(Shoot(room, Pose2(3.0, 3.0, 0.2), rng));
  const PlaceSignature corridor =
      ComputePlaceSignature(Shoot(MakeCorridor(), Pose2(4.0, 1.1, 0.3), rng));
  const PlaceSignature hall = ComputePlaceSignature(Shoot(MakeHall(), Pose2(6.0, 4.0, -1.0), rng));
  const double corridor_score = PlaceSignatureScore(reference, corridor);
  const double hall_score = PlaceSignatureScore(reference, hall);
  std::uniform_real_distribution<double> x(2.5, 5.5), y(2.5, 3.8), turn(-kPi, kPi);
  double min_same = 1.0;
  for (int trial = 0; trial < 20; ++trial) {
    const Pose2 pose(x(rng), y(rng), turn(rng));
    const double same =
        PlaceSignatureScore(reference, ComputePlaceSignature(Shoot(room, pose, rng)));
    EXPECT_GT(same, kMinSameRoomScore) << pose;
    EXPECT_GT(same, corridor_score) << pose;
    EXPECT_GT(same, hall_score) << pose;
    min_same = std::min(min_same, same);
  }
  std::printf("same room: min %.3f; corridor %.3f, hall %.3f\n", min_same, corridor_score,
              hall_score);
}

TEST(PlaceSignatureTest, IsTotalOnDegenerateScans) {
  const SegmentScan empty;
  const PlaceSignature none = ComputePlaceSignature(empty);
  EXPECT_EQ(none.num_segments, 0);
  EXPECT_EQ(PlaceSignatureScore(none, none), 0.0);

  SegmentScan one;
  one.segments.push_back(FitLineSegment(std::vector<Eigen::Vector2d>{{2.0, -1.0}, {2.0, 1.0}}));
  const PlaceSignature single = ComputePlaceSignature(one);
  EXPECT_EQ(single.num_segments, 1);
  const double self = PlaceSignatureScore(single, single);
  // Only the length histogram has content: a single wall says little about the place.
  const PlaceSignatureOptions defaults;
  EXPECT_NEAR(self,
              defaults.length_weight /
                  (defaults.separation_weight + defaults.angle_weight + defaults.length_weight),
              1e-12);
  EXPECT_EQ(PlaceSignatureScore(single, none), 0.0);

  std::mt19937_64 rng(kSeed);
  const PlaceSignature room =
      ComputePlaceSignature(Shoot(hw::MakeFurnishedRoom(), Pose2(3.0, 3.0, 0.2), rng));
  for (const PlaceSignature* s : {&none, &single}) {
    const double score = PlaceSignatureScore(room, *s);
    EXPECT_FALSE(std::isnan(score));
    EXPECT_GE(score, 0.0);
    EXPECT_LE(score, self + 1e-12);
  }

  // Two coincident segments (zero separation) and a zero-length one.
  SegmentScan odd = one;
  odd.segments.push_back(one.segments.front());
  LineSegment point = one.segments.front();
  point.end_point = point.start_point;
  odd.segments.push_back(point);
  const PlaceSignature degenerate = ComputePlaceSignature(odd);
  EXPECT_EQ(degenerate.num_segments, 2);
  const double score = PlaceSignatureScore(degenerate, room);
  EXPECT_FALSE(std::isnan(score));
  EXPECT_GE(score, 0.0);
  EXPECT_LE(score, 1.0);
}

}  // namespace
}  // namespace panoloc::core

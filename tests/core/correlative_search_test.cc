#include "core/correlative_search.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/scan_points.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"
#include "tests/core/render_testing.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
constexpr double kSeedTransTolM = 0.15;  // the brief: a seed within 15 cm of the truth
// A test point on a reference point scores about 1 (the smoothing's peak, up to the cell).
constexpr double kMinOccupancyOnPoint = 0.5;

using testing::Plrf456;
using testing::PosePair;
using testing::RenderSegments;
using testing::SensorCase;
using testing::Sick180;

ScanPoints RenderPoints(const hw::PolygonWorld& world, const Pose2& T_world_sensor,
                        const hw::RenderOptions& render, uint64_t seed) {
  return RenderSegments(world, T_world_sensor, render, seed).points;
}

// Translations of up to about 1 m, inside the default 2 m window around the reference sensor.
std::vector<PosePair> FurnishedRoomPairs() {
  return {
      {Pose2(3.0, 3.0, 0.1), Pose2(3.6, 3.3, 0.3), 5},
      {Pose2(4.5, 3.5, -0.4), Pose2(3.8, 3.0, -0.1), 17},
      {Pose2(2.5, 2.8, 1.2), Pose2(3.1, 3.4, 0.9), 29},
  };
}

class CorrelativeSearchSensorTest : public ::testing::TestWithParam<SensorCase> {
 protected:
  hw::PolygonWorld world_ = hw::MakeFurnishedRoom();
  CorrelativeSearchOptions options_;
};

TEST_P(CorrelativeSearchSensorTest, SeedAtTrueRotationLiesNearTrueTranslation) {
  for (const PosePair& pair : FurnishedRoomPairs()) {
    const ScanPoints ref = RenderPoints(world_, pair.T_world_ref, GetParam().render, pair.seed);
    const ScanPoints test =
        RenderPoints(world_, pair.T_world_test, GetParam().render, pair.seed + 1000);
    const Pose2 truth = Pose2::Between(pair.T_world_ref, pair.T_world_test);
    const CorrelationGrid grid(ref, options_);
    ASSERT_FALSE(grid.empty());
    // The true rotation among wrong ones, as the DP's hypotheses give them.
    const std::vector<double> rotations = {truth.phi() + kPi / 2.0, truth.phi(),
                                           truth.phi() - 20.0 * kDeg};
    const std::vector<Pose2> seeds =
        CorrelativeSeeds(test, grid, rotations, Eigen::Vector2d::Zero(), options_);
    ASSERT_FALSE(seeds.empty());
    EXPECT_LE(seeds.size(), rotations.size() * options_.seeds_per_rotation);
    double best_distance = std::numeric_limits<double>::infinity();
    std::string listing;
    for (const Pose2& seed : seeds) {
      listing += seed.DebugString() + " ";
      // Every seed carries one of the requested rotations and lies in the window.
      bool known_rotation = false;
      for (double phi : rotations) known_rotation |= seed.phi() == phi;
      EXPECT_TRUE(known_rotation) << seed.DebugString();
      EXPECT_LE(seed.translation().cwiseAbs().maxCoeff(), options_.window_m + 1e-9);
      if (seed.phi() != truth.phi()) continue;
      best_distance = std::min(best_distance, (seed.translation() - truth.translation()).norm());
    }
    EXPECT_LT(best_distance, kSeedTransTolM)
        << "seed " << pair.seed << " truth " << truth.DebugString() << " seeds " << listing;
  }
}

TEST_P(CorrelativeSearchSensorTest, GridIsHighOnReferencePointsAndZeroFarAway) {
  const ScanPoints ref = RenderPoints(world_, Pose2(3.0, 3.0, 0.1), GetParam().render, 3);
  const CorrelationGrid grid(ref, options_);
  ASSERT_FALSE(grid.empty());
  for (int i = 0; i < ref.size(); i += 10) {
    if (ref.xy[i].norm() > options_.max_extent_m) continue;
    EXPECT_GT(grid.At(ref.xy[i]), kMinOccupancyOnPoint) << i;
    EXPECT_LE(grid.At(ref.xy[i]), 1.0f) << i;
  }
  EXPECT_EQ(grid.At({100.0, 100.0}), 0.0f);
  EXPECT_EQ(grid.At({std::numeric_limits<double>::quiet_NaN(), 0.0}), 0.0f);
}

INSTANTIATE_TEST_SUITE_P(CorrelativeSearch, CorrelativeSearchSensorTest,
                         ::testing::Values(Sick180(), Plrf456()),
                         [](const ::testing::TestParamInfo<SensorCase>& info) {
                           return info.param.name;
                         });

ScanPoints Line(int count) {
  ScanPoints s;
  s.max_range_m = 30.0;
  s.angular_resolution_rad = kDeg;
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector2d p(3.0, -1.0 + 0.05 * i);
    s.xy.push_back(p);
    s.bearing_rad.push_back(std::atan2(p.y(), p.x()));
    s.range_m.push_back(p.norm());
  }
  return s;
}

TEST(CorrelativeSearchTest, EmptyGridOrEmptyTestGivesNoSeeds) {
  const CorrelativeSearchOptions options;
  const std::vector<double> rotations = {0.0, 0.5};
  const CorrelationGrid grid(Line(40), options);
  ASSERT_FALSE(grid.empty());
  EXPECT_TRUE(
      CorrelativeSeeds(Line(40), CorrelationGrid(), rotations, {0.0, 0.0}, options).empty());
  EXPECT_TRUE(CorrelativeSeeds(ScanPoints{}, grid, rotations, {0.0, 0.0}, options).empty());
  const CorrelationGrid from_empty(ScanPoints{}, options);
  EXPECT_TRUE(from_empty.empty());
  EXPECT_TRUE(CorrelativeSeeds(Line(40), from_empty, rotations, {0.0, 0.0}, options).empty());
  // Reference points all beyond max_extent_m leave the grid empty too.
  CorrelativeSearchOptions near = options;
  near.max_extent_m = 1.0;
  EXPECT_TRUE(CorrelationGrid(Line(40), near).empty());
  // No rotations, no seeds.
  EXPECT_TRUE(CorrelativeSeeds(Line(40), grid, {}, {0.0, 0.0}, options).empty());
}

TEST(CorrelativeSearchTest, IdenticalPointsSeedTheIdentity) {
  const CorrelativeSearchOptions options;
  const ScanPoints points = Line(40);
  const CorrelationGrid grid(points, options);
  const std::vector<double> rotations = {0.0};
  const std::vector<Pose2> seeds = CorrelativeSeeds(points, grid, rotations, {0.0, 0.0}, options);
  ASSERT_FALSE(seeds.empty());
  // A straight wall binds only its normal direction (x here); the best seed is on it.
  EXPECT_LT(std::abs(seeds.front().x()), options.resolution_m + 1e-9) << seeds.front();
}

TEST(CorrelativeSearchOptionsTest, DefaultsAreValid) {
  EXPECT_TRUE(Validate(CorrelativeSearchOptions{}).ok());
}

TEST(CorrelativeSearchOptionsTest, ValidateRejectsEachBadOption) {
  const auto bad = [](auto mutate) {
    CorrelativeSearchOptions o;
    mutate(o);
    return Validate(o);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.resolution_m = 0.0; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.window_m = -1.0; }).ok());
  EXPECT_FALSE(bad([&](CorrelativeSearchOptions& o) { o.sigma_m = nan; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) {
                 o.max_extent_m = std::numeric_limits<double>::infinity();
               }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.seed_separation_m = 0.0; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.window_m = 30.0; }).ok());  // 300 cells
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.max_points = 9; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.seeds_per_rotation = 0; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.min_score_fraction = 0.0; }).ok());
  EXPECT_FALSE(bad([](CorrelativeSearchOptions& o) { o.min_score_fraction = 1.5; }).ok());
  EXPECT_EQ(bad([](CorrelativeSearchOptions& o) { o.max_points = 9; }).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace panoloc::core

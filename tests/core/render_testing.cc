#include "tests/core/render_testing.h"

#include <numbers>
#include <random>
#include <utility>

#include <gtest/gtest.h>

#include "core/segment_extractor.h"

namespace panoloc::core::testing {

SensorCase Sick180() {
  SensorCase c{"Sick180", {}};
  c.render.num_samples = 181;
  c.render.start_angle_rad = -std::numbers::pi / 2.0;
  c.render.field_of_view_rad = std::numbers::pi;
  c.render.max_range_m = 30.0;
  c.render.range_noise_sigma_m = 0.01;
  return c;
}

SensorCase Plrf456() { return {"Plrf456", {}}; }

SegmentScan RenderSegments(const hw::PolygonWorld& world, const Pose2& T_world_sensor,
                           const hw::RenderOptions& render, uint64_t seed) {
  std::mt19937_64 rng(seed);
  absl::StatusOr<Scan> scan = hw::RenderScan(world, T_world_sensor, render, rng);
  EXPECT_TRUE(scan.ok()) << scan.status();
  absl::StatusOr<SegmentScan> segments = ExtractSegments(*scan);
  EXPECT_TRUE(segments.ok()) << segments.status();
  return *std::move(segments);
}

}  // namespace panoloc::core::testing

#include "core/loop_closure_presets.h"

#include <numbers>

#include <gtest/gtest.h>

#include "core/engine.h"

namespace panoloc::core {
namespace {

SensorInfo SickSensor() {
  SensorInfo sensor;
  sensor.field_of_view_rad = std::numbers::pi;
  sensor.angular_resolution_rad = std::numbers::pi / 180.0;
  sensor.max_range_m = 50.0;
  return sensor;
}

TEST(LoopClosurePresetsTest, TakesTheMappingEnginesMatcherAndVerificationAndChi2Thirty) {
  for (const SensorInfo& sensor : {SickSensor(), SensorInfo{}}) {
    const LoopClosureOptions options = LoopClosureOptionsForSensor(sensor);
    const EngineOptions engine = EngineOptionsForSensor(sensor, EngineMode::kMapping);
    EXPECT_EQ(options.cycle_check.max_chi2, 30.0);
    EXPECT_EQ(options.matcher.max_hypotheses, engine.matcher.max_hypotheses);
    EXPECT_EQ(options.matcher.min_hypothesis_ratio, engine.matcher.min_hypothesis_ratio);
    EXPECT_EQ(options.verification.dp_hypotheses, engine.verification.dp_hypotheses);
    EXPECT_EQ(options.verification.dp_hypothesis_ratio, engine.verification.dp_hypothesis_ratio);
    // The rest are LoopClosureOptions' defaults.
    const LoopClosureOptions defaults;
    EXPECT_EQ(options.loop_radius_m, defaults.loop_radius_m);
    EXPECT_EQ(options.cross_frame_candidates, defaults.cross_frame_candidates);
    EXPECT_EQ(options.min_cross_frame_support, defaults.min_cross_frame_support);
    // Measured again at point level on the SICK's half turn, not on the panoramic scanner.
    EXPECT_EQ(options.remeasure_sequential, !sensor.IsPanoramic());
    EXPECT_EQ(options.min_unlinked_support_spread_m, sensor.IsPanoramic() ? 0.0 : 0.3);
    EXPECT_TRUE(Validate(options).ok());
  }
}

}  // namespace
}  // namespace panoloc::core

#include "hw/plrf_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace panoloc::hw {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

TEST(PlrfModelTest, DefaultsAreTheThesisValues) {
  const PlrfOptions o;
  EXPECT_EQ(o.sampling_rate_hz, 50000.0);  // figure 3.2 b
  EXPECT_EQ(o.mirror_speed_rpm, 1280.0);
  EXPECT_EQ(o.max_range_m, 15.0);  // 3.1
  EXPECT_NEAR(o.rail_shadow_width_rad, 5.0 * kDeg, 1e-12);
  EXPECT_EQ(o.thermal_noise_m_per_sqrt_hz, 0.0127e-3);  // 3.2.1
  EXPECT_EQ(o.drift_sigma_at_1s_m, 0.25e-3);            // 3.2.2
  EXPECT_EQ(o.reflectivity_bias_max_m, 0.075);          // 3.2.6
  EXPECT_EQ(o.peak_sensitivity_range_m, 2.5);           // 3.2
  EXPECT_TRUE(o.correct_reflectivity);
  EXPECT_TRUE(o.motion_distortion);
  EXPECT_TRUE(Validate(o).ok());
}

TEST(PlrfModelTest, SamplesPerRevolutionOfFigure32) {
  // (a) 16667 samples/s at 2190 rpm: 456; (b) 50000 at 1280: 2344. A scan has the floor or the
  // ceiling of the mean.
  const double a = NominalSamplesPerRevolution(16667.0, 2190.0);
  const double b = NominalSamplesPerRevolution(50000.0, 1280.0);
  EXPECT_EQ(std::floor(a), 456.0);
  EXPECT_EQ(std::ceil(b), 2344.0);
  EXPECT_NEAR(RevolutionPeriod(3000.0), 0.020, 1e-12);  // 3.2.6
}

TEST(PlrfModelTest, RejectsSettingsBeyondTheDeviceLimits) {
  PlrfOptions o;
  o.sampling_rate_hz = 50001.0;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.mirror_speed_rpm = 3001.0;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.max_range_m = 15.5;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.mixed_pixel_probability = 1.5;
  EXPECT_FALSE(Validate(o).ok());
  o = {};
  o.sampling_rate_hz = 1000.0;
  o.mirror_speed_rpm = 3000.0;  // 20 samples per revolution: allowed
  EXPECT_TRUE(Validate(o).ok());
}

TEST(PlrfModelTest, NoiseFollowsTheLinesOfFigure33) {
  PlrfOptions o;
  o.max_range_m = 9.0;
  // 3.2.1: 10000 samples/s gives 1.27 mm, where the thermal line meets the diode floor.
  o.sampling_rate_hz = 10000.0;
  EXPECT_NEAR(RangeNoiseSigma(o, 1.0), 1.27e-3, 1e-6);
  // Below 10000 samples/s the laser diode floor limits.
  o.sampling_rate_hz = 4000.0;
  EXPECT_NEAR(RangeNoiseSigma(o, 1.0), o.diode_noise_floor_m, 1e-12);
  // Between, thermal noise: 0.0127 mm * sqrt(rate).
  o.sampling_rate_hz = 12000.0;
  EXPECT_NEAR(RangeNoiseSigma(o, 1.0), 0.0127e-3 * std::sqrt(12000.0), 1e-9);
  // Above 15000 samples/s the sampling resolution (9 m line) limits; twice for 18 m.
  o.sampling_rate_hz = 30000.0;
  EXPECT_NEAR(RangeNoiseSigma(o, 1.0), 1.5556e-3 * 2.0, 1e-7);
  o.max_range_m = 4.5;
  EXPECT_NEAR(RangeNoiseSigma(o, 1.0), 0.0127e-3 * std::sqrt(30000.0), 1e-9);
  // Weak returns are noisier, at most by sqrt(1 / kPlrfMinNoiseSignal).
  EXPECT_NEAR(RangeNoiseSigma(o, 0.25), 2.0 * RangeNoiseSigma(o, 1.0), 1e-9);
  EXPECT_EQ(RangeNoiseSigma(o, 1e-6), RangeNoiseSigma(o, kPlrfMinNoiseSignal));
}

TEST(PlrfModelTest, DriftGrowsFromQuarterMillimetreToTwoAndAHalf) {
  const PlrfOptions o;
  EXPECT_NEAR(DriftSigma(o, 1.0), 0.25e-3, 1e-9);
  EXPECT_NEAR(DriftSigma(o, 10.0 * 3600.0), 2.5e-3, 0.15e-3);
  EXPECT_EQ(DriftSigma(o, 0.0), 0.0);
}

TEST(PlrfModelTest, SignalPeaksAtTwoAndAHalfMetres) {
  const PlrfOptions o;
  EXPECT_NEAR(SignalStrength(o, 0.85, 1.0, 2.5), 1.0, 1e-12);
  EXPECT_LT(SignalStrength(o, 0.85, 1.0, 1.0), 1.0);
  EXPECT_GT(SignalStrength(o, 0.85, 1.0, 0.05), 0.49);  // right up to the front face (3.2)
  EXPECT_LT(SignalStrength(o, 0.85, 1.0, 10.0), SignalStrength(o, 0.85, 1.0, 5.0));
  EXPECT_LT(SignalStrength(o, 0.2, 1.0, 5.0), SignalStrength(o, 0.85, 1.0, 5.0));
  EXPECT_EQ(AmplitudeOf(1.7), 255);
  EXPECT_EQ(AmplitudeOf(0.0), 0);
  // 3.2.6: up to 7.5 cm between very weak and very strong returns.
  EXPECT_NEAR(ReflectivityBias(o, 0) - ReflectivityBias(o, 255), 0.075, 1e-12);
  // Dropouts grow with range and darkness.
  EXPECT_GT(DropoutProbability(o, SignalStrength(o, 0.2, 1.0, 10.0)),
            DropoutProbability(o, SignalStrength(o, 0.85, 1.0, 10.0)));
  EXPECT_LT(DropoutProbability(o, 1.0), 1e-9);
}

}  // namespace
}  // namespace panoloc::hw

#ifndef PANOLOC_HW_PLRF_MODEL_H_
#define PANOLOC_HW_PLRF_MODEL_H_

#include <cstdint>
#include <numbers>

#include "absl/status/status.h"

// The measurement model of the panoramic laser range finder (PLRF) of chapter 3: an AccuRange
// 4000-LV range sensor behind a rotating mirror. Pure functions of the options; the simulator
// (sim_scanner.h) draws its samples from them, and the tests compare simulated statistics against
// them.

namespace panoloc::hw {

// Limits of the device (3.1).
inline constexpr double kPlrfMaxSamplingRateHz = 50000.0;
inline constexpr double kPlrfMaxMirrorSpeedRpm = 3000.0;
inline constexpr double kPlrfMaxRangeM = 15.0;
// Position encoder counts per mirror revolution (3.2.5): 0.18 degree resolution.
inline constexpr int kPlrfEncoderCounts = 2000;

struct PlrfOptions {
  // --- Acquisition parameters of 3.1 ---
  // Range samples per second, Hz, in (0, 50000]. Figure 3.2 uses 16667 and 50000.
  double sampling_rate_hz = 50000.0;
  // Mirror speed, revolutions per minute, in [60, 3000]. Figure 3.2 uses 2190 and 1280.
  double mirror_speed_rpm = 1280.0;
  // Maximum expected range (3.2.3), metres, in (0, 15]. Farther targets give no return; it also
  // sets the sampling-resolution noise (3.2.4).
  double max_range_m = 15.0;
  // Laser power on; with the laser off every sample is "no return" with amplitude 0.
  bool laser_on = true;

  // --- Scanner geometry ---
  // Sensor-frame angle of the encoder's index pulse, where every revolution starts, radians.
  double index_angle_rad = -std::numbers::pi;
  // Centres of the two rail shadows (3.1), sensor frame, radians. Samples there give no return.
  double rail_shadow_1_center_rad = std::numbers::pi / 2.0;
  double rail_shadow_2_center_rad = -std::numbers::pi / 2.0;
  // Width of each rail shadow, radians, in [0, 0.5]: two 5 degree sectors leave about 350 degrees.
  double rail_shadow_width_rad = 5.0 * std::numbers::pi / 180.0;
  // Relative standard deviation of the mirror period from revolution to revolution, in [0, 0.05].
  // With 0 the sample count N_nu of (3.1) still alternates between floor and ceil of
  // rate * 60 / rpm because the sampling clock is not locked to the mirror.
  double mirror_speed_jitter = 0.0005;

  // --- Range noise (3.2.1 - 3.2.4); the white-noise sigma is the highest of the three lines of
  // figure 3.3 at the sampling rate ---
  // Detector thermal noise density (3.2.1), metres per sqrt(Hz), >= 0: 0.0127 mm/sqrt(Hz), i.e.
  // 1.27 mm at 10000 samples/s, for the 85 % target of figure 3.3 at full signal. Weaker signals
  // raise it by 1 / sqrt(signal) (our assumption; figure 3.3 is for one target only), at most by
  // the factor at kPlrfMinNoiseSignal.
  double thermal_noise_m_per_sqrt_hz = 0.0127e-3;
  // Laser diode noise floor, metres, >= 0: the horizontal line of figure 3.3 that limits below
  // 10000 samples/s, where it meets the thermal line (3.2.2).
  double diode_noise_floor_m = 1.27e-3;
  // Sampling-resolution limit (3.2.4): sigma = resolution_noise_m * (rate / 15000 Hz) *
  // (max_range / 9 m), metres, >= 0. The diagonal line of figure 3.3 crosses the thermal line at
  // 15000 samples/s for 9 m (1.556 mm) and has twice the slope for 18 m.
  double resolution_noise_m = 1.5556e-3;
  // Slow laser diode drift (3.2.2): a random process common to all samples, with standard
  // deviation drift_sigma_at_1s_m * (t / 1 s)^drift_exponent after t seconds of operation:
  // 0.25 mm at 1 s and 2.5 mm at 10 h give the exponent 0.22. Metres, >= 0; exponent in [0, 1].
  double drift_sigma_at_1s_m = 0.25e-3;
  double drift_exponent = 0.22;

  // --- Signal strength and the factors of 3.2.6 ---
  // Range of greatest sensitivity (3.2), metres, > 0: the return is strongest there.
  double peak_sensitivity_range_m = 2.5;
  // Range difference between very weak and very strong returns (3.2.6), metres, in [0, 0.2]: the
  // raw reading is long by reflectivity_bias_max_m * (1 - amplitude / 255).
  double reflectivity_bias_max_m = 0.075;
  // Apply the host's reflectivity correction from the 8-bit amplitude (3.1: "the host ... provides
  // the necessary calibration, i.e. correction for target reflectivity"). False gives raw readings.
  bool correct_reflectivity = true;
  // Samples whose 8-bit amplitude is below this are flagged too weak (no return), in [0, 255].
  int min_valid_amplitude = 3;
  // Weak returns drop out at random with probability exp(-signal / dropout_signal_scale), so more
  // often with range and on dark surfaces. Signal 1 = the 85 % target at 2.5 m, normal
  // incidence. In [0, 1]; 0 disables dropouts.
  double dropout_signal_scale = 0.02;

  // --- Outliers (3.2.6) ---
  // Probability that a sample whose footprint straddles a range jump reads a mixed range lying
  // between the two surfaces, in [0, 1].
  double mixed_pixel_probability = 0.5;
  // Smallest range jump within one sample's footprint that can mix, metres, > 0.
  double mixed_pixel_min_jump_m = 0.05;
  // Probability that a beam hitting a specular surface off its normal bounces on and reads the
  // total path length (too far), in [0, 1]; otherwise only the weak diffuse part returns.
  double specular_bounce_probability = 0.6;
  // Within this angle of a specular surface's normal the mirror reflection returns straight into
  // the sensor: a strong, correct reading. Radians, in [0, pi/2].
  double specular_normal_cone_rad = 3.0 * std::numbers::pi / 180.0;

  // Sample every beam from the platform pose at its own sample time (3.2.6). False takes the
  // whole scan from the pose at its start, a snapshot.
  bool motion_distortion = true;

  // Seed of every random draw; the same seed gives the same scans.
  uint64_t seed = 1;
};

absl::Status Validate(const PlrfOptions& options);

// Signals below this are treated as this one for the thermal noise (the factor is at most 4.5).
inline constexpr double kPlrfMinNoiseSignal = 0.05;

// rate * 60 / rpm: the mean number of samples per revolution. Figure 3.2: 456.6 and 2343.75; one
// scan has the floor or the ceiling of it, 456 or 457, 2343 or 2344.
double NominalSamplesPerRevolution(double sampling_rate_hz, double mirror_speed_rpm);

// Duration of one revolution, seconds: 60 / rpm (20 ms at 3000 rpm, 3.2.6).
double RevolutionPeriod(double mirror_speed_rpm);

// Relative optical sensitivity at a range, peaking at 1 at peak_sensitivity_range_m: with q = r /
// r_peak, 0.5 + 0.5 q^2 below the peak (near targets stay measurable, 3.2) and 2 q^2 / (1 + q^4)
// beyond it (the 1 / r^2 fall-off of a diffuse return).
double RangeSensitivity(const PlrfOptions& options, double range_m);

// Signal strength of a diffuse return, relative to the 85 % target at the peak range at normal
// incidence (= 1; stronger returns saturate the 8-bit amplitude).
double SignalStrength(const PlrfOptions& options, double reflectivity, double cos_incidence,
                      double range_m);

// The 8-bit amplitude output of 3.2.6: round(255 * min(signal, 1)).
uint8_t AmplitudeOf(double signal);

// Raw range bias of a return of this amplitude, metres (3.2.6).
double ReflectivityBias(const PlrfOptions& options, uint8_t amplitude);

// Standard deviation of the white range noise at the options' rate and maximum range for a return
// of this signal strength, metres: max(diode floor, thermal, resolution) of figure 3.3.
double RangeNoiseSigma(const PlrfOptions& options, double signal);

// Probability that a valid-amplitude return drops out.
double DropoutProbability(const PlrfOptions& options, double signal);

// Standard deviation of the laser diode drift after `elapsed_s` seconds of operation, metres.
double DriftSigma(const PlrfOptions& options, double elapsed_s);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_PLRF_MODEL_H_

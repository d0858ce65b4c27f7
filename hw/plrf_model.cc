#include "hw/plrf_model.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"

namespace panoloc::hw {
namespace {

absl::Status CheckRange(const char* name, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("PlrfOptions.%s must be in [%g, %g], got %g", name, lo, hi, value));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status Validate(const PlrfOptions& o) {
  if (!(o.sampling_rate_hz > 0.0 && o.sampling_rate_hz <= kPlrfMaxSamplingRateHz)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("PlrfOptions.sampling_rate_hz must be in (0, %g] (3.1), got %g",
                        kPlrfMaxSamplingRateHz, o.sampling_rate_hz));
  }
  if (absl::Status s =
          CheckRange("mirror_speed_rpm", o.mirror_speed_rpm, 60.0, kPlrfMaxMirrorSpeedRpm);
      !s.ok()) {
    return s;
  }
  if (!(o.max_range_m > 0.0 && o.max_range_m <= kPlrfMaxRangeM)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PlrfOptions.max_range_m must be in (0, %g], got %g", kPlrfMaxRangeM, o.max_range_m));
  }
  const double n = NominalSamplesPerRevolution(o.sampling_rate_hz, o.mirror_speed_rpm);
  if (n < 8.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PlrfOptions: %g samples/s at %g rpm give only %g samples per revolution (need >= 8)",
        o.sampling_rate_hz, o.mirror_speed_rpm, n));
  }
  for (const auto& [name, value] :
       {std::pair{"index_angle_rad", o.index_angle_rad},
        std::pair{"rail_shadow_1_center_rad", o.rail_shadow_1_center_rad},
        std::pair{"rail_shadow_2_center_rad", o.rail_shadow_2_center_rad}}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(absl::StrFormat("PlrfOptions.%s must be finite", name));
    }
  }
  struct Bound {
    const char* name;
    double value, lo, hi;
  };
  const Bound bounds[] = {
      {"rail_shadow_width_rad", o.rail_shadow_width_rad, 0.0, 0.5},
      {"mirror_speed_jitter", o.mirror_speed_jitter, 0.0, 0.05},
      {"thermal_noise_m_per_sqrt_hz", o.thermal_noise_m_per_sqrt_hz, 0.0, 1e-3},
      {"diode_noise_floor_m", o.diode_noise_floor_m, 0.0, 0.1},
      {"resolution_noise_m", o.resolution_noise_m, 0.0, 0.1},
      {"drift_sigma_at_1s_m", o.drift_sigma_at_1s_m, 0.0, 0.1},
      {"drift_exponent", o.drift_exponent, 0.0, 1.0},
      {"peak_sensitivity_range_m", o.peak_sensitivity_range_m, 1e-3, 100.0},
      {"reflectivity_bias_max_m", o.reflectivity_bias_max_m, 0.0, 0.2},
      {"min_valid_amplitude", static_cast<double>(o.min_valid_amplitude), 0.0, 255.0},
      {"dropout_signal_scale", o.dropout_signal_scale, 0.0, 1.0},
      {"mixed_pixel_probability", o.mixed_pixel_probability, 0.0, 1.0},
      {"mixed_pixel_min_jump_m", o.mixed_pixel_min_jump_m, 1e-6, 100.0},
      {"specular_bounce_probability", o.specular_bounce_probability, 0.0, 1.0},
      {"specular_normal_cone_rad", o.specular_normal_cone_rad, 0.0, std::numbers::pi / 2.0},
  };
  for (const Bound& b : bounds) {
    if (absl::Status s = CheckRange(b.name, b.value, b.lo, b.hi); !s.ok()) return s;
  }
  return absl::OkStatus();
}

double NominalSamplesPerRevolution(double sampling_rate_hz, double mirror_speed_rpm) {
  return sampling_rate_hz * 60.0 / mirror_speed_rpm;
}

double RevolutionPeriod(double mirror_speed_rpm) { return 60.0 / mirror_speed_rpm; }

double RangeSensitivity(const PlrfOptions& options, double range_m) {
  const double q = std::max(0.0, range_m) / options.peak_sensitivity_range_m;
  if (q <= 1.0) return 0.5 + 0.5 * q * q;
  return 2.0 * q * q / (1.0 + q * q * q * q);
}

double SignalStrength(const PlrfOptions& options, double reflectivity, double cos_incidence,
                      double range_m) {
  return reflectivity / 0.85 * std::clamp(cos_incidence, 0.0, 1.0) *
         RangeSensitivity(options, range_m);
}

uint8_t AmplitudeOf(double signal) {
  return static_cast<uint8_t>(std::lround(255.0 * std::clamp(signal, 0.0, 1.0)));
}

double ReflectivityBias(const PlrfOptions& options, uint8_t amplitude) {
  return options.reflectivity_bias_max_m * (1.0 - amplitude / 255.0);
}

double RangeNoiseSigma(const PlrfOptions& options, double signal) {
  const double s = std::clamp(signal, kPlrfMinNoiseSignal, 1.0);
  const double thermal =
      options.thermal_noise_m_per_sqrt_hz * std::sqrt(options.sampling_rate_hz) / std::sqrt(s);
  const double resolution = options.resolution_noise_m * (options.sampling_rate_hz / 15000.0) *
                            (options.max_range_m / 9.0);
  return std::max({options.diode_noise_floor_m, thermal, resolution});
}

double DropoutProbability(const PlrfOptions& options, double signal) {
  if (options.dropout_signal_scale <= 0.0) return 0.0;
  return std::exp(-std::max(0.0, signal) / options.dropout_signal_scale);
}

double DriftSigma(const PlrfOptions& options, double elapsed_s) {
  if (elapsed_s <= 0.0) return 0.0;
  return options.drift_sigma_at_1s_m * std::pow(elapsed_s, options.drift_exponent);
}

}  // namespace panoloc::hw

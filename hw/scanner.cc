#include "hw/scanner.h"

#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "hw/plrf_model.h"

namespace panoloc::hw {

absl::Status Validate(const ScannerConfig& config) {
  if (!(config.sampling_rate_hz > 0.0 && config.sampling_rate_hz <= kPlrfMaxSamplingRateHz)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("sampling rate must be in (0, %g] samples/s (3.1), got %g",
                        kPlrfMaxSamplingRateHz, config.sampling_rate_hz));
  }
  if (!(config.mirror_speed_rpm >= 60.0 && config.mirror_speed_rpm <= kPlrfMaxMirrorSpeedRpm)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("mirror speed must be in [60, %g] rpm (3.1), got %g",
                        kPlrfMaxMirrorSpeedRpm, config.mirror_speed_rpm));
  }
  if (!(config.max_range_m > 0.0 && config.max_range_m <= kPlrfMaxRangeM)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "maximum range must be in (0, %g] m (3.1), got %g", kPlrfMaxRangeM, config.max_range_m));
  }
  if (NominalSamplesPerRevolution(config.sampling_rate_hz, config.mirror_speed_rpm) < 8.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%g samples/s at %g rpm give fewer than 8 samples per revolution",
                        config.sampling_rate_hz, config.mirror_speed_rpm));
  }
  return absl::OkStatus();
}

std::string HealthStateName(HealthState state) {
  switch (state) {
    case HealthState::kOk:
      return "ok";
    case HealthState::kDegraded:
      return "degraded";
    case HealthState::kDown:
      return "down";
  }
  return "unknown";
}

ScannerClock ScannerClock::Real() {
  return ScannerClock{[] { return absl::Now(); }, [](absl::Duration d) { absl::SleepFor(d); }};
}

}  // namespace panoloc::hw

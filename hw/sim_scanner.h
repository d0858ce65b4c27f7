#ifndef PANOLOC_HW_SIM_SCANNER_H_
#define PANOLOC_HW_SIM_SCANNER_H_

#include <cstdint>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "hw/platform.h"
#include "hw/plrf_model.h"
#include "hw/scanner.h"
#include "hw/scene.h"
#include "hw/sensor_models.h"

namespace panoloc::hw {

// What happened to one simulated sample, for tests and statistics.
enum class SampleOutcome : uint8_t {
  kReturn = 0,      // a diffuse (or near-normal specular) return from the first surface
  kNoTarget = 1,    // nothing within the maximum range (also through glass), or beam lost
  kRailShadow = 2,  // inside one of the two rail sectors (3.1)
  kTooWeak = 3,     // amplitude below min_valid_amplitude
  kDropout = 4,     // weak return dropped out at random
  kMixed = 5,       // mixed-pixel outlier between two surfaces (3.2.6)
  kSpecular = 6,    // specular bounce: reads the total path, too far (3.2.6)
  kLaserOff = 7,
};

struct SimScannerOptions {
  // The device model and its initial configuration (Configure changes rate, rpm, range, laser).
  PlrfOptions plrf;
  // Which scanner is simulated (sensor_models.h). The default, the PLRF, renders from `plrf`;
  // any other model renders its own beams, noise and rate (sensor_render.h) and takes only
  // plrf.laser_on, plrf.motion_distortion and plrf.seed from `plrf`, its maximum range being the
  // model's until Configure lowers it.
  SensorModel sensor;
  // Let the scene's people walk; false leaves them out.
  bool simulate_people = true;
  // Pace NextScan so that each scan is returned when its revolution would have ended in wall time;
  // false returns scans as fast as they are computed.
  bool real_time = false;
  // The device goes down (Unavailable) after delivering this many scans, for fault tests; < 0
  // never.
  int64_t fault_after_scans = -1;
  // DeviceInfo::source, e.g. the scenario name.
  std::string source = "simulation";
};

absl::Status Validate(const SimScannerOptions& options);

// A simulated PLRF (chapter 3) on a simulated platform. Scans are taken at the drive's scan times
// (each scan is the revolution that starts then); a drive without scan times gives back-to-back
// revolutions forever, the platform held at its last state. Each sample is cast from the platform
// pose at its own sample time (motion distortion, 3.2.6), at its true beam angle, and reported at
// the nominal angle of (3.1): start + u * 360 deg / N_nu, the start read from the 2000-count
// encoder. Every scan has all N_nu samples of the revolution (SensorInfo field of view 2 pi);
// rail shadows, misses and dropouts are "no return" samples at max range with amplitude 0.
// Deterministic: the same options, scene and drive give the same scans. Thread-safe.
// With another sensor model than the PLRF (SimScannerOptions::sensor) every scan has the model's
// beams and SensorInfo, one scan per 1 / scan_rate_hz; Configure then accepts any rate and rpm
// (the model fixes them), a max range in (0, the model's] and the laser switch.
class SimScanner final : public Scanner {
 public:
  SimScanner(Scene scene, Drive drive, SimScannerOptions options = {},
             ScannerClock clock = ScannerClock::Real());

  absl::Status Open() override;
  absl::Status Close() override;
  absl::Status Start() override;
  absl::Status Stop() override;
  absl::Status Configure(const ScannerConfig& config) override;
  ScannerConfig config() const override;
  absl::StatusOr<ScanReading> NextScan(absl::Duration timeout) override;
  DeviceInfo device_info() const override;
  Health health() const override;

  // Fault injection: the device is down with `reason` until ClearFault.
  void InjectFault(const std::string& reason);
  void ClearFault();

  // Outcome of every sample of the last scan returned.
  std::vector<SampleOutcome> last_outcomes() const;

 private:
  enum class State { kClosed, kOpen, kStarted };
  absl::StatusOr<ScanReading> Render(double t0_s, double* period_s)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Render for a sensor model other than the PLRF.
  absl::StatusOr<ScanReading> RenderModel(double t0_s, double* period_s)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Nominal time between scans at the current configuration, seconds.
  double NominalPeriod() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const Scene scene_;
  const Drive drive_;
  const SimScannerOptions options_;
  const ScannerClock clock_;

  mutable absl::Mutex mu_;
  PlrfOptions plrf_ ABSL_GUARDED_BY(mu_);
  // Maximum range of a sensor model other than the PLRF, metres.
  double model_max_range_m_ ABSL_GUARDED_BY(mu_) = 0.0;
  State state_ ABSL_GUARDED_BY(mu_) = State::kClosed;
  std::optional<std::string> fault_ ABSL_GUARDED_BY(mu_);
  std::mt19937_64 rng_ ABSL_GUARDED_BY(mu_);
  int64_t sequence_ ABSL_GUARDED_BY(mu_) = 0;
  size_t next_scheduled_ ABSL_GUARDED_BY(mu_) = 0;
  double next_continuous_s_ ABSL_GUARDED_BY(mu_) = 0.0;
  double drift_m_ ABSL_GUARDED_BY(mu_) = 0.0;
  double drift_time_s_ ABSL_GUARDED_BY(mu_) = 0.0;
  // Wall time of sim time 0 in real-time mode, set by the first NextScan after Start.
  std::optional<absl::Time> wall_origin_ ABSL_GUARDED_BY(mu_);
  double sim_origin_s_ ABSL_GUARDED_BY(mu_) = 0.0;
  std::vector<SampleOutcome> outcomes_ ABSL_GUARDED_BY(mu_);
};

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SIM_SCANNER_H_

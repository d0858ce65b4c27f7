#ifndef PANOLOC_HW_SCANNER_H_
#define PANOLOC_HW_SCANNER_H_

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "core/pose2.h"
#include "core/scan.h"

// The scanner the server drives (thesis chapter 3): a simulated PLRF, a replayed log, or a device.

namespace panoloc::hw {

// The adjustable parameters of 3.1.
struct ScannerConfig {
  // Range samples per second, Hz, in (0, 50000] for the PLRF.
  double sampling_rate_hz = 50000.0;
  // Mirror speed, revolutions per minute, in [60, 3000] for the PLRF.
  double mirror_speed_rpm = 1280.0;
  // Maximum expected range (3.2.3), metres, in (0, 15] for the PLRF.
  double max_range_m = 15.0;
  // Laser power on or off.
  bool laser_on = true;
};

// Checks the PLRF limits of 3.1.
absl::Status Validate(const ScannerConfig& config);

// What a scanner is.
struct DeviceInfo {
  std::string model;   // "simulated PLRF (AccuRange 4000-LV)", "CARMEN log replay"
  std::string source;  // scenario name, log path, device node
  // Angular width the scanner sees, radians: about 350 degrees for the PLRF (3.1).
  double field_of_view_rad = 0.0;
  // Mean samples per revolution at the current configuration (rate * 60 / rpm); a single scan has
  // the floor or the ceiling of it. For a replay, the size of the first scan.
  double samples_per_revolution = 0.0;
  double max_range_m = 0.0;
};

enum class HealthState : int { kOk = 0, kDegraded = 1, kDown = 2 };

struct Health {
  HealthState state = HealthState::kDown;
  std::string reason;  // empty when ok
};

// "ok", "degraded", "down".
std::string HealthStateName(HealthState state);

// One scan with what was known about the platform when it was taken.
struct ScanReading {
  core::Scan scan;       // stamp = start of the acquisition (index pulse), seconds
  int64_t sequence = 0;  // 0, 1, 2, ... since Open
  std::optional<core::Pose2> odometry_pose;  // platform odometry at the scan stamp, if any
  std::optional<core::Pose2> true_pose;      // ground truth at the scan stamp (simulation, logs)
  double tv_mps = 0.0;                       // platform velocities at the stamp, if known
  double rv_radps = 0.0;
};

// Time source and sleep, injectable so that tests of pacing need no real time.
struct ScannerClock {
  std::function<absl::Time()> now;
  std::function<void(absl::Duration)> sleep;
  // absl::Now and absl::SleepFor.
  static ScannerClock Real();
};

// A laser scanner. Lifecycle: Open -> (Configure) -> Start -> NextScan ... -> Stop -> Close.
// Errors: FailedPrecondition for a call out of order (NextScan before Start), InvalidArgument for
// a configuration out of the device's limits, Unavailable while the device is down (health()
// says why), DeadlineExceeded when no scan arrives within the timeout, OutOfRange when a finite
// source (a scripted drive, a log) has no more scans. Implementations are thread-safe.
class Scanner {
 public:
  virtual ~Scanner() = default;

  virtual absl::Status Open() = 0;
  virtual absl::Status Close() = 0;
  virtual absl::Status Start() = 0;
  virtual absl::Status Stop() = 0;
  // Allowed while open, started or not.
  virtual absl::Status Configure(const ScannerConfig& config) = 0;
  virtual ScannerConfig config() const = 0;
  // Waits at most `timeout` for the next scan.
  virtual absl::StatusOr<ScanReading> NextScan(absl::Duration timeout) = 0;
  virtual DeviceInfo device_info() const = 0;
  virtual Health health() const = 0;
};

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SCANNER_H_

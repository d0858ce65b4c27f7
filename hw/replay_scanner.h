#ifndef PANOLOC_HW_REPLAY_SCANNER_H_
#define PANOLOC_HW_REPLAY_SCANNER_H_

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "hw/carmen_log.h"
#include "hw/scanner.h"

namespace panoloc::hw {

struct ReplayScannerOptions {
  // Log to play (plain or gzip); ignored when the scanner is given a parsed log.
  std::string path;
  CarmenReadOptions read;
  // Playback speed relative to the recorded time stamps, in [0, 1000]: 1 plays at the recorded
  // rate, 2 twice as fast, 0 as fast as possible.
  double speed = 1.0;
  // Start over at the first scan after the last one; false ends with OutOfRange.
  bool loop = false;
  // Play only laser lines of this kind; unset plays every laser line.
  std::optional<LaserKind> kind;
  // What the recording's scanner was set to; config() reports it and Configure may not change
  // the sampling rate or the mirror speed (a recording cannot be re-sampled).
  ScannerConfig recorded_config;
};

absl::Status Validate(const ReplayScannerOptions& options);

// Plays the laser lines of a CARMEN log (hw::ReadCarmenLog) as a Scanner. Every reading carries
// the line's odometry pose (LaserOdometry in odometry_interpolation.h: the line's own for FLASER
// and ROBOTLASER lines; for RAWLASER lines, which log none, the ODOM lines' pose interpolated at
// the line's stamp, or none outside them), and the true pose of a TRUEPOS line with the same
// timestamp if there is one. Pacing starts at the first NextScan after Start: scan i is due
// (stamp_i - stamp_0) / speed after it; Stop pauses, Start re-bases at the next scan. Configure
// may lower the maximum range (samples beyond it become invalid) and switch the laser off (all
// samples invalid). Thread-safe.
class ReplayScanner final : public Scanner {
 public:
  explicit ReplayScanner(ReplayScannerOptions options, ScannerClock clock = ScannerClock::Real());
  // Plays an already parsed log.
  ReplayScanner(CarmenLog log, ReplayScannerOptions options,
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

  // Number of scans in the log (after Open).
  int num_scans() const;

 private:
  enum class State { kClosed, kOpen, kStarted };
  const ReplayScannerOptions options_;
  const ScannerClock clock_;
  const std::optional<CarmenLog> given_log_;

  mutable absl::Mutex mu_;
  State state_ ABSL_GUARDED_BY(mu_) = State::kClosed;
  std::optional<std::string> error_ ABSL_GUARDED_BY(mu_);
  std::vector<LaserRecord> lasers_ ABSL_GUARDED_BY(mu_);
  std::vector<std::optional<core::Pose2>> odometry_ ABSL_GUARDED_BY(mu_);  // per laser
  std::map<double, core::Pose2> true_poses_ ABSL_GUARDED_BY(mu_);
  ScannerConfig config_ ABSL_GUARDED_BY(mu_);
  size_t next_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t sequence_ ABSL_GUARDED_BY(mu_) = 0;
  std::optional<absl::Time> wall_origin_ ABSL_GUARDED_BY(mu_);
  double stamp_origin_s_ ABSL_GUARDED_BY(mu_) = 0.0;
};

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_REPLAY_SCANNER_H_

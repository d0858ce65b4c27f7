#ifndef PANOLOC_HW_SIM_RECORDING_H_
#define PANOLOC_HW_SIM_RECORDING_H_

#include <string>

#include "absl/status/statusor.h"
#include "core/pose2.h"
#include "hw/carmen_log.h"
#include "hw/platform.h"
#include "hw/scene.h"
#include "hw/sim_scanner.h"

// Runs a simulated scenario to the end and records it as a CARMEN log plus ground truth in the
// TUM trajectory format, the output of panoloc-sim.

namespace panoloc::hw {

struct RecordingOptions {
  // The scanner model and its configuration; plrf.seed seeds the sensor noise. With another
  // sensor model than the PLRF (scanner.sensor) the log's laser lines carry that model's field of
  // view, CARMEN laser type and accuracy, and a PARAM line panoloc_sim_sensor names it.
  SimScannerOptions scanner;
  // The platform and its odometry errors; drive.seed seeds the odometry noise.
  DifferentialDriveOptions drive;
  // ODOM lines per second between the scans, Hz, in (0, 1000]; 0 writes ODOM only with scans.
  double odometry_rate_hz = 10.0;
  // Host name written in every line; no whitespace.
  std::string host = "panoloc-sim";
};

struct Recording {
  // PARAM lines describing the run, then ODOM, ROBOTLASER1 and TRUEPOS lines in time order. Each
  // scan is a ROBOTLASER1 line over the full turn (field of view 2 pi, its own N_nu samples and
  // start angle) with the 8-bit amplitudes as direct remissions, laser and robot pose = odometry,
  // followed by a TRUEPOS line with the same timestamp.
  CarmenLog log;
  // "stamp x y z qx qy qz qw" per scan, the true pose at the scan stamp (z = 0, rotation about z).
  std::string tum_ground_truth;
  // The same for the odometry poses.
  std::string tum_odometry;
  int num_scans = 0;
  Drive drive;
};

// One TUM line (without newline): "%.6f x y 0 0 0 sin(phi/2) cos(phi/2)" with 9 digits.
std::string FormatTumLine(double stamp_s, const core::Pose2& pose);

// Simulates `path` in `scene` and records every scan until the drive ends. Deterministic: the
// same inputs give the same log byte for byte. InvalidArgument for bad options or a path whose
// drive fails, plus any scanner error.
absl::StatusOr<Recording> RecordScenario(const Scene& scene, const Path& path,
                                         const RecordingOptions& options);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SIM_RECORDING_H_

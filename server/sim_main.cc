// panoloc-sim: simulates a scenario (a built-in one or a world file plus a path file) with the
// PLRF of chapter 3 or another sensor model (--sensor) on a differential-drive platform (7.1) and
// writes a CARMEN log plus the ground truth (and odometry) as TUM trajectories
// "stamp x y z qx qy qz qw".
#include <cstdio>
#include <fstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_format.h"
#include "hw/carmen_log.h"
#include "hw/scenario.h"
#include "hw/sensor_models.h"
#include "hw/sim_recording.h"
#include "hw/sim_scenario.h"

ABSL_FLAG(std::string, scenario, "", "built-in scenario (see --list)");
ABSL_FLAG(std::string, world, "", "world file (instead of --scenario; format: hw/README.md)");
ABSL_FLAG(std::string, path, "", "path file (instead of --scenario)");
ABSL_FLAG(bool, list, false, "list the built-in scenarios, worlds and sensors and exit");
ABSL_FLAG(std::string, sensor, "plrf", "sensor model (see --list): plrf, sick-lms-1deg, ...");
ABSL_FLAG(std::string, dump_world, "", "write the scenario's world file here and exit");
ABSL_FLAG(std::string, dump_path, "", "write the scenario's path file here and exit");
ABSL_FLAG(std::string, out, "", "CARMEN log to write (gzip-compressed when it ends in .gz)");
ABSL_FLAG(std::string, tum, "", "ground truth to write in TUM format (default: <out>.tum)");
ABSL_FLAG(std::string, tum_odom, "", "odometry to write in TUM format (optional)");
ABSL_FLAG(uint64_t, seed, 1, "seed of the sensor noise; the odometry uses seed + 1");
ABSL_FLAG(double, sampling_rate, 0.0, "samples/s, (0, 50000]; 0 = the scenario's");
ABSL_FLAG(double, mirror_rpm, 0.0, "mirror speed rpm, [60, 3000]; 0 = the scenario's");
ABSL_FLAG(double, max_range, 0.0,
          "maximum range, metres, (0, the sensor's]; 0 = the sensor's (15 for the PLRF)");
ABSL_FLAG(bool, people, false, "let the world's people walk");
ABSL_FLAG(bool, motion_distortion, true, "sample each beam at its own time (3.2.6)");
ABSL_FLAG(bool, raw_reflectivity, false, "skip the host's reflectivity correction (3.2.6)");
ABSL_FLAG(bool, perfect_odometry, false, "odometry without systematic or random error");
ABSL_FLAG(double, odometry_rate, 10.0, "ODOM lines per second; 0 = only with scans");

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "panoloc-sim: %s\n", message.c_str());
  return 1;
}

bool WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  return static_cast<bool>(out);
}

int Run() {
  namespace hw = panoloc::hw;
  if (absl::GetFlag(FLAGS_list)) {
    std::printf("scenarios:\n");
    for (const std::string& name : hw::BuiltinScenarioNames()) {
      std::printf("  %-20s %s\n", name.c_str(), hw::BuiltinScenario(name)->description.c_str());
    }
    std::printf("aliasing scenarios:\n");
    for (const std::string& name : hw::AliasingScenarioNames()) {
      std::printf("  %-20s %s\n", name.c_str(), hw::BuiltinScenario(name)->description.c_str());
    }
    std::printf("worlds:\n");
    for (const std::string& name : hw::BuiltinWorldNames()) std::printf("  %s\n", name.c_str());
    std::printf("sensors:\n");
    for (const std::string& name : hw::SensorModelNames()) {
      std::printf("  %-20s %s\n", name.c_str(), hw::FindSensorModel(name)->description.c_str());
    }
    return 0;
  }
  hw::ScenarioSpec spec;
  const std::string scenario = absl::GetFlag(FLAGS_scenario);
  if (!scenario.empty()) {
    absl::StatusOr<hw::ScenarioSpec> builtin = hw::BuiltinScenario(scenario);
    if (!builtin.ok()) return Fail(std::string(builtin.status().message()));
    spec = *builtin;
  }
  if (const std::string w = absl::GetFlag(FLAGS_world); !w.empty()) {
    absl::StatusOr<std::string> text = hw::ReadTextFile(w);
    if (!text.ok()) return Fail(std::string(text.status().message()));
    spec.world_text = *text;
    spec.name = w;
  }
  if (const std::string p = absl::GetFlag(FLAGS_path); !p.empty()) {
    absl::StatusOr<std::string> text = hw::ReadTextFile(p);
    if (!text.ok()) return Fail(std::string(text.status().message()));
    spec.path_text = *text;
  }
  if (spec.world_text.empty() || spec.path_text.empty()) {
    return Fail("give --scenario, or --world and --path (see --list and --help)");
  }
  if (const std::string d = absl::GetFlag(FLAGS_dump_world); !d.empty()) {
    if (!WriteText(d, spec.world_text)) return Fail("cannot write " + d);
  }
  if (const std::string d = absl::GetFlag(FLAGS_dump_path); !d.empty()) {
    if (!WriteText(d, spec.path_text)) return Fail("cannot write " + d);
  }
  if (!absl::GetFlag(FLAGS_dump_world).empty() || !absl::GetFlag(FLAGS_dump_path).empty()) {
    return 0;
  }
  absl::StatusOr<hw::Scene> scene = hw::ParseWorld(spec.world_text);
  if (!scene.ok()) return Fail("world: " + std::string(scene.status().message()));
  absl::StatusOr<hw::Path> path = hw::ParsePath(spec.path_text);
  if (!path.ok()) return Fail("path: " + std::string(path.status().message()));

  absl::StatusOr<hw::SensorModel> sensor = hw::FindSensorModel(absl::GetFlag(FLAGS_sensor));
  if (!sensor.ok()) return Fail("--sensor: " + std::string(sensor.status().message()));
  const std::string out = absl::GetFlag(FLAGS_out);
  if (out.empty()) return Fail("--out is required");
  hw::RecordingOptions options;
  options.scanner = hw::ScannerOptionsFor(spec, *sensor, absl::GetFlag(FLAGS_seed));
  hw::PlrfOptions& plrf = options.scanner.plrf;
  plrf.sampling_rate_hz = absl::GetFlag(FLAGS_sampling_rate) > 0.0
                              ? absl::GetFlag(FLAGS_sampling_rate)
                              : spec.sampling_rate_hz;
  plrf.mirror_speed_rpm = absl::GetFlag(FLAGS_mirror_rpm) > 0.0 ? absl::GetFlag(FLAGS_mirror_rpm)
                                                                : spec.mirror_speed_rpm;
  if (const double max_range = absl::GetFlag(FLAGS_max_range); max_range != 0.0) {
    if (!sensor->is_plrf && !(max_range > 0.0 && max_range <= sensor->max_range_m)) {
      return Fail(absl::StrFormat("--max_range must be in (0, %g] for %s", sensor->max_range_m,
                                  sensor->name));
    }
    plrf.max_range_m = max_range;
    if (!sensor->is_plrf) options.scanner.sensor.max_range_m = max_range;
  }
  plrf.seed = absl::GetFlag(FLAGS_seed);
  plrf.motion_distortion = absl::GetFlag(FLAGS_motion_distortion);
  plrf.correct_reflectivity = !absl::GetFlag(FLAGS_raw_reflectivity);
  options.scanner.simulate_people = absl::GetFlag(FLAGS_people);
  options.scanner.source = spec.name;
  options.drive.seed = plrf.seed + 1;
  if (absl::GetFlag(FLAGS_perfect_odometry)) {
    options.drive.left_wheel_scale_error = options.drive.right_wheel_scale_error = 0.0;
    options.drive.wheel_base_error = 0.0;
    options.drive.wheel_slip_sigma_m_per_sqrt_m = 0.0;
    options.drive.turn_slip_sigma_rad_per_sqrt_rad = 0.0;
  }
  options.odometry_rate_hz = absl::GetFlag(FLAGS_odometry_rate);

  absl::StatusOr<hw::Recording> rec = hw::RecordScenario(*scene, *path, options);
  if (!rec.ok()) return Fail(std::string(rec.status().message()));
  if (absl::Status s = hw::WriteCarmenLog(rec->log, out); !s.ok()) {
    return Fail(std::string(s.message()));
  }
  std::string tum = absl::GetFlag(FLAGS_tum);
  if (tum.empty()) tum = out + ".tum";
  if (!WriteText(tum, rec->tum_ground_truth)) return Fail("cannot write " + tum);
  if (const std::string t = absl::GetFlag(FLAGS_tum_odom); !t.empty()) {
    if (!WriteText(t, rec->tum_odometry)) return Fail("cannot write " + t);
  }
  const hw::PlatformState last = rec->drive.states().back();
  std::printf("%s (%s): %d scans, %.1f s, %.2f m driven; wrote %s and %s\n", spec.name.c_str(),
              sensor->name.c_str(), rec->num_scans, rec->drive.duration_s(),
              rec->drive.path_length_m(), out.c_str(), tum.c_str());
  const panoloc::core::Pose2 odo_error =
      panoloc::core::Pose2::Between(last.true_pose, last.odometry_pose);
  std::printf("final true pose %s, odometry error %s\n", last.true_pose.DebugString().c_str(),
              odo_error.DebugString().c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "panoloc-sim --scenario=lab_c_drive --out=lab.log [--tum=lab.tum] | --world=W --path=P "
      "--out=...");
  absl::ParseCommandLine(argc, argv);
  return Run();
}

#include "hw/sim_scenario.h"

#include <utility>

namespace panoloc::hw {

SimScannerOptions ScannerOptionsFor(const ScenarioSpec& spec, const SensorModel& model,
                                    uint64_t seed) {
  SimScannerOptions options;
  options.plrf.sampling_rate_hz = spec.sampling_rate_hz;
  options.plrf.mirror_speed_rpm = spec.mirror_speed_rpm;
  options.plrf.seed = seed;
  options.sensor = model;
  options.source = spec.name;
  return options;
}

absl::StatusOr<SimulatedScenario> LoadSimulatedScenario(std::string_view scenario,
                                                        const SimulatedScenarioOptions& options) {
  absl::StatusOr<SensorModel> model = FindSensorModel(options.sensor);
  if (!model.ok()) return model.status();
  absl::StatusOr<ScenarioSpec> spec = BuiltinScenario(scenario);
  if (!spec.ok()) return spec.status();
  absl::StatusOr<Scene> scene = ParseWorld(spec->world_text);
  if (!scene.ok()) return scene.status();
  absl::StatusOr<Path> path = ParsePath(spec->path_text);
  if (!path.ok()) return path.status();
  DifferentialDriveOptions drive_options = options.drive;
  drive_options.seed = options.seed + 1;
  absl::StatusOr<Drive> drive = SimulateDrive(*path, drive_options);
  if (!drive.ok()) return drive.status();
  SimulatedScenario out;
  out.scanner = ScannerOptionsFor(*spec, *model, options.seed);
  out.scanner.simulate_people = options.simulate_people;
  if (absl::Status s = Validate(out.scanner); !s.ok()) return s;
  out.spec = *std::move(spec);
  out.scene = *std::move(scene);
  out.path = *std::move(path);
  out.drive = *std::move(drive);
  return out;
}

absl::StatusOr<std::vector<ScanReading>> RenderAllScans(const SimulatedScenario& scenario) {
  SimScannerOptions options = scenario.scanner;
  options.real_time = false;
  SimScanner scanner(scenario.scene, scenario.drive, options);
  if (absl::Status s = scanner.Open(); !s.ok()) return s;
  if (absl::Status s = scanner.Start(); !s.ok()) return s;
  std::vector<ScanReading> readings;
  for (;;) {
    absl::StatusOr<ScanReading> reading = scanner.NextScan(absl::InfiniteDuration());
    if (absl::IsOutOfRange(reading.status())) break;
    if (!reading.ok()) return reading.status();
    readings.push_back(*std::move(reading));
  }
  return readings;
}

}  // namespace panoloc::hw

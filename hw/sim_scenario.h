#ifndef PANOLOC_HW_SIM_SCENARIO_H_
#define PANOLOC_HW_SIM_SCENARIO_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "hw/platform.h"
#include "hw/scanner.h"
#include "hw/scenario.h"
#include "hw/scene.h"
#include "hw/sensor_models.h"
#include "hw/sim_scanner.h"

// A built-in scenario rendered with any sensor model in one call, for tests of the engine (and
// panoloc-sim): the scene, the drive with its ground truth and the scanner options.

namespace panoloc::hw {

struct SimulatedScenarioOptions {
  // Sensor model name (SensorModelNames()); "plrf" is the PLRF at the scenario's rate and rpm.
  std::string sensor = kPlrfSensorName;
  // Seed of the sensor noise; the odometry uses seed + 1 (as panoloc-sim).
  uint64_t seed = 1;
  // Let the scene's people walk (people_office_drive has six).
  bool simulate_people = false;
  // The platform and its odometry errors; drive.seed is overwritten with seed + 1.
  DifferentialDriveOptions drive;
};

// One scenario ready to render.
struct SimulatedScenario {
  ScenarioSpec spec;
  Scene scene;
  Path path;
  Drive drive;  // true poses (ground truth) and odometry at every time, the scan times
  SimScannerOptions scanner;
};

// Loads a built-in scenario (BuiltinScenario) with a sensor model. NotFound for an unknown
// scenario, InvalidArgument for an unknown sensor (naming it) or bad options.
absl::StatusOr<SimulatedScenario> LoadSimulatedScenario(std::string_view scenario,
                                                        const SimulatedScenarioOptions& options);

// The scanner options of `spec` rendered with `model`: for the PLRF the spec's sampling rate
// and mirror speed, else the model itself.
SimScannerOptions ScannerOptionsFor(const ScenarioSpec& spec, const SensorModel& model,
                                    uint64_t seed);

// Every scan of the drive, in order, each with its odometry and true pose.
absl::StatusOr<std::vector<ScanReading>> RenderAllScans(const SimulatedScenario& scenario);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SIM_SCENARIO_H_

#include "server/setup.h"

#include <algorithm>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "hw/platform.h"
#include "hw/replay_scanner.h"
#include "hw/scenario.h"
#include "hw/sensor_models.h"
#include "hw/sim_scenario.h"
#include "hw/sim_scanner.h"

namespace panoloc::server {

absl::StatusOr<std::unique_ptr<hw::Scanner>> MakeScanner(const std::string& spec,
                                                         const ScannerSpecOptions& options) {
  if (spec == "none") return std::unique_ptr<hw::Scanner>();
  if (absl::StartsWith(spec, "sim:")) {
    // sim:SCENARIO or sim:SCENARIO@SENSOR (a model of hw/sensor_models.h; default the PLRF).
    std::string name = spec.substr(4);
    std::string sensor_name = "plrf";
    if (const size_t at = name.find('@'); at != std::string::npos) {
      sensor_name = name.substr(at + 1);
      name.resize(at);
    }
    absl::StatusOr<hw::SensorModel> sensor = hw::FindSensorModel(sensor_name);
    if (!sensor.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("scanner: ", sensor.status().message()));
    }
    absl::StatusOr<hw::ScenarioSpec> scenario = hw::BuiltinScenario(name);
    if (!scenario.ok()) return scenario.status();
    absl::StatusOr<hw::Scene> scene = hw::ParseWorld(scenario->world_text);
    if (!scene.ok()) return scene.status();
    absl::StatusOr<hw::Path> path = hw::ParsePath(scenario->path_text);
    if (!path.ok()) return path.status();
    absl::StatusOr<hw::Drive> drive = hw::SimulateDrive(*path, hw::DifferentialDriveOptions{});
    if (!drive.ok()) return drive.status();
    hw::SimScannerOptions sim =
        hw::ScannerOptionsFor(*scenario, *sensor, hw::PlrfOptions{}.seed);
    sim.real_time = options.real_time;
    if (absl::Status s = hw::Validate(sim); !s.ok()) return s;
    return std::unique_ptr<hw::Scanner>(
        new hw::SimScanner(std::move(*scene), std::move(*drive), sim));
  }
  if (absl::StartsWith(spec, "replay:")) {
    hw::ReplayScannerOptions replay;
    replay.path = spec.substr(7);
    replay.speed = options.real_time ? options.replay_speed : 0.0;
    replay.loop = options.replay_loop;
    if (absl::Status s = hw::Validate(replay); !s.ok()) return s;
    return std::unique_ptr<hw::Scanner>(new hw::ReplayScanner(replay));
  }
  return absl::InvalidArgumentError(
      absl::StrCat("scanner: '", spec, "' is not none, sim:SCENARIO[@SENSOR] or replay:FILE"));
}

absl::StatusOr<core::EngineMode> ParseModeName(std::string_view name) {
  std::string n(name);
  std::replace(n.begin(), n.end(), '_', '-');
  if (n == "chained") return core::EngineMode::kChained;
  if (n == "best-match") return core::EngineMode::kBestMatch;
  if (n == "mapping") return core::EngineMode::kMapping;
  if (n == "localize-only") return core::EngineMode::kLocalizeOnly;
  return absl::InvalidArgumentError(absl::StrCat(
      "mode: '", n, "' is not one of chained, best-match, mapping, localize-only"));
}

std::string ModeName(core::EngineMode mode) {
  switch (mode) {
    case core::EngineMode::kChained:
      return "chained";
    case core::EngineMode::kBestMatch:
      return "best-match";
    case core::EngineMode::kMapping:
      return "mapping";
    case core::EngineMode::kLocalizeOnly:
      return "localize-only";
  }
  return "unknown";
}

}  // namespace panoloc::server

#ifndef PANOLOC_HW_SCENARIO_H_
#define PANOLOC_HW_SCENARIO_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "hw/platform.h"
#include "hw/scene.h"

// Worlds and paths as text files users can write themselves (format in hw/README.md), and the
// built-in scenarios modelled on chapter 7 of the thesis.

namespace panoloc::hw {

// Parses a world file: named surfaces, walls, polylines, polygons, rectangles, circles and
// people. InvalidArgument "line N: ..." for the first malformed line.
absl::StatusOr<Scene> ParseWorld(std::string_view text);
// Parses a path file: the start pose, speeds, scan scheduling and motion commands.
// InvalidArgument "line N: ..." for the first malformed line.
absl::StatusOr<Path> ParsePath(std::string_view text);

// Reads a file and parses it; NotFound when it cannot be opened, else the parser's error
// prefixed with the path ("lab.world: line 3: ...").
absl::StatusOr<Scene> ReadWorldFile(const std::string& path);
absl::StatusOr<Path> ReadPathFile(const std::string& path);
// The whole file as text; NotFound / Unavailable on failure.
absl::StatusOr<std::string> ReadTextFile(const std::string& path);

// A world, a drive through it, and the scanner settings used there.
struct ScenarioSpec {
  std::string name;         // "lab_c_drive"
  std::string description;  // one line, citing the thesis section
  std::string world_text;   // world file contents
  std::string path_text;    // path file contents
  double sampling_rate_hz = 50000.0;
  double mirror_speed_rpm = 1280.0;
};

// Names of the built-in scenarios of chapter 7, in a fixed order.
std::vector<std::string> BuiltinScenarioNames();
// Names of the built-in aliasing scenarios for the engine's trust tests, in a fixed order:
// "shelves_drive" (repetitive warehouse shelving), "corridor40_drive" (featureless 40 m
// corridor), "symmetric_room_drive" (empty symmetric room), "people_office_drive" (an office with
// people walking by; they walk with SimScannerOptions::simulate_people).
std::vector<std::string> AliasingScenarioNames();
// BuiltinScenarioNames() followed by AliasingScenarioNames().
std::vector<std::string> AllScenarioNames();
// Any of AllScenarioNames(); NotFound for an unknown name (the message lists the known ones).
absl::StatusOr<ScenarioSpec> BuiltinScenario(std::string_view name);

// The text of the built-in worlds: "laboratory", "elevator_hall", "corridor", "t_intersection",
// and the aliasing worlds "warehouse", "corridor40", "symmetric_room", "people_office".
std::vector<std::string> BuiltinWorldNames();
absl::StatusOr<std::string> BuiltinWorldText(std::string_view name);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SCENARIO_H_

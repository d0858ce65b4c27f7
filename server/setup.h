#ifndef PANOLOC_SERVER_SETUP_H_
#define PANOLOC_SERVER_SETUP_H_

#include <memory>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "core/engine.h"
#include "hw/scanner.h"

// What panoloc-server's flags name, turned into objects.

namespace panoloc::server {

struct ScannerSpecOptions {
  // Pace scans at the device's real rate (sim: the revolution period; replay: the log's stamps).
  bool real_time = true;
  // Replay: playback speed relative to the recording (ignored when !real_time: as fast as possible).
  double replay_speed = 1.0;
  // Replay: start over at the end.
  bool replay_loop = false;
};

// "none" (null scanner), "sim:SCENARIO[@SENSOR]" (a built-in scenario of hw/scenario.h, seen by
// a sensor model of hw/sensor_models.h, default the PLRF), "replay:FILE" (a
// CARMEN log). InvalidArgument naming "scanner" for anything else, NotFound for an unknown
// scenario.
absl::StatusOr<std::unique_ptr<hw::Scanner>> MakeScanner(const std::string& spec,
                                                         const ScannerSpecOptions& options = {});

// "chained", "best-match", "mapping", "localize-only" (underscores allowed too).
absl::StatusOr<core::EngineMode> ParseModeName(std::string_view name);
std::string ModeName(core::EngineMode mode);

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_SETUP_H_

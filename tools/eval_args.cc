#include "tools/eval_args.h"

#include <algorithm>
#include <optional>
#include <string_view>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace panoloc::tools {

absl::StatusOr<PairsCommand> ParsePairsCommand(const std::vector<std::string>& args) {
  PairsCommand command;
  std::optional<std::string> log;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg.size() < 2 || arg.substr(0, 2) != "--") {
      if (log.has_value()) {
        return absl::InvalidArgumentError(
            absl::StrCat("one LOG only: '", *log, "' and '", arg, "' given"));
      }
      log = arg;
      continue;
    }
    std::string name = arg.substr(2);
    std::optional<std::string> value;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name.resize(eq);
    }
    std::replace(name.begin(), name.end(), '-', '_');
    const std::string flag = absl::StrCat("--", name);
    if (name == "json") {
      if (value.has_value() && *value != "true" && *value != "false") {
        return absl::InvalidArgumentError(
            absl::StrCat("--json takes no value (or true|false), not '", *value, "'"));
      }
      command.json = !value.has_value() || *value == "true";
      continue;
    }
    if (name != "odometry" && name != "mode" && name != "max_scans" && name != "pairs_out") {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag ", arg));
    }
    if (!value.has_value()) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(absl::StrCat(flag, " needs a value"));
      }
      value = args[++i];
    }
    if (name == "odometry") {
      absl::StatusOr<OdometrySource> source = ParseOdometrySource(*value);
      if (!source.ok()) return source.status();
      command.options.odometry = *source;
    } else if (name == "mode") {
      absl::StatusOr<core::EngineMode> mode = ParseEvalMode(*value);
      if (!mode.ok()) return mode.status();
      command.options.mode = *mode;
    } else if (name == "pairs_out") {
      if (value->empty()) return absl::InvalidArgumentError("--pairs_out needs a file name");
      command.pairs_out = *value;
    } else {
      int n = 0;
      if (!absl::SimpleAtoi(*value, &n) || n < 0) {
        return absl::InvalidArgumentError(
            absl::StrCat("--max_scans must be an integer >= 0 (0 = all), not '", *value, "'"));
      }
      command.options.max_scans = n;
    }
  }
  if (!log.has_value()) return absl::InvalidArgumentError("LOG missing");
  command.log = *std::move(log);
  return command;
}

absl::StatusOr<MapCommand> ParseMapCommand(const std::vector<std::string>& args) {
  MapCommand command;
  std::optional<std::string> log;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg.size() < 2 || arg.substr(0, 2) != "--") {
      if (log.has_value()) {
        return absl::InvalidArgumentError(
            absl::StrCat("one LOG only: '", *log, "' and '", arg, "' given"));
      }
      log = arg;
      continue;
    }
    std::string name = arg.substr(2);
    std::optional<std::string> value;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name.resize(eq);
    }
    std::replace(name.begin(), name.end(), '-', '_');
    const std::string flag = absl::StrCat("--", name);
    if (name == "json" || name == "no_loops") {
      if (value.has_value() && *value != "true" && *value != "false") {
        return absl::InvalidArgumentError(
            absl::StrCat(flag, " takes no value (or true|false), not '", *value, "'"));
      }
      const bool on = !value.has_value() || *value == "true";
      if (name == "json") {
        command.json = on;
      } else {
        command.options.loops = !on;
      }
      continue;
    }
    if (name != "odometry" && name != "max_scans") {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag ", arg));
    }
    if (!value.has_value()) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(absl::StrCat(flag, " needs a value"));
      }
      value = args[++i];
    }
    if (name == "odometry") {
      absl::StatusOr<OdometrySource> source = ParseOdometrySource(*value);
      if (!source.ok()) return source.status();
      if (*source == OdometrySource::kReference) {
        return absl::InvalidArgumentError("--odometry must be zero or raw for map");
      }
      command.options.odometry = *source;
    } else {
      int n = 0;
      if (!absl::SimpleAtoi(*value, &n) || n < 0) {
        return absl::InvalidArgumentError(
            absl::StrCat("--max_scans must be an integer >= 0 (0 = all), not '", *value, "'"));
      }
      command.options.max_scans = n;
    }
  }
  if (!log.has_value()) return absl::InvalidArgumentError("LOG missing");
  command.log = *std::move(log);
  return command;
}

std::string EvalUsage() {
  return "usage: panoloc-eval pairs LOG [--odometry zero|raw|reference]\n"
         "                    [--mode chained|best-match|mapping] [--max_scans N] [--json]\n"
         "                    [--pairs_out FILE]\n"
         "Runs the engine over the laser scans of a CARMEN log (plain or gzip) and scores the\n"
         "displacement between consecutive scans against the log's poses (the reference), at\n"
         "10 cm / 3 deg and 5 cm / 2 deg. --odometry: what the engine gets as odometry (default\n"
         "zero: none; raw: the log's chained raw odometry increments; reference: the reference\n"
         "poses, an upper bound). --mode: default chained. --max_scans: the first N scans only\n"
         "(default 0 = all). --json: one JSON object. --pairs_out: a tab-separated table of\n"
         "every pair (status, errors, reference, estimated and odometry displacement). Exit\n"
         "status 0, 2 for bad arguments or input, 1 for an engine error.\n"
         "\n"
         "usage: panoloc-eval map LOG [--odometry zero|raw] [--max_scans N] [--json] [--no_loops]\n"
         "Runs MAPPING over the laser scans of the log, then the offline loop-closure and\n"
         "pose-graph pass over the finished map (not used by the engine), and scores the relative\n"
         "pose of every node pair within an original frame (before) and within a component of the\n"
         "pass (after) against the log's poses: mean and p95, by distance band. --no_loops: the\n"
         "frames only. Exit status 0, 2 for bad arguments or input, 1 for an engine or\n"
         "optimiser error.\n";
}

}  // namespace panoloc::tools

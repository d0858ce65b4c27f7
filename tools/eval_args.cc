#include "tools/eval_args.h"

#include <algorithm>
#include <initializer_list>
#include <optional>
#include <string_view>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace panoloc::tools {

namespace {

// One flag of a command line, its name with '-' turned to '_' and its value ("true" or
// "false" for a switch).
struct Flag {
  std::string name;
  std::string value;
};

struct CommandLine {
  std::string log;
  std::vector<Flag> flags;  // in the order given
};

// Exactly one LOG and flags from `switches` (no value, or =true|false) and `valued` (a value
// joined with '=' or in the next argument), in any order. InvalidArgument naming the flag for
// an unknown flag or a missing or bad value, and for a missing or second LOG.
absl::StatusOr<CommandLine> ScanCommandLine(const std::vector<std::string>& args,
                                            std::initializer_list<std::string_view> switches,
                                            std::initializer_list<std::string_view> valued) {
  auto among = [](std::initializer_list<std::string_view> names, const std::string& name) {
    return std::find(names.begin(), names.end(), name) != names.end();
  };
  CommandLine line;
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
    if (among(switches, name)) {
      if (value.has_value() && *value != "true" && *value != "false") {
        return absl::InvalidArgumentError(
            absl::StrCat(flag, " takes no value (or true|false), not '", *value, "'"));
      }
      line.flags.push_back({name, value.value_or("true")});
      continue;
    }
    if (!among(valued, name)) return absl::InvalidArgumentError(absl::StrCat("unknown flag ", arg));
    if (!value.has_value()) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(absl::StrCat(flag, " needs a value"));
      }
      value = args[++i];
    }
    line.flags.push_back({name, *value});
  }
  if (!log.has_value()) return absl::InvalidArgumentError("LOG missing");
  line.log = *std::move(log);
  return line;
}

absl::StatusOr<int> ParseMaxScans(const std::string& value) {
  int n = 0;
  if (!absl::SimpleAtoi(value, &n) || n < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max_scans must be an integer >= 0 (0 = all), not '", value, "'"));
  }
  return n;
}

}  // namespace

absl::StatusOr<PairsCommand> ParsePairsCommand(const std::vector<std::string>& args) {
  absl::StatusOr<CommandLine> line =
      ScanCommandLine(args, {"json"}, {"odometry", "mode", "max_scans", "pairs_out"});
  if (!line.ok()) return line.status();
  PairsCommand command;
  command.log = line->log;
  for (const Flag& f : line->flags) {
    if (f.name == "json") {
      command.json = f.value == "true";
    } else if (f.name == "odometry") {
      absl::StatusOr<OdometrySource> source = ParseOdometrySource(f.value);
      if (!source.ok()) return source.status();
      command.options.odometry = *source;
    } else if (f.name == "mode") {
      absl::StatusOr<core::EngineMode> mode = ParseEvalMode(f.value);
      if (!mode.ok()) return mode.status();
      command.options.mode = *mode;
    } else if (f.name == "pairs_out") {
      if (f.value.empty()) return absl::InvalidArgumentError("--pairs_out needs a file name");
      command.pairs_out = f.value;
    } else {
      absl::StatusOr<int> n = ParseMaxScans(f.value);
      if (!n.ok()) return n.status();
      command.options.max_scans = *n;
    }
  }
  return command;
}

absl::StatusOr<MapCommand> ParseMapCommand(const std::vector<std::string>& args) {
  absl::StatusOr<CommandLine> line =
      ScanCommandLine(args, {"json", "no_loops"}, {"odometry", "max_scans"});
  if (!line.ok()) return line.status();
  MapCommand command;
  command.log = line->log;
  for (const Flag& f : line->flags) {
    if (f.name == "json") {
      command.json = f.value == "true";
    } else if (f.name == "no_loops") {
      command.options.loops = f.value != "true";
    } else if (f.name == "odometry") {
      absl::StatusOr<OdometrySource> source = ParseOdometrySource(f.value);
      if (!source.ok()) return source.status();
      if (*source == OdometrySource::kReference) {
        return absl::InvalidArgumentError("--odometry must be zero or raw for map");
      }
      command.options.odometry = *source;
    } else {
      absl::StatusOr<int> n = ParseMaxScans(f.value);
      if (!n.ok()) return n.status();
      command.options.max_scans = *n;
    }
  }
  return command;
}

absl::StatusOr<RelocalizeCommand> ParseRelocalizeCommand(const std::vector<std::string>& args) {
  absl::StatusOr<CommandLine> line =
      ScanCommandLine(args, {"json", "no_verify"}, {"max_scans", "stride", "rows_out"});
  if (!line.ok()) return line.status();
  RelocalizeCommand command;
  command.log = line->log;
  for (const Flag& f : line->flags) {
    if (f.name == "json") {
      command.json = f.value == "true";
    } else if (f.name == "no_verify") {
      command.options.verify = f.value != "true";
    } else if (f.name == "rows_out") {
      command.rows_out = f.value;
    } else if (f.name == "stride") {
      int k = 0;
      if (!absl::SimpleAtoi(f.value, &k) || k < 1) {
        return absl::InvalidArgumentError(
            absl::StrCat("--stride must be an integer >= 1, not '", f.value, "'"));
      }
      command.options.stride = k;
    } else {
      absl::StatusOr<int> n = ParseMaxScans(f.value);
      if (!n.ok()) return n.status();
      command.options.max_scans = *n;
    }
  }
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
         "optimiser error.\n"
         "\n"
         "usage: panoloc-eval relocalize LOG [--max_scans N] [--stride K] [--json] [--no_verify]\n"
         "                    [--rows_out FILE]\n"
         "Maps the even keyframes of the log by MAPPING (no odometry), relocalizes every K-th odd\n"
         "keyframe (default 3) with no prior against that map, by the DP alone and verified at\n"
         "point level, and scores the answers against the log's poses: recall@1 at 10 cm / 3 deg\n"
         "and 5 cm / 2 deg, recall@k, the share of confident (not ambiguous) answers and how many\n"
         "of those are right, time per query. --no_verify: the DP alone. --rows_out: a\n"
         "tab-separated table of the verified queries (evidence, confidence, error). Exit status\n"
         "0, 2 for bad arguments or input, 1 for an engine error.\n";
}

}  // namespace panoloc::tools

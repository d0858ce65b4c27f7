// panoloc-eval: offline evaluation of the engine on recorded CARMEN logs. `panoloc-eval pairs`
// scores the displacement between consecutive keyframes against the log's reference poses
// (tools/eval_pairs.h); `panoloc-eval map` scores all node pairs of a MAPPING run before and after
// the offline loop-closure pass (tools/eval_map.h); `panoloc-eval relocalize` scores global
// relocalization against a map of the even keyframes (tools/eval_relocalize.h).
#include <cstdio>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "hw/carmen_log.h"
#include "tools/eval_args.h"
#include "tools/eval_map.h"
#include "tools/eval_pairs.h"
#include "tools/eval_relocalize.h"

namespace {

constexpr int kExitEngineError = 1;
constexpr int kExitBadInput = 2;

int Fail(int code, const absl::Status& status) {
  std::fprintf(stderr, "panoloc-eval: %s\n", std::string(status.message()).c_str());
  return code;
}

// Prints a bad command line's error and the usage; the exit status for it.
int BadCommandLine(const absl::Status& status) {
  Fail(kExitBadInput, status);
  std::fputs(panoloc::tools::EvalUsage().c_str(), stderr);
  return kExitBadInput;
}

// The log named on the command line, with at least one laser line; else the error is printed
// and `exit_code` set.
std::optional<panoloc::hw::CarmenLog> ReadLaserLog(const std::string& path, int& exit_code) {
  absl::StatusOr<panoloc::hw::CarmenLog> log = panoloc::hw::ReadCarmenLog(path);
  if (!log.ok()) {
    exit_code = Fail(kExitBadInput, log.status());
    return std::nullopt;
  }
  if (panoloc::tools::Keyframes(*log, 1).empty()) {
    exit_code = Fail(kExitBadInput, absl::InvalidArgumentError(
                                        path + ": no laser lines (FLASER, ROBOTLASER1, ...)"));
    return std::nullopt;
  }
  return *std::move(log);
}

// An evaluation's error: bad input (2) or the engine's (1).
int EvaluationFailed(const absl::Status& status) {
  return Fail(absl::IsInvalidArgument(status) ? kExitBadInput : kExitEngineError, status);
}

int RunPairs(const std::vector<std::string>& args) {
  absl::StatusOr<panoloc::tools::PairsCommand> command = panoloc::tools::ParsePairsCommand(args);
  if (!command.ok()) return BadCommandLine(command.status());
  int exit_code = 0;
  std::optional<panoloc::hw::CarmenLog> log = ReadLaserLog(command->log, exit_code);
  if (!log.has_value()) return exit_code;
  absl::StatusOr<panoloc::tools::PairsReport> report =
      panoloc::tools::EvaluatePairs(*log, command->options);
  if (!report.ok()) return EvaluationFailed(report.status());
  if (!command->pairs_out.empty()) {
    std::FILE* f = std::fopen(command->pairs_out.c_str(), "w");
    if (f == nullptr) {
      return Fail(kExitBadInput, absl::InvalidArgumentError(
                                     "--pairs_out: cannot open " + command->pairs_out));
    }
    const std::string table = panoloc::tools::FormatPairsTable(*report);
    const bool written = std::fwrite(table.data(), 1, table.size(), f) == table.size();
    if (std::fclose(f) != 0 || !written) {
      return Fail(kExitBadInput, absl::DataLossError("--pairs_out: cannot write " +
                                                     command->pairs_out));
    }
  }
  if (command->json) {
    std::printf("%s\n", panoloc::tools::FormatPairsReportJson(*report, command->log).c_str());
  } else {
    std::fputs(panoloc::tools::FormatPairsReport(*report, command->log).c_str(), stdout);
  }
  return 0;
}

int RunMap(const std::vector<std::string>& args) {
  absl::StatusOr<panoloc::tools::MapCommand> command = panoloc::tools::ParseMapCommand(args);
  if (!command.ok()) return BadCommandLine(command.status());
  int exit_code = 0;
  std::optional<panoloc::hw::CarmenLog> log = ReadLaserLog(command->log, exit_code);
  if (!log.has_value()) return exit_code;
  absl::StatusOr<panoloc::tools::MapReport> report =
      panoloc::tools::EvaluateMap(*log, command->options);
  if (!report.ok()) return EvaluationFailed(report.status());
  if (command->json) {
    std::printf("%s\n", panoloc::tools::FormatMapReportJson(*report, command->log).c_str());
  } else {
    std::fputs(panoloc::tools::FormatMapReport(*report, command->log).c_str(), stdout);
  }
  return 0;
}

int RunRelocalize(const std::vector<std::string>& args) {
  absl::StatusOr<panoloc::tools::RelocalizeCommand> command =
      panoloc::tools::ParseRelocalizeCommand(args);
  if (!command.ok()) return BadCommandLine(command.status());
  int exit_code = 0;
  std::optional<panoloc::hw::CarmenLog> log = ReadLaserLog(command->log, exit_code);
  if (!log.has_value()) return exit_code;
  absl::StatusOr<panoloc::tools::RelocalizeReport> report =
      panoloc::tools::EvaluateRelocalization(*log, command->options);
  if (!report.ok()) return EvaluationFailed(report.status());
  if (!command->rows_out.empty()) {
    std::ofstream rows(command->rows_out);
    rows << panoloc::tools::FormatVerifiedRows(*report);
    if (!rows) {
      std::fprintf(stderr, "panoloc-eval: cannot write %s\n", command->rows_out.c_str());
      return 2;
    }
  }
  if (command->json) {
    std::printf("%s\n", panoloc::tools::FormatRelocalizeReportJson(*report, command->log).c_str());
  } else {
    std::fputs(panoloc::tools::FormatRelocalizeReport(*report, command->log).c_str(), stdout);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    std::fputs(panoloc::tools::EvalUsage().c_str(), args.empty() ? stderr : stdout);
    return args.empty() ? kExitBadInput : 0;
  }
  if (args[0] != "pairs" && args[0] != "map" && args[0] != "relocalize") {
    std::fprintf(stderr, "panoloc-eval: unknown command '%s'\n", args[0].c_str());
    std::fputs(panoloc::tools::EvalUsage().c_str(), stderr);
    return kExitBadInput;
  }
  const std::string command = args[0];
  args.erase(args.begin());
  for (const std::string& arg : args) {
    if (arg == "--help" || arg == "-h") {
      std::fputs(panoloc::tools::EvalUsage().c_str(), stdout);
      return 0;
    }
  }
  if (command == "relocalize") return RunRelocalize(args);
  return command == "map" ? RunMap(args) : RunPairs(args);
}

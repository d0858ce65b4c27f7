// panoloc-eval: offline evaluation of the engine on recorded CARMEN logs. `panoloc-eval pairs`
// scores the displacement between consecutive keyframes against the log's reference poses
// (tools/eval_pairs.h); `panoloc-eval map` scores all node pairs of a MAPPING run before and after
// the offline loop-closure pass (tools/eval_map.h).
#include <cstdio>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "hw/carmen_log.h"
#include "tools/eval_args.h"
#include "tools/eval_map.h"
#include "tools/eval_pairs.h"

namespace {

constexpr int kExitEngineError = 1;
constexpr int kExitBadInput = 2;

int Fail(int code, const absl::Status& status) {
  std::fprintf(stderr, "panoloc-eval: %s\n", std::string(status.message()).c_str());
  return code;
}

int RunPairs(const std::vector<std::string>& args) {
  absl::StatusOr<panoloc::tools::PairsCommand> command = panoloc::tools::ParsePairsCommand(args);
  if (!command.ok()) {
    Fail(kExitBadInput, command.status());
    std::fputs(panoloc::tools::EvalUsage().c_str(), stderr);
    return kExitBadInput;
  }
  absl::StatusOr<panoloc::hw::CarmenLog> log = panoloc::hw::ReadCarmenLog(command->log);
  if (!log.ok()) return Fail(kExitBadInput, log.status());
  if (panoloc::tools::Keyframes(*log, 1).empty()) {
    return Fail(kExitBadInput, absl::InvalidArgumentError(
                                   command->log + ": no laser lines (FLASER, ROBOTLASER1, ...)"));
  }
  absl::StatusOr<panoloc::tools::PairsReport> report =
      panoloc::tools::EvaluatePairs(*log, command->options);
  if (!report.ok()) {
    const int code = absl::IsInvalidArgument(report.status()) ? kExitBadInput : kExitEngineError;
    return Fail(code, report.status());
  }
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
  if (!command.ok()) {
    Fail(kExitBadInput, command.status());
    std::fputs(panoloc::tools::EvalUsage().c_str(), stderr);
    return kExitBadInput;
  }
  absl::StatusOr<panoloc::hw::CarmenLog> log = panoloc::hw::ReadCarmenLog(command->log);
  if (!log.ok()) return Fail(kExitBadInput, log.status());
  if (panoloc::tools::Keyframes(*log, 1).empty()) {
    return Fail(kExitBadInput, absl::InvalidArgumentError(
                                   command->log + ": no laser lines (FLASER, ROBOTLASER1, ...)"));
  }
  absl::StatusOr<panoloc::tools::MapReport> report =
      panoloc::tools::EvaluateMap(*log, command->options);
  if (!report.ok()) {
    const int code = absl::IsInvalidArgument(report.status()) ? kExitBadInput : kExitEngineError;
    return Fail(code, report.status());
  }
  if (command->json) {
    std::printf("%s\n", panoloc::tools::FormatMapReportJson(*report, command->log).c_str());
  } else {
    std::fputs(panoloc::tools::FormatMapReport(*report, command->log).c_str(), stdout);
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
  if (args[0] != "pairs" && args[0] != "map") {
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
  return command == "map" ? RunMap(args) : RunPairs(args);
}

#ifndef PANOLOC_TOOLS_EVAL_ARGS_H_
#define PANOLOC_TOOLS_EVAL_ARGS_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "tools/eval_map.h"
#include "tools/eval_pairs.h"
#include "tools/eval_relocalize.h"

// The command line of `panoloc-eval pairs`, parsed by hand so that every error names its flag.

namespace panoloc::tools {

struct PairsCommand {
  std::string log;  // the CARMEN log to read
  PairsOptions options;
  bool json = false;  // one JSON object instead of the readable summary
  std::string pairs_out;  // when not empty: the per-pair table is written to this file
};

// Parses the arguments after "pairs": exactly one LOG and the flags --odometry zero|raw|reference,
// --mode chained|best-match|mapping, --max_scans N (N >= 0), --pairs_out FILE and --json, in any order. A flag's
// value may follow it or be joined with '='; hyphens and underscores are interchangeable in flag
// names (--max-scans). InvalidArgument naming the flag for an unknown flag, a missing or bad
// value, and for a missing or second LOG.
absl::StatusOr<PairsCommand> ParsePairsCommand(const std::vector<std::string>& args);

struct MapCommand {
  std::string log;  // the CARMEN log to read
  MapOptions options;
  bool json = false;  // one JSON object instead of the readable summary
};

// Parses the arguments after "map": exactly one LOG and the flags --odometry zero|raw,
// --max_scans N (N >= 0), --json and --no_loops, in any order, with the conventions of
// ParsePairsCommand. InvalidArgument naming the flag for an unknown flag, a missing or bad value,
// and for a missing or second LOG.
absl::StatusOr<MapCommand> ParseMapCommand(const std::vector<std::string>& args);

struct RelocalizeCommand {
  std::string log;  // the CARMEN log to read
  RelocalizeOptions options;
  bool json = false;  // one JSON object instead of the readable summary
  std::string rows_out;  // when set, the verified rows go to this file (FormatVerifiedRows)
};

// Parses the arguments after "relocalize": exactly one LOG and the flags --max_scans N (N >= 0),
// --stride K (K >= 1), --json, --no_verify and --rows_out FILE, in any order, with the
// conventions of ParsePairsCommand. InvalidArgument naming the flag for an unknown flag, a
// missing or bad value, and for a missing or second LOG.
absl::StatusOr<RelocalizeCommand> ParseRelocalizeCommand(const std::vector<std::string>& args);

// The usage text of panoloc-eval, ending in '\n'.
std::string EvalUsage();

}  // namespace panoloc::tools

#endif  // PANOLOC_TOOLS_EVAL_ARGS_H_

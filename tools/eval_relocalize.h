#ifndef PANOLOC_TOOLS_EVAL_RELOCALIZE_H_
#define PANOLOC_TOOLS_EVAL_RELOCALIZE_H_

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/pose2.h"
#include "core/verified_relocalization.h"
#include "hw/carmen_log.h"
#include "tools/eval_pairs.h"

// Evaluation of global relocalization (6.4.1) on a recorded log against its reference poses
// (panoloc-eval relocalize). A map is built by MAPPING from the EVEN keyframes only (no
// odometry), remembering which keyframe made each node; then every stride-th ODD keyframe is
// relocalized against that map with no prior, by core::Relocalize (the DP over the nodes the
// place signature pre-selects) and, unless switched off, by core::RelocalizeVerified (the same
// hypotheses verified at point level, core/verified_relocalization.h). A hypothesis's pose is
// in the frame of its node, so it is scored by the relative pose node -> query: D_est =
// X_node^-1 X_query against D_ref = R_kf(node)^-1 R_query (the logged poses of the two
// keyframes), within 10 cm / 3 degrees (and 5 cm / 2 degrees).

namespace panoloc::tools {

struct RelocalizeOptions {
  // The first this many keyframes only, >= 0; 0 = all.
  int max_scans = 0;
  // Every stride-th odd keyframe is a query (keyframes 1, 1 + 2 stride, ...), >= 1.
  int stride = 3;
  // Also relocalize with point-level verification (core::RelocalizeVerified) and score it.
  bool verify = true;
};

// InvalidArgument for a negative max_scans or a stride below 1.
absl::Status Validate(const RelocalizeOptions& options);

// The relocalization options for a sensor: the defaults with the matcher, the similarity floor
// and the per-scan noise terms of the engine (core::EngineOptionsForSensor(sensor, kMapping)).
core::RelocalizationOptions RelocalizationOptionsForSensor(const core::SensorInfo& sensor);
// (core::VerifiedRelocalizationOptionsForSensor: the same with the engine's point-level
// verification options on top.)

// One hypothesis of a query, as far as scoring needs it.
struct ScoredHypothesis {
  core::NodeId node = core::kNoNode;
  core::Pose2 pose;  // in the node's frame
};

// One query as scored.
struct QueryRow {
  int keyframe = 0;         // index of the query keyframe in the log
  int hypotheses = 0;       // returned (0: no answer)
  bool ambiguous = false;   // the result's flag
  // An answer to trust: the verified result's `confident`; for the DP's, not ambiguous.
  bool confident = false;
  double confidence = 0.0;  // the verified result's (0 for the DP's)
  // Rank (0-based) of the first hypothesis within kLooseTolerance, -1 if none.
  int right_rank = -1;
  bool right_tight = false;  // the first hypothesis within kTightTolerance
  PairError error;           // of the first hypothesis (zero without an answer)
  double time_s = 0.0;       // wall clock of the query, informational
  // The verified result's evidence (zero for the DP's): the best hypothesis's verified score,
  // the best distinct runner-up's, and the best's inlier and violation fractions.
  double best_score = 0.0;
  double runner_up_score = 0.0;
  double inlier_fraction = 0.0;
  double violation_fraction = 0.0;
  int segments = 0;  // of the query scan
};

// Scores the hypotheses of one query (best first) against the reference: hypothesis h is right
// when D_est = X_node^-1 h.pose, X_node the pose of h.node in `map`, is within kLooseTolerance of
// D_ref = node_reference[h.node]^-1 query_reference. A hypothesis whose node is missing from
// `map` or `node_reference` counts as wrong.
QueryRow ScoreQuery(const std::vector<ScoredHypothesis>& hypotheses, const core::GraphMap& map,
                    const std::map<core::NodeId, core::Pose2>& node_reference,
                    const core::Pose2& query_reference);

// The summary of a set of queries.
struct RelocalizationScore {
  int queries = 0;
  int answered = 0;            // with at least one hypothesis
  int right_at_1 = 0;          // the first hypothesis within 10 cm / 3 degrees
  int right_at_1_tight = 0;    // ... within 5 cm / 2 degrees
  int right_at_k = 0;          // any returned hypothesis within 10 cm / 3 degrees
  int confident = 0;           // answered and flagged confident (QueryRow::confident)
  int confident_right = 0;     // of those, the first hypothesis right (10 cm / 3 degrees)
  double median_time_s = 0.0;  // per query, wall clock, informational
  double p90_time_s = 0.0;

  // Percentages of `queries` (confident_right of `confident`), in [0, 100]; 0 without.
  double RecallAt1Percent() const;
  double RecallAt1TightPercent() const;
  double RecallAtKPercent() const;
  double ConfidentPercent() const;
  double ConfidentPrecisionPercent() const;
};

RelocalizationScore Summarize(const std::vector<QueryRow>& rows);

// Calibration of the verified confidence: queries binned by confidence, and how many of each
// bin were right at 1 (10 cm / 3 degrees).
struct ConfidenceBin {
  double lower = 0.0;  // [lower, upper)
  double upper = 0.0;
  int queries = 0;
  int right = 0;
};
std::vector<ConfidenceBin> CalibrationBins(const std::vector<QueryRow>& rows);

struct RelocalizeReport {
  RelocalizeOptions options;
  int scans = 0;          // keyframes read
  int map_keyframes = 0;  // the even ones, given to MAPPING
  int nodes = 0;
  int frames = 0;
  int hypotheses_per_query = 0;         // at most this many returned (k of recall@k)
  std::vector<QueryRow> dp_rows;        // core::Relocalize
  std::vector<QueryRow> verified_rows;  // core::RelocalizeVerified (empty without verify)
  RelocalizationScore dp;
  RelocalizationScore verified;
  double mapping_time_s = 0.0;  // informational
};

// Builds the map, relocalizes the queries and scores them (see the file comment).
// InvalidArgument for invalid options or a log without laser records; engine errors are passed
// on. A log too short for a query gives a report with no queries.
absl::StatusOr<RelocalizeReport> EvaluateRelocalization(const hw::CarmenLog& log,
                                                        const RelocalizeOptions& options);

// A readable multi-line summary (each line ending in '\n'); `log_name` heads it.
std::string FormatRelocalizeReport(const RelocalizeReport& report, std::string_view log_name);
// One JSON object on one line (no trailing newline) with flat keys; `log_name` is its "log".
std::string FormatRelocalizeReportJson(const RelocalizeReport& report, std::string_view log_name);
// The verified rows as a tab-separated table with a header line (each line ending in '\n'):
// keyframe, segments, hypotheses, right_rank, ambiguous, confident, confidence, best_score,
// runner_up_score, inlier_fraction, violation_fraction, error_m, error_deg, time_ms.
std::string FormatVerifiedRows(const RelocalizeReport& report);

}  // namespace panoloc::tools

#endif  // PANOLOC_TOOLS_EVAL_RELOCALIZE_H_

#include "tools/eval_relocalize.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/scan.h"
#include "core/segment_extractor.h"

namespace panoloc::tools {
namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

double Percent(int part, int whole) { return whole > 0 ? 100.0 * part / whole : 0.0; }

// The value at rank ceil(q n) - 1 of the sorted values (as eval_map's p95); 0 when empty.
double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  const size_t rank =
      static_cast<size_t>(std::max(0.0, std::ceil(q * static_cast<double>(values.size())) - 1.0));
  std::nth_element(values.begin(), values.begin() + rank, values.end());
  return values[rank];
}

bool Within(const PairError& e, double tolerance_m, double tolerance_rad) {
  return e.translation_m <= tolerance_m && e.rotation_rad <= tolerance_rad;
}

// One row of the readable table.
std::string ScoreRow(std::string_view label, const RelocalizationScore& s) {
  return absl::StrFormat("  %-10s %7.1f %% %7.1f %% %7.1f %% %7.1f %% %7.1f %% %5d %7.1f %7.1f\n",
                         std::string(label), s.RecallAt1Percent(), s.RecallAt1TightPercent(),
                         s.RecallAtKPercent(), s.ConfidentPercent(), s.ConfidentPrecisionPercent(),
                         s.queries - s.answered, 1e3 * s.median_time_s, 1e3 * s.p90_time_s);
}

std::string ScoreJson(const RelocalizationScore& s, std::string_view prefix) {
  return absl::StrFormat(
      "\"%1$s_queries\": %2$d, \"%1$s_answered\": %3$d, \"%1$s_no_answer\": %4$d, "
      "\"%1$s_right_at_1\": %5$d, \"%1$s_right_at_1_tight\": %6$d, \"%1$s_right_at_k\": %7$d, "
      "\"%1$s_confident\": %8$d, \"%1$s_confident_right\": %9$d, "
      "\"%1$s_recall_at_1_pct_10cm_3deg\": %10$.2f, \"%1$s_recall_at_1_pct_5cm_2deg\": %11$.2f, "
      "\"%1$s_recall_at_k_pct\": %12$.2f, \"%1$s_confident_pct\": %13$.2f, "
      "\"%1$s_confident_precision_pct\": %14$.2f, \"%1$s_median_time_s\": %15$.5f, "
      "\"%1$s_p90_time_s\": %16$.5f",
      std::string(prefix), s.queries, s.answered, s.queries - s.answered, s.right_at_1,
      s.right_at_1_tight, s.right_at_k, s.confident, s.confident_right, s.RecallAt1Percent(),
      s.RecallAt1TightPercent(), s.RecallAtKPercent(), s.ConfidentPercent(),
      s.ConfidentPrecisionPercent(), s.median_time_s, s.p90_time_s);
}

}  // namespace

absl::Status Validate(const RelocalizeOptions& options) {
  if (options.max_scans < 0) return absl::InvalidArgumentError("--max_scans must be >= 0");
  if (options.stride < 1) return absl::InvalidArgumentError("--stride must be >= 1");
  return absl::OkStatus();
}

core::RelocalizationOptions RelocalizationOptionsForSensor(const core::SensorInfo& sensor) {
  const core::EngineOptions engine =
      core::EngineOptionsForSensor(sensor, core::EngineMode::kMapping);
  core::RelocalizationOptions options;
  options.matcher = engine.matcher;
  options.min_similarity = engine.min_similarity;
  options.scan_angle_offset_sigma_steps = engine.scan_angle_offset_sigma_steps;
  options.scan_heading_sigma_rad = engine.scan_heading_sigma_rad;
  options.scan_range_drift_sigma_m = engine.scan_range_drift_sigma_m;
  return options;
}

QueryRow ScoreQuery(const std::vector<ScoredHypothesis>& hypotheses, const core::GraphMap& map,
                    const std::map<core::NodeId, core::Pose2>& node_reference,
                    const core::Pose2& query_reference) {
  QueryRow row;
  row.hypotheses = static_cast<int>(hypotheses.size());
  for (size_t i = 0; i < hypotheses.size(); ++i) {
    const ScoredHypothesis& h = hypotheses[i];
    const core::Node* node = map.FindNode(h.node);
    const auto ref = node_reference.find(h.node);
    if (node == nullptr || ref == node_reference.end()) continue;
    const core::Pose2 d_est = core::Pose2::Between(node->pose, h.pose);
    const core::Pose2 d_ref = core::Pose2::Between(ref->second, query_reference);
    const PairError e = DisplacementError(d_ref, d_est);
    if (i == 0) {
      row.error = e;
      row.right_tight = Within(e, kTightToleranceM, kTightToleranceRad);
    }
    if (row.right_rank < 0 && Within(e, kLooseToleranceM, kLooseToleranceRad)) {
      row.right_rank = static_cast<int>(i);
    }
  }
  return row;
}

double RelocalizationScore::RecallAt1Percent() const { return Percent(right_at_1, queries); }
double RelocalizationScore::RecallAt1TightPercent() const {
  return Percent(right_at_1_tight, queries);
}
double RelocalizationScore::RecallAtKPercent() const { return Percent(right_at_k, queries); }
double RelocalizationScore::ConfidentPercent() const { return Percent(confident, queries); }
double RelocalizationScore::ConfidentPrecisionPercent() const {
  return Percent(confident_right, confident);
}

RelocalizationScore Summarize(const std::vector<QueryRow>& rows) {
  RelocalizationScore s;
  std::vector<double> times;
  for (const QueryRow& r : rows) {
    ++s.queries;
    times.push_back(r.time_s);
    if (r.hypotheses == 0) continue;
    ++s.answered;
    if (r.right_rank == 0) ++s.right_at_1;
    if (r.right_tight) ++s.right_at_1_tight;
    if (r.right_rank >= 0) ++s.right_at_k;
    if (r.confident) {
      ++s.confident;
      if (r.right_rank == 0) ++s.confident_right;
    }
  }
  s.median_time_s = Quantile(times, 0.5);
  s.p90_time_s = Quantile(times, 0.9);
  return s;
}

std::vector<ConfidenceBin> CalibrationBins(const std::vector<QueryRow>& rows) {
  constexpr double kEdges[] = {0.0, 0.5, 0.8, 0.9, 0.95, 0.985, 1.0};
  constexpr int kBins = static_cast<int>(std::size(kEdges)) - 1;
  std::vector<ConfidenceBin> bins(kBins);
  for (int b = 0; b < kBins; ++b) {
    bins[b].lower = kEdges[b];
    bins[b].upper = kEdges[b + 1];
  }
  for (const QueryRow& r : rows) {
    if (r.hypotheses == 0) continue;
    int b = 0;
    while (b + 1 < kBins && r.confidence >= kEdges[b + 1]) ++b;
    ++bins[b].queries;  // the last bin holds 1.0 itself
    if (r.right_rank == 0) ++bins[b].right;
  }
  return bins;
}

absl::StatusOr<RelocalizeReport> EvaluateRelocalization(const hw::CarmenLog& log,
                                                        const RelocalizeOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  const std::vector<const hw::LaserRecord*> keyframes = Keyframes(log, options.max_scans);
  if (keyframes.empty()) {
    return absl::InvalidArgumentError("the log has no laser records (FLASER, ROBOTLASER1, ...)");
  }
  RelocalizeReport report;
  report.options = options;
  report.scans = static_cast<int>(keyframes.size());
  const core::SensorInfo& sensor = keyframes.front()->scan.sensor();
  core::EngineOptions engine_options =
      core::EngineOptionsForSensor(sensor, core::EngineMode::kMapping);
  engine_options.use_odometry = false;
  absl::StatusOr<core::Engine> engine = core::Engine::Create(engine_options);
  if (!engine.ok()) return engine.status();

  // The map from the even keyframes; a node's reference pose is its keyframe's logged pose.
  std::map<core::NodeId, core::Pose2> node_reference;
  const auto mapping_start = std::chrono::steady_clock::now();
  for (size_t k = 0; k < keyframes.size(); k += 2) {
    core::SegmentScan segments;
    absl::StatusOr<core::PoseEstimate> estimate =
        ProcessKeyframe(*engine, *keyframes[k], k, std::nullopt, segments);
    if (!estimate.ok()) return estimate.status();
    ++report.map_keyframes;
    if (estimate->new_node.has_value()) {
      node_reference[*estimate->new_node] = keyframes[k]->laser_pose;
    }
  }
  report.mapping_time_s = Seconds(mapping_start);
  const core::GraphMap map = std::move(*engine).ReleaseMap();
  report.nodes = map.num_nodes();
  report.frames = map.num_frames();

  const core::RelocalizationOptions dp_options = RelocalizationOptionsForSensor(sensor);
  const core::VerifiedRelocalizationOptions verified_options =
      core::VerifiedRelocalizationOptionsForSensor(sensor);
  report.hypotheses_per_query = dp_options.max_hypotheses;
  for (size_t k = 1; k < keyframes.size(); k += 2 * static_cast<size_t>(options.stride)) {
    absl::StatusOr<core::SegmentScan> segments =
        core::ExtractSegments(keyframes[k]->scan, core::SegmentExtractorOptions{});
    if (!segments.ok()) {
      return absl::Status(segments.status().code(),
                          absl::StrCat("scan ", k, ": ", segments.status().message()));
    }
    const core::Pose2& truth = keyframes[k]->laser_pose;
    {
      const auto start = std::chrono::steady_clock::now();
      const core::RelocalizationResult r = core::Relocalize(*segments, map, dp_options);
      const double time_s = Seconds(start);
      std::vector<ScoredHypothesis> scored;
      for (const core::PoseHypothesis& h : r.hypotheses) scored.push_back({h.node, h.pose});
      QueryRow row = ScoreQuery(scored, map, node_reference, truth);
      row.keyframe = static_cast<int>(k);
      row.ambiguous = r.ambiguous;
      row.confident = !r.ambiguous;
      row.time_s = time_s;
      report.dp_rows.push_back(row);
    }
    if (options.verify) {
      const auto start = std::chrono::steady_clock::now();
      const core::VerifiedRelocalizationResult r =
          core::RelocalizeVerified(*segments, map, verified_options);
      const double time_s = Seconds(start);
      std::vector<ScoredHypothesis> scored;
      for (const core::VerifiedRelocalizationHypothesis& h : r.hypotheses) {
        scored.push_back({h.hypothesis.node, h.hypothesis.pose});
      }
      QueryRow row = ScoreQuery(scored, map, node_reference, truth);
      row.keyframe = static_cast<int>(k);
      row.ambiguous = r.ambiguous;
      row.confidence = r.confidence;
      row.confident = r.confident;
      row.time_s = time_s;
      row.best_score = r.best_score;
      row.runner_up_score = r.runner_up_score;
      row.segments = segments->size();
      if (!r.hypotheses.empty()) {
        row.inlier_fraction = r.hypotheses.front().evidence.InlierFraction();
        row.violation_fraction = r.hypotheses.front().evidence.ViolationFraction();
      }
      report.verified_rows.push_back(row);
    }
  }
  report.dp = Summarize(report.dp_rows);
  report.verified = Summarize(report.verified_rows);
  return report;
}

std::string FormatRelocalizeReport(const RelocalizeReport& report, std::string_view log_name) {
  std::string out = absl::StrFormat("panoloc-eval relocalize %s\n", log_name);
  absl::StrAppendFormat(&out,
                        "  map from %d even keyframes (of %d): %d nodes in %d frames (%.2f s); "
                        "%d queries (odd keyframes, stride %d), no prior, k = %d\n",
                        report.map_keyframes, report.scans, report.nodes, report.frames,
                        report.mapping_time_s, report.dp.queries, report.options.stride,
                        report.hypotheses_per_query);
  out += "               recall@1  recall@1  recall@k confident  conf.    no   median    p90\n";
  out += "             10cm/3deg  5cm/2deg 10cm/3deg            right answer     ms     ms\n";
  out += ScoreRow("dp", report.dp);
  if (report.options.verify) {
    out += ScoreRow("verified", report.verified);
    out += "  verified confidence:";
    for (const ConfidenceBin& b : CalibrationBins(report.verified_rows)) {
      absl::StrAppendFormat(&out, " [%g,%g%s %d/%d", b.lower, b.upper,
                            b.upper >= 1.0 ? "]" : ")", b.right, b.queries);
    }
    out += " right\n";
  }
  return out;
}

std::string FormatRelocalizeReportJson(const RelocalizeReport& report, std::string_view log_name) {
  std::string out = absl::StrFormat(
      "{\"log\": \"%s\", \"scans\": %d, \"map_keyframes\": %d, \"nodes\": %d, \"frames\": %d, "
      "\"stride\": %d, \"k\": %d, \"mapping_time_s\": %.3f, ",
      JsonEscape(log_name), report.scans, report.map_keyframes, report.nodes, report.frames,
      report.options.stride, report.hypotheses_per_query, report.mapping_time_s);
  out += ScoreJson(report.dp, "dp");
  if (report.options.verify) {
    out += ", ";
    out += ScoreJson(report.verified, "verified");
  }
  out += "}";
  return out;
}

std::string FormatVerifiedRows(const RelocalizeReport& report) {
  std::string out =
      "keyframe\tsegments\thypotheses\tright_rank\tambiguous\tconfident\tconfidence\tbest_score\t"
      "runner_up_score\tinlier_fraction\tviolation_fraction\terror_m\terror_deg\ttime_ms\n";
  for (const QueryRow& r : report.verified_rows) {
    absl::StrAppendFormat(&out, "%d\t%d\t%d\t%d\t%d\t%d\t%.4f\t", r.keyframe, r.segments,
                          r.hypotheses, r.right_rank, r.ambiguous ? 1 : 0, r.confident ? 1 : 0,
                          r.confidence);
    absl::StrAppendFormat(&out, "%.2f\t%.2f\t%.4f\t%.4f\t%.4f\t%.3f\t%.2f\n", r.best_score,
                          r.runner_up_score, r.inlier_fraction, r.violation_fraction,
                          r.error.translation_m, r.error.rotation_rad * 180.0 / 3.141592653589793,
                          1e3 * r.time_s);
  }
  return out;
}

}  // namespace panoloc::tools

#include "tools/eval_pairs.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <utility>
#include <variant>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/scan.h"
#include "core/segment_extractor.h"

namespace panoloc::tools {
namespace {

constexpr double kRadToDeg = 180.0 / 3.141592653589793;

bool Within(const PairError& e, double tolerance_m, double tolerance_rad) {
  return e.translation_m <= tolerance_m && e.rotation_rad <= tolerance_rad;
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  const double upper = values[mid];
  if (values.size() % 2 == 1) return upper;
  const double lower = *std::max_element(values.begin(), values.begin() + mid);
  return 0.5 * (lower + upper);
}

// Accumulates the scored pairs of an Accuracy.
class AccuracyBuilder {
 public:
  void AddFailure() { ++pairs_; }
  void Add(const PairError& e) {
    ++pairs_;
    translations_.push_back(e.translation_m);
    rotations_.push_back(e.rotation_rad);
    if (Within(e, kLooseToleranceM, kLooseToleranceRad)) ++loose_;
    if (Within(e, kTightToleranceM, kTightToleranceRad)) ++tight_;
  }
  Accuracy Build() const {
    Accuracy a;
    a.pairs = pairs_;
    a.scored = static_cast<int>(translations_.size());
    a.within_loose = loose_;
    a.within_tight = tight_;
    a.median_translation_m = Median(translations_);
    a.median_rotation_rad = Median(rotations_);
    return a;
  }

 private:
  int pairs_ = 0;
  int loose_ = 0;
  int tight_ = 0;
  std::vector<double> translations_;
  std::vector<double> rotations_;
};

double Percent(int part, int whole) { return whole > 0 ? 100.0 * part / whole : 0.0; }

// The JSON fields of an Accuracy, each key prefixed with `prefix`.
std::string AccuracyJson(const Accuracy& a, std::string_view prefix) {
  return absl::StrFormat(
      "\"%1$s_scored\": %2$d, \"%1$s_within_10cm_3deg\": %3$d, \"%1$s_within_5cm_2deg\": %4$d, "
      "\"%1$s_pct_10cm_3deg\": %5$.2f, \"%1$s_pct_5cm_2deg\": %6$.2f, "
      "\"%1$s_median_translation_m\": %7$.5f, \"%1$s_median_rotation_deg\": %8$.4f",
      std::string(prefix), a.scored, a.within_loose, a.within_tight, a.LoosePercent(),
      a.TightPercent(), a.median_translation_m, a.median_rotation_rad * kRadToDeg);
}

// One row of the summary's table (see FormatPairsReport).
std::string AccuracyRow(std::string_view label, const Accuracy& a) {
  return absl::StrFormat("  %-16s %7.1f %% %7.1f %% %6.1f cm %6.2f deg %6d/%d", std::string(label),
                         a.LoosePercent(), a.TightPercent(), 100.0 * a.median_translation_m,
                         a.median_rotation_rad * kRadToDeg, a.scored, a.pairs);
}

}  // namespace

std::string JsonEscape(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += absl::StrFormat("\\u%04x", static_cast<int>(c));
        } else {
          out += c;
        }
    }
  }
  return out;
}

const char* OdometrySourceName(OdometrySource source) {
  switch (source) {
    case OdometrySource::kZero:
      return "zero";
    case OdometrySource::kRaw:
      return "raw";
    case OdometrySource::kReference:
      return "reference";
  }
  return "unknown";
}

absl::StatusOr<OdometrySource> ParseOdometrySource(std::string_view name) {
  for (const OdometrySource source :
       {OdometrySource::kZero, OdometrySource::kRaw, OdometrySource::kReference}) {
    if (name == OdometrySourceName(source)) return source;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--odometry must be zero, raw or reference, not '", std::string(name), "'"));
}

const char* EvalModeName(core::EngineMode mode) {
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

absl::StatusOr<core::EngineMode> ParseEvalMode(std::string_view name) {
  for (const core::EngineMode mode :
       {core::EngineMode::kChained, core::EngineMode::kBestMatch, core::EngineMode::kMapping}) {
    if (name == EvalModeName(mode)) return mode;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--mode must be chained, best-match or mapping, not '", std::string(name), "'"));
}

absl::Status Validate(const PairsOptions& options) {
  if (options.max_scans < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max_scans must be >= 0 (0 = all), not ", options.max_scans));
  }
  if (options.mode == core::EngineMode::kLocalizeOnly) {
    return absl::InvalidArgumentError("--mode: localize-only needs a map and is not offered");
  }
  switch (options.odometry) {
    case OdometrySource::kZero:
    case OdometrySource::kRaw:
    case OdometrySource::kReference:
      break;
    default:
      return absl::InvalidArgumentError("--odometry: unknown odometry source");
  }
  return absl::OkStatus();
}

std::vector<const hw::LaserRecord*> Keyframes(const hw::CarmenLog& log, int max_scans) {
  std::vector<const hw::LaserRecord*> out;
  std::optional<hw::LaserKind> kind;
  for (const hw::CarmenRecord& record : log.records) {
    const hw::LaserRecord* laser = std::get_if<hw::LaserRecord>(&record);
    if (laser == nullptr) continue;
    if (!kind.has_value()) kind = laser->kind;
    if (laser->kind != *kind) continue;
    if (max_scans > 0 && static_cast<int>(out.size()) >= max_scans) break;
    out.push_back(laser);
  }
  return out;
}

RawOdometry ChainRawOdometry(const hw::CarmenLog& log, int max_scans) {
  RawOdometry out;
  const std::vector<const hw::LaserRecord*> keyframes = Keyframes(log, max_scans);
  if (keyframes.empty()) return out;
  const hw::LaserKind kind = keyframes.front()->kind;
  const size_t n = keyframes.size();
  out.chained.push_back(core::Pose2());
  // Walk the records in file order; between keyframe k (seen) and k+1 (not yet) keep the first
  // and the last ODOM line.
  size_t seen = 0;
  std::optional<core::Pose2> first;
  std::optional<core::Pose2> last;
  int lines_since_keyframe = 0;
  for (const hw::CarmenRecord& record : log.records) {
    if (const hw::OdometryRecord* odom = std::get_if<hw::OdometryRecord>(&record)) {
      if (seen == 0) continue;  // before the first keyframe
      if (!first.has_value()) first = odom->pose;
      last = odom->pose;
      ++lines_since_keyframe;
      continue;
    }
    const hw::LaserRecord* laser = std::get_if<hw::LaserRecord>(&record);
    if (laser == nullptr || laser->kind != kind) continue;
    if (seen > 0) {
      const bool has = first.has_value();
      const core::Pose2 increment = has ? core::Pose2::Between(*first, *last) : core::Pose2();
      out.increments.push_back(increment);
      out.has_odometry.push_back(has);
      out.chained.push_back(out.chained.back() * increment);
      out.odometry_lines += lines_since_keyframe;
    }
    ++seen;
    if (seen == n) break;
    first.reset();
    last.reset();
    lines_since_keyframe = 0;
  }
  return out;
}

hw::CarmenLog WithRawOdometry(const hw::CarmenLog& log) {
  const RawOdometry raw = ChainRawOdometry(log);
  hw::CarmenLog out;
  size_t k = 0;
  for (const hw::CarmenRecord& record : log.records) {
    const auto* laser = std::get_if<hw::LaserRecord>(&record);
    if (laser == nullptr) continue;
    hw::LaserRecord moved = *laser;
    if (k < raw.chained.size()) moved.odom_pose = raw.chained[k];
    ++k;
    out.records.push_back(moved);
  }
  return out;
}

PairError DisplacementError(const core::Pose2& d_ref, const core::Pose2& d_est) {
  const core::Pose2 e = d_ref.inverse() * d_est;
  return PairError{.translation_m = e.translation().norm(), .rotation_rad = std::abs(e.phi())};
}

double Accuracy::LoosePercent() const { return Percent(within_loose, pairs); }
double Accuracy::TightPercent() const { return Percent(within_tight, pairs); }

ReferenceAudit AuditReference(const core::PointIndex& test, const core::PointIndex& ref,
                              const core::Pose2& d_ref, const core::Pose2& d_other,
                              const core::VerificationOptions& verification) {
  ReferenceAudit audit;
  if (test.empty() || ref.empty()) return audit;
  auto accepted = [&](const core::PointMatchResult& r) {
    return r.InlierFraction() >= verification.min_inlier_fraction &&
           r.ViolationFraction() <= verification.max_violation_fraction &&
           r.forward.inliers + r.backward.inliers >= verification.min_inliers;
  };
  audit.at_reference = core::Verify(test, ref, d_ref, verification.points);
  audit.refined = core::RefineAndVerify(test, ref, d_ref, verification.points);
  auto far = [&](const core::PointMatchResult& r) {
    return !Within(DisplacementError(d_ref, r.T_ref_test), kLooseToleranceM, kLooseToleranceRad);
  };
  if (accepted(audit.at_reference)) return audit;
  if (accepted(audit.refined)) {
    // The refinement walked from the reference to a fit: a contradiction when it is far.
    audit.contradicted = far(audit.refined);
    return audit;
  }
  audit.other = core::RefineAndVerify(test, ref, d_other, verification.points);
  audit.contradicted = accepted(audit.other) && far(audit.other);
  return audit;
}

PairsScore ScorePairs(const std::vector<core::Pose2>& reference,
                      const std::vector<ScanEstimate>& estimates,
                      const std::vector<bool>& contradicted) {
  ABSL_RAW_CHECK(reference.size() == estimates.size(), "one estimate per reference pose");
  ABSL_RAW_CHECK(contradicted.empty() || contradicted.size() + 1 == reference.size(),
                 "one contradiction flag per pair");
  PairsScore score;
  AccuracyBuilder accuracy;
  AccuracyBuilder uncontradicted;
  for (size_t k = 0; k + 1 < estimates.size(); ++k) {
    const ScanEstimate& a = estimates[k];
    const ScanEstimate& b = estimates[k + 1];
    PairRow& row = score.rows.emplace_back();
    row.k = static_cast<int>(k);
    row.status = b.status;
    row.ambiguous = b.ambiguous;
    row.reference = core::Pose2::Between(reference[k], reference[k + 1]);
    row.reference_contradicted = !contradicted.empty() && contradicted[k];
    if (row.reference_contradicted) ++score.reference_contradicted;
    if (a.status == core::PoseStatus::kLost || b.status == core::PoseStatus::kLost ||
        a.frame == core::kNoFrame || b.frame == core::kNoFrame) {
      ++score.lost_pairs;
      accuracy.AddFailure();
      if (!row.reference_contradicted) uncontradicted.AddFailure();
      continue;
    }
    if (a.frame != b.frame) {
      ++score.frame_change_pairs;
      accuracy.AddFailure();
      if (!row.reference_contradicted) uncontradicted.AddFailure();
      continue;
    }
    row.scored = true;
    row.estimate = core::Pose2::Between(a.pose, b.pose);
    const PairError e = DisplacementError(row.reference, row.estimate);
    row.error = e;
    accuracy.Add(e);
    if (!row.reference_contradicted) uncontradicted.Add(e);
    if (b.status == core::PoseStatus::kComplete && !b.ambiguous &&
        (e.translation_m > kConfidentWrongM || e.rotation_rad > kConfidentWrongRad)) {
      ++score.confident_wrong;
    }
  }
  score.accuracy = accuracy.Build();
  score.uncontradicted = uncontradicted.Build();
  return score;
}

Accuracy ScoreIncrements(const std::vector<core::Pose2>& reference,
                         const std::vector<core::Pose2>& increments) {
  ABSL_RAW_CHECK(increments.size() == (reference.empty() ? 0 : reference.size() - 1),
                 "one increment per pair of reference poses");
  AccuracyBuilder accuracy;
  for (size_t k = 0; k < increments.size(); ++k) {
    accuracy.Add(
        DisplacementError(core::Pose2::Between(reference[k], reference[k + 1]), increments[k]));
  }
  return accuracy.Build();
}

absl::StatusOr<core::PoseEstimate> ProcessKeyframe(core::Engine& engine,
                                                   const hw::LaserRecord& keyframe, size_t k,
                                                   const std::optional<core::Pose2>& odometry,
                                                   core::SegmentScan& segments) {
  absl::StatusOr<core::SegmentScan> extracted =
      core::ExtractSegments(keyframe.scan, core::SegmentExtractorOptions{});
  if (!extracted.ok()) return extracted.status();
  segments = *std::move(extracted);
  absl::StatusOr<core::PoseEstimate> estimate = engine.Process(segments, keyframe.scan, odometry);
  if (!estimate.ok()) {
    return absl::Status(estimate.status().code(),
                        absl::StrCat("scan ", k, ": ", estimate.status().message()));
  }
  return estimate;
}

absl::StatusOr<PairsReport> EvaluatePairs(const hw::CarmenLog& log, const PairsOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  const std::vector<const hw::LaserRecord*> keyframes = Keyframes(log, options.max_scans);
  if (keyframes.empty()) {
    return absl::InvalidArgumentError("the log has no laser records (FLASER, ROBOTLASER1, ...)");
  }
  PairsReport report;
  report.options = options;
  report.scans = static_cast<int>(keyframes.size());
  report.pairs = report.scans - 1;

  std::vector<core::Pose2> reference;
  reference.reserve(keyframes.size());
  for (const hw::LaserRecord* laser : keyframes) reference.push_back(laser->laser_pose);

  const RawOdometry raw = ChainRawOdometry(log, options.max_scans);
  ABSL_RAW_CHECK(raw.chained.size() == keyframes.size(), "one chained pose per keyframe");
  report.odometry_lines = raw.odometry_lines;
  report.has_odometry = raw.odometry_lines > 0;
  report.pairs_without_odometry =
      static_cast<int>(std::count(raw.has_odometry.begin(), raw.has_odometry.end(), false));
  report.odometry_alone = ScoreIncrements(reference, raw.increments);
  report.odometry_increments = raw.increments;

  core::EngineOptions engine_options =
      core::EngineOptionsForSensor(keyframes.front()->scan.sensor(), options.mode);
  engine_options.use_odometry = options.odometry != OdometrySource::kZero;
  absl::StatusOr<core::Engine> engine = core::Engine::Create(engine_options);
  if (!engine.ok()) return engine.status();

  std::vector<ScanEstimate> estimates;
  estimates.reserve(keyframes.size());
  std::vector<bool> contradicted;
  contradicted.reserve(keyframes.size());
  core::PointIndex previous_points;
  double audit_s = 0.0;
  const auto start = std::chrono::steady_clock::now();
  for (size_t k = 0; k < keyframes.size(); ++k) {
    std::optional<core::Pose2> odometry;
    switch (options.odometry) {
      case OdometrySource::kZero:
        break;
      case OdometrySource::kRaw:
        odometry = raw.chained[k];
        break;
      case OdometrySource::kReference:
        odometry = reference[k];
        break;
    }
    core::SegmentScan segments;
    absl::StatusOr<core::PoseEstimate> estimate =
        ProcessKeyframe(*engine, *keyframes[k], k, odometry, segments);
    if (!estimate.ok()) return estimate.status();
    const int status = static_cast<int>(estimate->status);
    if (status >= 0 && status < kNumPoseStatuses) ++report.status_counts[status];
    if (estimate->ambiguous) ++report.ambiguous_flags;
    estimates.push_back(ScanEstimate{.status = estimate->status,
                                     .frame = estimate->frame,
                                     .pose = estimate->pose,
                                     .ambiguous = estimate->ambiguous});
    {
      // The reference audit against the engine's estimate, outside the engine's timing.
      const auto audit_start = std::chrono::steady_clock::now();
      core::PointIndex points(segments.points, engine_options.verification.points);
      if (k > 0) {
        const ScanEstimate& a = estimates[k - 1];
        const ScanEstimate& b = estimates[k];
        const bool has_estimate = a.status != core::PoseStatus::kLost &&
                                  b.status != core::PoseStatus::kLost && a.frame == b.frame &&
                                  a.frame != core::kNoFrame;
        contradicted.push_back(
            has_estimate &&
            AuditReference(points, previous_points,
                           core::Pose2::Between(reference[k - 1], reference[k]),
                           core::Pose2::Between(a.pose, b.pose), engine_options.verification)
                .contradicted);
      }
      previous_points = std::move(points);
      audit_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - audit_start)
                     .count();
    }
  }
  report.wall_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() - audit_s;
  report.scans_per_s = report.wall_time_s > 0.0 ? report.scans / report.wall_time_s : 0.0;
  report.engine = ScorePairs(reference, estimates, contradicted);
  return report;
}

std::string FormatPairsReport(const PairsReport& report, std::string_view log_name) {
  std::string out = absl::StrFormat("panoloc-eval pairs %s\n", std::string(log_name));
  absl::StrAppendFormat(&out, "  mode %s, odometry %s: %d scans, %d pairs\n",
                        EvalModeName(report.options.mode),
                        OdometrySourceName(report.options.odometry), report.scans, report.pairs);
  out += "                   10cm/3deg  5cm/2deg    median     median  scored\n";
  absl::StrAppend(&out, AccuracyRow("engine", report.engine.accuracy), "\n");
  if (report.has_odometry) {
    absl::StrAppend(&out, AccuracyRow("odometry alone", report.odometry_alone), "\n");
    absl::StrAppendFormat(&out, "  (%d ODOM lines; %d pairs without any: identity increments)\n",
                          report.odometry_lines, report.pairs_without_odometry);
  } else {
    out += "  odometry alone: none (no ODOM lines between the scans)\n";
  }
  out += "  statuses:";
  for (int s = 0; s < kNumPoseStatuses; ++s) {
    absl::StrAppendFormat(&out, " %s %d%s", core::PoseStatusName(static_cast<core::PoseStatus>(s)),
                          report.status_counts[s], s + 1 < kNumPoseStatuses ? "," : "");
  }
  absl::StrAppendFormat(&out, "; ambiguous flag %d\n", report.ambiguous_flags);
  absl::StrAppendFormat(&out, "  unscored pairs: %d with a LOST scan, %d across a frame change\n",
                        report.engine.lost_pairs, report.engine.frame_change_pairs);
  absl::StrAppendFormat(
      &out, "  confident-wrong pairs: %d (COMPLETE, not ambiguous, > 30 cm or > 5 deg)\n",
      report.engine.confident_wrong);
  absl::StrAppendFormat(
      &out,
      "  reference contradicted by the laser: %d pairs; engine on the other %d: %.1f %% "
      "(%.1f %%)\n",
      report.engine.reference_contradicted, report.engine.uncontradicted.pairs,
      report.engine.uncontradicted.LoosePercent(), report.engine.uncontradicted.TightPercent());
  absl::StrAppendFormat(&out, "  time %.2f s, %.1f scans/s\n", report.wall_time_s,
                        report.scans_per_s);
  return out;
}

std::string FormatPairsReportJson(const PairsReport& report, std::string_view log_name) {
  std::string out = absl::StrFormat(
      "{\"log\": \"%s\", \"mode\": \"%s\", \"odometry\": \"%s\", \"scans\": %d, \"pairs\": %d, ",
      JsonEscape(log_name), EvalModeName(report.options.mode),
      OdometrySourceName(report.options.odometry), report.scans, report.pairs);
  absl::StrAppend(&out, AccuracyJson(report.engine.accuracy, "engine"), ", ");
  absl::StrAppendFormat(
      &out, "\"lost_pairs\": %d, \"frame_change_pairs\": %d, \"confident_wrong\": %d, ",
      report.engine.lost_pairs, report.engine.frame_change_pairs, report.engine.confident_wrong);
  absl::StrAppendFormat(&out, "\"reference_contradicted\": %d, ",
                        report.engine.reference_contradicted);
  absl::StrAppend(&out, AccuracyJson(report.engine.uncontradicted, "uncontradicted"), ", ");
  for (int s = 0; s < kNumPoseStatuses; ++s) {
    absl::StrAppendFormat(&out, "\"%s\": %d, ",
                          core::PoseStatusName(static_cast<core::PoseStatus>(s)),
                          report.status_counts[s]);
  }
  absl::StrAppendFormat(&out, "\"ambiguous_flags\": %d, ", report.ambiguous_flags);
  absl::StrAppendFormat(&out,
                        "\"has_odometry\": %s, \"odometry_lines\": %d, "
                        "\"pairs_without_odometry\": %d, ",
                        report.has_odometry ? "true" : "false", report.odometry_lines,
                        report.pairs_without_odometry);
  absl::StrAppend(&out, AccuracyJson(report.odometry_alone, "odometry"), ", ");
  absl::StrAppendFormat(&out, "\"wall_time_s\": %.3f, \"scans_per_s\": %.2f}", report.wall_time_s,
                        report.scans_per_s);
  return out;
}

std::string FormatPairsTable(const PairsReport& report) {
  std::string out =
      "k\tstatus\tambiguous\tscored\terror_m\terror_deg\tref_x\tref_y\tref_phi_deg\t"
      "est_x\test_y\test_phi_deg\todom_x\todom_y\todom_phi_deg\treference_contradicted\n";
  for (const PairRow& row : report.engine.rows) {
    absl::StrAppendFormat(&out, "%d\t%s\t%d\t%d\t%.4f\t%.3f\t%.4f\t%.4f\t%.3f\t", row.k,
                          core::PoseStatusName(row.status), row.ambiguous ? 1 : 0,
                          row.scored ? 1 : 0, row.error.translation_m,
                          row.error.rotation_rad * kRadToDeg, row.reference.x(), row.reference.y(),
                          row.reference.phi() * kRadToDeg);
    if (row.scored) {
      absl::StrAppendFormat(&out, "%.4f\t%.4f\t%.3f\t", row.estimate.x(), row.estimate.y(),
                            row.estimate.phi() * kRadToDeg);
    } else {
      out += "\t\t\t";
    }
    const size_t k = static_cast<size_t>(row.k);
    if (report.has_odometry && k < report.odometry_increments.size()) {
      const core::Pose2& d = report.odometry_increments[k];
      absl::StrAppendFormat(&out, "%.4f\t%.4f\t%.3f\t", d.x(), d.y(), d.phi() * kRadToDeg);
    } else {
      out += "\t\t\t";
    }
    absl::StrAppend(&out, row.reference_contradicted ? 1 : 0, "\n");
  }
  return out;
}

}  // namespace panoloc::tools

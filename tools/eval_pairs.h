#ifndef PANOLOC_TOOLS_EVAL_PAIRS_H_
#define PANOLOC_TOOLS_EVAL_PAIRS_H_

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/graph_map.h"
#include "core/point_matcher.h"
#include "core/pose2.h"
#include "core/verified_match.h"
#include "hw/carmen_log.h"

// Evaluation of the engine on a recorded log by consecutive pairs of keyframes (panoloc-eval
// pairs): every laser scan of a CARMEN log is one keyframe (the Radish "corrected" logs are
// already thinned to keyframes), its logged laser pose is the reference, and the displacement the
// engine estimates between two consecutive keyframes is compared with the reference's. The
// reference is never given to the engine except as odometry with OdometrySource::kReference.
// The README of the Radish logs (radish/README.md in the shared data directory) describes the
// logs and why consecutive pairs are scored rather than absolute poses.

namespace panoloc::tools {

// What the engine gets as odometry, per scan.
enum class OdometrySource : int {
  kZero = 0,       // none: EngineOptions::use_odometry = false, no odometry pose
  kRaw = 1,        // the chained raw odometry increments (ChainRawOdometry)
  kReference = 2,  // the reference pose itself: an upper bound, not an evaluation
};

// "zero", "raw", "reference".
const char* OdometrySourceName(OdometrySource source);
// InvalidArgument naming --odometry for anything else.
absl::StatusOr<OdometrySource> ParseOdometrySource(std::string_view name);

// "chained", "best-match", "mapping" (localize-only needs a stored map and is not offered).
const char* EvalModeName(core::EngineMode mode);
// InvalidArgument naming --mode for anything else.
absl::StatusOr<core::EngineMode> ParseEvalMode(std::string_view name);

struct PairsOptions {
  OdometrySource odometry = OdometrySource::kZero;
  // kChained, kBestMatch or kMapping.
  core::EngineMode mode = core::EngineMode::kChained;
  // Only the first this many laser scans of the log are evaluated, >= 0; 0 = all of them.
  int max_scans = 0;
};

// InvalidArgument for a negative max_scans or the kLocalizeOnly mode.
absl::Status Validate(const PairsOptions& options);

// The keyframes of a log: the laser records of the kind of its first laser record (FLASER in the
// Radish logs; other kinds, such as a rear laser, are ignored), in file order, at most
// `max_scans` of them (0 = all).
std::vector<const hw::LaserRecord*> Keyframes(const hw::CarmenLog& log, int max_scans = 0);

// The raw odometry between keyframes, as the data README prescribes. In the Radish corrected
// logs the first ODOM line after keyframe k re-anchors the odometry at k's corrected pose and the
// following ODOM lines integrate the raw wheel odometry from there, so the increment from k to
// k+1 is (the first ODOM line after k)^-1 * (the last ODOM line before k+1), in file order (the
// timestamps of several logs are truncated or zero). With no ODOM line between the two keyframes
// the increment is the identity (has_odometry false). ODOM lines before the first keyframe and
// after the last one are not used; laser lines of other kinds do not separate keyframes.
struct RawOdometry {
  // increments[k]: from keyframe k to k+1; size keyframes - 1 (0 for fewer than 2 keyframes).
  std::vector<core::Pose2> increments;
  // has_odometry[k]: at least one ODOM line lies between keyframes k and k+1.
  std::vector<bool> has_odometry;
  // chained[k]: the increments composed from the identity at keyframe 0; size keyframes.
  std::vector<core::Pose2> chained;
  // ODOM lines between the first and the last keyframe.
  int odometry_lines = 0;
};

RawOdometry ChainRawOdometry(const hw::CarmenLog& log, int max_scans = 0);

// The log's laser records alone, each with the chained raw odometry (ChainRawOdometry) in its
// odometry field: a corrected log's FLASER odometry is the corrected pose (the reference), so a
// job given this log sees the wheels' odometry as panoloc-eval's --odometry raw does.
hw::CarmenLog WithRawOdometry(const hw::CarmenLog& log);

// Scoring tolerances (data README: the reference is good to a few centimetres).
inline constexpr double kLooseToleranceM = 0.10;
inline constexpr double kLooseToleranceRad = 3.0 * 3.141592653589793 / 180.0;
inline constexpr double kTightToleranceM = 0.05;
inline constexpr double kTightToleranceRad = 2.0 * 3.141592653589793 / 180.0;
// A pair whose later scan is COMPLETE and not flagged ambiguous, with an error beyond either of
// these, is "confident-wrong": the engine claims a complete localization that is wrong.
inline constexpr double kConfidentWrongM = 0.30;
inline constexpr double kConfidentWrongRad = 5.0 * 3.141592653589793 / 180.0;

// The error of an estimated displacement: E = D_ref^-1 * D_est, its translation |t(E)| (metres)
// and rotation |phi(E)| (radians, in [0, pi]).
struct PairError {
  double translation_m = 0.0;
  double rotation_rad = 0.0;
};
PairError DisplacementError(const core::Pose2& d_ref, const core::Pose2& d_est);

// Success rates over `pairs` consecutive pairs, of which `scored` had an estimated displacement;
// the others count as failures.
struct Accuracy {
  int pairs = 0;
  int scored = 0;
  int within_loose = 0;  // scored and within kLooseTolerance{M,Rad} (10 cm and 3 degrees)
  int within_tight = 0;  // scored and within kTightTolerance{M,Rad} (5 cm and 2 degrees)
  // Medians over the scored pairs; 0 when none was scored.
  double median_translation_m = 0.0;
  double median_rotation_rad = 0.0;

  // Percentages of all pairs, in [0, 100]; 0 without pairs.
  double LoosePercent() const;
  double TightPercent() const;
};

// One scan's estimate, as far as scoring needs it.
struct ScanEstimate {
  core::PoseStatus status = core::PoseStatus::kLost;
  core::FrameId frame = core::kNoFrame;
  core::Pose2 pose;
  bool ambiguous = false;
};

// The scoring of per-scan estimates against per-scan reference poses (same length).
// One consecutive pair as scored, for the per-pair table (FormatPairsTable).
struct PairRow {
  int k = 0;  // the pair (k, k+1)
  core::PoseStatus status = core::PoseStatus::kLost;  // of scan k+1
  bool ambiguous = false;                              // of scan k+1
  bool scored = false;  // false: a LOST scan or a frame change (the error fields are then 0)
  PairError error;
  core::Pose2 reference;  // D_ref = R_k^-1 R_{k+1}
  core::Pose2 estimate;   // D_est = X_k^-1 X_{k+1} (identity when not scored)
  // The laser contradicts the reference here (AuditReference); the pair is scored all the same.
  bool reference_contradicted = false;
};

struct PairsScore {
  Accuracy accuracy;
  // Every pair in order, pairs = rows.size().
  std::vector<PairRow> rows;
  // Pairs not scored: with a LOST scan (or one without a frame), or across a change of frame.
  int lost_pairs = 0;
  int frame_change_pairs = 0;
  // Scored pairs whose later scan is COMPLETE and not ambiguous with an error beyond
  // kConfidentWrong{M,Rad}.
  int confident_wrong = 0;
  // Pairs whose reference the laser contradicts (PairRow::reference_contradicted), and the
  // engine's success within kLooseTolerance on all the other pairs.
  int reference_contradicted = 0;
  Accuracy uncontradicted;
};

// Whether the laser data of a pair contradicts its reference displacement: the two scans do
// not fit at D_ref by the engine's own acceptance thresholds (inlier and violation fractions and
// inlier count as in core::VerificationOptions, core::Verify), and they do fit at a displacement
// beyond kLooseTolerance{M,Rad} of D_ref: the one the point-level refinement reaches from D_ref
// (core::RefineAndVerify, which would absorb the few centimetres the reference is good to) or,
// when that one does not fit, `d_other` refined (the engine's estimate). A pair the laser cannot tell (a corridor along its axis, a
// scan with few points) contradicts nothing. This separates errors of the reference (scans
// stamped with the pose of another instant in fast turns, jitter along corridors) from the
// engine's; the pairs are still scored against the reference.
struct ReferenceAudit {
  bool contradicted = false;
  core::PointMatchResult at_reference;  // the evidence of D_ref itself
  core::PointMatchResult refined;       // refined from D_ref
  core::PointMatchResult other;         // refined from d_other
};
ReferenceAudit AuditReference(const core::PointIndex& test, const core::PointIndex& ref,
                              const core::Pose2& d_ref, const core::Pose2& d_other,
                              const core::VerificationOptions& verification);

// Pair (k, k+1) is scored when neither scan is kLost and both are in the same frame (not
// kNoFrame): D_est = X_k^-1 X_{k+1} against D_ref = R_k^-1 R_{k+1}. `reference` and `estimates`
// must have the same size (a CHECK). `contradicted`, when not empty, has one flag per pair
// (reference.size() - 1, a CHECK): the pairs whose reference the laser contradicts.
PairsScore ScorePairs(const std::vector<core::Pose2>& reference,
                      const std::vector<ScanEstimate>& estimates,
                      const std::vector<bool>& contradicted = {});

// The odometry alone: every pair is scored, increments[k] against R_k^-1 R_{k+1};
// `increments` must have reference.size() - 1 elements (a CHECK; none for fewer than 2 poses).
Accuracy ScoreIncrements(const std::vector<core::Pose2>& reference,
                         const std::vector<core::Pose2>& increments);

inline constexpr int kNumPoseStatuses = 5;  // kComplete .. kAmbiguous

struct PairsReport {
  PairsOptions options;
  int scans = 0;
  int pairs = 0;  // scans - 1
  PairsScore engine;
  // Scans per PoseStatus, indexed by its value; and scans with PoseEstimate::ambiguous set.
  std::array<int, kNumPoseStatuses> status_counts{};
  int ambiguous_flags = 0;
  // The odometry alone (ChainRawOdometry's increments against the reference), whatever
  // options.odometry is; meaningful only when has_odometry.
  bool has_odometry = false;  // some ODOM line lies between the evaluated keyframes
  int odometry_lines = 0;
  int pairs_without_odometry = 0;  // pairs with no ODOM line between them (identity increment)
  Accuracy odometry_alone;
  std::vector<core::Pose2> odometry_increments;  // per pair, as ChainRawOdometry gives them
  // Wall time of extraction and engine over all scans, seconds; informational only.
  double wall_time_s = 0.0;
  double scans_per_s = 0.0;
};

// One keyframe through the engine: segments by core::ExtractSegments with default options (into
// `segments`), then Engine::Process with the scan and `odometry`; an error names the scan `k`.
absl::StatusOr<core::PoseEstimate> ProcessKeyframe(core::Engine& engine,
                                                   const hw::LaserRecord& keyframe, size_t k,
                                                   const std::optional<core::Pose2>& odometry,
                                                   core::SegmentScan& segments);

// Runs the engine over the keyframes of `log` (segments by core::ExtractSegments with default
// options, engine options by core::EngineOptionsForSensor for the first scan's sensor and
// options.mode, odometry as options.odometry) and scores consecutive pairs. InvalidArgument for
// invalid options or a log without laser records; an engine error is passed on.
absl::StatusOr<PairsReport> EvaluatePairs(const hw::CarmenLog& log, const PairsOptions& options);

// `s` as the contents of a JSON string: quotes, backslashes and control characters escaped.
std::string JsonEscape(std::string_view s);

// A readable multi-line summary (each line ending in '\n'); `log_name` heads it.
std::string FormatPairsReport(const PairsReport& report, std::string_view log_name);
// One JSON object on one line (no trailing newline) with flat keys; `log_name` is its "log".
std::string FormatPairsReportJson(const PairsReport& report, std::string_view log_name);
// The per-pair table (--pairs_out): a header line, then one tab-separated line per pair: k,
// status and ambiguous flag of scan k+1, scored (0/1), translation error (m), rotation error (deg),
// reference and estimated displacement (x y m, phi deg), and the odometry-alone displacement when
// the log has odometry (else empty fields). Every line ends in '\n'.
std::string FormatPairsTable(const PairsReport& report);

}  // namespace panoloc::tools

#endif  // PANOLOC_TOOLS_EVAL_PAIRS_H_

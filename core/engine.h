#ifndef PANOLOC_CORE_ENGINE_H_
#define PANOLOC_CORE_ENGINE_H_

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/dp_matcher.h"
#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/place_signature.h"
#include "core/pose2.h"
#include "core/relative_localization.h"
#include "core/point_matcher.h"
#include "core/verified_match.h"

namespace panoloc::core {

// The localization engine of chapters 6.3-7, fed one segment scan at a time.
//
//   kChained:      localize against the previous scan and concatenate (6.28)-(6.30).
//   kBestMatch:    every completely localized scan is recorded; the current scan is localized
//                  against the best matching of at most T recorded scans (7.2.1), the T nearest
//                  to the current estimate when it is known, else the T most recent.
//   kMapping:      exploration (6.4.2): a recognized place gives an edge and localization to its
//                  node; an unrecognized one a new initial node and frame; new nodes where the
//                  scene has changed (no node shares enough of it) or the nearest node is far,
//                  so the refinement varies: dense at doorways, sparse in halls. After a
//                  stretch of partial localization (corridor, 7.4) complete localization is
//                  re-established in a new frame, linked by a topological edge.
//   kLocalizeOnly: against the given map, which is never changed; when lost, the next scan is
//                  relocalized globally against every node.
// In the map-based modes a scan that neither a reference nor the tracker places is bridged by the
// odometry when it is given (kPredicted, in the same frame, while the pose's sigma stays within
// max_frame_sigma_m), instead of losing the pose or opening a frame. An edge of kMapping into
// another frame records the displacement measured on the way, by the laser or the odometry
// (EdgeAttributes::measured; never the motion model's guess), which relates the frames for the
// pose graph (core/loop_closure.h).
//
// Thread-compatible: one thread feeds scans; map() must not be read concurrently with Process.

// On-disk/wire values: never renumber.
enum class EngineMode : int { kChained = 0, kBestMatch = 1, kMapping = 2, kLocalizeOnly = 3 };

// kComplete / kPartial: localized by the laser (6.2.2). kLost: no usable estimate. kPredicted:
// the laser gave no match this scan; the pose is the last one moved by the odometry (or the
// engine's motion model), with a covariance grown by its error model. kAmbiguous: several
// hypotheses remain plausible (thesis ch. 8); the pose is the best track's, the others are in
// PoseEstimate::alternatives, until one dominates.
enum class PoseStatus : int { kComplete = 0, kPartial = 1, kLost = 2, kPredicted = 3, kAmbiguous = 4 };

// "COMPLETE", "PARTIAL", "LOST", "PREDICTED", "AMBIGUOUS".
const char* PoseStatusName(PoseStatus status);

struct EngineOptions {
  EngineMode mode = EngineMode::kBestMatch;
  MatcherOptions matcher;
  // T of 7.2.1: at most this many references per scan, >= 1; the thesis uses 10 to 20.
  int max_references = 15;
  // A reference is recognized when its normalised similarity Q / min(m, n) (the mean q over the
  // segments the smaller scan could pair, in [0, 1]) is at least this, in (0, 1].
  double min_similarity = 0.4;
  // kMapping, variable refinement (6.4.2, figure 6.5: dense where the scene changes quickly with
  // the distance travelled, a doorway; sparse in a large room). A new node is added where the
  // scene has changed: when no node of the frame shares at least this fraction of it with the
  // current scan, i.e. for every complete match the smaller of the fractions of the segment
  // length of the current scan and of the node's scan that P_opt (5.6) pairs is below this.
  // New walls coming into view lower the first, walls of the node no longer seen the second. In
  // [0, 1]; 0 turns it off. Measured in the simulated elevator hall (tests/core/
  // engine_scenario_test.cc): above 0.8 for all 40 scans standing at one spot, mostly above
  // 0.85 for 1 to 1.5 m of driving in the open hall, but below 0.8 within 0.3 to 1 m while
  // passing the doorway, where the view changes from the hall to the small room.
  double new_node_shared_fraction = 0.8;
  // ... or when the normalised similarity of the chosen match falls below this, in [0, 1]; 0
  // turns it off (the default: the similarity level of correct matches differs between scenes
  // and scans rather than with the distance travelled, 0.5 to 0.75 in the elevator hall even
  // between scans from one spot, so that an absolute threshold fires everywhere or nowhere) ...
  double new_node_similarity = 0.0;
  // ... or when the nearest node of the frame is farther than this, metres, > 0 (the spacing in
  // open halls, where the scene changes slowly).
  double new_node_distance_m = 3.0;
  // kMapping: a completely localized pose whose translational standard deviation (largest
  // eigenvalue of C_xy) exceeds this has lost the frame's catchment area (7.4): a new frame is
  // started, metres, > 0.
  double max_frame_sigma_m = 0.5;
  // kMapping: after complete localization was lost (partial or lost scans, the corridor of 7.4)
  // a complete match counts as recognizing a mapped place only when its normalised similarity
  // is at least this (6.4.2, case 1: "a satisfying similarity measure"); otherwise the
  // catchment area of the frame has been left and a new frame is started (case 2), in (0, 1].
  double recognition_similarity = 0.7;
  // kMapping: before a new frame is started (a place not recognized among the references of the
  // current frame, or its catchment area left), the scan is matched against the nodes of the
  // other frames (and, for an unrecognized place, the rest of the current one). A complete,
  // unambiguous match with a normalised similarity of at least this is a place already in the
  // map (6.4.2, case 1): the engine localizes to that node and continues in its frame instead of
  // opening a new one, so a building revisited after a corridor does not fragment into ever more
  // coordinate systems, in (0, 1]. 1 turns this off. The same search is made when a node is
  // due in the current frame, so that a frame opened after a corridor that leads back into
  // mapped rooms is left for the one that maps them.
  double rejoin_similarity = 0.7;
  // ... of those nodes at most this many, the best by their place signature (core/
  // place_signature.h, as RelocalizationOptions::max_candidates), are matched, so that the
  // search costs the same in a map of any size, >= 0; 0 matches every node.
  int rejoin_candidates = 50;
  // Scans with fewer segments are not made into nodes, >= 2.
  int min_segments_for_node = 3;
  // Errors common to all points of one scan, which the segment statistics of (6.4)-(6.18)
  // cannot see; each displacement between two scans gets the covariance these cause in both
  // scans on top of its own. The angles of a panoramic scan (3.1, 3.2.5): its first sample falls
  // anywhere within one angular step after the index pulse, and the free-running sampling clock
  // stretches the revolution by up to a step. The offset of the first sample and that of the
  // last one are independent and uniform over a step: their mean rotates the scan (standard
  // deviation step / sqrt(24)), their difference warps it linearly over the turn (step /
  // sqrt(6)), which moves walls tangentially and so shifts the pose. This is the unit of both
  // in angular steps (SensorInfo::angular_resolution_rad), >= 0; 1 / sqrt(12) per offset.
  double scan_angle_offset_sigma_steps = 0.28867513459481287;  // 1 / sqrt(12)
  // The rotation of scans whose resolution is unknown, radians, >= 0.
  double scan_heading_sigma_rad = 5.235987755982989e-4;  // 0.03 degrees
  // The range drift of the laser diode, common to all samples of a scan (3.2.2: 0.25 mm after
  // 1 s, 0.5 mm after 20 s of operation), metres, >= 0. A common range offset moves every
  // segment along its normal; where the walls do not balance each other (the window front of
  // the laboratory) it shifts the pose.
  double scan_range_drift_sigma_m = 0.0005;
  // Hypotheses at the same place as the best one (not distinct by the matcher's thresholds) whose
  // Q is at least this fraction of the best Q match equally well within noise; of these the one
  // with the smallest covariance, i.e. the shortest concatenation chain, is taken (7.2.2: on
  // returning to the zero position the chain has length 1), in (0, 1]. 1 takes the best Q.
  double equal_match_ratio = 0.9;
  // How many alternatives (besides the chosen one) are reported, >= 0.
  int num_alternatives = 3;
  // Keep the raw scan (if given) in new nodes.
  bool keep_raw_scans = false;
  // Without odometry, ambiguities are resolved by nearness to the last pose (5.1.2): the
  // near-equal hypothesis with the smallest Mahalanobis distance to it, under its covariance
  // plus an unknown motion since the last scan of this standard deviation, metres (> 0) and
  // radians (> 0).
  double motion_sigma_m = 1.0;
  double motion_sigma_rad = 0.5235987755982988;  // 30 degrees
  // Plausibility gate (5.1.2) on the squared Mahalanobis distance of a hypothesis from the last
  // pose under the covariance of motion_sigma_m / motion_sigma_rad above (or from the odometry's
  // prediction): while an estimate is at hand, hypotheses beyond it are dropped as implausible
  // jumps; when none is left the scan counts as unrecognized. >= 0; 0 turns the gate off (the
  // default: the panoramic PLRF scans of chapter 7 are not aliased). For scanners with a narrow
  // field of view in rectilinear buildings, where a 90 degree twin can outscore the truth, e.g.
  // 11.34 (the 99 % quantile of chi^2 with 3 degrees of freedom) with motion sigmas that bound
  // the motion between scans.
  double motion_gate_chi2 = 0.0;
  // Odometry as an optional prior (5.1.2). Off by default: the laser is the only input, as in
  // chapter 7. When on, the odometry pose given to Process predicts the current pose from the
  // last one; the prediction chooses the references and resolves ambiguities among near-equal
  // hypotheses (the one nearest to it in the Mahalanobis sense wins). It never replaces a laser
  // localization, and a scan without odometry is processed as if it were off.
  bool use_odometry = false;
  // Odometry error model of that prediction: translational standard deviation as a fraction of
  // the distance driven (>= 0) plus odometry_min_sigma_m (metres, > 0) ...
  double odometry_translation_error = 0.1;
  double odometry_min_sigma_m = 0.02;
  // ... and rotational standard deviation as a fraction of the angle turned (>= 0), plus this
  // per metre driven (rad / m, >= 0), plus odometry_min_sigma_rad (radians, > 0). MARVIN's
  // odometry is off by about 10 degrees after 26 m (7.8, 7.12).
  double odometry_rotation_error = 0.1;
  double odometry_rotation_error_rad_per_m = 0.02;
  double odometry_min_sigma_rad = 0.017453292519943295;  // 1 degree
  // Odometry gate: a laser hypothesis farther than this squared Mahalanobis distance from the
  // odometry's prediction (under the error model above) is dropped, unless no hypothesis inside
  // it is verified and one outside it is, unambiguously (wheel slip), >= 0; 0 turns it off.
  // 11.34: 99 % of chi^2(3).
  double odometry_gate_chi2 = 11.344866730144373;
  // ... the gate of that exception, >= 0 (not above odometry_gate_chi2: no exception): a slip
  // moves the wheels' estimate of the translation, it does not turn a scan round. 100 (10
  // sigma) admits a metre of slip on a metre's step and keeps out the 180 degree twins of a
  // corridor (on the Infinite Corridor log, ungated, 8 of the 1940 pairs took a twin against
  // good odometry).
  double odometry_slip_chi2 = 100.0;
  // Point-level verification (core/verified_match.h): every hypothesis of the DP, and the
  // prediction of the motion prior, is refined against the reference's points and scored by its
  // inliers and free-space violations; the verified score picks the winner and sets the
  // ambiguity flag (kChained). The map-based modes drop the candidates the points contradict
  // and keep the DP's pose and rank (VerificationOptions::refine_map_candidates). Needs
  // SegmentScan::points (ExtractSegments fills them); scans or nodes without points are matched
  // by the DP alone.
  bool verify = true;
  VerificationOptions verification;
  // kChained with odometry: the verified laser step and the odometry's step are fused by their
  // information, so that the odometry keeps the pose where the laser binds it weakly (along a
  // corridor); in the map-based modes a PARTIAL localization is fused with the odometry's
  // prediction the same way (its degenerate direction is the odometry's). false: the laser
  // alone.
  bool fuse_odometry = true;
  // kBestMatch and kMapping: when no reference gives a verified candidate, the verified step
  // from the previous scan carries the pose on in the current frame (a tracker between the
  // recognitions of chapter 7) instead of losing it or opening a new frame; needs verify.
  bool track_between_references = true;
  // ... and without odometry a tracked step may turn at most this much more than the last
  // displacement did, radians (> 0): a corridor seen by a 180 degree scanner from its other end
  // verifies as well as the truth (on ACES, 5 such steps of 117 to 180 degrees).
  double max_track_turn_rad = 1.5707963267948966;  // 90 degrees
  // kMapping: a place recognized with no estimate at hand (after the scan before was lost, so
  // no gate bounded the search) is adopted only when the verified global relocalization
  // (core/verified_relocalization.h, RelocalizeVerified with the options calibrated for the
  // sensor) is confident of the same pose; otherwise the scan is unrecognized (a new frame).
  // A wrong adoption bends the frame it lands in for good, while a new frame costs only a join
  // that loop closure can make. Off by default (the panoramic scans of chapter 7 are not
  // aliased); on for scanners of less than a full turn.
  bool verify_recognitions = false;
};

absl::Status Validate(const EngineOptions& options);

// The engine parameters for a sensor, in `mode`. A panoramic scanner (the PLRF of chapter 7) gets
// the defaults above. A scanner with a limited field of view (the 180 degree SICK of the Radish
// logs) sees fewer and shorter walls of a scene, so correct matches reach normalised similarities
// of only 0.2 to 0.5: the recognition thresholds are lowered (0.2 / 0.3 / 0.4), new nodes are
// made by that similarity (0.4) or 1.5 m of distance rather than by the shared fraction (which,
// at 0.5 to 0.7, gave fewer nodes but more coordinate systems on these logs), a hypothesis
// needs at least 3 segment pairs, the motion gate (99 % of chi^2(3), 0.4 m and 10 degrees
// between scans) drops the rectilinear twins a narrow view cannot tell apart, and MAPPING
// verifies its recognitions after being lost (verify_recognitions). Measured on the Radish logs
// (tests/core/engine_real_logs_test.cc).
EngineOptions EngineOptionsForSensor(const SensorInfo& sensor, EngineMode mode);

// One candidate pose of the current scan.
struct PoseHypothesis {
  NodeId node = kNoNode;  // the reference node (kNoNode for kChained's previous scan)
  FrameId frame = kNoFrame;
  Pose2 pose;  // in `frame`
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  LocalizationStatus status = LocalizationStatus::kFailed;
  double q = 0.0;           // Q_max (5.5)
  double similarity = 0.0;  // Q / min(m, n)
};

struct PoseEstimate {
  PoseStatus status = PoseStatus::kLost;
  Pose2 pose;  // in `frame`; meaningful unless kLost with frame == kNoFrame
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  // kPartial: the translatory direction along which the pose is not determined (unit, frame).
  Eigen::Vector2d degenerate_direction = Eigen::Vector2d::Zero();
  FrameId frame = kNoFrame;
  NodeId node = kNoNode;  // the matched node
  double q = 0.0;
  bool ambiguous = false;
  std::vector<PoseHypothesis> alternatives;  // the next best, best first
  // Changes of the map made by this scan (kBestMatch, kMapping), for persisting them.
  std::optional<FrameId> new_frame;
  std::optional<NodeId> new_node;
  std::vector<std::pair<NodeId, NodeId>> new_edges;

  std::string DebugString() const;
};

class Engine {
 public:
  // InvalidArgument for invalid options. `map` is the map to localize in or to continue.
  static absl::StatusOr<Engine> Create(const EngineOptions& options, GraphMap map = {});

  // Processes the next scan. `raw` is kept in new nodes when keep_raw_scans. Total for any scan
  // (an empty one yields kLost); errors only for an internal inconsistency of the map.
  // `odometry` is the platform's odometry pose at the scan (any fixed frame); used only when
  // options().use_odometry.
  absl::StatusOr<PoseEstimate> Process(const SegmentScan& scan,
                                       const std::optional<Scan>& raw = std::nullopt,
                                       const std::optional<Pose2>& odometry = std::nullopt);

  const GraphMap& map() const { return map_; }
  GraphMap ReleaseMap() && { return std::move(map_); }
  const EngineOptions& options() const { return options_; }

 private:
  Engine(const EngineOptions& options, GraphMap map) : options_(options), map_(std::move(map)) {}

  // kChained: the scan against the previous one (6.3), verified at point level.
  absl::StatusOr<PoseEstimate> ProcessChained(const SegmentScan& scan,
                                              const std::optional<PoseWithCovariance>& odometry);
  // The verified step from `reference` (the previous scan) to `scan` (6.3): the DP's hypotheses,
  // the motion prior (odometry, else the last verified motion and standing still) and, when
  // those leave it unverified or ambiguous, correlative seeds, all refined and verified at
  // point level; the odometry's slip exception; the odometry fused in. The returned pose and
  // covariance are the step's (relative); kLost when nothing was verified.
  PoseEstimate VerifiedStep(const SegmentScan& scan, const SegmentScan& reference,
                            const PointIndex& test_index, const PointIndex& reference_index,
                            const std::optional<PoseWithCovariance>& odometry) const;
  // The map-based modes (kBestMatch, kMapping, kLocalizeOnly) for one scan; `index` holds its
  // points (empty without verification).
  absl::StatusOr<PoseEstimate> ProcessWithMap(const SegmentScan& scan,
                                              const std::optional<Scan>& raw,
                                              const std::optional<PoseWithCovariance>& predicted,
                                              const std::optional<PoseWithCovariance>& odometry,
                                              const PointIndex& index);
  // kBestMatch and kMapping when no reference gives a candidate: the verified step from the
  // previous scan carries the pose on in the current frame (a tracker between the recognitions
  // of chapter 7), when it is complete or partial, unambiguous, and keeps the frame's
  // uncertainty within max_frame_sigma_m. kMapping and kBestMatch then add a node for a
  // complete step as for a recognized place. False when it does not apply.
  // Without odometry the step may turn at most max_track_turn_rad from the last displacement's.
  absl::StatusOr<bool> TrackFromPreviousScan(const SegmentScan& scan,
                                             const std::optional<Scan>& raw,
                                             const std::optional<PoseEstimate>& tracked,
                                             PoseEstimate& estimate);
  // The tracker's step for TrackFromPreviousScan: the verified step from the previous scan
  // (VerifiedStep, `index` the scan's points), when the tracker applies (kBestMatch, kMapping,
  // an estimate at hand, points on both scans) and the step is complete or partial and
  // unambiguous (and without odometry within max_track_turn_rad); relative to the previous scan.
  std::optional<PoseEstimate> StepFromPreviousScan(
      const SegmentScan& scan, const std::optional<PoseWithCovariance>& odometry,
      const PointIndex& index) const;
  // verify_recognitions: whether the verified global relocalization of `scan` is confident of
  // `best`'s pose (same frame, not distinct by the matcher's distinct_* thresholds).
  bool RecognitionConfirmed(const SegmentScan& scan, const PoseHypothesis& best) const;
  // The plausibility gate (5.1.2) with motion_gate_chi2 > 0 and an estimate at hand: the
  // odometry's prediction, or the last pose with the unknown motion's sigmas added; nullopt
  // otherwise.
  std::optional<PoseWithCovariance> MotionGate(
      const std::optional<PoseWithCovariance>& predicted) const;
  // The chained step of the DP alone (verification off, or no points).
  PoseEstimate ChainedByDp(const SegmentScan& scan, const SegmentScan& reference,
                           const std::optional<PoseWithCovariance>& predicted);
  // The matcher options of a verified match: more and weaker DP hypotheses than the DP alone
  // reports (VerificationOptions::dp_hypotheses), since verification, not Q, picks the winner.
  MatcherOptions VerifiedMatcherOptions() const;
  // The odometry's displacement since the last scan with its error model, when use_odometry and
  // both odometry poses are known.
  std::optional<PoseWithCovariance> OdometryDelta(const std::optional<Pose2>& odometry) const;
  // kBestMatch, kMapping, kLocalizeOnly: verifies (and, with
  // VerificationOptions::refine_map_candidates, refines) each candidate against its node's
  // points and drops those not accepted (with their entries of the parallel `sources` and
  // `ambiguous`); the others keep their rank by Q, which the choice among equally good matches
  // of chapter 7 (the shortest chain, 7.2.2) relies on. False, changing nothing, when
  // verification is off, the scan has no points or a candidate's node has none.
  bool VerifyCandidates(const SegmentScan& scan, std::vector<PoseHypothesis>& candidates,
                        std::vector<const MatchHypothesis*>& sources,
                        std::vector<bool>& ambiguous);
  // The point index of a node's scan, built on first use.
  const PointIndex& NodeIndex(const Node& node);
  std::vector<NodeId> SelectReferences(const std::optional<PoseWithCovariance>& predicted) const;
  // The current pose moved by the odometry since the last scan, when use_odometry and both
  // odometry poses are known.
  std::optional<PoseWithCovariance> Predict(const std::optional<Pose2>& odometry) const;
  absl::StatusOr<NodeId> AddNodeHere(const SegmentScan& scan, const std::optional<Scan>& raw,
                                     bool new_frame, PoseEstimate& estimate);
  absl::Status Link(NodeId from, NodeId to, bool topological, PoseEstimate& estimate);
  // kMapping, instead of a new frame (see rejoin_similarity): the scan against the map's nodes
  // outside `skip_frame` and outside `tried` (with `older_only`, only frames older than the
  // current one); the recognized place, if any.
  std::optional<PoseHypothesis> Rejoin(const SegmentScan& scan, FrameId skip_frame,
                                       const std::vector<NodeId>& tried,
                                       bool older_only = false) const;
  // Continues in the frame of `place` (from Rejoin), linked from the previous node; `here` is
  // the scan's pose in the previous node's frame when known (the link then records the way).
  absl::Status AdoptRejoined(const SegmentScan& scan, const std::optional<Scan>& raw,
                             const PoseHypothesis& place,
                             const std::optional<PoseWithCovariance>& here,
                             PoseEstimate& estimate);
  // A topological edge from -> to between two frames (Link) that also records the displacement
  // measured on the way (EdgeAttributes::measured; engine_links.cc): the scan at `here` in from's
  // frame and at `there` in to's frame. Nothing when the edge exists.
  absl::Status LinkAcrossFrames(NodeId from, const PoseWithCovariance& here, NodeId to,
                                const PoseWithCovariance& there, PoseEstimate& estimate);

  EngineOptions options_;
  GraphMap map_;
  // Current estimate.
  bool have_pose_ = false;
  FrameId frame_ = kNoFrame;
  PoseWithCovariance pose_;
  PoseStatus last_status_ = PoseStatus::kLost;
  NodeId last_node_ = kNoNode;
  bool lost_complete_ = false;  // kMapping: partial or lost since the last complete scan
  std::optional<SegmentScan> previous_scan_;  // the previous scan (every mode)
  PointIndex previous_index_;                 // the points of previous_scan_ (with verification)
  std::optional<Pose2> last_motion_;          // the last displacement (the motion model)
  absl::flat_hash_map<NodeId, PointIndex> node_index_;  // NodeIndex's cache
  std::optional<Pose2> last_odometry_;        // odometry of the previous scan
};

struct RelocalizationOptions {
  MatcherOptions matcher;
  // How many hypotheses are returned, >= 1.
  int max_hypotheses = 5;
  // Hypotheses with a normalised similarity below this are dropped, in [0, 1].
  double min_similarity = 0.4;
  // The result is ambiguous when the runner-up (a hypothesis at a different place: another frame,
  // or farther than the matcher's distinct thresholds) scores at least this fraction of the
  // best Q, in (0, 1].
  double ambiguity_ratio = 0.9;
  // The errors common to all points of a scan, added to each hypothesis's covariance for both
  // the scan and the node's reference scan, exactly as Engine::Process does; same meaning, units
  // and defaults as the EngineOptions fields of the same names.
  double scan_angle_offset_sigma_steps = 0.28867513459481287;  // 1 / sqrt(12)
  double scan_heading_sigma_rad = 5.235987755982989e-4;        // 0.03 degrees
  double scan_range_drift_sigma_m = 0.0005;
  // The references are matched in the order of their place signature score (place_signature.h),
  // best first: the right node found early lifts the floor that MatchAgainstReferences shares
  // across references, which prunes the others. The result does not depend on the order (see
  // Relocalize). false matches in the map's node order, the behaviour before the signature.
  bool order_by_signature = true;
  // Pre-selection: only this many nodes, those of the highest signature scores, are matched
  // exactly, >= 0; 0 matches every node (exhaustive, exact). The result then holds the best
  // hypotheses among those nodes only (RelocalizationResult::nodes_matched says so). 50, from
  // the recall measured on the full Radish logs (180 degree SICK; relocalization_real_logs_test):
  // the node the exhaustive search ranks best is among the top 10 / 25 / 50 / 100 by signature
  // for 0.76 / 0.88 / 0.92 / 0.96 of the queries on intel (408 nodes), 0.68 / 0.87 / 0.94 / 0.97
  // on ACES (187 nodes); 25 already reaches 1.0 on the simulated panoramic drives. On intel a
  // query then costs 6 ms instead of 23 ms for all nodes, on a panoramic map of 1000 nodes
  // 0.12 s instead of 3.5 s (bench/engine_bench.cc, CPU medians). 25 loses 0.05 of intel's
  // queries for half the time; 100 gains 0.03 to 0.04 for twice the matching.
  int max_candidates = 50;
  // The signature used for ordering and pre-selection; computed per call for every node (a few
  // microseconds each).
  PlaceSignatureOptions signature;
};

absl::Status Validate(const RelocalizationOptions& options);

struct RelocalizationResult {
  std::vector<PoseHypothesis> hypotheses;  // best Q first
  bool ambiguous = false;
  // How many nodes were matched exactly, and how many the map has: fewer matched than the map
  // has means a pre-selected search (RelocalizationOptions::max_candidates), whose hypotheses
  // are the best among the pre-selected nodes only.
  int nodes_matched = 0;
  int map_nodes = 0;
};

// Global relocalization (6.4.1): `scan` against the nodes of `map` without a prior; the n best
// hypotheses over the matched nodes (all of them with max_candidates = 0, else the
// max_candidates best by place signature) and all their matcher hypotheses.
// The result does not depend on the order in which the nodes are searched (order_by_signature):
// it holds the hypotheses of every matched node whose Q_max is at least min_hypothesis_ratio
// times the best node's (RankedMatch::complete: those are searched exactly whatever the order),
// ranked by Q with ties in node order. Nodes below that ratio, which the floor shared across the
// search cut short, contribute nothing: what had been found of them depended on what was
// searched before. (Before the signature they contributed the hypotheses found, so the
// hypotheses below min_hypothesis_ratio times the best Q may differ from that version.)
// `options` must be valid (a CHECK).
RelocalizationResult Relocalize(const SegmentScan& scan, const GraphMap& map,
                                const RelocalizationOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_ENGINE_H_

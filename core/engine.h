#ifndef PANOLOC_CORE_ENGINE_H_
#define PANOLOC_CORE_ENGINE_H_

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/dp_matcher.h"
#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/pose2.h"
#include "core/relative_localization.h"

namespace panoloc::core {

// The localization engine of chapters 6.3-7, fed one segment scan at a time.
//
//   kChained:      localize against the previous scan and concatenate (6.28)-(6.30).
//   kBestMatch:    every completely localized scan is recorded; the current scan is localized
//                  against the best matching of at most T recorded scans (7.2.1), the T nearest
//                  to the current estimate when it is known, else the T most recent.
//   kMapping:      exploration (6.4.2): a recognized place gives an edge and localization to its
//                  node; an unrecognized one a new initial node and frame; new nodes where the
//                  scene has changed (similarity drop) or the nearest node is far. After a
//                  stretch of partial localization (corridor, 7.4) complete localization is
//                  re-established in a new frame, linked by a topological edge.
//   kLocalizeOnly: against the given map, which is never changed; when lost, the next scan is
//                  relocalized globally against every node.
//
// Thread-compatible: one thread feeds scans; map() must not be read concurrently with Process.

// On-disk/wire values: never renumber.
enum class EngineMode : int { kChained = 0, kBestMatch = 1, kMapping = 2, kLocalizeOnly = 3 };

enum class PoseStatus : int { kComplete = 0, kPartial = 1, kLost = 2 };

struct EngineOptions {
  EngineMode mode = EngineMode::kBestMatch;
  MatcherOptions matcher;
  // T of 7.2.1: at most this many references per scan, >= 1; the thesis uses 10 to 20.
  int max_references = 15;
  // A reference is recognized when its normalised similarity Q / min(m, n) (the mean q over the
  // segments the smaller scan could pair, in [0, 1]) is at least this, in (0, 1].
  double min_similarity = 0.4;
  // kMapping: a new node is added when the best normalised similarity falls below this, in
  // (0, 1] (the scene has changed: dense nodes at doorways) ...
  double new_node_similarity = 0.7;
  // ... or when the nearest node of the frame is farther than this, metres, > 0 (sparse in halls).
  double new_node_distance_m = 1.5;
  // kMapping: a completely localized pose whose translational standard deviation (largest
  // eigenvalue of C_xy) exceeds this has lost the frame's catchment area (7.4): a new frame is
  // started, metres, > 0.
  double max_frame_sigma_m = 0.5;
  // Scans with fewer segments are not made into nodes, >= 2.
  int min_segments_for_node = 3;
  // How many alternatives (besides the chosen one) are reported, >= 0.
  int num_alternatives = 3;
  // Keep the raw scan (if given) in new nodes.
  bool keep_raw_scans = false;
};

absl::Status Validate(const EngineOptions& options);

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
  absl::StatusOr<PoseEstimate> Process(const SegmentScan& scan,
                                       const std::optional<Scan>& raw = std::nullopt);

  const GraphMap& map() const { return map_; }
  GraphMap ReleaseMap() && { return std::move(map_); }
  const EngineOptions& options() const { return options_; }

 private:
  Engine(const EngineOptions& options, GraphMap map) : options_(options), map_(std::move(map)) {}

  std::vector<NodeId> SelectReferences() const;
  absl::StatusOr<NodeId> AddNodeHere(const SegmentScan& scan, const std::optional<Scan>& raw,
                                     bool new_frame, PoseEstimate& estimate);
  absl::Status Link(NodeId from, NodeId to, bool topological, PoseEstimate& estimate);

  EngineOptions options_;
  GraphMap map_;
  // Current estimate.
  bool have_pose_ = false;
  FrameId frame_ = kNoFrame;
  PoseWithCovariance pose_;
  PoseStatus last_status_ = PoseStatus::kLost;
  NodeId last_node_ = kNoNode;
  bool lost_complete_ = false;  // kMapping: partial or lost since the last complete scan
  std::optional<SegmentScan> previous_scan_;  // kChained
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
};

absl::Status Validate(const RelocalizationOptions& options);

struct RelocalizationResult {
  std::vector<PoseHypothesis> hypotheses;  // best Q first
  bool ambiguous = false;
};

// Global relocalization (6.4.1): `scan` against every node of `map` without a prior; the n best
// hypotheses over all nodes and all matcher hypotheses. `options` must be valid (a CHECK).
RelocalizationResult Relocalize(const SegmentScan& scan, const GraphMap& map,
                                const RelocalizationOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_ENGINE_H_

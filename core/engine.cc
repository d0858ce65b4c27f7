#include "core/engine.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

// Normalised similarity: the mean q over the pairs the smaller scan allows, in [0, 1].
double Normalised(double q, int m, int n) { return q / std::max(1, std::min(m, n)); }

PoseStatus ToPoseStatus(LocalizationStatus s) {
  switch (s) {
    case LocalizationStatus::kComplete:
      return PoseStatus::kComplete;
    case LocalizationStatus::kPartial:
      return PoseStatus::kPartial;
    case LocalizationStatus::kFailed:
      break;
  }
  return PoseStatus::kLost;
}

// The pose of the test scan in the reference node's frame: X_node * T_ref_test (6.28)-(6.30).
PoseHypothesis MakeHypothesis(const Node& node, const SegmentScan& test, const MatchHypothesis& h) {
  PoseHypothesis p;
  p.node = node.id;
  p.frame = node.frame;
  const PoseWithCovariance X =
      Concatenate({node.pose, node.covariance}, {h.relative.T_ref_test, h.relative.covariance});
  p.pose = X.pose;
  p.covariance = X.covariance;
  p.status = h.relative.status;
  p.q = h.q;
  p.similarity = Normalised(h.q, test.size(), node.scan.size());
  return p;
}

double MaxTranslationSigma(const Eigen::Matrix3d& covariance) {
  const Eigen::Matrix2d c = covariance.topLeftCorner<2, 2>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(0.5 * (c + c.transpose()));
  return std::sqrt(std::max(0.0, solver.eigenvalues().maxCoeff()));
}

bool Distinct(const PoseHypothesis& a, const PoseHypothesis& b, const MatcherOptions& m) {
  if (a.frame != b.frame) return true;
  return (a.pose.translation() - b.pose.translation()).norm() > m.distinct_translation_m ||
         std::abs(NormalizeAngle(a.pose.phi() - b.pose.phi())) > m.distinct_rotation_rad;
}

}  // namespace

absl::Status Validate(const EngineOptions& o) {
  if (absl::Status s = Validate(o.matcher); !s.ok()) return s;
  if (o.max_references < 1) return absl::InvalidArgumentError("max_references must be >= 1");
  if (!(o.min_similarity > 0.0 && o.min_similarity <= 1.0)) {
    return absl::InvalidArgumentError("min_similarity must be in (0, 1]");
  }
  if (!(o.new_node_similarity > 0.0 && o.new_node_similarity <= 1.0)) {
    return absl::InvalidArgumentError("new_node_similarity must be in (0, 1]");
  }
  if (!(o.new_node_distance_m > 0.0) || !std::isfinite(o.new_node_distance_m)) {
    return absl::InvalidArgumentError("new_node_distance_m must be finite and > 0");
  }
  if (!(o.max_frame_sigma_m > 0.0)) {
    return absl::InvalidArgumentError("max_frame_sigma_m must be > 0");
  }
  if (o.min_segments_for_node < 2) {
    return absl::InvalidArgumentError("min_segments_for_node must be >= 2");
  }
  if (o.num_alternatives < 0) return absl::InvalidArgumentError("num_alternatives must be >= 0");
  switch (o.mode) {
    case EngineMode::kChained:
    case EngineMode::kBestMatch:
    case EngineMode::kMapping:
    case EngineMode::kLocalizeOnly:
      return absl::OkStatus();
  }
  return absl::InvalidArgumentError("unknown engine mode");
}

absl::Status Validate(const RelocalizationOptions& o) {
  if (absl::Status s = Validate(o.matcher); !s.ok()) return s;
  if (o.max_hypotheses < 1) return absl::InvalidArgumentError("max_hypotheses must be >= 1");
  if (!(o.min_similarity >= 0.0 && o.min_similarity <= 1.0)) {
    return absl::InvalidArgumentError("min_similarity must be in [0, 1]");
  }
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError("ambiguity_ratio must be in (0, 1]");
  }
  return absl::OkStatus();
}

std::string PoseEstimate::DebugString() const {
  static constexpr const char* kNames[] = {"COMPLETE", "PARTIAL", "LOST"};
  return absl::StrFormat(
      "PoseEstimate{%s, frame=%d, node=%d, X=%s, s=[%.4f m, %.4f m, %.3f deg], Q=%.3f%s, %d alt}",
      kNames[static_cast<int>(status)], frame, node, pose.DebugString(),
      std::sqrt(std::max(0.0, covariance(0, 0))), std::sqrt(std::max(0.0, covariance(1, 1))),
      std::sqrt(std::max(0.0, covariance(2, 2))) * 180.0 / 3.141592653589793, q,
      ambiguous ? ", ambiguous" : "", alternatives.size());
}

absl::StatusOr<Engine> Engine::Create(const EngineOptions& options, GraphMap map) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  Engine engine(options, std::move(map));
  engine.last_node_ = engine.map_.LastNode();
  return engine;
}

std::vector<NodeId> Engine::SelectReferences() const {
  if (have_pose_) {
    absl::StatusOr<std::vector<NodeId>> near =
        map_.NearestNodes(frame_, pose_.pose.translation(), options_.max_references);
    if (near.ok() && !near->empty()) return *std::move(near);
  }
  std::vector<NodeId> ids = map_.NodeIds();
  if (options_.mode == EngineMode::kBestMatch) {
    // The T most recent recordings (7.2.1).
    const size_t t = static_cast<size_t>(options_.max_references);
    if (ids.size() > t) ids.erase(ids.begin(), ids.end() - t);
  }
  // kMapping and kLocalizeOnly without an estimate: global relocalization over all nodes.
  return ids;
}

absl::StatusOr<NodeId> Engine::AddNodeHere(const SegmentScan& scan, const std::optional<Scan>& raw,
                                           bool new_frame, PoseEstimate& estimate) {
  Node node;
  node.scan = scan;
  node.stamp_s = scan.stamp_s;
  if (options_.keep_raw_scans) node.raw_scan = raw;
  absl::StatusOr<NodeId> id;
  if (new_frame) {
    id = map_.AddInitialNode(std::move(node));
    if (!id.ok()) return id.status();
    frame_ = map_.FindNode(*id)->frame;
    estimate.new_frame = frame_;
    pose_ = PoseWithCovariance{};
  } else {
    node.frame = frame_;
    node.pose = pose_.pose;
    node.covariance = 0.5 * (pose_.covariance + pose_.covariance.transpose());
    id = map_.AddNode(std::move(node));
    if (!id.ok()) return id.status();
  }
  estimate.new_node = *id;
  return id;
}

absl::Status Engine::Link(NodeId from, NodeId to, bool topological, PoseEstimate& estimate) {
  if (from == kNoNode || to == kNoNode || from == to || map_.HasEdge(from, to)) {
    return absl::OkStatus();
  }
  Edge edge{from, to, {}};
  const Node* a = map_.FindNode(from);
  const Node* b = map_.FindNode(to);
  if (topological || a->frame != b->frame) {
    // Between frames only a bearing and a directive can be given (6.4.1): the heading the robot
    // left with, and to follow the corridor when complete localization was lost on the way.
    edge.attributes.kind = EdgeKind::kTopological;
    edge.attributes.bearing_rad = a->pose.phi();
    edge.attributes.directive =
        lost_complete_ ? TopologicalDirective::kFollowCorridor : TopologicalDirective::kGoStraight;
  }
  if (absl::Status s = map_.AddEdge(edge); !s.ok()) return s;
  estimate.new_edges.emplace_back(from, to);
  return absl::OkStatus();
}

absl::StatusOr<PoseEstimate> Engine::Process(const SegmentScan& scan,
                                             const std::optional<Scan>& raw) {
  PoseEstimate estimate;
  const MatcherOptions& mo = options_.matcher;

  if (options_.mode == EngineMode::kChained) {
    if (!previous_scan_.has_value()) {
      previous_scan_ = scan;
      have_pose_ = true;
      frame_ = 0;
      pose_ = PoseWithCovariance{};
      estimate.status = PoseStatus::kComplete;
      estimate.frame = frame_;
      return estimate;
    }
    const MatchResult match = MatchScans(scan, *previous_scan_, mo);
    previous_scan_ = scan;
    estimate.frame = frame_;
    if (match.empty() || match.hypotheses.front().relative.status == LocalizationStatus::kFailed) {
      // The chain is broken for good (6.3): the pose is kept but no longer maintained.
      estimate.status = PoseStatus::kLost;
      estimate.pose = pose_.pose;
      estimate.covariance = pose_.covariance;
      return estimate;
    }
    const MatchHypothesis& best = match.hypotheses.front();
    pose_ = Concatenate(pose_, {best.relative.T_ref_test, best.relative.covariance});
    estimate.status = ToPoseStatus(best.relative.status);
    estimate.pose = pose_.pose;
    estimate.covariance = pose_.covariance;
    estimate.q = best.q;
    estimate.ambiguous = match.ambiguous;
    if (estimate.status == PoseStatus::kPartial) {
      const Eigen::Vector2d v2 = best.relative.well_determined_direction;
      estimate.degenerate_direction = pose_.pose.rotation() * Eigen::Vector2d(-v2.y(), v2.x());
    }
    return estimate;
  }

  const bool can_add =
      options_.mode == EngineMode::kBestMatch || options_.mode == EngineMode::kMapping;
  const bool node_worthy = scan.size() >= options_.min_segments_for_node;
  if (map_.empty()) {
    if (!can_add || !node_worthy) return estimate;  // kLost
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
    if (!id.ok()) return id.status();
    have_pose_ = true;
    last_node_ = *id;
    estimate.status = PoseStatus::kComplete;
    estimate.frame = frame_;
    estimate.node = *id;
    return estimate;
  }

  // Match against the references (5.18, 5.28) and collect every usable hypothesis.
  const std::vector<NodeId> refs = SelectReferences();
  std::vector<const SegmentScan*> ref_scans;
  ref_scans.reserve(refs.size());
  for (NodeId id : refs) ref_scans.push_back(&map_.FindNode(id)->scan);
  const std::vector<RankedMatch> ranked = MatchAgainstReferences(scan, ref_scans, mo);
  std::vector<PoseHypothesis> candidates;
  std::vector<const MatchHypothesis*> sources;
  std::vector<bool> ambiguous;
  for (const RankedMatch& r : ranked) {
    const Node& node = *map_.FindNode(refs[r.ref_index]);
    for (const MatchHypothesis& h : r.result.hypotheses) {
      PoseHypothesis p = MakeHypothesis(node, scan, h);
      if (p.status == LocalizationStatus::kFailed || p.similarity < options_.min_similarity) {
        continue;
      }
      candidates.push_back(p);
      sources.push_back(&h);
      ambiguous.push_back(r.result.ambiguous);
    }
  }
  std::vector<size_t> order(candidates.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return candidates[a].q > candidates[b].q; });

  if (order.empty()) {
    estimate.status = PoseStatus::kLost;
    if (have_pose_) {
      estimate.frame = frame_;
      estimate.pose = pose_.pose;
      estimate.covariance = pose_.covariance;
    }
    if (options_.mode == EngineMode::kMapping && node_worthy) {
      // An unrecognized place: a new initial node and coordinate system (6.4.2, case 2), linked
      // to the previous node.
      const NodeId previous = last_node_;
      absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
      if (!id.ok()) return id.status();
      if (absl::Status s = Link(previous, *id, /*topological=*/true, estimate); !s.ok()) return s;
      last_node_ = *id;
      have_pose_ = true;
      lost_complete_ = false;
      estimate.status = PoseStatus::kComplete;
      estimate.frame = frame_;
      estimate.node = *id;
      estimate.pose = Pose2();
      estimate.covariance.setZero();
      return estimate;
    }
    if (options_.mode == EngineMode::kMapping) lost_complete_ = true;
    have_pose_ = false;  // the next scan searches more widely
    last_status_ = PoseStatus::kLost;
    return estimate;
  }

  // The best hypothesis; with an estimate at hand an ambiguity is resolved by nearness to it
  // (5.1.2): among the near-equal ones the closest in the current frame wins.
  size_t chosen = order.front();
  if (have_pose_ && ambiguous[chosen]) {
    double best_distance = std::numeric_limits<double>::infinity();
    for (size_t i : order) {
      if (candidates[i].q < mo.ambiguity_ratio * candidates[order.front()].q) break;
      if (candidates[i].frame != frame_) continue;
      const double d = (candidates[i].pose.translation() - pose_.pose.translation()).norm();
      if (d < best_distance) {
        best_distance = d;
        chosen = i;
      }
    }
  }
  const PoseHypothesis& c = candidates[chosen];
  estimate.status = ToPoseStatus(c.status);
  estimate.frame = c.frame;
  estimate.node = c.node;
  estimate.pose = c.pose;
  estimate.covariance = c.covariance;
  estimate.q = c.q;
  estimate.ambiguous = ambiguous[chosen];
  for (size_t i : order) {
    if (i == chosen) continue;
    if (static_cast<int>(estimate.alternatives.size()) >= options_.num_alternatives) break;
    estimate.alternatives.push_back(candidates[i]);
  }
  if (estimate.status == PoseStatus::kPartial) {
    const Node& node = *map_.FindNode(c.node);
    const Eigen::Vector2d v2 = sources[chosen]->relative.well_determined_direction;
    estimate.degenerate_direction = node.pose.rotation() * Eigen::Vector2d(-v2.y(), v2.x());
  }
  pose_ = {c.pose, c.covariance};
  frame_ = c.frame;
  have_pose_ = true;
  last_status_ = estimate.status;

  if (estimate.status == PoseStatus::kPartial) {
    if (options_.mode == EngineMode::kMapping) lost_complete_ = true;
    return estimate;  // no node is made from a partial localization
  }
  if (options_.mode == EngineMode::kBestMatch && node_worthy) {
    // Every completely localized scan is recorded (7.2.1).
    absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
    if (!id.ok()) return id.status();
    last_node_ = *id;
  } else if (options_.mode == EngineMode::kMapping) {
    if (MaxTranslationSigma(c.covariance) > options_.max_frame_sigma_m) {
      // Complete again, but with the uncertainty accumulated outside the frame's catchment area
      // (the corridor of 7.4): complete localization is re-established in a new frame.
      if (node_worthy) {
        const NodeId previous = last_node_;
        absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/true, estimate);
        if (!id.ok()) return id.status();
        if (absl::Status s = Link(previous, *id, true, estimate); !s.ok()) return s;
        last_node_ = *id;
        estimate.frame = frame_;
        estimate.node = *id;
        estimate.pose = Pose2();
        estimate.covariance.setZero();
      }
    } else {
      // A recognized place (6.4.2, case 1): an edge from the previous node if there is none.
      if (absl::Status s = Link(last_node_, c.node, false, estimate); !s.ok()) return s;
      last_node_ = c.node;
      absl::StatusOr<std::vector<NodeId>> nearest =
          map_.NearestNodes(frame_, c.pose.translation(), 1);
      const double distance =
          nearest.ok() && !nearest->empty()
              ? (map_.FindNode(nearest->front())->pose.translation() - c.pose.translation()).norm()
              : std::numeric_limits<double>::infinity();
      if (node_worthy && (c.similarity < options_.new_node_similarity ||
                          distance > options_.new_node_distance_m)) {
        absl::StatusOr<NodeId> id = AddNodeHere(scan, raw, /*new_frame=*/false, estimate);
        if (!id.ok()) return id.status();
        if (absl::Status s = Link(c.node, *id, false, estimate); !s.ok()) return s;
        last_node_ = *id;
      }
    }
    lost_complete_ = false;
  }
  return estimate;
}

RelocalizationResult Relocalize(const SegmentScan& scan, const GraphMap& map,
                                const RelocalizationOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid RelocalizationOptions");
  const std::vector<NodeId> ids = map.NodeIds();
  std::vector<const SegmentScan*> refs;
  refs.reserve(ids.size());
  for (NodeId id : ids) refs.push_back(&map.FindNode(id)->scan);
  RelocalizationResult result;
  for (const RankedMatch& r : MatchAgainstReferences(scan, refs, options.matcher)) {
    const Node& node = *map.FindNode(ids[r.ref_index]);
    for (const MatchHypothesis& h : r.result.hypotheses) {
      PoseHypothesis p = MakeHypothesis(node, scan, h);
      if (p.status == LocalizationStatus::kFailed || p.similarity < options.min_similarity) {
        continue;
      }
      result.hypotheses.push_back(p);
    }
  }
  std::stable_sort(result.hypotheses.begin(), result.hypotheses.end(),
                   [](const PoseHypothesis& a, const PoseHypothesis& b) { return a.q > b.q; });
  if (!result.hypotheses.empty()) {
    const PoseHypothesis& best = result.hypotheses.front();
    for (size_t i = 1; i < result.hypotheses.size(); ++i) {
      const PoseHypothesis& h = result.hypotheses[i];
      if (h.q < options.ambiguity_ratio * best.q) break;
      if (Distinct(best, h, options.matcher)) {
        result.ambiguous = true;
        break;
      }
    }
  }
  if (static_cast<int>(result.hypotheses.size()) > options.max_hypotheses) {
    result.hypotheses.resize(options.max_hypotheses);
  }
  return result;
}

}  // namespace panoloc::core

#include "core/loop_closure.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <numeric>
#include <optional>
#include <set>
#include <utility>

#include <Eigen/Eigenvalues>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/point_matcher.h"

namespace panoloc::core {
namespace {

bool Finite(const Eigen::Matrix3d& m) { return m.allFinite(); }

// A verified (or external) relative pose of two nodes, before acceptance.
struct Measurement {
  NodeId from = kNoNode;  // reference
  NodeId to = kNoNode;    // test
  Pose2 T_from_to;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  double inlier_fraction = 0.0;
  bool external = false;
};

// Union-find over small integer indices.
class DisjointSets {
 public:
  explicit DisjointSets(int n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0); }
  int Find(int i) {
    while (parent_[i] != i) i = parent_[i] = parent_[parent_[i]];
    return i;
  }
  bool Union(int a, int b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return false;
    parent_[std::max(a, b)] = std::min(a, b);
    return true;
  }

 private:
  std::vector<int> parent_;
};

// Everything the pass needs to know about the map's nodes, by dense index.
struct NodeTable {
  std::vector<NodeId> ids;  // ascending
  std::map<NodeId, int> index;
  const Node* node(const GraphMap& map, int i) const { return map.FindNode(ids[i]); }
};

// The rotation difference of two poses, in [0, pi].
double RotationDistance(const Pose2& a, const Pose2& b) {
  return std::abs(NormalizeAngle(a.phi() - b.phi()));
}

}  // namespace

absl::Status Validate(const LoopClosureOptions& o) {
  if (absl::Status s = Validate(o.matcher); !s.ok()) return s;
  if (absl::Status s = Validate(o.verification); !s.ok()) return s;
  if (absl::Status s = Validate(o.signature); !s.ok()) return s;
  if (absl::Status s = Validate(o.cycle_check); !s.ok()) return s;
  if (absl::Status s = Validate(o.optimizer); !s.ok()) return s;
  if (!(o.loop_radius_m > 0.0) || !std::isfinite(o.loop_radius_m)) {
    return absl::InvalidArgumentError("loop_radius_m must be > 0 and finite");
  }
  if (o.min_hops < 1) return absl::InvalidArgumentError("min_hops must be >= 1");
  if (o.max_candidates_per_node < 0) {
    return absl::InvalidArgumentError("max_candidates_per_node must be >= 0");
  }
  if (o.cross_frame_candidates < 0) {
    return absl::InvalidArgumentError("cross_frame_candidates must be >= 0");
  }
  if (!(o.min_cross_frame_inlier_fraction >= 0.0 && o.min_cross_frame_inlier_fraction <= 1.0)) {
    return absl::InvalidArgumentError("min_cross_frame_inlier_fraction must be in [0, 1]");
  }
  if (!(o.min_cross_frame_similarity >= 0.0 && o.min_cross_frame_similarity <= 1.0)) {
    return absl::InvalidArgumentError("min_cross_frame_similarity must be in [0, 1]");
  }
  if (o.min_cross_frame_support < 1) {
    return absl::InvalidArgumentError("min_cross_frame_support must be >= 1");
  }
  if (!(o.cross_frame_agreement_m > 0.0) || !(o.cross_frame_agreement_rad > 0.0)) {
    return absl::InvalidArgumentError("cross_frame_agreement_m and _rad must be > 0");
  }
  if (!(o.single_match_inlier_fraction >= 0.0)) {
    return absl::InvalidArgumentError("single_match_inlier_fraction must be >= 0");
  }
  if (!(o.min_sigma_m > 0.0) || !(o.min_sigma_rad > 0.0) || !std::isfinite(o.min_sigma_m) ||
      !std::isfinite(o.min_sigma_rad)) {
    return absl::InvalidArgumentError("min_sigma_m and min_sigma_rad must be > 0 and finite");
  }
  if (!(o.remeasure_max_change_m > 0.0) || !(o.remeasure_max_change_rad > 0.0) ||
      !std::isfinite(o.remeasure_max_change_m) || !std::isfinite(o.remeasure_max_change_rad)) {
    return absl::InvalidArgumentError(
        "remeasure_max_change_m and remeasure_max_change_rad must be > 0 and finite");
  }
  if (!(o.min_unlinked_support_spread_m >= 0.0) || !std::isfinite(o.min_unlinked_support_spread_m)) {
    return absl::InvalidArgumentError("min_unlinked_support_spread_m must be finite and >= 0");
  }
  if (o.max_rounds < 1) return absl::InvalidArgumentError("max_rounds must be >= 1");
  if (o.proximity_passes < 0) return absl::InvalidArgumentError("proximity_passes must be >= 0");
  return absl::OkStatus();
}

std::string LoopConstraint::DebugString() const {
  return absl::StrFormat("LoopConstraint{%d -> %d, %s, %s%s, inliers %.2f, support %d, switch %.3f%s}",
                         from, to, T_from_to.DebugString(),
                         across_frames ? "across frames" : "in frame", external ? ", external" : "",
                         inlier_fraction, support, switch_value,
                         switched_off ? ", SWITCHED OFF" : "");
}

Eigen::Matrix3d FloorCovariance(const Eigen::Matrix3d& covariance, double min_sigma_m,
                                double min_sigma_rad) {
  Eigen::Matrix3d c = 0.5 * (covariance + covariance.transpose());
  c(0, 0) += min_sigma_m * min_sigma_m;
  c(1, 1) += min_sigma_m * min_sigma_m;
  c(2, 2) += min_sigma_rad * min_sigma_rad;
  return c;
}

Eigen::Matrix3d SequentialCovariance(const Pose2& X_a, const Pose2& X_b, const Eigen::Matrix3d& C_a,
                                     const Eigen::Matrix3d& C_b, double min_sigma_m,
                                     double min_sigma_rad) {
  const Pose2 dX = Pose2::Between(X_a, X_b);
  const double c = std::cos(X_a.phi());
  const double s = std::sin(X_a.phi());
  // (6.29): the Jacobians of X_a * dX with respect to X_a and to dX.
  Eigen::Matrix3d j1;
  j1 << 1.0, 0.0, -dX.x() * s - dX.y() * c,  //
      0.0, 1.0, dX.x() * c - dX.y() * s,     //
      0.0, 0.0, 1.0;
  Eigen::Matrix3d j2_inv;  // J2 is a rotation by phi_a (and 1): its inverse is its transpose
  j2_inv << c, s, 0.0,  //
      -s, c, 0.0,       //
      0.0, 0.0, 1.0;
  Eigen::Matrix3d diff = C_b - j1 * C_a * j1.transpose();
  diff = j2_inv * (0.5 * (diff + diff.transpose())) * j2_inv.transpose();
  if (!Finite(diff)) diff.setZero();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(diff);
  Eigen::Matrix3d abs_diff = eig.eigenvectors() * eig.eigenvalues().cwiseAbs().asDiagonal() *
                             eig.eigenvectors().transpose();
  if (!Finite(abs_diff)) abs_diff.setZero();
  return FloorCovariance(abs_diff, min_sigma_m, min_sigma_rad);
}

absl::StatusOr<LoopClosureResult> CloseLoops(const GraphMap& map,
                                             const LoopClosureOptions& options,
                                             std::span<const ExternalLoopCandidate> external) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (map.empty()) return absl::InvalidArgumentError("the map has no nodes");
  LoopClosureResult result;
  LoopClosureStats& stats = result.stats;
  stats.frames = map.num_frames();
  stats.nodes = map.num_nodes();

  NodeTable table;
  table.ids = map.NodeIds();
  for (int i = 0; i < static_cast<int>(table.ids.size()); ++i) table.index[table.ids[i]] = i;
  const int n = static_cast<int>(table.ids.size());
  for (int i = 0; i < n; ++i) {
    if (table.node(map, i)->scan.points.empty()) ++stats.nodes_without_points;
  }
  if (stats.nodes_without_points == n) {
    return absl::FailedPreconditionError(
        "no node of the map has scan points (SegmentScan::points): loop candidates cannot be "
        "verified");
  }
  for (size_t k = 0; k < external.size(); ++k) {
    const ExternalLoopCandidate& e = external[k];
    if (map.FindNode(e.from) == nullptr || map.FindNode(e.to) == nullptr || e.from == e.to) {
      return absl::InvalidArgumentError(absl::StrCat("external candidate ", k, " (", e.from,
                                                     " -> ", e.to, "): unknown or equal nodes"));
    }
    if (!std::isfinite(e.T_from_to.x()) || !std::isfinite(e.T_from_to.y()) ||
        !std::isfinite(e.T_from_to.phi())) {
      return absl::InvalidArgumentError(
          absl::StrCat("external candidate ", k, ": non-finite relative pose"));
    }
    if (absl::Status s = ValidateConstraintCovariance(e.covariance); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("external candidate ", k, ": ", s.message()));
    }
  }

  // --- 1. Sequential constraints ---
  PoseGraph graph;
  graph.nodes.reserve(n);
  for (int i = 0; i < n; ++i) {
    graph.nodes.push_back(PoseGraphNode{.id = table.ids[i], .pose = table.node(map, i)->pose});
  }
  std::vector<int> edge_loop;  // per graph edge: index into result.loops, -1 for sequential
  std::vector<std::vector<int>> adjacency(n);
  DisjointSets frame_pieces(n);
  std::set<std::pair<NodeId, NodeId>> linked;
  const auto add_sequential = [&](const Node& a, const Node& b) {
    PoseGraphEdge edge;
    edge.from = a.id;
    edge.to = b.id;
    edge.T_from_to = Pose2::Between(a.pose, b.pose);
    edge.covariance = SequentialCovariance(a.pose, b.pose, a.covariance, b.covariance,
                                           options.min_sigma_m, options.min_sigma_rad);
    edge.kind = ConstraintKind::kSequential;
    graph.edges.push_back(edge);
    edge_loop.push_back(-1);
    const int ia = table.index.at(a.id);
    const int ib = table.index.at(b.id);
    adjacency[ia].push_back(ib);
    adjacency[ib].push_back(ia);
    frame_pieces.Union(ia, ib);
    ++stats.sequential_constraints;
  };
  // Edges between frames that carry the way the engine measured (EdgeAttributes::measured):
  // constraints that relate the frames, and place them before any loop is found.
  struct FrameLink {
    NodeId from = kNoNode;
    NodeId to = kNoNode;
    Pose2 T_from_to;
  };
  std::vector<FrameLink> frame_links;
  for (const Edge& e : map.Edges()) {
    const Node* a = map.FindNode(e.from);
    const Node* b = map.FindNode(e.to);
    if (a == nullptr || b == nullptr) continue;
    const auto key = std::minmax(e.from, e.to);
    if (a->frame != b->frame) {
      if (!e.attributes.measured.has_value() || !linked.insert({key.first, key.second}).second) {
        continue;
      }
      PoseGraphEdge edge;
      edge.from = a->id;
      edge.to = b->id;
      edge.T_from_to = e.attributes.measured->T_from_to;
      edge.covariance = FloorCovariance(e.attributes.measured->covariance, options.min_sigma_m,
                                        options.min_sigma_rad);
      edge.kind = ConstraintKind::kSequential;
      graph.edges.push_back(edge);
      edge_loop.push_back(-1);
      const int ia = table.index.at(a->id);
      const int ib = table.index.at(b->id);
      adjacency[ia].push_back(ib);
      adjacency[ib].push_back(ia);
      frame_links.push_back(FrameLink{a->id, b->id, edge.T_from_to});
      ++stats.frame_links;
      continue;
    }
    if (!linked.insert({key.first, key.second}).second) continue;
    add_sequential(*a, *b);
  }
  // Nodes of one frame share its coordinates even where no edge joins them: join the pieces
  // between consecutive nodes (by id) with the same covariance recovery.
  for (FrameId f : map.FrameIds()) {
    absl::StatusOr<std::vector<NodeId>> ids = map.NodesInFrame(f);
    if (!ids.ok()) return ids.status();
    for (size_t k = 1; k < ids->size(); ++k) {
      const int ia = table.index.at((*ids)[k - 1]);
      const int ib = table.index.at((*ids)[k]);
      if (frame_pieces.Find(ia) == frame_pieces.Find(ib)) continue;
      add_sequential(*table.node(map, ia), *table.node(map, ib));
      linked.insert({table.ids[ia], table.ids[ib]});
      ++stats.frame_gap_constraints;
    }
  }

  // --- 2. Candidates ---
  // The nodes within min_hops constraints of node `ib`, itself included (BFS): never candidates.
  const auto within_hops = [&](int ib) {
    std::set<int> near_in_graph = {ib};
    std::vector<int> layer = {ib};
    for (int hop = 0; hop < options.min_hops && !layer.empty(); ++hop) {
      std::vector<int> next;
      for (int i : layer) {
        for (int j : adjacency[i]) {
          if (near_in_graph.insert(j).second) next.push_back(j);
        }
      }
      layer = std::move(next);
    }
    return near_in_graph;
  };
  std::vector<std::pair<int, int>> within;  // (reference, test) indices, reference older
  if (options.max_candidates_per_node > 0) {
    for (int ib = 0; ib < n; ++ib) {
      const Node& b = *table.node(map, ib);
      if (b.scan.points.empty()) continue;
      const std::set<int> near_in_graph = within_hops(ib);
      absl::StatusOr<std::vector<NodeId>> close =
          map.NodesWithinRadius(b.frame, b.pose.translation(), options.loop_radius_m);
      if (!close.ok()) return close.status();
      int taken = 0;
      for (NodeId id : *close) {
        if (taken >= options.max_candidates_per_node) break;
        const int ia = table.index.at(id);
        if (ia >= ib || near_in_graph.count(ia) > 0) continue;
        if (table.node(map, ia)->scan.points.empty()) continue;
        within.emplace_back(ia, ib);
        ++taken;
      }
    }
  }
  std::vector<std::pair<int, int>> across;
  if (options.cross_frame_candidates > 0 && map.num_frames() > 1) {
    std::vector<PlaceSignature> signatures;
    signatures.reserve(n);
    for (int i = 0; i < n; ++i) {
      signatures.push_back(ComputePlaceSignature(table.node(map, i)->scan, options.signature));
    }
    std::set<std::pair<int, int>> seen;
    std::vector<std::pair<double, int>> scored;
    for (int ib = 0; ib < n; ++ib) {
      const Node& b = *table.node(map, ib);
      if (b.scan.points.empty()) continue;
      scored.clear();
      for (int ia = 0; ia < n; ++ia) {
        const Node& a = *table.node(map, ia);
        if (a.frame == b.frame || a.scan.points.empty()) continue;
        scored.emplace_back(
            PlaceSignatureScore(signatures[ib], signatures[ia], options.signature), ia);
      }
      const size_t keep =
          std::min(scored.size(), static_cast<size_t>(options.cross_frame_candidates));
      std::partial_sort(scored.begin(), scored.begin() + keep, scored.end(),
                        [](const auto& x, const auto& y) {
                          return x.first > y.first || (x.first == y.first && x.second < y.second);
                        });
      for (size_t k = 0; k < keep; ++k) {
        const int ia = scored[k].second;
        const auto key = std::minmax(ia, ib);
        if (seen.insert({key.first, key.second}).second) across.emplace_back(key.first, key.second);
      }
    }
  }
  stats.candidates_within = static_cast<int>(within.size());
  stats.candidates_across = static_cast<int>(across.size());

  // --- Matching ---
  std::map<int, PointIndex> indices;
  const auto index_of = [&](int i) -> const PointIndex& {
    auto it = indices.find(i);
    if (it == indices.end()) {
      it = indices
               .emplace(i, PointIndex(table.node(map, i)->scan.points, options.verification.points))
               .first;
    }
    return it->second;
  };
  MatcherOptions matcher = options.matcher;
  matcher.max_hypotheses = std::max(matcher.max_hypotheses, options.verification.dp_hypotheses);
  matcher.min_hypothesis_ratio =
      std::min(matcher.min_hypothesis_ratio, options.verification.dp_hypothesis_ratio);
  // `seed`: one more start for the refinement, competing by its verified score like the DP's
  // hypotheses (no prior: the match stays independent of the chain that the cycle check
  // compares it with).
  const auto match = [&](int ia, int ib, bool across_frames,
                         const std::optional<Pose2>& seed) -> std::optional<Measurement> {
    const Node& a = *table.node(map, ia);
    const Node& b = *table.node(map, ib);
    const MatchResult dp = MatchScans(b.scan, a.scan, matcher);
    if (across_frames) {
      const int smaller = std::min(a.scan.size(), b.scan.size());
      if (dp.empty() || smaller <= 0 ||
          dp.q_max() / smaller < options.min_cross_frame_similarity) {
        return std::nullopt;
      }
    }
    std::vector<Pose2> seeds;
    if (seed.has_value()) seeds.push_back(*seed);
    const VerifiedMatch verified =
        VerifyMatch(b.scan, a.scan, index_of(ib), index_of(ia), dp, std::nullopt,
                    options.verification, matcher.localization, seeds);
    const VerifiedHypothesis* best = verified.best();
    if (best == nullptr || !best->accepted || verified.ambiguous ||
        best->relative.status != LocalizationStatus::kComplete) {
      return std::nullopt;
    }
    Measurement m;
    m.from = a.id;
    m.to = b.id;
    m.T_from_to = best->relative.T_ref_test;
    m.covariance =
        FloorCovariance(best->relative.covariance, options.min_sigma_m, options.min_sigma_rad);
    m.inlier_fraction = best->evidence.InlierFraction();
    if (across_frames && m.inlier_fraction < options.min_cross_frame_inlier_fraction) {
      return std::nullopt;
    }
    if (!Finite(m.covariance) || !ValidateConstraintCovariance(m.covariance).ok()) {
      return std::nullopt;
    }
    return m;
  };

  // The loop-closure edge of a measurement.
  const auto loop_edge = [](const Measurement& m) {
    PoseGraphEdge edge;
    edge.from = m.from;
    edge.to = m.to;
    edge.T_from_to = m.T_from_to;
    edge.covariance = m.covariance;
    edge.kind = ConstraintKind::kLoopClosure;
    return edge;
  };
  // Adds an accepted constraint to the graph and the result.
  const auto accept = [&](const Measurement& m, bool across_frames, int support) {
    graph.edges.push_back(loop_edge(m));
    edge_loop.push_back(static_cast<int>(result.loops.size()));
    result.loops.push_back(LoopConstraint{.from = m.from,
                                          .to = m.to,
                                          .T_from_to = m.T_from_to,
                                          .covariance = m.covariance,
                                          .across_frames = across_frames,
                                          .external = m.external,
                                          .inlier_fraction = m.inlier_fraction,
                                          .support = support});
    ++stats.accepted;
  };
  // The cycle check against the graph so far; kNoCycle counts as passing (it joins frames).
  const auto passes_cycle_check = [&](const Measurement& m) -> absl::StatusOr<bool> {
    absl::StatusOr<CycleCheckResult> check =
        CheckCycleConsistency(graph, loop_edge(m), options.cycle_check);
    if (!check.ok()) return check.status();
    return check->verdict != CycleVerdict::kInconsistent;
  };

  // --- 1b. The sequential constraints measured again at point level ---
  if (options.remeasure_sequential) {
    for (PoseGraphEdge& edge : graph.edges) {
      const int ia = table.index.at(edge.from);
      const int ib = table.index.at(edge.to);
      // The links between frames are measurements of their own, not local poses.
      if (table.node(map, ia)->frame != table.node(map, ib)->frame) continue;
      if (table.node(map, ia)->scan.points.empty() || table.node(map, ib)->scan.points.empty()) {
        continue;
      }
      const std::optional<Measurement> m = match(ia, ib, false, edge.T_from_to);
      if (!m.has_value() ||
          (m->T_from_to.translation() - edge.T_from_to.translation()).norm() >
              options.remeasure_max_change_m ||
          RotationDistance(m->T_from_to, edge.T_from_to) > options.remeasure_max_change_rad) {
        continue;
      }
      edge.T_from_to = m->T_from_to;
      ++stats.sequential_remeasured;
    }
  }

  std::vector<Measurement> within_matches;
  std::vector<Measurement> across_matches;
  for (const ExternalLoopCandidate& e : external) {
    Measurement m{.from = e.from,
                  .to = e.to,
                  .T_from_to = e.T_from_to,
                  .covariance = 0.5 * (e.covariance + e.covariance.transpose()),
                  .external = true};
    if (map.FindNode(e.from)->frame == map.FindNode(e.to)->frame) {
      within_matches.push_back(m);
    } else {
      across_matches.push_back(m);
    }
  }
  // Within a frame the local poses' relative pose is the seed.
  for (const auto& [ia, ib] : within) {
    const Pose2 local = Pose2::Between(table.node(map, ia)->pose, table.node(map, ib)->pose);
    if (std::optional<Measurement> m = match(ia, ib, false, local)) within_matches.push_back(*m);
  }
  for (const auto& [ia, ib] : across) {
    if (std::optional<Measurement> m = match(ia, ib, true, std::nullopt)) {
      across_matches.push_back(*m);
    }
  }
  stats.matched = static_cast<int>(within_matches.size() + across_matches.size()) -
                  static_cast<int>(external.size());

  // --- 3. Acceptance within frames: the cycle check ---
  for (const Measurement& m : within_matches) {
    absl::StatusOr<bool> ok = passes_cycle_check(m);
    if (!ok.ok()) return ok.status();
    if (*ok) {
      accept(m, false, 0);
    } else {
      ++stats.rejected_by_cycle_check;
    }
  }

  // Frames related by measured links (their union), by index.
  std::map<FrameId, int> frame_index;
  for (FrameId f : map.FrameIds()) frame_index.emplace(f, static_cast<int>(frame_index.size()));
  DisjointSets linked_frames(static_cast<int>(frame_index.size()));
  for (const FrameLink& link : frame_links) {
    linked_frames.Union(frame_index.at(map.FindNode(link.from)->frame),
                        frame_index.at(map.FindNode(link.to)->frame));
  }
  // How far the nodes of one side of some cross-frame matches spread across their line: the
  // square root of the smaller eigenvalue of their positions' covariance (local poses).
  const auto lateral_spread = [&](const std::vector<NodeId>& ids) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (NodeId id : ids) mean += map.FindNode(id)->pose.translation();
    mean /= static_cast<double>(ids.size());
    Eigen::Matrix2d c = Eigen::Matrix2d::Zero();
    for (NodeId id : ids) {
      const Eigen::Vector2d d = map.FindNode(id)->pose.translation() - mean;
      c += d * d.transpose();
    }
    c /= static_cast<double>(ids.size());
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(c);
    return std::sqrt(std::max(0.0, eig.eigenvalues()(0)));
  };

  // --- Across frames: agreeing support, then the cycle check once frames are joined ---
  // T_F_G, the pose of frame G in frame F (F the lower id) implied by a measurement.
  const auto frame_offset = [&](const Measurement& m) {
    const Node& from = *map.FindNode(m.from);
    const Node& to = *map.FindNode(m.to);
    const Pose2 T_from_frame_to_frame = from.pose * m.T_from_to * to.pose.inverse();
    return from.frame < to.frame ? T_from_frame_to_frame : T_from_frame_to_frame.inverse();
  };
  std::map<std::pair<FrameId, FrameId>, std::vector<int>> groups;
  for (int k = 0; k < static_cast<int>(across_matches.size()); ++k) {
    const FrameId fa = map.FindNode(across_matches[k].from)->frame;
    const FrameId fb = map.FindNode(across_matches[k].to)->frame;
    groups[std::minmax(fa, fb)].push_back(k);
  }
  struct Accepted {
    int support = 0;
    double inlier_fraction = 0.0;
    std::vector<int> members;
  };
  std::vector<Accepted> accepted_groups;
  for (const auto& [frames, members] : groups) {
    std::vector<Pose2> offsets;
    for (int k : members) offsets.push_back(frame_offset(across_matches[k]));
    // The lower-frame and higher-frame node of a measurement.
    const auto sides = [&](int k) {
      const Measurement& m = across_matches[k];
      return map.FindNode(m.from)->frame == frames.first ? std::make_pair(m.from, m.to)
                                                         : std::make_pair(m.to, m.from);
    };
    int best = -1;
    int best_support = 0;
    double best_inliers = -1.0;
    std::vector<int> best_agreeing;
    for (size_t x = 0; x < members.size(); ++x) {
      std::vector<int> agreeing;
      std::set<NodeId> low_nodes, high_nodes;
      for (size_t y = 0; y < members.size(); ++y) {
        const double dt = (offsets[x].translation() - offsets[y].translation()).norm();
        if (dt > options.cross_frame_agreement_m ||
            RotationDistance(offsets[x], offsets[y]) > options.cross_frame_agreement_rad) {
          continue;
        }
        agreeing.push_back(members[y]);
        const auto [low, high] = sides(members[y]);
        low_nodes.insert(low);
        high_nodes.insert(high);
      }
      // Independent support: as many as there are distinct nodes on the sparser side.
      const int support = static_cast<int>(std::min(low_nodes.size(), high_nodes.size()));
      const double inliers = across_matches[members[x]].inlier_fraction;
      if (support > best_support || (support == best_support && inliers > best_inliers)) {
        best = static_cast<int>(x);
        best_support = support;
        best_inliers = inliers;
        best_agreeing = std::move(agreeing);
      }
    }
    const bool strong = best >= 0 && (best_support >= options.min_cross_frame_support ||
                                      best_inliers >= options.single_match_inlier_fraction);
    if (!strong) {
      stats.rejected_by_support += static_cast<int>(members.size());
      continue;
    }
    if (options.min_unlinked_support_spread_m > 0.0 &&
        linked_frames.Find(frame_index.at(frames.first)) !=
            linked_frames.Find(frame_index.at(frames.second))) {
      std::vector<NodeId> low_side, high_side;
      for (int k : best_agreeing) {
        const auto [low, high] = sides(k);
        low_side.push_back(low);
        high_side.push_back(high);
      }
      if (std::max(lateral_spread(low_side), lateral_spread(high_side)) <
          options.min_unlinked_support_spread_m) {
        stats.rejected_by_spread += static_cast<int>(members.size());
        continue;
      }
    }
    stats.rejected_by_support += static_cast<int>(members.size() - best_agreeing.size());
    accepted_groups.push_back(Accepted{best_support, best_inliers, std::move(best_agreeing)});
  }
  std::stable_sort(accepted_groups.begin(), accepted_groups.end(),
                   [](const Accepted& x, const Accepted& y) {
                     return x.support > y.support ||
                            (x.support == y.support && x.inlier_fraction > y.inlier_fraction);
                   });
  for (const Accepted& group : accepted_groups) {
    for (int k : group.members) {
      absl::StatusOr<bool> ok = passes_cycle_check(across_matches[k]);
      if (!ok.ok()) return ok.status();
      if (*ok) {
        accept(across_matches[k], true, group.support);
      } else {
        ++stats.rejected_by_cycle_check;
      }
    }
  }

  // --- 4. Initial poses: frames placed breadth first by their first accepted constraint, the
  // verified loops before the measured links ---
  {
    std::map<FrameId, Pose2> frame_pose;  // T_component_frame
    std::vector<FrameLink> relations;
    for (const LoopConstraint& loop : result.loops) {
      if (loop.across_frames) relations.push_back(FrameLink{loop.from, loop.to, loop.T_from_to});
    }
    relations.insert(relations.end(), frame_links.begin(), frame_links.end());
    std::map<FrameId, std::vector<int>> frame_loops;
    for (int l = 0; l < static_cast<int>(relations.size()); ++l) {
      frame_loops[map.FindNode(relations[l].from)->frame].push_back(l);
      frame_loops[map.FindNode(relations[l].to)->frame].push_back(l);
    }
    for (FrameId root : map.FrameIds()) {
      if (frame_pose.count(root) > 0) continue;
      frame_pose[root] = Pose2();
      std::deque<FrameId> queue = {root};
      while (!queue.empty()) {
        const FrameId f = queue.front();
        queue.pop_front();
        for (int l : frame_loops[f]) {
          const FrameLink& loop = relations[l];
          const Node& from = *map.FindNode(loop.from);
          const Node& to = *map.FindNode(loop.to);
          const Pose2 T_fromframe_toframe = from.pose * loop.T_from_to * to.pose.inverse();
          if (from.frame == f && frame_pose.count(to.frame) == 0) {
            frame_pose[to.frame] = frame_pose[f] * T_fromframe_toframe;
            queue.push_back(to.frame);
          } else if (to.frame == f && frame_pose.count(from.frame) == 0) {
            frame_pose[from.frame] = frame_pose[f] * T_fromframe_toframe.inverse();
            queue.push_back(from.frame);
          }
        }
      }
    }
    for (int i = 0; i < n; ++i) {
      const Node& node = *table.node(map, i);
      graph.nodes[i].pose = frame_pose.at(node.frame) * node.pose;
    }
  }

  // --- Optimisation; switched-off loops are removed and the rest optimised again ---
  std::optional<PoseGraphResult> optimized;
  const auto optimize = [&]() -> absl::Status {
  for (int round = 0; round < options.max_rounds; ++round) {
    absl::StatusOr<PoseGraphResult> r = OptimizePoseGraph(graph, options.optimizer);
    if (!r.ok()) return r.status();
    ++stats.rounds;
    std::vector<int> removed;
    for (size_t e = 0; e < graph.edges.size(); ++e) {
      if (edge_loop[e] < 0) continue;
      LoopConstraint& loop = result.loops[edge_loop[e]];
      loop.switch_value = r->edges[e].switch_value;
      if (r->edges[e].rejected) removed.push_back(static_cast<int>(e));
    }
    optimized = *std::move(r);
    if (removed.empty() || round + 1 == options.max_rounds) {
      for (int e : removed) result.loops[edge_loop[e]].switched_off = true;
      stats.switched_off += static_cast<int>(removed.size());
      break;
    }
    // Drop them and start again from the poses reached.
    for (PoseGraphNode& node : graph.nodes) node.pose = optimized->poses.at(node.id);
    PoseGraph kept;
    kept.nodes = graph.nodes;
    std::vector<int> kept_loop;
    for (size_t e = 0; e < graph.edges.size(); ++e) {
      if (std::find(removed.begin(), removed.end(), static_cast<int>(e)) != removed.end()) {
        result.loops[edge_loop[e]].switched_off = true;
        continue;
      }
      kept.edges.push_back(graph.edges[e]);
      kept_loop.push_back(edge_loop[e]);
    }
    stats.switched_off += static_cast<int>(removed.size());
    graph = std::move(kept);
    edge_loop = std::move(kept_loop);
  }
  return absl::OkStatus();
  };
  if (absl::Status s = optimize(); !s.ok()) return s;

  // --- 5. Loops by proximity in the optimised poses ---
  // Frames joined by links or loops, and drifted stretches of one frame, bring places near each
  // other that the local poses kept apart. Node pairs of one component within loop_radius_m in
  // the optimised poses, not tried yet and more than min_hops constraints apart, are matched
  // with their optimised relative pose as the seed (across frames with the cross-frame filters;
  // no support is needed, the cycle check sees the component), and the graph optimised again.
  std::set<std::pair<int, int>> tried;
  for (const auto& [ia, ib] : within) tried.insert(std::minmax(ia, ib));
  for (const auto& [ia, ib] : across) tried.insert(std::minmax(ia, ib));
  for (int pass = 0; pass < options.proximity_passes && options.max_candidates_per_node > 0;
       ++pass) {
    std::map<NodeId, int> component_of;
    for (int c = 0; c < static_cast<int>(optimized->components.size()); ++c) {
      for (NodeId id : optimized->components[c]) component_of[id] = c;
    }
    const auto position = [&](int i) { return optimized->poses.at(table.ids[i]).translation(); };
    const double cell = options.loop_radius_m;
    std::map<std::pair<int64_t, int64_t>, std::vector<int>> grid;
    const auto cell_of = [&](const Eigen::Vector2d& p) {
      return std::make_pair(static_cast<int64_t>(std::floor(p.x() / cell)),
                            static_cast<int64_t>(std::floor(p.y() / cell)));
    };
    for (int i = 0; i < n; ++i) {
      if (!table.node(map, i)->scan.points.empty()) grid[cell_of(position(i))].push_back(i);
    }
    std::vector<std::pair<int, int>> near;
    for (int ib = 0; ib < n; ++ib) {
      if (table.node(map, ib)->scan.points.empty()) continue;
      const std::set<int> near_in_graph = within_hops(ib);
      const auto [cx, cy] = cell_of(position(ib));
      std::vector<std::pair<double, int>> close;
      for (int64_t dx = -1; dx <= 1; ++dx) {
        for (int64_t dy = -1; dy <= 1; ++dy) {
          auto it = grid.find({cx + dx, cy + dy});
          if (it == grid.end()) continue;
          for (int ia : it->second) {
            if (ia >= ib || near_in_graph.count(ia) > 0 || tried.count({ia, ib}) > 0 ||
                component_of.at(table.ids[ia]) != component_of.at(table.ids[ib])) {
              continue;
            }
            const double d = (position(ia) - position(ib)).norm();
            if (d <= options.loop_radius_m) close.emplace_back(d, ia);
          }
        }
      }
      std::sort(close.begin(), close.end());
      if (static_cast<int>(close.size()) > options.max_candidates_per_node) {
        close.resize(options.max_candidates_per_node);
      }
      for (const auto& [d, ia] : close) {
        near.emplace_back(ia, ib);
        tried.insert({ia, ib});
      }
    }
    stats.candidates_proximity += static_cast<int>(near.size());
    int accepted_here = 0;
    for (const auto& [ia, ib] : near) {
      const bool across_frames = table.node(map, ia)->frame != table.node(map, ib)->frame;
      const Pose2 seed = Pose2::Between(optimized->poses.at(table.ids[ia]),
                                        optimized->poses.at(table.ids[ib]));
      std::optional<Measurement> m = match(ia, ib, across_frames, seed);
      if (!m.has_value()) continue;
      ++stats.matched;
      absl::StatusOr<bool> ok = passes_cycle_check(*m);
      if (!ok.ok()) return ok.status();
      if (!*ok) {
        ++stats.rejected_by_cycle_check;
        continue;
      }
      accept(*m, across_frames, 0);
      ++accepted_here;
    }
    if (accepted_here == 0) break;
    for (PoseGraphNode& node : graph.nodes) node.pose = optimized->poses.at(node.id);
    if (absl::Status s = optimize(); !s.ok()) return s;
  }
  stats.accepted -= stats.switched_off;

  result.global_poses = optimized->poses;
  result.num_components = static_cast<int>(optimized->components.size());
  for (int c = 0; c < result.num_components; ++c) {
    for (NodeId id : optimized->components[c]) result.component[id] = c;
  }
  result.summary = optimized->summary;
  return result;
}

}  // namespace panoloc::core

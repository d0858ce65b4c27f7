#include "core/verified_relocalization.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>
#include <tuple>
#include <utility>

#include "absl/base/internal/raw_logging.h"
#include "absl/container/flat_hash_map.h"
#include "core/dp_matcher.h"
#include "core/place_signature.h"
#include "core/pose2.h"
#include "core/relative_localization.h"
#include "core/scan_points.h"

namespace panoloc::core {
namespace {

// Two hypotheses are at different places: other frames, or farther apart than the distinct
// thresholds within one frame.
bool Distinct(const PoseHypothesis& a, const PoseHypothesis& b, const VerificationOptions& o) {
  if (a.frame != b.frame) return true;
  return (a.pose.translation() - b.pose.translation()).norm() > o.distinct_translation_m ||
         std::abs(NormalizeAngle(a.pose.phi() - b.pose.phi())) > o.distinct_rotation_rad;
}

// The same place (the refinements of two DP hypotheses converged together).
bool Same(const PoseHypothesis& a, const PoseHypothesis& b, const VerificationOptions& o) {
  return a.frame == b.frame &&
         (a.pose.translation() - b.pose.translation()).norm() <= 0.25 * o.distinct_translation_m &&
         std::abs(NormalizeAngle(a.pose.phi() - b.pose.phi())) <= 0.25 * o.distinct_rotation_rad;
}

// The frame covariance of a hypothesis whose verification found the translation along `w_node`
// (unit, in the node's frame) unbound by the points: its variance along that direction, rotated
// into the frame, is raised to at least min_sigma_m^2, as VerifyMatch raises the relative
// covariance of a partial match (6.2.2).
void RaiseAlong(const Eigen::Vector2d& w_node, double node_phi, double min_sigma_m,
                Eigen::Matrix3d& covariance) {
  const double c = std::cos(node_phi), s = std::sin(node_phi);
  const Eigen::Vector2d w(c * w_node.x() - s * w_node.y(), s * w_node.x() + c * w_node.y());
  const double along = w.dot(covariance.topLeftCorner<2, 2>() * w);
  const double wanted = min_sigma_m * min_sigma_m;
  if (along < wanted) covariance.topLeftCorner<2, 2>() += (wanted - along) * w * w.transpose();
}

// Whether the node has points to verify against: its scan's, or its raw scan's (a stored map
// keeps the raw samples, not the points).
bool HasPoints(const Node& node) {
  return !node.scan.points.empty() || (node.raw_scan.has_value() && !node.raw_scan->empty());
}

// The index of the node's points (see HasPoints).
PointIndex NodeIndex(const Node& node, const PointMatchOptions& options) {
  if (!node.scan.points.empty() || !node.raw_scan.has_value()) {
    return PointIndex(node.scan.points, options);
  }
  return PointIndex(MakeScanPoints(*node.raw_scan), options);
}

// Whether a position lies within 3 sigma of the prior's (see VerifiedRelocalizationOptions::
// prior); `slack_m2` is added to the variance along both axes.
bool WithinPrior(const PoseHypothesis& prior, FrameId frame, const Pose2& pose,
                 const Eigen::Matrix3d& covariance, double slack_m2) {
  if (frame != prior.frame) return false;
  const Eigen::Vector2d d = pose.translation() - prior.pose.translation();
  const Eigen::Matrix2d c = prior.covariance.topLeftCorner<2, 2>() +
                            covariance.topLeftCorner<2, 2>() +
                            (1e-6 + slack_m2) * Eigen::Matrix2d::Identity();
  return d.dot(c.ldlt().solve(d)) <= 9.0;
}

// Adds an accepted hypothesis; two refined to the same place are one, the better verified one
// stays.
void AddAccepted(VerifiedRelocalizationHypothesis v, const VerificationOptions& o,
                 std::vector<VerifiedRelocalizationHypothesis>& accepted) {
  auto same = std::find_if(accepted.begin(), accepted.end(),
                           [&](const VerifiedRelocalizationHypothesis& a) {
                             return Same(a.hypothesis, v.hypothesis, o);
                           });
  if (same == accepted.end()) {
    accepted.push_back(std::move(v));
  } else if (v.evidence.score > same->evidence.score) {
    *same = std::move(v);
  }
}

// Ranks the accepted hypotheses by verified score, sets the ambiguity flag and the confidence
// from those scores, and keeps the best max_hypotheses.
void RankVerified(std::vector<VerifiedRelocalizationHypothesis> accepted, int scan_segments,
                  const VerifiedRelocalizationOptions& options,
                  VerifiedRelocalizationResult& result) {
  std::stable_sort(
      accepted.begin(), accepted.end(),
      [](const VerifiedRelocalizationHypothesis& a, const VerifiedRelocalizationHypothesis& b) {
        return a.evidence.score > b.evidence.score;
      });
  if (!accepted.empty()) {
    const VerifiedRelocalizationHypothesis& best = accepted.front();
    const double s1 = best.evidence.score;
    double s2 = 0.0;  // the best distinct runner-up's score
    for (size_t i = 1; i < accepted.size(); ++i) {
      if (Distinct(best.hypothesis, accepted[i].hypothesis, options.verification)) {
        s2 = std::max(0.0, accepted[i].evidence.score);
        break;
      }
    }
    // A weak best (few inliers) is no confident answer either: the right place may be among
    // the nodes that were not searched, and nothing at hand contradicts the best.
    result.best_score = s1;
    result.runner_up_score = s2;
    result.ambiguous =
        (s2 > 0.0 && s2 >= options.ambiguity_ratio * s1) || s1 < options.min_confident_score;
    const double s = std::max(s1, 1.0);
    const double margin = std::clamp(1.0 - s2 / s, 0.0, 1.0);
    const std::array<double, 6> x = {1.0,
                                     margin,
                                     best.evidence.InlierFraction(),
                                     best.evidence.ViolationFraction(),
                                     std::log(s / 100.0),
                                     std::log(std::max(scan_segments, 1))};
    double z = 0.0;
    for (size_t i = 0; i < x.size(); ++i) z += options.confidence_weights[i] * x[i];
    result.confidence = 1.0 / (1.0 + std::exp(-z));
    result.confident = !result.ambiguous && result.confidence >= options.min_confidence;
  }
  if (static_cast<int>(accepted.size()) > options.max_hypotheses) {
    accepted.resize(options.max_hypotheses);
  }
  result.hypotheses = std::move(accepted);
}

// The caller's check, asked by every worker before each unit of work; the first failure stops
// them all and is kept. Thread-safe.
class StopFlag {
 public:
  explicit StopFlag(const RelocalizationCheck& check) : check_(check) {}
  // False once a check failed (this one or an earlier one).
  bool Check() {
    if (stopped_.load(std::memory_order_acquire)) return false;
    if (!check_) return true;
    absl::Status s = check_();
    if (s.ok()) return true;
    std::lock_guard<std::mutex> lock(mu_);
    if (status_.ok()) status_ = std::move(s);
    stopped_.store(true, std::memory_order_release);
    return false;
  }
  absl::Status status() {
    std::lock_guard<std::mutex> lock(mu_);
    return status_;
  }

 private:
  const RelocalizationCheck& check_;
  std::atomic<bool> stopped_{false};
  std::mutex mu_;
  absl::Status status_;
};

// Runs work(0) ... work(n - 1), thread t of `threads` taking t, t + threads, ...; each item only
// after stop.Check() passed.
void ForEachShared(size_t n, int threads, StopFlag& stop, const std::function<void(size_t)>& work) {
  const size_t used = std::min(static_cast<size_t>(std::max(threads, 1)), std::max<size_t>(n, 1));
  const auto share = [&](size_t k) {
    for (size_t i = k; i < n; i += used) {
      if (!stop.Check()) return;
      work(i);
    }
  };
  std::vector<std::thread> workers;
  workers.reserve(used - 1);
  for (size_t k = 1; k < used; ++k) workers.emplace_back(share, k);
  share(0);
  for (std::thread& w : workers) w.join();
}

}  // namespace

absl::Status Validate(const VerifiedRelocalizationOptions& o) {
  if (absl::Status s = Validate(o.relocalization); !s.ok()) return s;
  if (absl::Status s = Validate(o.verification); !s.ok()) return s;
  if (o.max_hypotheses < 1) return absl::InvalidArgumentError("max_hypotheses must be >= 1");
  if (o.max_candidates < 0 || o.max_verified < 0) {
    return absl::InvalidArgumentError("max_candidates and max_verified must be >= 0");
  }
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError("ambiguity_ratio must be in (0, 1]");
  }
  if (!(o.min_confident_score >= 0.0) || !std::isfinite(o.min_confident_score)) {
    return absl::InvalidArgumentError("min_confident_score must be finite and >= 0");
  }
  for (double w : o.confidence_weights) {
    if (!std::isfinite(w)) return absl::InvalidArgumentError("confidence_weights must be finite");
  }
  if (!(o.min_confidence >= 0.0 && o.min_confidence <= 1.0)) {
    return absl::InvalidArgumentError("min_confidence must be in [0, 1]");
  }
  return absl::OkStatus();
}

VerifiedRelocalizationOptions VerifiedRelocalizationOptionsForSensor(const SensorInfo& sensor) {
  const EngineOptions engine = EngineOptionsForSensor(sensor, EngineMode::kMapping);
  VerifiedRelocalizationOptions options;
  options.relocalization.matcher = engine.matcher;
  options.relocalization.min_similarity = engine.min_similarity;
  options.relocalization.scan_angle_offset_sigma_steps = engine.scan_angle_offset_sigma_steps;
  options.relocalization.scan_heading_sigma_rad = engine.scan_heading_sigma_rad;
  options.relocalization.scan_range_drift_sigma_m = engine.scan_range_drift_sigma_m;
  options.verification = engine.verification;
  return options;
}

VerifiedRelocalizationResult VerifyRelocalization(const SegmentScan& scan, const GraphMap& map,
                                                  const RelocalizationResult& dp,
                                                  const VerifiedRelocalizationOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid VerifiedRelocalizationOptions");
  VerifiedRelocalizationResult result;
  result.nodes_matched = dp.nodes_matched;
  result.map_nodes = dp.map_nodes;
  if (scan.points.empty() || dp.hypotheses.empty()) return result;
  const VerificationOptions& vo = options.verification;
  const RelativeLocalizationOptions& localization = options.relocalization.matcher.localization;
  const PointIndex scan_index(scan.points, vo.points);
  absl::flat_hash_map<NodeId, PointIndex> node_index;
  const MatchResult no_dp;  // the hypothesis comes in as a seed, not as the DP's of one pair

  std::vector<VerifiedRelocalizationHypothesis> accepted;
  for (size_t rank = 0; rank < dp.hypotheses.size(); ++rank) {
    const PoseHypothesis& h = dp.hypotheses[rank];
    const Node* node = map.FindNode(h.node);
    if (node == nullptr || !HasPoints(*node)) continue;
    auto it = node_index.find(node->id);
    if (it == node_index.end())
      it = node_index.emplace(node->id, NodeIndex(*node, vo.points)).first;
    // The hypothesis's pose is node.pose (+) T_node_scan (6.28); its relative pose is the seed.
    const Pose2 seed = node->pose.inverse() * h.pose;
    const VerifiedMatch verified = VerifyMatch(scan, node->scan, scan_index, it->second, no_dp,
                                               std::nullopt, vo, localization, {&seed, 1});
    ++result.verified;
    const VerifiedHypothesis* best = verified.best();
    if (best == nullptr) {
      ++result.rejected;
      continue;
    }
    VerifiedRelocalizationHypothesis v;
    v.dp_rank = static_cast<int>(rank);
    v.evidence = best->evidence;
    v.hypothesis = h;
    v.hypothesis.pose = node->pose * best->relative.T_ref_test;
    v.hypothesis.status = best->relative.status;
    if (best->relative.status == LocalizationStatus::kPartial) {
      // Unbound along the normal of the well-determined direction (6.25).
      const Eigen::Vector2d& d = best->relative.well_determined_direction;
      RaiseAlong(Eigen::Vector2d(-d.y(), d.x()), node->pose.phi(),
                 localization.max_translation_sigma_m, v.hypothesis.covariance);
    }
    AddAccepted(std::move(v), vo, accepted);
  }
  RankVerified(std::move(accepted), scan.size(), options, result);
  return result;
}

VerifiedRelocalizationResult RelocalizeVerified(const SegmentScan& scan, const GraphMap& map,
                                                const VerifiedRelocalizationOptions& options) {
  absl::StatusOr<VerifiedRelocalizationResult> result =
      RelocalizeVerified(scan, map, options, RelocalizationCheck());
  ABSL_RAW_CHECK(result.ok(), "RelocalizeVerified without a check failed");
  return *std::move(result);
}

RelocalizationIndex::RelocalizationIndex(const GraphMap& map,
                                         const VerifiedRelocalizationOptions& options) {
  for (NodeId id : map.NodeIds()) {
    const Node& node = *map.FindNode(id);
    signatures_.emplace(id, ComputePlaceSignature(node.scan, options.relocalization.signature));
    if (HasPoints(node)) points_.emplace(id, NodeIndex(node, options.verification.points));
  }
}

const PlaceSignature* RelocalizationIndex::signature(NodeId id) const {
  auto it = signatures_.find(id);
  return it == signatures_.end() ? nullptr : &it->second;
}

const PointIndex* RelocalizationIndex::points(NodeId id) const {
  auto it = points_.find(id);
  return it == points_.end() ? nullptr : &it->second;
}

absl::StatusOr<VerifiedRelocalizationResult> RelocalizeVerified(
    const SegmentScan& scan, const GraphMap& map, const VerifiedRelocalizationOptions& options,
    const RelocalizationCheck& check) {
  return RelocalizeVerified(scan, map, options, check, nullptr);
}

absl::StatusOr<VerifiedRelocalizationResult> RelocalizeVerified(
    const SegmentScan& scan, const GraphMap& map, const VerifiedRelocalizationOptions& options,
    const RelocalizationCheck& check, const RelocalizationIndex* index) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid VerifiedRelocalizationOptions");
  VerifiedRelocalizationResult result;
  const std::vector<NodeId> ids = map.NodeIds();
  result.map_nodes = static_cast<int>(ids.size());
  if (scan.points.empty() || scan.segments.empty() || ids.empty()) return result;
  const VerificationOptions& vo = options.verification;
  const RelocalizationOptions& ro = options.relocalization;
  StopFlag stop(check);
  if (!stop.Check()) return stop.status();

  // The candidates: the nodes of the highest place signature scores, ties in node order.
  const PlaceSignature query = ComputePlaceSignature(scan, ro.signature);
  std::vector<std::pair<double, int>> scored;
  scored.reserve(ids.size());
  for (size_t k = 0; k < ids.size(); ++k) {
    const Node& node = *map.FindNode(ids[k]);
    if (!HasPoints(node)) continue;
    if (options.prior.has_value() && node.frame != options.prior->frame) continue;
    const PlaceSignature* stored = index != nullptr ? index->signature(node.id) : nullptr;
    const double score =
        stored != nullptr
            ? PlaceSignatureScore(query, *stored, ro.signature)
            : PlaceSignatureScore(query, ComputePlaceSignature(node.scan, ro.signature),
                                  ro.signature);
    scored.emplace_back(score, static_cast<int>(k));
  }
  const size_t keep = options.max_candidates > 0 && !options.prior.has_value()
                          ? std::min(scored.size(), static_cast<size_t>(options.max_candidates))
                          : scored.size();
  std::partial_sort(scored.begin(), scored.begin() + keep, scored.end(),
                    [](const auto& a, const auto& b) {
                      return a.first > b.first || (a.first == b.first && a.second < b.second);
                    });
  scored.resize(keep);
  if (!stop.Check()) return stop.status();

  // Each candidate by the DP alone (no floor shared across references: a right node whose Q is
  // well below a wrong one's is still searched to the end), with the more and weaker hypotheses
  // that verification wants (VerificationOptions::dp_hypotheses), each verified; a hypothesis
  // whose segments fail to localize it comes in with its lock's transform, which the
  // refinement corrects (VerifyMatch). The candidates are independent, so threads share them
  // out without changing the result.
  MatcherOptions matcher = ro.matcher;
  matcher.prior.reset();
  matcher.max_hypotheses = std::max(matcher.max_hypotheses, vo.dp_hypotheses);
  matcher.min_hypothesis_ratio = std::min(matcher.min_hypothesis_ratio, vo.dp_hypothesis_ratio);
  const int threads = std::max(1, ro.matcher.num_threads);
  std::vector<MatchResult> dp(scored.size());
  ForEachShared(scored.size(), threads, stop, [&](size_t c) {
    dp[c] = MatchScans(scan, map.FindNode(ids[scored[c].second])->scan, matcher);
  });
  if (!stop.Check()) return stop.status();
  result.nodes_matched = static_cast<int>(scored.size());
  // (Q, candidate, hypothesis): the DP's hypotheses over all candidates.
  std::vector<std::tuple<double, int, int>> all;
  for (size_t c = 0; c < scored.size(); ++c) {
    const Node& node = *map.FindNode(ids[scored[c].second]);
    for (size_t i = 0; i < dp[c].hypotheses.size(); ++i) {
      const MatchHypothesis& h = dp[c].hypotheses[i];
      if (options.prior.has_value() &&
          !WithinPrior(*options.prior, node.frame,
                       node.pose * (h.relative.status == LocalizationStatus::kFailed
                                        ? h.T_lock
                                        : h.relative.T_ref_test),
                       node.covariance, 0.25)) {
        continue;
      }
      all.emplace_back(h.q, static_cast<int>(c), static_cast<int>(i));
    }
  }
  // The best max_verified of them by Q (5.5), ties in candidate order, are verified.
  const size_t verify = options.max_verified > 0
                            ? std::min(all.size(), static_cast<size_t>(options.max_verified))
                            : all.size();
  std::partial_sort(all.begin(), all.begin() + verify, all.end(), [](const auto& a, const auto& b) {
    return std::get<0>(a) > std::get<0>(b) ||
           (std::get<0>(a) == std::get<0>(b) &&
            std::tie(std::get<1>(a), std::get<2>(a)) < std::tie(std::get<1>(b), std::get<2>(b)));
  });
  std::vector<MatchResult> chosen(scored.size());
  for (size_t j = 0; j < verify; ++j) {
    const auto& [key, c, i] = all[j];
    chosen[c].hypotheses.push_back(dp[c].hypotheses[i]);
  }
  std::vector<size_t> to_verify;
  for (size_t c = 0; c < scored.size(); ++c) {
    if (!chosen[c].empty()) to_verify.push_back(c);
  }
  const PointIndex scan_index(scan.points, vo.points);
  std::vector<VerifiedMatch> verified(to_verify.size());
  ForEachShared(to_verify.size(), threads, stop, [&](size_t t) {
    const size_t c = to_verify[t];
    const Node& node = *map.FindNode(ids[scored[c].second]);
    const PointIndex* stored = index != nullptr ? index->points(node.id) : nullptr;
    std::optional<PointIndex> made;
    if (stored == nullptr) made.emplace(NodeIndex(node, vo.points));
    verified[t] = VerifyMatch(scan, node.scan, scan_index, stored != nullptr ? *stored : *made,
                              chosen[c], std::nullopt, vo, matcher.localization);
  });
  if (!stop.Check()) return stop.status();
  // Merged in candidate order, as one thread would have found them.
  std::vector<VerifiedRelocalizationHypothesis> accepted;
  for (size_t t = 0; t < to_verify.size(); ++t) {
    const Node& node = *map.FindNode(ids[scored[to_verify[t]].second]);
    for (size_t i = 0; i < verified[t].hypotheses.size(); ++i) {
      const VerifiedHypothesis& h = verified[t].hypotheses[i];
      ++result.verified;
      if (!h.accepted) {
        ++result.rejected;
        continue;
      }
      VerifiedRelocalizationHypothesis v;
      v.evidence = h.evidence;
      v.dp_rank = static_cast<int>(i);
      PoseHypothesis& p = v.hypothesis;
      p.node = node.id;
      p.frame = node.frame;
      // (6.28)-(6.30): the node's pose and covariance, then the verified displacement.
      const PoseWithCovariance X =
          Concatenate({node.pose, node.covariance}, {h.relative.T_ref_test, h.relative.covariance});
      p.pose = X.pose;
      p.covariance = X.covariance;
      p.status = h.relative.status;
      p.q = h.q;
      const int smaller = std::min(scan.size(), node.scan.size());
      p.similarity = smaller > 0 ? h.q / smaller : 0.0;
      if (options.prior.has_value() &&
          !WithinPrior(*options.prior, p.frame, p.pose, p.covariance, 0.0)) {
        continue;
      }
      AddAccepted(std::move(v), vo, accepted);
    }
  }
  RankVerified(std::move(accepted), scan.size(), options, result);
  return result;
}

}  // namespace panoloc::core

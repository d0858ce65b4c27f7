#include "core/verified_relocalization.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <Eigen/Core>

#include "absl/base/internal/raw_logging.h"
#include "absl/container/flat_hash_map.h"
#include "core/dp_matcher.h"
#include "core/pose2.h"
#include "core/relative_localization.h"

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

}  // namespace

absl::Status Validate(const VerifiedRelocalizationOptions& o) {
  if (absl::Status s = Validate(o.relocalization); !s.ok()) return s;
  if (absl::Status s = Validate(o.verification); !s.ok()) return s;
  if (o.max_hypotheses < 1) return absl::InvalidArgumentError("max_hypotheses must be >= 1");
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError("ambiguity_ratio must be in (0, 1]");
  }
  if (!(o.confidence_full_margin > 0.0 && o.confidence_full_margin <= 1.0)) {
    return absl::InvalidArgumentError("confidence_full_margin must be in (0, 1]");
  }
  return absl::OkStatus();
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
    if (node == nullptr || node->scan.points.empty()) continue;
    auto it = node_index.find(node->id);
    if (it == node_index.end()) {
      it = node_index.emplace(node->id, PointIndex(node->scan.points, vo.points)).first;
    }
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
    // Two DP hypotheses refined to the same place are one; the better verified one stays.
    auto same = std::find_if(accepted.begin(), accepted.end(),
                             [&](const VerifiedRelocalizationHypothesis& a) {
                               return Same(a.hypothesis, v.hypothesis, vo);
                             });
    if (same == accepted.end()) {
      accepted.push_back(std::move(v));
    } else if (v.evidence.score > same->evidence.score) {
      *same = std::move(v);
    }
  }
  std::stable_sort(accepted.begin(), accepted.end(),
                   [](const VerifiedRelocalizationHypothesis& a,
                      const VerifiedRelocalizationHypothesis& b) {
                     return a.evidence.score > b.evidence.score;
                   });
  if (!accepted.empty()) {
    const VerifiedRelocalizationHypothesis& best = accepted.front();
    const double s1 = best.evidence.score;
    double s2 = 0.0;  // the best distinct runner-up's score
    for (size_t i = 1; i < accepted.size(); ++i) {
      if (Distinct(best.hypothesis, accepted[i].hypothesis, vo)) {
        s2 = std::max(0.0, accepted[i].evidence.score);
        break;
      }
    }
    result.ambiguous = s2 > 0.0 && s2 >= options.ambiguity_ratio * s1;
    if (!result.ambiguous && s1 > 0.0) {
      const double margin = 1.0 - s2 / s1;
      result.confidence = std::clamp(margin / options.confidence_full_margin, 0.0, 1.0);
    }
  }
  if (static_cast<int>(accepted.size()) > options.max_hypotheses) {
    accepted.resize(options.max_hypotheses);
  }
  result.hypotheses = std::move(accepted);
  return result;
}

VerifiedRelocalizationResult RelocalizeVerified(const SegmentScan& scan, const GraphMap& map,
                                                const VerifiedRelocalizationOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid VerifiedRelocalizationOptions");
  return VerifyRelocalization(scan, map, Relocalize(scan, map, options.relocalization), options);
}

}  // namespace panoloc::core

#ifndef PANOLOC_CORE_VERIFIED_MATCH_H_
#define PANOLOC_CORE_VERIFIED_MATCH_H_

#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/correlative_search.h"
#include "core/dp_matcher.h"
#include "core/line_segment.h"
#include "core/point_matcher.h"
#include "core/pose2.h"
#include "core/relative_localization.h"

namespace panoloc::core {

// A scan-to-scan match whose hypotheses were refined and verified at point level
// (core/point_matcher.h). The hypotheses come from the DP (chapter 5) and from seeds that a
// motion prior gives (odometry, the last motion); each is refined by the point-level ICP, the
// segments are paired anew at the refined pose and localized (6.12)-(6.18) for the status
// (complete / partial, 6.2.2) and the covariance, and the point evidence is the score.

struct VerificationOptions {
  PointMatchOptions points;
  // Refine the pose at point level (true), or only verify the DP's pose (false).
  bool refine = true;
  // A hypothesis is accepted when the inliers are at least this fraction of the visible points
  // (both directions), in [0, 1] ...
  double min_inlier_fraction = 0.5;
  // ... the violations at most this fraction, in [0, 1] (people walking by put points of
  // one scan where the other's beams passed: a correct match in the simulated office with six
  // people reaches 0.11 to 0.18, wrong ones 0.3 and more) ...
  double max_violation_fraction = 0.25;
  // ... and at least this many points are inliers, >= 0.
  int min_inliers = 20;
  // Segments pair at the refined pose when their normals differ by at most this (radians, > 0),
  // the test segment's mean lies within max_pair_distance_m of the reference line (metres, > 0),
  // and their extents along the line overlap or come within max_pair_gap_m (metres, >= 0).
  double max_pair_angle_rad = 0.08726646259971647;  // 5 degrees
  double max_pair_distance_m = 0.1;
  double max_pair_gap_m = 0.3;
  // Two verified hypotheses are distinct beyond these (as MatcherOptions::distinct_*).
  double distinct_translation_m = 0.25;
  double distinct_rotation_rad = 0.17453292519943295;  // 10 degrees
  // The match is ambiguous when a distinct accepted hypothesis scores at least this fraction of
  // the best one, in (0, 1]. 0.8 rather than the DP's 0.9: the verified score of a corridor's
  // aliases differs by the few points on its doors and ends, and 0.8 flags most of them (on the
  // development logs intel and ACES, no guess: confident-wrong pairs 17 -> 10 and 22 -> 8,
  // with no loss of correct ones).
  double ambiguity_ratio = 0.8;
  // The DP reports at least this many hypotheses (>= 1) down to this fraction of the best Q (in
  // (0, 1]) for verification: the right one is often not the DP's best on a 180 degree scan
  // (on intel and ACES, no guess: 3 / 0.8 -> 8 / 0.5 raises the success from 88.3 / 61.3 % to
  // 90.1 / 68.1 %).
  int dp_hypotheses = 8;
  double dp_hypothesis_ratio = 0.5;
  // The map-based modes verify at most this many of a scan's candidates, the best by Q, >= 1.
  int max_map_candidates = 10;
  // ... and refine them too (true), or keep the DP's pose (false, the default: the relative
  // localization of (6.12)-(6.18) on a correct P_opt is the more precise estimate, and its
  // covariance is the one the NEES tests of chapter 7 hold it to; refined poses with it gave a
  // per-scan NEES of 8 to 11 against a band of 2.3 to 3.8 standing still in the simulator).
  bool refine_map_candidates = false;
  // When the DP's hypotheses and the prior leave the match unverified or ambiguous, seeds from
  // a correlative translation search at the DP's rotations (core/correlative_search.h) are
  // verified too.
  bool correlative_search = true;
  CorrelativeSearchOptions search;
  // The chosen hypothesis's evidence is also tested along the weakest translatory direction of
  // its point-level information: moved by +/- unbound_shift_m (metres, >= 0; 0 = no test) along
  // it, the pose keeps at least unbound_keep_fraction (in (0, 1]) of its evidence (inlier minus
  // violation fraction) when the scene does not bind that direction: a corridor whose walls fade
  // out at the scanner's range, where the segments' slightly unequal angles and the ends of the
  // walls make the localization of (6.12)-(6.18) look complete. The match is then kPartial along
  // it (6.2.2), its standard deviation there at least max_translation_sigma_m. 0.5 m is twice
  // max_translation_sigma_m: a direction determined to that sigma loses evidence at two sigma.
  // 0.9 was chosen on the development logs intel and ACES (no guess: confident-wrong pairs
  // 13 -> 2 and 11 -> 1, no correct pair lost; 0.95 left 7 on ACES, 0.85 changed nothing more).
  double unbound_shift_m = 0.5;
  double unbound_keep_fraction = 0.9;
};

absl::Status Validate(const VerificationOptions& options);

// A motion prior for one match: the expected T_ref_test with its covariance. With `gate_chi2`
// > 0 hypotheses beyond that squared Mahalanobis distance are dropped (odometry); 0 uses the
// prior only as a seed and to break ties (a weak motion model).
struct MotionPrior {
  Pose2 T_ref_test;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  double gate_chi2 = 0.0;
};

struct VerifiedHypothesis {
  RelativePose relative;  // T_ref_test refined; status and covariance from the segments
  std::vector<SegmentPair> pairs;
  double q = 0.0;  // the DP's Q of the hypothesis it came from; 0 for a prior seed
  bool from_prior = false;
  PointMatchResult evidence;
  double prior_distance2 = 0.0;  // squared Mahalanobis distance from the prior, 0 without one
  bool accepted = false;
};

struct VerifiedMatch {
  // Accepted hypotheses first, each group by verified score, best first.
  std::vector<VerifiedHypothesis> hypotheses;
  bool ambiguous = false;
  // The chosen hypothesis, or null when none was accepted.
  const VerifiedHypothesis* best() const;
};

// The segment pairs that agree at `T_ref_test` (see VerificationOptions), each test segment with
// at most one reference segment and vice versa, the closest first.
std::vector<SegmentPair> PairsAtPose(const SegmentScan& test, const SegmentScan& ref,
                                     const Pose2& T_ref_test, const VerificationOptions& options);

// Refines and verifies the DP's hypotheses of `dp` and the prior's seed. `test_index` and
// `ref_index` index the points of `test` and `ref`. With a prior, the chosen hypothesis is the
// one nearest to it among the accepted ones scoring within ambiguity_ratio of the best (5.1.2).
VerifiedMatch VerifyMatch(const SegmentScan& test, const SegmentScan& ref,
                          const PointIndex& test_index, const PointIndex& ref_index,
                          const MatchResult& dp, const std::optional<MotionPrior>& prior,
                          const VerificationOptions& options,
                          const RelativeLocalizationOptions& localization,
                          std::span<const Pose2> extra_seeds = {});

// The rotations of the DP's hypotheses and of the prior, each once (within 1.5 degrees), for
// the correlative search.
std::vector<double> CandidateRotations(const MatchResult& dp,
                                       const std::optional<MotionPrior>& prior);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_VERIFIED_MATCH_H_

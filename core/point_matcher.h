#ifndef PANOLOC_CORE_POINT_MATCHER_H_
#define PANOLOC_CORE_POINT_MATCHER_H_

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/pose2.h"
#include "core/scan_points.h"

namespace panoloc::core {

// Point-level refinement and verification of a scan-to-scan hypothesis: evidence that the
// segment assignment of chapter 5 does not see. The DP scores how well segments agree; a wrong
// hypothesis in a repetitive or rectilinear place can pair walls well and still put points of
// one scan where the other scan's beams passed freely, or leave most points far from anything.
//
//   1. Refinement: a robust point-to-line ICP from the hypothesis (the test points against the
//      reference points, each with the normal of its neighbourhood; Cauchy weights; a
//      correspondence gate that shrinks over the iterations).
//   2. Evidence, in both directions (test into reference, reference into test): a point that the
//      other scan could have seen (inside its field of view and range) is an inlier when it lies
//      within inlier_distance_m of the other scan's points, a free-space violation when the
//      other scan's beam in its direction reached farther than the point by more than the
//      margin (the beam passed through the place where the point is), neutral otherwise
//      (occluded, or a gap).
//   3. The verified score: inliers minus violation_weight times violations, over both
//      directions.

struct PointMatchOptions {
  // At most this many test points take part in the refinement (evenly subsampled), >= 10.
  int max_points = 250;
  // Gauss-Newton iterations, >= 1.
  int max_iterations = 20;
  // The correspondence gate starts at this distance, metres (> 0) ...
  double initial_gate_m = 0.6;
  // ... shrinks by this factor per iteration, in (0, 1] ...
  double gate_shrink = 0.7;
  // ... down to this, metres, in (0, initial_gate_m].
  double final_gate_m = 0.15;
  // Scale of the Cauchy weight of a point-to-line residual, metres, > 0 ...
  double robust_scale_m = 0.03;
  // ... or this fraction of the current gate if larger, >= 0 (see RefineAndVerify).
  double robust_gate_fraction = 0.5;
  // A reference point's normal comes from its neighbours in scan order within this distance,
  // metres, > 0; a neighbourhood that is not line-like (ratio of the smaller to the larger
  // eigenvalue above max_normal_eigen_ratio, in (0, 1)) gives no normal and the point is used
  // point-to-point.
  double normal_radius_m = 0.6;
  double max_normal_eigen_ratio = 0.15;
  // Evidence: a point is an inlier within this distance of the other scan's points, metres, > 0.
  double inlier_distance_m = 0.08;
  // A free-space violation needs the other beam to pass the point by more than this, metres
  // (> 0), plus range_margin_fraction of the point's range (>= 0).
  double free_space_margin_m = 0.3;
  double range_margin_fraction = 0.05;
  // Weight of a violation against an inlier in the verified score, >= 0.
  double violation_weight = 3.0;
};

absl::Status Validate(const PointMatchOptions& options);

// The reference side of point matching: the points of one scan in a uniform grid, with the
// normals of their neighbourhoods. Built once per scan and reused for every hypothesis against
// it. Immutable after construction; thread-safe for concurrent reads.
class PointIndex {
 public:
  PointIndex() = default;
  PointIndex(const ScanPoints& points, const PointMatchOptions& options);

  bool empty() const { return points_.empty(); }
  const ScanPoints& points() const { return points_; }
  const Eigen::Vector2d& normal(int i) const { return normals_[i]; }
  bool has_normal(int i) const { return has_normal_[i] != 0; }

  // The point nearest to `p` within `radius_m`, or -1.
  int Nearest(const Eigen::Vector2d& p, double radius_m) const;
  // The measured range of the beam of this scan in the direction `bearing_rad` (the nearest
  // valid sample within 1.5 angular steps), or a negative value when there is none (outside
  // the field of view, a gap of invalid samples).
  double BeamRange(double bearing_rad) const;

 private:
  ScanPoints points_;
  std::vector<Eigen::Vector2d> normals_;
  std::vector<uint8_t> has_normal_;
  // A dense grid over the points' bounding box: cell c holds points cell_points_[cell_start_[c]
  // .. cell_start_[c + 1]); the cell grows for wide outdoor scans so that the grid stays small.
  double cell_m_ = 0.25;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();
  int width_ = 0, height_ = 0;
  std::vector<int> cell_start_;
  std::vector<int> cell_points_;
  double step_rad_ = 0.0;  // angular step for BeamRange
};

// The evidence of one direction (points of scan A moved into scan B's frame).
struct PointEvidence {
  int points = 0;      // points considered
  int visible = 0;     // inside B's field of view and range
  int inliers = 0;
  int violations = 0;
};

struct PointMatchResult {
  Pose2 T_ref_test;  // refined; ref_point = T_ref_test * test_point
  // Gauss-Newton information of the refinement, (J^T W J) / sigma^2 over the point-to-line
  // residuals, (x, y, phi); zero when refinement was not run. The residuals of neighbouring
  // points are correlated (a wall is one surface), so this overstates the certainty; callers
  // that need an honest covariance take it from the segments (6.12)-(6.18).
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  int correspondences = 0;  // in the last iteration
  double rms_m = 0.0;       // robust RMS point-to-line residual in the last iteration
  PointEvidence forward;    // test points in the reference
  PointEvidence backward;   // reference points in the test scan
  double score = 0.0;       // the verified score (see the file comment)

  // Inliers over the visible points of both directions, in [0, 1]; 0 when none is visible.
  double InlierFraction() const;
  // Violations over the visible points of both directions, in [0, 1].
  double ViolationFraction() const;
  std::string DebugString() const;
};

// Refines `initial` (ref_point = initial * test_point) by the robust point-to-line ICP of the
// file comment, then verifies the refined pose. `test_index` is the test scan's own index
// (for the backward evidence). Total: too few points or no correspondences leave the initial
// pose and give zero evidence. `options` must be valid (a CHECK).
PointMatchResult RefineAndVerify(const PointIndex& test_index, const PointIndex& ref_index,
                                 const Pose2& initial, const PointMatchOptions& options);

// Only the evidence of a pose, without refinement.
PointMatchResult Verify(const PointIndex& test_index, const PointIndex& ref_index,
                        const Pose2& T_ref_test, const PointMatchOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_POINT_MATCHER_H_

#ifndef PANOLOC_CORE_LINE_SEGMENT_H_
#define PANOLOC_CORE_LINE_SEGMENT_H_

#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/pose2.h"
#include "core/scan.h"
#include "core/scan_points.h"

namespace panoloc::core {

// A line segment l_i = [a, alpha, rho_s, rho_e] (4.2) together with the statistics of the scan
// points it was fitted to (4.6 to 4.10), which the statistical similarity measure (5.10 to 5.15)
// and the relative localization (6.14) need. Coordinates are those of the scan's sensor frame.
// Invariants: num_points >= 2; a_m >= 0; v2 = [cos alpha, sin alpha] is the unit normal pointing
// away from the sensor; v1 = [-sin alpha, cos alpha] points from the start to the end point, i.e.
// counter-clockwise as seen from the sensor; lambda1 >= lambda2 >= 0.
struct LineSegment {
  // Hesse normal form of the underlying line: cos(alpha) x + sin(alpha) y = a.
  double a_m = 0.0;
  double alpha_rad = 0.0;  // in [-pi, pi)
  // Angles of the start and end points seen from the sensor. rho_s_rad lies in the angle range of
  // the scan; rho_e_rad = rho_s_rad + the angular extent, so rho_e_rad > rho_s_rad even when a
  // segment of a panoramic scan crosses the +-pi seam.
  double rho_s_rad = 0.0;
  double rho_e_rad = 0.0;

  // Statistics of the M points (4.7 to 4.10), with the 1/(M-1) normalisation of (4.7).
  int num_points = 0;                                     // M
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();         // m (4.9)
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();   // C (4.8)
  double lambda1 = 0.0;                                   // variance along the line (4.6)
  double lambda2 = 0.0;                                   // variance across the line (4.6)
  Eigen::Vector2d v1 = Eigen::Vector2d::UnitY();          // direction (4.10)
  Eigen::Vector2d v2 = Eigen::Vector2d::UnitX();          // normal (4.10)

  // The first and last point projected onto the line.
  Eigen::Vector2d start_point = Eigen::Vector2d::Zero();
  Eigen::Vector2d end_point = Eigen::Vector2d::Zero();
  // Sample indices in the source scan of the first and last point (inclusive). For a segment of a
  // panoramic scan that crosses the seam, last_index < first_index and the points wrap around.
  int first_index = 0;
  int last_index = 0;

  double length_m() const { return (end_point - start_point).norm(); }
  // E_TLS = (M - 1) lambda2 (4.5).
  double tls_error() const { return (num_points - 1) * lambda2; }
  // Signed perpendicular distance of a point to the underlying line (4.4), positive away from
  // the sensor.
  double SignedDistance(const Eigen::Vector2d& p) const { return v2.dot(p) - a_m; }

  std::string DebugString() const;
};

// Orthogonal linear regression (total least squares) of (4.4) to (4.11) over `points` (at least
// two; a CHECK). The segment's extent comes from projecting the first and last point onto the
// fitted line, which fixes its direction; first_index and last_index are left 0.
LineSegment FitLineSegment(std::span<const Eigen::Vector2d> points);

// The same segment expressed in another frame: `T_new_old` maps points of the segment's current
// frame into the new one. Mean, covariance, eigenvectors, end points and [a, alpha, rho_s, rho_e]
// are transformed exactly; M, lambda1, lambda2 and the sample indices are unchanged. The normal
// v2 keeps pointing away from the sensor that observed the segment, so that the two faces of a
// thin wall stay distinguishable; hence a_m = v2 . m may be negative in the new frame (the line
// then passes behind the new origin as seen along v2).
LineSegment TransformSegment(const LineSegment& segment, const Pose2& T_new_old);

// A corner c_i(i+1) = [alpha_i, alpha_(i+1), r, rho] (4.12): the intersection of two successive
// segments whose directions differ by more than the threshold.
struct Corner {
  int first_segment = 0;   // index i into SegmentScan::segments
  int second_segment = 0;  // index i+1 (0 for the wrap-around pair of a panoramic scan)
  double alpha_first_rad = 0.0;
  double alpha_second_rad = 0.0;
  double r_m = 0.0;      // range of the intersection point (4.13)
  double rho_rad = 0.0;  // angle of the intersection point (4.13)
  Eigen::Vector2d point = Eigen::Vector2d::Zero();

  std::string DebugString() const;
};

// The ordered sequence L of line segments of one scan (4.2). Segments are sorted by rho_s_rad.
// A panoramic scan's sequence is cyclic: its last segment neighbours its first.
struct SegmentScan {
  std::vector<LineSegment> segments;
  std::vector<Corner> corners;
  bool cyclic = false;
  SensorInfo sensor;
  double stamp_s = 0.0;
  // The valid samples the segments were extracted from (ExtractSegments fills it), for
  // point-level verification; empty when only the segments are known.
  ScanPoints points;

  int size() const { return static_cast<int>(segments.size()); }
  std::string DebugString() const;
};

// The largest magnitude of a length or coordinate anywhere in a valid SegmentScan, metres: 100
// times kMaxSensorRangeM, so that squared lengths summed over kMaxScanSamples points stay far
// from overflow (a segment at a = 1e300 gave an infinite covariance).
inline constexpr double kMaxCoordinateM = 1e7;

// What every consumer of a SegmentScan from outside (a request, a stored blob) relies on, so
// that the work per scan stays bounded and the arithmetic finite; InvalidArgument naming the
// element otherwise. A valid sensor (Validate(SensorInfo)); at most kMaxScanSamples segments;
// per segment: every value finite, lengths and coordinates within kMaxCoordinateM, variances
// (lambda1, lambda2, covariance) within kMaxCoordinateM^2, angles within 4 pi, rho_e_rad >=
// rho_s_rad, 2 <= num_points <= kMaxScanSamples, sample indices in [0, kMaxScanSamples), and the
// sample runs of all segments (first_index to last_index, wrapping around the 2 pi /
// angular_resolution_rad beams of a turn as the engine counts them) at most 2 kMaxScanSamples
// in total (a scan's segments cover disjoint runs of its samples); corners finite, within the
// same bounds, with segment indices in range. It does not check the geometric invariants of
// LineSegment (a_m >= 0 is lost by TransformSegment).
absl::Status Validate(const SegmentScan& scan);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_LINE_SEGMENT_H_

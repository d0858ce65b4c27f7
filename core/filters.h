#ifndef PANOLOC_CORE_FILTERS_H_
#define PANOLOC_CORE_FILTERS_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose2.h"
#include "core/scan.h"

namespace panoloc::core {

// The three scan filters of section 4.3. Each is a pure function of its inputs (thread-safe) and
// total: any Scan is accepted, and the only error is InvalidArgument for invalid options. A
// filter whose result has no point left returns a scan holding a single invalid ("no return",
// range = sensor.max_range_m) sample at angle 0, so that sensor info and stamp survive; callers
// test num_valid().

// ---------------------------------------------------------------------------------------------
// Median filter (4.3.1): rejects outliers while hardly blurring structure.

struct MedianFilterOptions {
  // Width W of the window centred on each sample, in samples (valid or not). Odd, >= 3. The
  // thesis uses W = 5 (figure 4.1) and warns that large windows render structure where there
  // is none. A window wider than the scan covers the whole scan.
  int window = 5;
};

absl::Status Validate(const MedianFilterOptions& options);

// Replaces the range of every valid sample by the median of the valid ranges in the window of W
// samples centred on it, O(N W). Angles, amplitudes and stamp are unchanged and invalid samples
// stay invalid (they keep their raw range and do not vote). For a panoramic scan
// (scan.IsPanoramic()) the window wraps around cyclically; for a linear scan it is truncated at
// the ends. When the number of valid ranges in a window is even, the result is the one of the two
// middle values closer to the sample's own range, so the result is always a measured range and a
// step edge is not smeared into a phantom point between the two surfaces. An empty scan is
// returned as it is.
absl::StatusOr<Scan> MedianFilter(const Scan& scan, const MedianFilterOptions& options = {});

// ---------------------------------------------------------------------------------------------
// Reduction filter (4.3.2): thins dense regions and equalises the point density.

struct ReductionFilterOptions {
  // Radius R of a group, metres, finite and > 0. The thesis advises "not exceeding values of a
  // few centimeters" (figure 4.2 uses a deliberately large 5 cm); 2 cm keeps fine structure.
  double radius_m = 0.02;
};

absl::Status Validate(const ReductionFilterOptions& options);

// One O(N) pass over the valid samples in scan order (invalid samples are skipped): a group
// starts at a valid sample, its seed, and takes the following valid samples while they lie within
// `radius_m` of the seed; the first sample farther away seeds the next group. Each group becomes
// one sample at the Cartesian mean of its members, converted back to polar, with the rounded mean
// amplitude if the scan has amplitudes. The result holds only these samples, in ascending angle,
// with the input's sensor info and stamp; its angles stay in the input's angle range. Groups do
// not wrap around the seam of a panoramic scan, so its first and last result may be closer than
// R. A mean at or inside sensor.min_range_m (only a group around the sensor itself) becomes an
// invalid sample. `group_first_indices`, if given, receives per result sample the input sample
// index of its group's seed (empty when the scan has no valid sample).
absl::StatusOr<Scan> ReductionFilter(const Scan& scan, const ReductionFilterOptions& options = {},
                                     std::vector<int>* group_first_indices = nullptr);

// ---------------------------------------------------------------------------------------------
// Projection filter (4.3.3, figure 4.3): keeps the points of a scan taken at A that would be
// visible from another position B.

struct ProjectionFilterOptions {
  // Two consecutive valid samples closer than this form a surface piece, metres, finite and > 0.
  // Pieces are what can be seen from behind and what screens other points. The default equals
  // the thesis's d_par,th = 25 cm (section 4.4.1), the gap at which a line segment is split.
  double max_surface_gap_m = 0.25;
  // A point is screened only when the ray from B crosses a piece more than this in front of the
  // point, metres, finite and >= 0. It keeps points from being occluded by the jitter of their
  // own surface; the default equals the thesis's d_perp,th = 5 cm, the finest structure that
  // segment extraction resolves (section 4.4.1).
  double occlusion_tolerance_m = 0.05;
};

absl::Status Validate(const ProjectionFilterOptions& options);

// Projects the scan taken at A onto position B, `T_a_b` being B's pose in A's sensor frame
// (p_a = T_a_b * p_b), O(N^2). Surface pieces join consecutive valid samples (for a panoramic
// scan also the last and the first) less than max_surface_gap_m apart. A point is removed when
//  - every piece it belongs to is seen from behind from B: the cross product of the piece's two
//    points changes sign between A and B, i.e. their angular order reverses (4.1); a point on the
//    silhouette, with one piece seen from the front, is kept;
//  - it is screened: the ray from B to it crosses any piece (including those seen from behind)
//    more than occlusion_tolerance_m before the point;
//  - its range from B is at or below sensor.min_range_m or at or beyond sensor.max_range_m.
// Surfaces that A did not see cannot screen anything. The remaining points form a scan in B's
// frame with the input's sensor info and stamp, angles wrapped into [c - pi, c + pi) with c the
// centre of the input's angle range, sorted ascending; of points with equal angles the nearest
// is kept. The result is not clipped to the field of view: it holds every visible point.
absl::StatusOr<Scan> ProjectionFilter(const Scan& scan_at_a, const Pose2& T_a_b,
                                      const ProjectionFilterOptions& options = {});

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_FILTERS_H_

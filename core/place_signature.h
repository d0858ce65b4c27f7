#ifndef PANOLOC_CORE_PLACE_SIGNATURE_H_
#define PANOLOC_CORE_PLACE_SIGNATURE_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/line_segment.h"

namespace panoloc::core {

// A cheap description of the place a segment scan was taken at that does not depend on the
// sensor's pose within it, for pre-selecting the references of a global relocalization (6.4.1)
// before the exact DP matcher of chapter 5. It holds three length-weighted, soft-binned,
// normalised histograms over the segments of the scan:
//  - separation: the perpendicular distance between the lines of two near-parallel segments,
//    split by whether their normals face each other (opposite walls: the width of a room or a
//    corridor) or point the same way (a recess, a pillar in front of a wall);
//  - relative angle: the angle between the directions of two segments, folded to [0, pi/2];
//  - length: the length of each segment on a logarithmic scale.
// Distances between lines, angles between directions and lengths are invariant to a rotation
// and translation of the sensor; what changes with the pose is which walls are seen and how far
// they are cut by occlusions, which the soft binning and the length weights make gradual.
// Plain value type.
//
// The defaults were chosen on the recall of the pre-selection (engine.h,
// RelocalizationOptions::max_candidates) on the full Intel log (every 4th query of
// relocalization_real_logs_test.cc): 10 degrees instead of 5, 0.15 m instead of 0.3 m and the
// weights 0.5 / 0.3 / 0.2 instead of 0.6 / 0.2 / 0.2 each brought the exhaustive best node into
// the top 25 more often (0.78 -> 0.84 of the queries together); every histogram alone does
// worse than the three together (top 25, at 5 degrees and 0.3 m: separation 0.64, angle 0.45,
// length 0.38, together 0.78). Coarser separation bins (0.5 m) did worse.
struct PlaceSignatureOptions {
  // Segments shorter than this do not contribute, metres, >= 0: the shortest clutter segments
  // come and go with the viewpoint.
  double min_segment_length_m = 0.15;
  // Two segments are near-parallel when their directions differ by at most this, radians, in
  // (0, pi/4). Extracted directions are good to about 1 degree; walls of real buildings are
  // not all exactly parallel.
  double parallel_tolerance_rad = 0.17453292519943295;  // 10 degrees
  // Separations below this are collinear pieces of one wall cut by occlusions and are ignored,
  // metres, >= 0.
  double min_separation_m = 0.1;
  // Width of one separation bin, metres, > 0, and the number of bins per normal orientation,
  // >= 1; separations beyond the last bin are clamped into it.
  double separation_bin_m = 0.25;
  int num_separation_bins = 48;  // 12 m
  // Bins of the relative angle over [0, pi/2], >= 1.
  int num_angle_bins = 18;  // 5 degrees
  // Length bins on log(length / min_segment_length_m), each a factor of this wide, > 1, and
  // the number of bins, >= 1.
  double length_bin_factor = 1.4142135623730951;  // sqrt(2)
  int num_length_bins = 12;
  // Weights of the three histogram intersections in the score, >= 0 and not all 0.
  double separation_weight = 0.5;
  double angle_weight = 0.3;
  double length_weight = 0.2;
};

absl::Status Validate(const PlaceSignatureOptions& options);

struct PlaceSignature {
  // Each histogram sums to 1, or is all zeros when nothing contributed (fewer than two usable
  // segments for the pair histograms, none for the length histogram).
  std::vector<double> separation;  // 2 * num_separation_bins: facing, then same-facing
  std::vector<double> angle;       // num_angle_bins
  std::vector<double> length;      // num_length_bins
  int num_segments = 0;            // segments that contributed

  std::string DebugString() const;
};

// Total: any scan (empty, a single segment) gives a valid signature. O(n^2) in the number of
// segments n, no matching; a few microseconds for n = 20. `options` must be valid (a CHECK).
PlaceSignature ComputePlaceSignature(const SegmentScan& scan,
                                     const PlaceSignatureOptions& options = {});

// The weighted histogram intersection sum_k min(a_k, b_k) of the three histograms, in [0, 1]:
// 1 for identical signatures, 0 when either scan had no usable segment (there is nothing to
// recognize) or they share no bin; a single segment scores at most length_weight / (sum of the
// weights). Both must come from the same options (a CHECK on the sizes). Never NaN.
double PlaceSignatureScore(const PlaceSignature& a, const PlaceSignature& b,
                           const PlaceSignatureOptions& options = {});

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_PLACE_SIGNATURE_H_

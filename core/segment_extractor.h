#ifndef PANOLOC_CORE_SEGMENT_EXTRACTOR_H_
#define PANOLOC_CORE_SEGMENT_EXTRACTOR_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/line_segment.h"
#include "core/scan.h"

namespace panoloc::core {

// Parameters of the split-and-merge line extraction of section 4.4.1 and the corner extraction
// of 4.4.2. Defaults are the thesis's values where it gives them.
struct SegmentExtractorOptions {
  // d_perp,th: a chord is split at the point farthest from it when that distance exceeds this,
  // metres, > 0. The thesis: "typically 5 cm".
  double d_perp_m = 0.05;
  // d_par,th: a chord is split between two consecutive points whose distance parallel to it
  // exceeds this, metres, > 0. The thesis: "about 25 cm".
  double d_par_m = 0.25;
  // Segments with fewer points are dropped as clutter, >= 2.
  int min_points = 6;
  // Number of groups the scan is first divided into, in [1, 10]; the thesis recommends 2 to 10.
  // Segments are not split at group boundaries (figure 4.6), so this only bounds the work.
  int num_groups = 4;
  // Delta alpha_th of (4.12): successive segments whose directions differ by more than this form
  // a corner, radians, in (0, pi/2].
  double corner_min_angle_rad = 0.5235987755982988;  // 30 degrees
  // A corner is kept only when its intersection point lies within this distance of the adjoining
  // end points of both segments, so that two unrelated successive walls make no corner, metres,
  // > 0.
  double corner_max_gap_m = 0.3;
};

absl::Status Validate(const SegmentExtractorOptions& options);

// Extracts the ordered line segments (4.2) and corners (4.12) of a scan. Only valid samples are
// used. A panoramic scan yields a cyclic sequence in which a wall that spans the first and the
// last sample is one segment. Returns InvalidArgument for invalid options; any Scan, including
// one with no valid sample, yields a (possibly empty) SegmentScan.
absl::StatusOr<SegmentScan> ExtractSegments(const Scan& scan,
                                            const SegmentExtractorOptions& options = {});

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SEGMENT_EXTRACTOR_H_

#ifndef PANOLOC_CORE_REFERENCE_MATCHER_H_
#define PANOLOC_CORE_REFERENCE_MATCHER_H_

#include "core/dp_matcher.h"
#include "core/line_segment.h"

namespace panoloc::core {

// The matching method of section 5.2 taken literally, as the test oracle of MatchScans: every
// start pair (i, j), every second lock (k, l) in P_ij \ {(i, j)}, the similarity of every
// admitted pair computed with SegmentSimilarity on segments moved by TransformSegment, and the
// DP of (5.24) on the dense re-sorted search matrix, scanning every predecessor of every
// non-dropout cell of R1 and R2 (5.26). O(m^2 n^2) locks of O(m^2 n^2) each: for tests and
// benchmarks only. Same options, same result as MatchScans.
MatchResult MatchScansExhaustive(const SegmentScan& test, const SegmentScan& ref,
                                 const MatcherOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_REFERENCE_MATCHER_H_

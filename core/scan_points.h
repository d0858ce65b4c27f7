#ifndef PANOLOC_CORE_SCAN_POINTS_H_
#define PANOLOC_CORE_SCAN_POINTS_H_

#include <vector>

#include <Eigen/Core>

#include "core/scan.h"

namespace panoloc::core {

// The valid samples of one scan (4.1) as points in its sensor frame, in ascending bearing, with
// the polar values they came from. Point-level verification (core/point_matcher.h) needs them
// besides the segments: the points off every segment, and the free space the beams crossed.
// Empty for scans known by their segments only (a client that sends segments, an old map).
struct ScanPoints {
  std::vector<Eigen::Vector2d> xy;  // sensor frame, metres
  std::vector<double> bearing_rad;  // strictly ascending, in the scan's angle range
  std::vector<double> range_m;
  double max_range_m = 0.0;           // the sensor's "no return" limit
  double angular_resolution_rad = 0.0;  // nominal step, 0 when unknown
  bool cyclic = false;                // panoramic: the last bearing neighbours the first

  int size() const { return static_cast<int>(xy.size()); }
  bool empty() const { return xy.empty(); }
};

// The valid samples of `scan`, in order.
ScanPoints MakeScanPoints(const Scan& scan);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_SCAN_POINTS_H_

#include "core/scan_points.h"

namespace panoloc::core {

ScanPoints MakeScanPoints(const Scan& scan) {
  ScanPoints out;
  out.max_range_m = scan.sensor().max_range_m;
  out.angular_resolution_rad = scan.sensor().angular_resolution_rad;
  out.cyclic = scan.IsPanoramic();
  out.xy.reserve(scan.num_valid());
  out.bearing_rad.reserve(scan.num_valid());
  out.range_m.reserve(scan.num_valid());
  for (int u = 0; u < scan.size(); ++u) {
    if (!scan.valid(u)) continue;
    out.xy.push_back(scan.Point(u));
    out.bearing_rad.push_back(scan.angle_rad(u));
    out.range_m.push_back(scan.range_m(u));
  }
  return out;
}

}  // namespace panoloc::core

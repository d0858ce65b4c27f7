#ifndef PANOLOC_TESTS_STORAGE_TEST_UTIL_H_
#define PANOLOC_TESTS_STORAGE_TEST_UTIL_H_

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include "core/graph_map.h"
#include "core/line_segment.h"
#include "core/scan.h"

namespace panoloc::storage::testing {

// A fresh database path in the test's temporary directory (old files of the same name removed).
inline std::string TempDbPath(const std::string& tag) {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string path = ::testing::TempDir() + "/panoloc_" + info->test_suite_name() + "_" +
                     info->name() + "_" + tag + "_" + std::to_string(getpid()) + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

// A segment scan of a square room seen from near its centre, shifted by `seed` so that scans
// differ; every statistic of every segment is non-trivial.
inline core::SegmentScan MakeSegmentScan(int seed) {
  core::SegmentScan scan;
  scan.cyclic = true;
  scan.stamp_s = 100.0 + seed;
  scan.sensor.angular_resolution_rad = 0.5 * std::numbers::pi / 180.0;
  const double d = 0.01 * seed;
  const std::vector<std::vector<Eigen::Vector2d>> walls = {
      {{2.0 + d, -1.0}, {2.01 + d, 0.0}, {1.99 + d, 1.0}},
      {{1.0, 2.0}, {0.0, 2.02}, {-1.0, 1.98 + d}},
      {{-2.0, 1.0}, {-2.01, 0.0}, {-1.99, -1.0 - d}},
  };
  for (const auto& points : walls) {
    core::LineSegment s = core::FitLineSegment(points);
    s.first_index = 10 * scan.size();
    s.last_index = s.first_index + 2;
    scan.segments.push_back(s);
  }
  core::Corner corner;
  corner.first_segment = 0;
  corner.second_segment = 1;
  corner.alpha_first_rad = scan.segments[0].alpha_rad;
  corner.alpha_second_rad = scan.segments[1].alpha_rad;
  corner.point = {2.0, 2.0};
  corner.r_m = corner.point.norm();
  corner.rho_rad = std::atan2(2.0, 2.0);
  scan.corners.push_back(corner);
  return scan;
}

inline core::Scan MakeRawScan(int seed) {
  core::SensorInfo sensor;
  std::vector<double> ranges;
  std::vector<uint8_t> amplitudes;
  for (int u = 0; u < 700; ++u) {
    ranges.push_back(u % 50 == 0 ? 0.0 : 2.0 + 0.001 * ((u * 7 + seed) % 13));
    amplitudes.push_back(static_cast<uint8_t>(u % 256));
  }
  return *core::Scan::CreateUniform(sensor, ranges, -3.05, 0.5 * std::numbers::pi / 180.0,
                                    amplitudes, 100.0 + seed);
}

inline core::Node MakeNode(core::NodeId id, core::FrameId frame, double x, int seed) {
  core::Node node;
  node.id = id;
  node.frame = frame;
  node.pose = core::Pose2(x, 0.5 * x, 0.1 * seed);
  node.covariance << 1e-4, 1e-5, 2e-6, 1e-5, 3e-4, 4e-6, 2e-6, 4e-6, 5e-5;
  node.covariance *= (1 + seed);
  node.scan = MakeSegmentScan(seed);
  node.stamp_s = 100.0 + seed;
  return node;
}

}  // namespace panoloc::storage::testing

#endif  // PANOLOC_TESTS_STORAGE_TEST_UTIL_H_

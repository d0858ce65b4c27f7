// Shared by the point-level tests (point matcher, correlative search, verified match): the sensor
// configurations they cross and one rendered, segmented scan of a world.
#ifndef PANOLOC_TESTS_CORE_RENDER_TESTING_H_
#define PANOLOC_TESTS_CORE_RENDER_TESTING_H_

#include <cstdint>
#include <string>

#include "core/line_segment.h"
#include "core/pose2.h"
#include "hw/polygon_world.h"

namespace panoloc::core::testing {

// A sensor configuration of the tests.
struct SensorCase {
  std::string name;
  hw::RenderOptions render;
};

// A SICK-like 180 degree scanner: 181 beams at 1 degree, 30 m, 1 cm noise. RenderScan sets the
// SensorInfo from these (field of view pi, angular resolution pi / 180, max range 30 m).
SensorCase Sick180();

// The panoramic PLRF of chapter 3 with 456 samples (RenderScan's defaults).
SensorCase Plrf456();

// A reference and a test pose in a world, and the seed of the test scan's noise.
struct PosePair {
  Pose2 T_world_ref;
  Pose2 T_world_test;
  uint64_t seed;
};

// The scan of `world` from `T_world_sensor` with its own seeded noise, segmented by
// ExtractSegments (which fills SegmentScan::points); a test failure if either fails.
SegmentScan RenderSegments(const hw::PolygonWorld& world, const Pose2& T_world_sensor,
                           const hw::RenderOptions& render, uint64_t seed);

}  // namespace panoloc::core::testing

#endif  // PANOLOC_TESTS_CORE_RENDER_TESTING_H_

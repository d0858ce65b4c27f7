// MAPPING's recognitions after being lost (EngineOptions::verify_recognitions) on simulated
// aliased drives seen by a 180-degree scanner, with the ground truth of every scan.
#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/sim_scenario.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

struct Recognitions {
  int adopted = 0;  // recognitions after being lost that continued a frame
  int wrong = 0;    // ... of them more than 0.3 m / 5 degrees from the truth
  int new_frames = 0;
};

// MAPPING over the drive with every `lose_every`-th scan replaced by an empty one (which loses
// the pose), so that the scan after it is recognized with no estimate at hand.
Recognitions RunLosingTheWay(const std::string& scenario, bool verify, int lose_every) {
  Recognitions out;
  hw::SimulatedScenarioOptions so;
  so.sensor = "sick-lms-1deg";
  absl::StatusOr<hw::SimulatedScenario> s = hw::LoadSimulatedScenario(scenario, so);
  EXPECT_TRUE(s.ok()) << s.status();
  if (!s.ok()) return out;
  absl::StatusOr<std::vector<hw::ScanReading>> readings = hw::RenderAllScans(*s);
  EXPECT_TRUE(readings.ok()) << readings.status();
  if (!readings.ok() || readings->empty()) return out;
  EngineOptions options =
      EngineOptionsForSensor(readings->front().scan.sensor(), EngineMode::kMapping);
  options.verify_recognitions = verify;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (!engine.ok()) return out;
  // The true pose of each frame's origin (its first node's scan).
  std::vector<std::optional<Pose2>> frame_origin;
  bool after_lost = false;
  for (size_t k = 0; k < readings->size(); ++k) {
    const hw::ScanReading& r = (*readings)[k];
    absl::StatusOr<SegmentScan> segments = ExtractSegments(r.scan, SegmentExtractorOptions{});
    EXPECT_TRUE(segments.ok()) << segments.status();
    if (!segments.ok()) return out;
    if (k > 0 && k % lose_every == 0) segments->segments.clear();
    absl::StatusOr<PoseEstimate> e = engine->Process(*segments, r.scan, std::nullopt);
    EXPECT_TRUE(e.ok()) << e.status();
    if (!e.ok()) return out;
    if (e->new_frame.has_value()) {
      if (frame_origin.size() <= static_cast<size_t>(*e->new_frame)) {
        frame_origin.resize(*e->new_frame + 1);
      }
      frame_origin[*e->new_frame] = *r.true_pose;
      if (after_lost) ++out.new_frames;
    } else if (after_lost && e->status == PoseStatus::kComplete && e->frame != kNoFrame &&
               static_cast<size_t>(e->frame) < frame_origin.size() &&
               frame_origin[e->frame].has_value()) {
      ++out.adopted;
      const Pose2 world = *frame_origin[e->frame] * e->pose;
      const Pose2 err = r.true_pose->inverse() * world;
      if (err.translation().norm() > 0.3 || std::abs(NormalizeAngle(err.phi())) > 5.0 * kDeg) {
        ++out.wrong;
      }
    }
    after_lost = e->status == PoseStatus::kLost;
  }
  return out;
}

// Shelf rows that repeat every 2.5 m, the way lost every 7th scan: without the check 5 of the 6
// places recognized after being lost are a neighbouring row (measured); with it none is adopted
// unless the verified relocalization is confident, and none is wrong.
TEST(EngineRecognitionTest, LostMappingDoesNotAdoptANeighbouringShelfRow) {
  const Recognitions unchecked = RunLosingTheWay("shelves_drive", /*verify=*/false, 7);
  const Recognitions checked = RunLosingTheWay("shelves_drive", /*verify=*/true, 7);
  SCOPED_TRACE(testing::Message() << "unchecked: " << unchecked.adopted << " adopted, "
                                  << unchecked.wrong << " wrong; checked: " << checked.adopted
                                  << " adopted, " << checked.wrong << " wrong, "
                                  << checked.new_frames << " new frames");
  EXPECT_GE(unchecked.wrong, 3);
  EXPECT_EQ(checked.wrong, 0);
  EXPECT_GT(checked.new_frames, unchecked.new_frames);
}

// The preset: on for the 180-degree scanner, off for the panoramic one of chapter 7.
TEST(EngineRecognitionTest, OnForScannersOfLessThanAFullTurn) {
  SensorInfo panoramic;
  EXPECT_TRUE(panoramic.IsPanoramic());
  EXPECT_FALSE(EngineOptionsForSensor(panoramic, EngineMode::kMapping).verify_recognitions);
  SensorInfo sick;
  sick.field_of_view_rad = std::numbers::pi;
  sick.angular_resolution_rad = kDeg;
  sick.max_range_m = 50.0;
  EXPECT_TRUE(EngineOptionsForSensor(sick, EngineMode::kMapping).verify_recognitions);
  EXPECT_FALSE(EngineOptions{}.verify_recognitions);
}

}  // namespace
}  // namespace panoloc::core

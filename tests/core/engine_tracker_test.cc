// The tracker of the map-based modes (EngineOptions::track_between_references): where no node
// gives a verified candidate, the verified step from the previous scan carries the pose on in the
// current frame. On the real intel excerpt (a 180 degree SICK, keyframes about 1 m apart), scored
// against its corrected poses.

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"

namespace panoloc::core {
namespace {

struct MappingRun {
  int frames = 0;
  int pairs_within = 0;  // consecutive scans in one frame, within 10 cm and 3 degrees
  int pairs = 0;
};

MappingRun RunMapping(bool track) {
  const std::string path = std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz";
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  EXPECT_TRUE(log.ok()) << log.status();
  std::vector<const hw::LaserRecord*> lasers;
  for (const hw::CarmenRecord& r : log->records) {
    if (const auto* laser = std::get_if<hw::LaserRecord>(&r)) lasers.push_back(laser);
  }
  EXPECT_GE(lasers.size(), 50u);
  EngineOptions options =
      EngineOptionsForSensor(lasers.front()->scan.sensor(), EngineMode::kMapping);
  options.track_between_references = track;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  MappingRun run;
  std::optional<PoseEstimate> previous;
  for (size_t k = 0; k < lasers.size(); ++k) {
    absl::StatusOr<SegmentScan> segments = ExtractSegments(lasers[k]->scan);
    EXPECT_TRUE(segments.ok());
    absl::StatusOr<PoseEstimate> e = engine->Process(*segments);
    EXPECT_TRUE(e.ok()) << e.status();
    if (k > 0) {
      ++run.pairs;
      if (previous->status != PoseStatus::kLost && e->status != PoseStatus::kLost &&
          previous->frame == e->frame) {
        const Pose2 d_ref = Pose2::Between(lasers[k - 1]->laser_pose, lasers[k]->laser_pose);
        const Pose2 err = d_ref.inverse() * Pose2::Between(previous->pose, e->pose);
        if (err.translation().norm() <= 0.10 && std::abs(err.phi()) <= 3.0 * std::numbers::pi / 180.0) {
          ++run.pairs_within;
        }
      }
    }
    previous = *e;
  }
  run.frames = engine->map().num_frames();
  return run;
}

TEST(MappingTrackerTest, FewerFramesAndMoreRightPairsOnTheIntelExcerpt) {
  const MappingRun with = RunMapping(true);
  const MappingRun without = RunMapping(false);
  SCOPED_TRACE(testing::Message() << "with the tracker " << with.frames << " frames, "
                                  << with.pairs_within << "/" << with.pairs
                                  << " pairs right; without " << without.frames << " frames, "
                                  << without.pairs_within << "/" << without.pairs);
  EXPECT_LT(with.frames, without.frames);
  EXPECT_GT(with.pairs_within, without.pairs_within);
  // Measured: 6 frames and 44 of 59 pairs with it, 15 and 34 without (engine_real_logs_test has
  // the full logs).
  EXPECT_LE(with.frames, 8);
  EXPECT_GE(with.pairs_within, 40);
}

TEST(MappingTrackerTest, TurnLimitIsValidated) {
  EngineOptions options;
  options.max_track_turn_rad = 0.0;
  EXPECT_FALSE(Engine::Create(options).ok());
}

}  // namespace
}  // namespace panoloc::core

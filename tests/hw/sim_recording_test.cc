#include "hw/sim_recording.h"

#include <gtest/gtest.h>

#include <cmath>
#include <sstream>
#include <string>

#include "hw/scenario.h"

namespace panoloc::hw {
namespace {

absl::StatusOr<Recording> Record(const std::string& name, uint64_t seed, bool people = false) {
  absl::StatusOr<ScenarioSpec> spec = BuiltinScenario(name);
  if (!spec.ok()) return spec.status();
  RecordingOptions options;
  options.scanner.plrf.seed = seed;
  options.scanner.plrf.sampling_rate_hz = spec->sampling_rate_hz;
  options.scanner.plrf.mirror_speed_rpm = spec->mirror_speed_rpm;
  options.scanner.simulate_people = people;
  options.drive.seed = seed + 1;
  absl::StatusOr<Scene> scene = ParseWorld(spec->world_text);
  absl::StatusOr<Path> path = ParsePath(spec->path_text);
  if (!scene.ok()) return scene.status();
  if (!path.ok()) return path.status();
  return RecordScenario(*scene, *path, options);
}

TEST(SimRecordingTest, SameSeedGivesTheSameLogByteForByte) {
  absl::StatusOr<Recording> a = Record("hall_o_drive", 3, /*people=*/true);
  absl::StatusOr<Recording> b = Record("hall_o_drive", 3, /*people=*/true);
  absl::StatusOr<Recording> c = Record("hall_o_drive", 4, /*people=*/true);
  ASSERT_TRUE(a.ok()) << a.status();
  const std::string text_a = *FormatCarmenLog(a->log);
  EXPECT_EQ(text_a, *FormatCarmenLog(b->log));
  EXPECT_EQ(a->tum_ground_truth, b->tum_ground_truth);
  EXPECT_NE(text_a, *FormatCarmenLog(c->log));
  EXPECT_EQ(a->num_scans, 20);
}

TEST(SimRecordingTest, LogReadsBackLosslesslyWithTruthAndTum) {
  absl::StatusOr<Recording> rec = Record("t_intersection", 1);
  ASSERT_TRUE(rec.ok()) << rec.status();
  const std::string text = *FormatCarmenLog(rec->log);
  absl::StatusOr<CarmenLog> back = ParseCarmenLog(text);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(*FormatCarmenLog(*back), text);
  const std::vector<const LaserRecord*> in = rec->log.RecordsOf<LaserRecord>();
  const std::vector<const LaserRecord*> out = back->RecordsOf<LaserRecord>();
  ASSERT_EQ(in.size(), 4u);
  ASSERT_EQ(out.size(), 4u);
  for (size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(out[i]->kind, LaserKind::kRobotLaser1);
    EXPECT_EQ(out[i]->scan.ranges_m(), in[i]->scan.ranges_m());
    EXPECT_EQ(out[i]->scan.angles_rad(), in[i]->scan.angles_rad());
    EXPECT_EQ(out[i]->scan.amplitudes(), in[i]->scan.amplitudes());
    EXPECT_TRUE(out[i]->scan.IsPanoramic());
  }
  EXPECT_EQ(back->RecordsOf<TruePoseRecord>().size(), 4u);
  EXPECT_GT(back->RecordsOf<OdometryRecord>().size(), 50u);
  // TUM: "stamp x y z qx qy qz qw", a unit quaternion about z.
  std::istringstream tum(rec->tum_ground_truth);
  int lines = 0;
  for (std::string line; std::getline(tum, line); ++lines) {
    std::istringstream fields(line);
    double v[8];
    for (double& x : v) ASSERT_TRUE(fields >> x) << line;
    EXPECT_EQ(v[3], 0.0);
    EXPECT_NEAR(v[6] * v[6] + v[7] * v[7], 1.0, 1e-8);
  }
  EXPECT_EQ(lines, 4);
  EXPECT_EQ(FormatTumLine(1.5, core::Pose2(1.0, 2.0, 3.14159265358979 / 2.0)),
            "1.500000 1.000000000 2.000000000 0 0 0 0.707106781 0.707106781");
}

TEST(SimRecordingTest, PathWithoutScansIsAnError) {
  absl::StatusOr<Scene> scene = ParseWorld("rect white 0 0 5 5\n");
  absl::StatusOr<Path> path = ParsePath("start 1 1 0\nforward 1\n");
  EXPECT_TRUE(absl::IsInvalidArgument(RecordScenario(*scene, *path, {}).status()));
}

}  // namespace
}  // namespace panoloc::hw

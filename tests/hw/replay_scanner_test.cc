#include "hw/replay_scanner.h"

#include <gtest/gtest.h>

#include <string>

#include "hw/scenario.h"
#include "hw/sim_recording.h"

namespace panoloc::hw {
namespace {

constexpr absl::Duration kNoWait = absl::ZeroDuration();

Recording RecordT() {
  absl::StatusOr<ScenarioSpec> spec = BuiltinScenario("t_intersection");
  EXPECT_TRUE(spec.ok());
  RecordingOptions options;
  options.scanner.plrf.sampling_rate_hz = spec->sampling_rate_hz;
  options.scanner.plrf.mirror_speed_rpm = spec->mirror_speed_rpm;
  absl::StatusOr<Recording> rec =
      RecordScenario(*ParseWorld(spec->world_text), *ParsePath(spec->path_text), options);
  EXPECT_TRUE(rec.ok()) << rec.status();
  return *std::move(rec);
}

TEST(ReplayScannerTest, PlaysEveryScanWithPosesAsFastAsPossible) {
  const Recording rec = RecordT();
  ReplayScannerOptions options;
  options.speed = 0.0;
  ReplayScanner replay(rec.log, options);
  EXPECT_TRUE(absl::IsFailedPrecondition(replay.NextScan(kNoWait).status()));
  ASSERT_TRUE(replay.Open().ok());
  ASSERT_TRUE(replay.Start().ok());
  EXPECT_EQ(replay.num_scans(), 4);
  EXPECT_EQ(replay.health().state, HealthState::kOk);
  const std::vector<const LaserRecord*> lasers = rec.log.RecordsOf<LaserRecord>();
  const std::vector<const TruePoseRecord*> truths = rec.log.RecordsOf<TruePoseRecord>();
  for (int i = 0; i < 4; ++i) {
    absl::StatusOr<ScanReading> r = replay.NextScan(kNoWait);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->sequence, i);
    EXPECT_EQ(r->scan.ranges_m(), lasers[i]->scan.ranges_m());
    ASSERT_TRUE(r->true_pose.has_value());
    EXPECT_EQ(r->true_pose->x(), truths[i]->true_pose.x());
    ASSERT_TRUE(r->odometry_pose.has_value());
  }
  EXPECT_TRUE(absl::IsOutOfRange(replay.NextScan(kNoWait).status()));
  EXPECT_EQ(replay.health().state, HealthState::kDegraded);
}

TEST(ReplayScannerTest, PacesAtTheRecordedRateWithAFakeClock) {
  const Recording rec = RecordT();
  const std::vector<const LaserRecord*> lasers = rec.log.RecordsOf<LaserRecord>();
  const double span = lasers.back()->timestamp_s - lasers.front()->timestamp_s;
  for (const double speed : {1.0, 2.0}) {
    absl::Time now = absl::UnixEpoch();
    ScannerClock clock{[&now] { return now; }, [&now](absl::Duration d) { now += d; }};
    ReplayScannerOptions options;
    options.speed = speed;
    ReplayScanner replay(rec.log, options, clock);
    ASSERT_TRUE(replay.Open().ok());
    ASSERT_TRUE(replay.Start().ok());
    ASSERT_TRUE(replay.NextScan(kNoWait).ok());
    // The second scan is seconds away: a short timeout expires.
    EXPECT_TRUE(absl::IsDeadlineExceeded(replay.NextScan(absl::Milliseconds(10)).status()));
    for (int i = 1; i < 4; ++i) ASSERT_TRUE(replay.NextScan(absl::Hours(1)).ok());
    EXPECT_NEAR(absl::ToDoubleSeconds(now - absl::UnixEpoch()), span / speed, 1e-6);
  }
}

TEST(ReplayScannerTest, LoopsAndConfigures) {
  const Recording rec = RecordT();
  ReplayScannerOptions options;
  options.speed = 0.0;
  options.loop = true;
  options.recorded_config.sampling_rate_hz = 16667.0;
  options.recorded_config.mirror_speed_rpm = 2190.0;
  ReplayScanner replay(rec.log, options);
  ASSERT_TRUE(replay.Open().ok());
  ASSERT_TRUE(replay.Start().ok());
  for (int i = 0; i < 9; ++i) ASSERT_TRUE(replay.NextScan(kNoWait).ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(replay.Configure({50000.0, 1280.0, 15.0, true})));
  ASSERT_TRUE(replay.Configure({16667.0, 2190.0, 2.0, true}).ok());
  absl::StatusOr<ScanReading> r = replay.NextScan(kNoWait);
  ASSERT_TRUE(r.ok());
  for (int u = 0; u < r->scan.size(); ++u) {
    if (r->scan.valid(u)) {
      EXPECT_LT(r->scan.range_m(u), 2.0);
    }
  }
  ASSERT_TRUE(replay.Configure({16667.0, 2190.0, 15.0, false}).ok());
  r = replay.NextScan(kNoWait);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->scan.num_valid(), 0);
}

TEST(ReplayScannerTest, ReadsAGzipLogFromDiskAndIsDownWithoutOne) {
  const Recording rec = RecordT();
  const std::string file = ::testing::TempDir() + "/replay_t.log.gz";
  ASSERT_TRUE(WriteCarmenLog(rec.log, file).ok());
  ReplayScannerOptions options;
  options.path = file;
  options.speed = 0.0;
  ReplayScanner replay(options);
  ASSERT_TRUE(replay.Open().ok());
  ASSERT_TRUE(replay.Start().ok());
  EXPECT_EQ(replay.num_scans(), 4);
  EXPECT_TRUE(replay.NextScan(kNoWait)->true_pose.has_value());
  EXPECT_EQ(replay.device_info().model, "CARMEN log replay");

  options.path = ::testing::TempDir() + "/does-not-exist.log";
  ReplayScanner missing(options);
  EXPECT_TRUE(absl::IsUnavailable(missing.Open()));
  EXPECT_EQ(missing.health().state, HealthState::kDown);
  EXPECT_TRUE(absl::IsUnavailable(missing.NextScan(kNoWait).status()));
}

}  // namespace
}  // namespace panoloc::hw

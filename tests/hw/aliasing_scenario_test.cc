#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "hw/scenario.h"
#include "hw/sensor_models.h"
#include "hw/sim_scenario.h"

namespace panoloc::hw {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr double kDeg = std::numbers::pi / 180.0;
// Distances in a built-in world and along its drive are given to the millimetre.
constexpr double kSizeTolerance = 1e-6;
// Closest a walking person's centre comes to the platform's: half the diagonal of a 0.5 m x 0.3 m
// person plus a 0.3 m platform radius.
constexpr double kPersonClearanceM = 0.6;

struct Bounds {
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
};

Bounds WorldBounds(const PolygonWorld& world) {
  Bounds b;
  for (const Wall& w : world.walls()) {
    for (const Eigen::Vector2d& p : {w.start, w.end}) {
      b.x0 = std::min(b.x0, p.x());
      b.y0 = std::min(b.y0, p.y());
      b.x1 = std::max(b.x1, p.x());
      b.y1 = std::max(b.y1, p.y());
    }
  }
  return b;
}

SimulatedScenario Load(const std::string& name, const std::string& sensor = "plrf",
                       bool people = false) {
  SimulatedScenarioOptions options;
  options.sensor = sensor;
  options.simulate_people = people;
  absl::StatusOr<SimulatedScenario> s = LoadSimulatedScenario(name, options);
  EXPECT_TRUE(s.ok()) << name << ": " << s.status();
  return s.ok() ? *std::move(s) : SimulatedScenario{};
}

TEST(AliasingScenarioTest, ListedAfterTheChapter7Scenarios) {
  EXPECT_THAT(AliasingScenarioNames(), ElementsAre("shelves_drive", "corridor40_drive",
                                                   "symmetric_room_drive", "people_office_drive"));
  const std::vector<std::string> all = AllScenarioNames();
  ASSERT_EQ(all.size(), BuiltinScenarioNames().size() + 4);
  EXPECT_EQ(all.front(), BuiltinScenarioNames().front());
  EXPECT_EQ(all.back(), "people_office_drive");
  for (const std::string& name : all) {
    absl::StatusOr<ScenarioSpec> spec = BuiltinScenario(name);
    ASSERT_TRUE(spec.ok()) << name;
    EXPECT_EQ(spec->name, name);
  }
  EXPECT_THAT(std::string(BuiltinScenario("moon").status().message()),
              HasSubstr("people_office_drive"));
  for (const char* world : {"warehouse", "corridor40", "symmetric_room", "people_office"}) {
    EXPECT_TRUE(BuiltinWorldText(world).ok()) << world;
  }
}

struct SizeCase {
  const char* name;
  double width_m, height_m;  // bounding box of the world's walls
  int min_scans, max_scans;
  double length_m;  // of the drive
  bool returns_to_start;
};

class AliasingSizeTest : public ::testing::TestWithParam<SizeCase> {};

TEST_P(AliasingSizeTest, WorldAndDriveHaveTheClaimedSizes) {
  const SizeCase c = GetParam();
  const SimulatedScenario s = Load(c.name);
  const Bounds b = WorldBounds(s.scene.world);
  EXPECT_NEAR(b.x1 - b.x0, c.width_m, kSizeTolerance) << c.name;
  EXPECT_NEAR(b.y1 - b.y0, c.height_m, kSizeTolerance) << c.name;
  const int scans = static_cast<int>(s.drive.scan_times_s().size());
  EXPECT_GE(scans, c.min_scans) << c.name;
  EXPECT_LE(scans, c.max_scans) << c.name;
  EXPECT_NEAR(s.drive.path_length_m(), c.length_m, 1e-3) << c.name;
  const core::Pose2 end = s.drive.states().back().true_pose;
  if (c.returns_to_start) {
    EXPECT_NEAR((end.translation() - s.path.start.translation()).norm(), 0.0, 1e-6) << c.name;
  }
  // The whole drive stays in free space, at least 30 cm from every wall.
  for (const PlatformState& state : s.drive.states()) {
    const Eigen::Vector2d p = state.true_pose.translation();
    for (int k = 0; k < 72; ++k) {
      int wall = -1;
      const double r = s.scene.world.CastRay(p, k * 5.0 * kDeg, 0.3, &wall);
      ASSERT_FALSE(std::isfinite(r)) << c.name << " at t=" << state.stamp_s << " wall " << wall;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    Scenarios, AliasingSizeTest,
    ::testing::Values(SizeCase{"shelves_drive", 24.0, 17.0, 65, 80, 67.5, false},
                      SizeCase{"corridor40_drive", 40.0, 2.0, 35, 45, 38.0, false},
                      SizeCase{"symmetric_room_drive", 8.0, 5.0, 35, 50, 10.0, true},
                      SizeCase{"people_office_drive", 12.0, 8.6, 50, 80, 20.4, true}),
    [](const ::testing::TestParamInfo<SizeCase>& info) { return std::string(info.param.name); });

// Within 1.4 m every aisle looks the same as the next one 2.5 m over, and the uprights repeat
// every 2.5 m along it: the shelving aliases in both directions.
TEST(AliasingScenarioTest, ShelfRowsRepeatEvery2Point5Metres) {
  const SimulatedScenario s = Load("shelves_drive");
  const PolygonWorld& world = s.scene.world;
  for (double y : {4.75, 7.25}) {
    for (double x : {6.0, 9.3, 13.1}) {
      for (int k = 0; k < 360; ++k) {
        const double a = k * kDeg;
        const Eigen::Vector2d p(x, y);
        const double r = world.CastRay(p, a, 1.4);
        EXPECT_DOUBLE_EQ(world.CastRay(p + Eigen::Vector2d(0.0, 2.5), a, 1.4), r);
        EXPECT_DOUBLE_EQ(world.CastRay(p + Eigen::Vector2d(2.5, 0.0), a, 1.4), r);
      }
    }
  }
  // The aisles are 1.5 m wide between the shelf faces and the drive runs along their middle.
  EXPECT_NEAR(world.CastRay({5.0, 4.75}, 90.0 * kDeg, 5.0), 0.75, 1e-9);
  EXPECT_NEAR(world.CastRay({5.0, 4.75}, -90.0 * kDeg, 5.0), 0.75, 1e-9);
}

TEST(AliasingScenarioTest, CorridorIsFeaturelessBeyondThePlrfsRange) {
  const SimulatedScenario s = Load("corridor40_drive");
  const PolygonWorld& world = s.scene.world;
  EXPECT_EQ(world.walls().size(), 4u);
  EXPECT_NEAR(world.CastRay({20.0, 1.0}, 0.0, 100.0), 20.0, 1e-9);
  EXPECT_NEAR(world.CastRay({20.0, 1.0}, 90.0 * kDeg, 100.0), 1.0, 1e-9);
  // In the middle third the PLRF (15 m) sees two parallel walls and nothing else.
  absl::StatusOr<std::vector<ScanReading>> scans = RenderAllScans(s);
  ASSERT_TRUE(scans.ok()) << scans.status();
  for (const ScanReading& r : *scans) {
    const double x = r.true_pose->x();
    if (x < 16.0 || x > 24.0) continue;
    for (int u = 0; u < r.scan.size(); ++u) {
      if (!r.scan.valid(u)) continue;
      const Eigen::Vector2d p = *r.true_pose * r.scan.Point(u);
      EXPECT_TRUE(std::abs(p.y()) < 0.1 || std::abs(p.y() - 2.0) < 0.1) << p.transpose();
    }
  }
}

TEST(AliasingScenarioTest, SymmetricRoomLooksTheSameTurnedByHalfATurn) {
  const SimulatedScenario s = Load("symmetric_room_drive");
  const PolygonWorld& world = s.scene.world;
  const Eigen::Vector2d centre(4.0, 2.5);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(2.0, 2.5), Eigen::Vector2d(5.3, 3.1)}) {
    const Eigen::Vector2d mirrored = 2.0 * centre - p;
    for (int k = 0; k < 360; ++k) {
      EXPECT_NEAR(world.CastRay(p, k * kDeg, 20.0),
                  world.CastRay(mirrored, k * kDeg + std::numbers::pi, 20.0), 1e-9);
    }
  }
}

TEST(AliasingScenarioTest, OfficePeopleWalkPastButNeverIntoThePlatform) {
  const SimulatedScenario s = Load("people_office_drive", "plrf", /*people=*/true);
  ASSERT_EQ(s.scene.people.size(), 6u);
  for (const PlatformState& state : s.drive.states()) {
    for (const Person& person : s.scene.people) {
      const Eigen::Vector2d d =
          Scene::PersonPosition(person, state.stamp_s) - state.true_pose.translation();
      ASSERT_GT(d.norm(), kPersonClearanceM)
          << "t=" << state.stamp_s << " person at "
          << Scene::PersonPosition(person, state.stamp_s).transpose() << " platform at "
          << state.true_pose.DebugString();
    }
  }
  // With the people walking, scans see them: samples read shorter than without.
  absl::StatusOr<std::vector<ScanReading>> with = RenderAllScans(s);
  SimulatedScenario empty = s;
  empty.scanner.simulate_people = false;
  absl::StatusOr<std::vector<ScanReading>> without = RenderAllScans(empty);
  ASSERT_TRUE(with.ok() && without.ok());
  ASSERT_EQ(with->size(), without->size());
  int scans_with_people = 0;
  for (size_t k = 0; k < with->size(); ++k) {
    const core::Scan& a = (*with)[k].scan;
    const core::Scan& b = (*without)[k].scan;
    int shorter = 0;
    for (int u = 0; u < std::min(a.size(), b.size()); ++u) {
      if (a.valid(u) && b.valid(u) && a.range_m(u) < b.range_m(u) - 0.3) ++shorter;
    }
    if (shorter >= 10) ++scans_with_people;
  }
  EXPECT_GE(scans_with_people, static_cast<int>(with->size()) / 2);
}

// Every scenario renders with every sensor model, with ground truth at every scan.
TEST(AliasingScenarioTest, EveryScenarioRendersWithEverySensor) {
  for (const std::string& sensor : SensorModelNames()) {
    const SensorModel model = FindSensorModel(sensor).value();
    for (const std::string& name : AliasingScenarioNames()) {
      const SimulatedScenario s = Load(name, sensor, /*people=*/true);
      absl::StatusOr<std::vector<ScanReading>> scans = RenderAllScans(s);
      ASSERT_TRUE(scans.ok()) << name << " " << sensor << ": " << scans.status();
      ASSERT_EQ(scans->size(), s.drive.scan_times_s().size()) << name << " " << sensor;
      for (size_t k = 0; k < scans->size(); ++k) {
        const ScanReading& r = (*scans)[k];
        ASSERT_TRUE(r.true_pose.has_value());
        const core::Pose2 truth = s.drive.StateAt(s.drive.scan_times_s()[k]).true_pose;
        EXPECT_NEAR((r.true_pose->translation() - truth.translation()).norm(), 0.0, 1e-12);
        EXPECT_DOUBLE_EQ(r.scan.stamp_s(), s.drive.scan_times_s()[k]);
        if (!model.is_plrf) {
          EXPECT_EQ(r.scan.size(), model.num_samples);
        }
        EXPECT_DOUBLE_EQ(r.scan.sensor().field_of_view_rad, model.sensor_info().field_of_view_rad);
        EXPECT_GT(r.scan.num_valid(), r.scan.size() / 10) << name << " " << sensor << " " << k;
      }
    }
  }
  // The chapter 7 scenarios too, with the line scanners (the PLRF is covered by their own tests).
  for (const std::string& name : BuiltinScenarioNames()) {
    absl::StatusOr<std::vector<ScanReading>> scans = RenderAllScans(Load(name, "sick-lms-1deg"));
    ASSERT_TRUE(scans.ok()) << name;
    EXPECT_FALSE(scans->empty()) << name;
  }
}

TEST(AliasingScenarioTest, UnknownSensorNamesTheSensor) {
  SimulatedScenarioOptions options;
  options.sensor = "lms-9000";
  absl::StatusOr<SimulatedScenario> s = LoadSimulatedScenario("corridor40_drive", options);
  EXPECT_TRUE(absl::IsInvalidArgument(s.status()));
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("'lms-9000'"));
  EXPECT_TRUE(absl::IsNotFound(LoadSimulatedScenario("moon", {}).status()));
}

}  // namespace
}  // namespace panoloc::hw

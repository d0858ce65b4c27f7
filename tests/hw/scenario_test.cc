#include "hw/scenario.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace panoloc::hw {
namespace {

using ::testing::HasSubstr;

std::string Message(const absl::Status& status) { return std::string(status.message()); }

TEST(ScenarioTest, ParsesWorldWithSurfacesShapesAndPeople) {
  absl::StatusOr<Scene> scene = ParseWorld(
      "# a room\n"
      "surface brick diffuse 0.4 0.003   # named surface\n"
      "polygon white 0 0  4 0  4 3  0 3\n"
      "wall glass 1 0.1  3 0.1\n"
      "rect brick 1 1 2 2\n"
      "circle metal 3 2 0.1 8\n"
      "polyline wood 0.5 2.5  1 2.8  1.5 2.5\n"
      "person 0.5 0.5 3.5 0.5 1.2\n");
  ASSERT_TRUE(scene.ok()) << scene.status();
  EXPECT_EQ(scene->world.walls().size(), 4u + 1u + 4u + 8u + 2u);
  EXPECT_EQ(scene->world.walls()[4].surface.kind, SurfaceKind::kGlass);
  EXPECT_EQ(scene->world.walls()[5].surface.reflectivity, 0.4);
  EXPECT_EQ(scene->world.walls()[5].surface.roughness_m, 0.003);
  EXPECT_EQ(scene->world.walls()[9].surface.kind, SurfaceKind::kSpecular);
  ASSERT_EQ(scene->people.size(), 1u);
  EXPECT_EQ(scene->At(0.0).walls().size(), scene->world.walls().size() + 4);
  EXPECT_NEAR(Scene::PersonPosition(scene->people[0], 1.0).x(), 1.7, 1e-12);
  EXPECT_NEAR(Scene::PersonPosition(scene->people[0], 3.5).x(), 3.5 - 1.2,
              1e-12);  // on its way back
}

TEST(ScenarioTest, MalformedWorldLinesGiveTheLineNumber) {
  const struct {
    const char* text;
    const char* error;
  } cases[] = {
      {"wall white 0 0 1 1\nbogus 1 2\n", "line 2: unknown world command 'bogus'"},
      {"\n\nwall white 0 0 x 1\n", "line 3: 'wall': argument 4 is not a finite number: 'x'"},
      {"wall white 0 0 1\n", "line 1: 'wall' expects SURFACE X0 Y0 X1 Y1, got 3 numbers"},
      {"wall marble 0 0 1 1\n", "line 1: unknown surface 'marble'"},
      {"# c\nsurface s diffuse 1.5\n", "line 2: Surface.reflectivity must be in [0, 1]"},
      {"surface s shiny 0.5\n", "line 1: unknown surface kind 'shiny'"},
      {"polygon white 0 0 1 1\n", "line 1: 'polygon' expects SURFACE and at least 3 X Y pairs"},
      {"circle white 0 0 -1\n", "line 1: 'circle' needs RADIUS > 0"},
      {"wall white 0 0 1 1\nperson 0 0 0 0 1\n", "line 2: Person: from and to"},
      {"wall white 0 0 0 0\n", "line 1: 'wall' has zero length"},
      {"wall white 0 0 1 nan\n", "line 1: 'wall': argument 5 is not a finite number"},
      {"# only a comment\n", "world has no walls"},
  };
  for (const auto& c : cases) {
    absl::StatusOr<Scene> scene = ParseWorld(c.text);
    EXPECT_TRUE(absl::IsInvalidArgument(scene.status())) << c.text;
    EXPECT_THAT(Message(scene.status()), HasSubstr(c.error)) << c.text;
  }
}

TEST(ScenarioTest, MalformedPathLinesGiveTheLineNumber) {
  const struct {
    const char* text;
    const char* error;
  } cases[] = {
      {"start 0 0 0\nfly 3\n", "line 2: unknown path command 'fly'"},
      {"start 0 0\n", "line 1: 'start' expects X Y THETA_DEG, got 2 arguments"},
      {"start 0 0 0\nforward 1 2\n", "line 2: 'forward' expects METRES, got 2 arguments"},
      {"start 0 0 0\n\nturn ninety\n", "line 3: 'turn': argument 1 is not a finite number"},
      {"start 0 0 0\nwait -1\n", "line 2: 'wait' must be >= 0"},
      {"start 0 0 0\nspeed 0 10\n", "line 2: speed must be in (0, 5] m/s"},
      {"start 0 0 0\nscan 2.5\n", "line 2: scan count must be an integer"},
      {"start 0 0 0\narc 0 90\n", "line 2: arc radius must be > 0"},
      {"start 0 0 0\nstart 1 1 1\n", "line 2: 'start' given twice"},
      {"forward 1\n", "path has no 'start' line"},
  };
  for (const auto& c : cases) {
    absl::StatusOr<Path> path = ParsePath(c.text);
    EXPECT_TRUE(absl::IsInvalidArgument(path.status())) << c.text;
    EXPECT_THAT(Message(path.status()), HasSubstr(c.error)) << c.text;
  }
}

TEST(ScenarioTest, FileErrorsNameTheFile) {
  EXPECT_TRUE(absl::IsNotFound(ReadWorldFile("/nonexistent/x.world").status()));
  const std::string file = ::testing::TempDir() + "/bad.path";
  {
    FILE* f = std::fopen(file.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fputs("start 0 0 0\nforward x\n", f);
    std::fclose(f);
  }
  absl::StatusOr<Path> path = ReadPathFile(file);
  EXPECT_THAT(Message(path.status()), HasSubstr("bad.path: line 2:"));
}

struct DriveExpectation {
  const char* name;
  int min_scans, max_scans;
  double min_length_m, max_length_m;
  bool returns_to_start;
};

TEST(ScenarioTest, BuiltinScenariosMatchChapter7) {
  const DriveExpectation expectations[] = {
      {"lab_standing", 40, 40, 0.0, 0.0, true},
      {"lab_c_drive", 48, 52, 25.8, 26.2, true},  // 7.2.2: about 26 m, about 50 scans
      {"lab_low_density", 4, 4, 5.0, 30.0, false},
      {"hall_standing", 40, 40, 0.0, 0.0, true},
      {"hall_o_drive", 19, 21, 7.7, 8.3, true},  // 7.3.2: about 8 m, about 20 scans
      {"hall_low_density", 3, 3, 5.0, 30.0, false},
      {"hall_doorway", 30, 200, 10.0, 30.0, false},
      {"corridor_drive", 15, 40, 25.0, 35.0, false},
      {"t_intersection", 4, 4, 5.0, 20.0, false},
  };
  ASSERT_EQ(BuiltinScenarioNames().size(), std::size(expectations));
  for (const DriveExpectation& e : expectations) {
    absl::StatusOr<ScenarioSpec> spec = BuiltinScenario(e.name);
    ASSERT_TRUE(spec.ok()) << e.name;
    absl::StatusOr<Scene> scene = ParseWorld(spec->world_text);
    ASSERT_TRUE(scene.ok()) << e.name << ": " << scene.status();
    absl::StatusOr<Path> path = ParsePath(spec->path_text);
    ASSERT_TRUE(path.ok()) << e.name << ": " << path.status();
    absl::StatusOr<Drive> drive = SimulateDrive(*path, DifferentialDriveOptions{});
    ASSERT_TRUE(drive.ok()) << e.name;
    const int scans = static_cast<int>(drive->scan_times_s().size());
    EXPECT_GE(scans, e.min_scans) << e.name;
    EXPECT_LE(scans, e.max_scans) << e.name;
    EXPECT_GE(drive->path_length_m(), e.min_length_m - 1e-9) << e.name;
    EXPECT_LE(drive->path_length_m(), e.max_length_m + 1e-9) << e.name;
    const core::Pose2 end = drive->states().back().true_pose;
    if (e.returns_to_start) {
      EXPECT_NEAR((end.translation() - path->start.translation()).norm(), 0.0, 1e-6) << e.name;
    }
    // Every scan position is in free space: no wall closer than 20 cm.
    for (double t : drive->scan_times_s()) {
      const Eigen::Vector2d p = drive->StateAt(t).true_pose.translation();
      for (int k = 0; k < 72; ++k) {
        const double a = k * 5.0 * 3.14159265358979 / 180.0;
        int wall = -1;
        const double r = scene->world.CastRay(p, a, 0.2, &wall);
        EXPECT_FALSE(std::isfinite(r)) << e.name << " at t=" << t << " wall " << wall;
      }
    }
  }
  // The doorway drive ends inside the small room (7.3.4).
  absl::StatusOr<Path> doorway = ParsePath(BuiltinScenario("hall_doorway")->path_text);
  absl::StatusOr<Drive> drive = SimulateDrive(*doorway, DifferentialDriveOptions{});
  EXPECT_GT(drive->states().back().true_pose.x(), 12.5);
  EXPECT_TRUE(absl::IsNotFound(BuiltinScenario("moon").status()));
}

TEST(ScenarioTest, CorridorIsSlightlyBentWithAGlassGallery) {
  absl::StatusOr<std::string> text = BuiltinWorldText("corridor");
  ASSERT_TRUE(text.ok());
  absl::StatusOr<Scene> scene = ParseWorld(*text);
  ASSERT_TRUE(scene.ok()) << scene.status();
  int glass = 0;
  for (const Wall& w : scene->world.walls()) glass += w.surface.kind == SurfaceKind::kGlass;
  EXPECT_EQ(glass, 2);  // the gallery: two straight halves, 2 degrees apart
  const Wall* second = nullptr;
  for (const Wall& w : scene->world.walls()) {
    if (w.surface.kind == SurfaceKind::kGlass && w.start.x() > 1.0) second = &w;
  }
  ASSERT_NE(second, nullptr);
  const Eigen::Vector2d d = second->end - second->start;
  EXPECT_NEAR(std::atan2(d.y(), d.x()) * 180.0 / 3.14159265358979, 2.0, 1e-3);
}

}  // namespace
}  // namespace panoloc::hw

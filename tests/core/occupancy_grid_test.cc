#include "core/occupancy_grid.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
// The walls of a 4 m x 3 m room around the world origin: x = -2.02 and 1.98, y = -1.47 and
// 1.53 (off the cell boundaries of a 5 cm grid, so that each wall lies in one column or row).
constexpr double kLeft = -2.02, kRight = 1.98, kBottom = -1.47, kTop = 1.53;

// Where a beam from `origin` along `angle` ends on the walls.
Eigen::Vector2d Hit(const Eigen::Vector2d& origin, double angle) {
  const Eigen::Vector2d d(std::cos(angle), std::sin(angle));
  double t = std::numeric_limits<double>::infinity();
  if (d.x() > 1e-12) t = std::min(t, (kRight - origin.x()) / d.x());
  if (d.x() < -1e-12) t = std::min(t, (kLeft - origin.x()) / d.x());
  if (d.y() > 1e-12) t = std::min(t, (kTop - origin.y()) / d.y());
  if (d.y() < -1e-12) t = std::min(t, (kBottom - origin.y()) / d.y());
  return origin + t * d;
}

// A scan of the room from `T_world_sensor`, one beam per half degree, points in the sensor
// frame; `world_hits` gets them in the world.
GridScan RoomScan(const Pose2& T_world_sensor, std::vector<Eigen::Vector2d>* world_hits) {
  GridScan scan;
  scan.T_world_sensor = T_world_sensor;
  const Pose2 T_sensor_world = T_world_sensor.inverse();
  for (int k = 0; k < 720; ++k) {
    const Eigen::Vector2d w = Hit(T_world_sensor.translation(), k * kPi / 360.0);
    scan.points.push_back(T_sensor_world * w);
    if (world_hits != nullptr) world_hits->push_back(w);
  }
  return scan;
}

TEST(OccupancyGridTest, WallsOccupiedFreeBetweenUnknownOutside) {
  std::vector<Eigen::Vector2d> hits;
  const std::vector<GridScan> scans = {RoomScan(Pose2(0.0, 0.0, 0.3), &hits),
                                       RoomScan(Pose2(-1.0, 0.5, -1.2), &hits),
                                       RoomScan(Pose2(1.2, -0.8, 2.5), &hits)};
  OccupancyGridOptions options;
  options.resolution_m = 0.05;
  options.margin_m = 0.5;
  absl::StatusOr<OccupancyGrid> grid = BuildOccupancyGrid(scans, options);
  ASSERT_TRUE(grid.ok()) << grid.status();
  // Origin: the lowest point less the margin, on a multiple of the resolution.
  EXPECT_NEAR(grid->origin_m.x(), -2.55, 1e-9);
  EXPECT_NEAR(grid->origin_m.y(), -2.0, 1e-9);
  EXPECT_EQ(grid->resolution_m, 0.05);
  EXPECT_EQ(grid->width, static_cast<int>(std::floor((kRight + 0.5 + 2.55) / 0.05)) + 1);

  int col = 0, row = 0;
  // Every cell a beam ended in is occupied.
  for (const Eigen::Vector2d& w : hits) {
    ASSERT_TRUE(grid->CellOf(w, &col, &row));
    EXPECT_EQ(grid->at(col, row), CellState::kOccupied) << w.transpose();
  }
  // Between the sensors and the walls: free (a lattice of the room's inside, away from the
  // walls by more than a cell).
  for (double x = kLeft + 0.1; x < kRight - 0.1; x += 0.1) {
    for (double y = kBottom + 0.1; y < kTop - 0.1; y += 0.1) {
      ASSERT_TRUE(grid->CellOf({x, y}, &col, &row));
      EXPECT_EQ(grid->at(col, row), CellState::kFree) << x << ", " << y;
    }
  }
  // Beyond the walls nothing was seen.
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(kRight + 0.2, 0.0),
                                   Eigen::Vector2d(kLeft - 0.2, 1.0),
                                   Eigen::Vector2d(0.0, kTop + 0.3),
                                   Eigen::Vector2d(0.5, kBottom - 0.4)}) {
    ASSERT_TRUE(grid->CellOf(p, &col, &row));
    EXPECT_EQ(grid->at(col, row), CellState::kUnknown) << p.transpose();
  }
  EXPECT_FALSE(grid->CellOf({kRight + 1.0, 0.0}, &col, &row));
}

TEST(OccupancyGridTest, WritesMapServerPgmAndYaml) {
  const std::vector<GridScan> scans = {RoomScan(Pose2(0.0, 0.0, 0.0), nullptr)};
  absl::StatusOr<OccupancyGrid> grid = BuildOccupancyGrid(scans);
  ASSERT_TRUE(grid.ok()) << grid.status();
  const std::string pgm = OccupancyGridPgm(*grid);
  const std::string header_start = "P5\n";
  ASSERT_EQ(pgm.substr(0, 3), header_start);
  const std::string dims = std::to_string(grid->width) + " " + std::to_string(grid->height) +
                           "\n255\n";
  const size_t at = pgm.find(dims);
  ASSERT_NE(at, std::string::npos);
  const size_t data = at + dims.size();
  ASSERT_EQ(pgm.size() - data, static_cast<size_t>(grid->width) * grid->height);
  // The first pixel row is the top of the map (highest y); pixel values 0 / 254 / 205.
  int col = 0, row = 0;
  ASSERT_TRUE(grid->CellOf({0.0, kTop}, &col, &row));  // a wall cell
  const auto pixel = [&](int c, int r) {
    return static_cast<unsigned char>(pgm[data + static_cast<size_t>(grid->height - 1 - r) *
                                                     grid->width + c]);
  };
  EXPECT_EQ(pixel(col, row), 0);
  ASSERT_TRUE(grid->CellOf({0.0, 0.5}, &col, &row));
  EXPECT_EQ(pixel(col, row), 254);
  EXPECT_EQ(pixel(0, 0), 205);
  EXPECT_EQ(pixel(grid->width - 1, grid->height - 1), 205);

  const std::string yaml = OccupancyGridYaml(*grid, "map.pgm");
  EXPECT_NE(yaml.find("image: map.pgm\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("resolution: 0.050000\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("origin: [-2.550000, -2.000000, 0.0]\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("negate: 0\n"), std::string::npos);
  EXPECT_NE(yaml.find("occupied_thresh: 0.65\n"), std::string::npos);
  EXPECT_NE(yaml.find("free_thresh: 0.196\n"), std::string::npos);
}

TEST(OccupancyGridTest, ABeamThroughAOnceSeenPointClearsIt) {
  // A point seen once (a person) and crossed by many later beams is free, not an obstacle.
  std::vector<GridScan> scans;
  GridScan person;
  person.T_world_sensor = Pose2(0.0, 0.0, 0.0);
  person.points = {{1.025, 0.025}};
  scans.push_back(person);
  for (int k = 0; k < 8; ++k) {
    GridScan wall;
    wall.T_world_sensor = Pose2(0.0, 0.0, 0.0);
    wall.points = {{3.025, 0.025}};
    scans.push_back(wall);
  }
  absl::StatusOr<OccupancyGrid> grid = BuildOccupancyGrid(scans);
  ASSERT_TRUE(grid.ok()) << grid.status();
  int col = 0, row = 0;
  ASSERT_TRUE(grid->CellOf({1.025, 0.025}, &col, &row));
  EXPECT_EQ(grid->at(col, row), CellState::kFree);
  ASSERT_TRUE(grid->CellOf({3.025, 0.025}, &col, &row));
  EXPECT_EQ(grid->at(col, row), CellState::kOccupied);
}

TEST(OccupancyGridTest, RefusesBadInput) {
  const std::vector<GridScan> room = {RoomScan(Pose2(0.0, 0.0, 0.0), nullptr)};
  OccupancyGridOptions options;
  options.resolution_m = 0.0;
  EXPECT_EQ(BuildOccupancyGrid(room, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.resolution_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(BuildOccupancyGrid(room, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = OccupancyGridOptions{};
  options.occupied_fraction = 0.0;
  EXPECT_FALSE(Validate(options).ok());
  EXPECT_EQ(BuildOccupancyGrid({}).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<GridScan> bad = room;
  bad[0].T_world_sensor = Pose2(std::numeric_limits<double>::infinity(), 0.0, 0.0);
  EXPECT_EQ(BuildOccupancyGrid(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = room;
  bad[0].points[3] = {std::numeric_limits<double>::quiet_NaN(), 0.0};
  EXPECT_EQ(BuildOccupancyGrid(bad).status().code(), absl::StatusCode::kInvalidArgument);
  // A grid too large for max_cells is refused before anything is allocated.
  options = OccupancyGridOptions{};
  options.resolution_m = 1e-4;
  absl::Status big = BuildOccupancyGrid(room, options).status();
  EXPECT_EQ(big.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(big.message().find("max_cells"), std::string::npos) << big;
}

}  // namespace
}  // namespace panoloc::core

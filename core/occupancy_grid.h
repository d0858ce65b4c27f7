#ifndef PANOLOC_CORE_OCCUPANCY_GRID_H_
#define PANOLOC_CORE_OCCUPANCY_GRID_H_

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose2.h"

namespace panoloc::core {

// An occupancy grid of one coordinate system (a component of a map at its global poses), for
// navigation stacks that take the ROS map_server format: every scan's beams are cast from its
// sensor origin to its points, the cells a beam crosses counting as seen free (a miss), the
// cell of a point as seen occupied (a hit); a cell never crossed nor hit is unknown.

struct OccupancyGridOptions {
  // Cell edge, metres, > 0 and finite.
  double resolution_m = 0.05;
  // Unknown border around everything seen (points and sensor origins), metres, >= 0.
  double margin_m = 0.5;
  // A cell with hits h and misses m is occupied when h > 0 and h >= occupied_fraction * (h + m),
  // in (0, 1]; otherwise free when m > 0. Below 1/2 because a wall is hit only by the beams
  // that end on it but crossed by every beam that grazes it at a shallow angle (a wall cell
  // straddling the surface), and a point seen once among many beams through (a person walking
  // by) should not stay as an obstacle: 0.25.
  double occupied_fraction = 0.25;
  // At most this many cells, >= 1 (a grid beyond it is refused, not allocated): 10^8 cells is
  // 500 m x 500 m at 5 cm.
  int64_t max_cells = 100'000'000;
};

absl::Status Validate(const OccupancyGridOptions& options);

// One scan to cast: its sensor pose in the grid's coordinate system and its returns (points
// where a beam ended on a surface; beams with no return are not given) in the sensor frame.
struct GridScan {
  Pose2 T_world_sensor;
  std::vector<Eigen::Vector2d> points;
};

// Values as in ROS nav_msgs/OccupancyGrid.
enum class CellState : int8_t { kUnknown = -1, kFree = 0, kOccupied = 100 };

struct OccupancyGrid {
  double resolution_m = 0.05;
  // The lower-left corner of cell (0, 0) in the grid's coordinate system, metres (ROS's
  // `origin`, the pose of the lower-left pixel, with no rotation).
  Eigen::Vector2d origin_m = Eigen::Vector2d::Zero();
  int width = 0;   // columns, along x
  int height = 0;  // rows, along y
  // Row-major from row 0 (the lowest y): cells[row * width + col].
  std::vector<CellState> cells;

  CellState at(int col, int row) const { return cells[static_cast<size_t>(row) * width + col]; }
  // The cell that contains `p`; false outside the grid.
  bool CellOf(const Eigen::Vector2d& p, int* col, int* row) const;
  // Counts of the cells in each state.
  int64_t Count(CellState state) const;
};

// The grid of the class comment. InvalidArgument for invalid options, no points at all, a
// non-finite pose or point, or a grid of more than max_cells cells (naming the size).
absl::StatusOr<OccupancyGrid> BuildOccupancyGrid(std::span<const GridScan> scans,
                                                 const OccupancyGridOptions& options = {});

// The grid as a binary PGM (P5, maxval 255), the top row (highest y) first, as map_server
// reads it with negate 0: occupied 0 (black), free 254 (white), unknown 205 (grey).
std::string OccupancyGridPgm(const OccupancyGrid& grid);
// The map_server YAML beside it: image (the PGM's file name, relative to the YAML), resolution,
// origin [x, y, 0.0], negate 0, occupied_thresh 0.65, free_thresh 0.196 (so that the three grey
// levels above read back as occupied, free and unknown).
std::string OccupancyGridYaml(const OccupancyGrid& grid, std::string_view image_file);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_OCCUPANCY_GRID_H_

#include "core/occupancy_grid.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

bool Finite(const Eigen::Vector2d& p) { return std::isfinite(p.x()) && std::isfinite(p.y()); }

// Cell indices along a beam from a to b (cell coordinates: metres / resolution from the
// origin), a's cell first, b's cell excluded: the traversal of Amanatides and Woo, which
// visits every cell the segment crosses (Bresenham may skip a corner-touching cell, which a
// wall cell must not be).
template <typename Visit>
void Traverse(const Eigen::Vector2d& a, const Eigen::Vector2d& b, Visit visit) {
  int col = static_cast<int>(std::floor(a.x()));
  int row = static_cast<int>(std::floor(a.y()));
  const int end_col = static_cast<int>(std::floor(b.x()));
  const int end_row = static_cast<int>(std::floor(b.y()));
  const Eigen::Vector2d d = b - a;
  const int step_col = d.x() > 0 ? 1 : -1;
  const int step_row = d.y() > 0 ? 1 : -1;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const double t_delta_col = d.x() != 0.0 ? std::abs(1.0 / d.x()) : kInf;
  const double t_delta_row = d.y() != 0.0 ? std::abs(1.0 / d.y()) : kInf;
  double t_col = d.x() != 0.0 ? ((step_col > 0 ? col + 1 - a.x() : a.x() - col) * t_delta_col)
                              : kInf;
  double t_row = d.y() != 0.0 ? ((step_row > 0 ? row + 1 - a.y() : a.y() - row) * t_delta_row)
                              : kInf;
  // At most the Manhattan distance in cells, a bound against rounding at the end.
  int steps = std::abs(end_col - col) + std::abs(end_row - row);
  while ((col != end_col || row != end_row) && steps-- >= 0) {
    visit(col, row);
    if (t_col < t_row) {
      col += step_col;
      t_col += t_delta_col;
    } else {
      row += step_row;
      t_row += t_delta_row;
    }
  }
}

}  // namespace

absl::Status Validate(const OccupancyGridOptions& options) {
  if (!(options.resolution_m > 0.0) || !std::isfinite(options.resolution_m)) {
    return absl::InvalidArgumentError("resolution_m: must be finite and > 0");
  }
  if (!(options.margin_m >= 0.0) || !std::isfinite(options.margin_m)) {
    return absl::InvalidArgumentError("margin_m: must be finite and >= 0");
  }
  if (!(options.occupied_fraction > 0.0 && options.occupied_fraction <= 1.0)) {
    return absl::InvalidArgumentError("occupied_fraction: must be in (0, 1]");
  }
  if (options.max_cells < 1) return absl::InvalidArgumentError("max_cells: must be >= 1");
  return absl::OkStatus();
}

bool OccupancyGrid::CellOf(const Eigen::Vector2d& p, int* col, int* row) const {
  const double c = std::floor((p.x() - origin_m.x()) / resolution_m);
  const double r = std::floor((p.y() - origin_m.y()) / resolution_m);
  if (!(c >= 0.0 && c < width && r >= 0.0 && r < height)) return false;
  *col = static_cast<int>(c);
  *row = static_cast<int>(r);
  return true;
}

int64_t OccupancyGrid::Count(CellState state) const {
  return std::count(cells.begin(), cells.end(), state);
}

absl::StatusOr<OccupancyGrid> BuildOccupancyGrid(std::span<const GridScan> scans,
                                                 const OccupancyGridOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  std::vector<std::vector<Eigen::Vector2d>> world(scans.size());
  size_t num_points = 0;
  for (size_t i = 0; i < scans.size(); ++i) {
    const Pose2& T = scans[i].T_world_sensor;
    if (!Finite(T.translation()) || !std::isfinite(T.phi())) {
      return absl::InvalidArgumentError(absl::StrCat("scans[", i, "]: the pose must be finite"));
    }
    lo = lo.cwiseMin(T.translation());
    hi = hi.cwiseMax(T.translation());
    world[i].reserve(scans[i].points.size());
    for (const Eigen::Vector2d& p : scans[i].points) {
      if (!Finite(p)) {
        return absl::InvalidArgumentError(absl::StrCat("scans[", i, "]: a point is not finite"));
      }
      const Eigen::Vector2d w = T * p;
      lo = lo.cwiseMin(w);
      hi = hi.cwiseMax(w);
      world[i].push_back(w);
    }
    num_points += scans[i].points.size();
  }
  if (num_points == 0) return absl::InvalidArgumentError("no scan has points");
  OccupancyGrid grid;
  grid.resolution_m = options.resolution_m;
  // The origin on a multiple of the resolution, so that grids of one map line up.
  const double res = options.resolution_m;
  const Eigen::Vector2d low = lo - Eigen::Vector2d::Constant(options.margin_m);
  const Eigen::Vector2d high = hi + Eigen::Vector2d::Constant(options.margin_m);
  grid.origin_m = Eigen::Vector2d(std::floor(low.x() / res) * res, std::floor(low.y() / res) * res);
  const double w = std::floor((high.x() - grid.origin_m.x()) / res) + 1.0;
  const double h = std::floor((high.y() - grid.origin_m.y()) / res) + 1.0;
  if (!(w * h <= static_cast<double>(options.max_cells))) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "the grid would be %.0f x %.0f cells (%.1f x %.1f m at %g m), more than max_cells %d", w,
        h, high.x() - low.x(), high.y() - low.y(), res, options.max_cells));
  }
  grid.width = static_cast<int>(w);
  grid.height = static_cast<int>(h);
  const size_t n = static_cast<size_t>(grid.width) * grid.height;
  std::vector<int32_t> hits(n, 0), misses(n, 0);
  const auto index = [&](int col, int row) -> int64_t {
    if (col < 0 || row < 0 || col >= grid.width || row >= grid.height) return -1;
    return static_cast<int64_t>(row) * grid.width + col;
  };
  for (size_t i = 0; i < scans.size(); ++i) {
    const Eigen::Vector2d a = (scans[i].T_world_sensor.translation() - grid.origin_m) / res;
    for (const Eigen::Vector2d& p : world[i]) {
      const Eigen::Vector2d b = (p - grid.origin_m) / res;
      Traverse(a, b, [&](int col, int row) {
        if (const int64_t k = index(col, row); k >= 0) ++misses[k];
      });
      if (const int64_t k =
              index(static_cast<int>(std::floor(b.x())), static_cast<int>(std::floor(b.y())));
          k >= 0) {
        ++hits[k];
      }
    }
  }
  grid.cells.assign(n, CellState::kUnknown);
  for (size_t k = 0; k < n; ++k) {
    const double total = static_cast<double>(hits[k]) + misses[k];
    if (hits[k] > 0 && hits[k] >= options.occupied_fraction * total) {
      grid.cells[k] = CellState::kOccupied;
    } else if (misses[k] > 0) {
      grid.cells[k] = CellState::kFree;
    }
  }
  return grid;
}

std::string OccupancyGridPgm(const OccupancyGrid& grid) {
  std::string out = absl::StrCat("P5\n# panoloc occupancy grid, ", grid.resolution_m,
                                 " m/cell\n", grid.width, " ", grid.height, "\n255\n");
  const size_t header = out.size();
  out.resize(header + static_cast<size_t>(grid.width) * grid.height);
  size_t k = header;
  for (int row = grid.height - 1; row >= 0; --row) {
    for (int col = 0; col < grid.width; ++col) {
      const CellState c = grid.at(col, row);
      out[k++] = static_cast<char>(c == CellState::kOccupied ? 0
                                   : c == CellState::kFree   ? 254
                                                             : 205);
    }
  }
  return out;
}

std::string OccupancyGridYaml(const OccupancyGrid& grid, std::string_view image_file) {
  return absl::StrFormat(
      "image: %s\nresolution: %.6f\norigin: [%.6f, %.6f, 0.0]\nnegate: 0\n"
      "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
      image_file, grid.resolution_m, grid.origin_m.x(), grid.origin_m.y());
}

}  // namespace panoloc::core

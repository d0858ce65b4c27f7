#ifndef PANOLOC_CORE_CORRELATIVE_SEARCH_H_
#define PANOLOC_CORE_CORRELATIVE_SEARCH_H_

#include <span>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/pose2.h"
#include "core/scan_points.h"

namespace panoloc::core {

// A correlative translation search for seeds of the point-level refinement. The DP of chapter 5
// finds the rotation of a match far more reliably than its translation where the scene binds
// one direction weakly (a corridor whose few door jambs and ends are short segments): its
// hypotheses then share the right rotation and sit at the wrong places along the corridor. For
// each candidate rotation this search scores every translation of a grid window by how many test
// points fall onto the reference's points (a smoothed occupancy of the reference, as in
// correlative scan matching), and returns the best local maxima as seeds.

struct CorrelativeSearchOptions {
  // Grid resolution and the half-width of the translation window, metres (> 0).
  double resolution_m = 0.1;
  double window_m = 2.0;
  // Standard deviation of the smoothing of a reference point, metres, > 0.
  double sigma_m = 0.1;
  // The grid covers at most this many metres around the reference sensor, > 0 (far points of an
  // outdoor scan add little and would make the grid large).
  double max_extent_m = 25.0;
  // At most this many test points are scored (evenly subsampled), >= 10.
  int max_points = 120;
  // Seeds per rotation: the best local maxima at least this far apart, metres (> 0), scoring at
  // least min_score_fraction of the rotation's best (in (0, 1]).
  int seeds_per_rotation = 3;
  double seed_separation_m = 0.3;
  double min_score_fraction = 0.7;
};

absl::Status Validate(const CorrelativeSearchOptions& options);

// The smoothed occupancy of a reference scan's points. Immutable; thread-safe for reads.
class CorrelationGrid {
 public:
  CorrelationGrid() = default;
  CorrelationGrid(const ScanPoints& ref, const CorrelativeSearchOptions& options);

  bool empty() const { return cells_.empty(); }
  // The occupancy at `p` (reference frame), in [0, 1]; 0 outside the grid.
  float At(const Eigen::Vector2d& p) const;

 private:
  double resolution_m_ = 0.1;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();  // corner of cell (0, 0)
  int width_ = 0, height_ = 0;
  std::vector<float> cells_;
};

// Seeds T_ref_test for the test points: per rotation of `rotations_rad`, the best translations
// within the window around `center` (reference frame), best first per rotation.
std::vector<Pose2> CorrelativeSeeds(const ScanPoints& test, const CorrelationGrid& grid,
                                    std::span<const double> rotations_rad,
                                    const Eigen::Vector2d& center,
                                    const CorrelativeSearchOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_CORRELATIVE_SEARCH_H_

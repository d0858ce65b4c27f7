#include "core/correlative_search.h"

#include <algorithm>
#include <cmath>

namespace panoloc::core {

absl::Status Validate(const CorrelativeSearchOptions& o) {
  if (!(o.resolution_m > 0.0) || !(o.window_m > 0.0) || !(o.sigma_m > 0.0) ||
      !(o.max_extent_m > 0.0) || !(o.seed_separation_m > 0.0) || !std::isfinite(o.window_m) ||
      !std::isfinite(o.max_extent_m) || !std::isfinite(o.resolution_m) ||
      !std::isfinite(o.sigma_m)) {
    return absl::InvalidArgumentError("correlative search distances must be finite and > 0");
  }
  if (o.window_m / o.resolution_m > 200.0 || o.max_extent_m / o.resolution_m > 2000.0) {
    return absl::InvalidArgumentError("correlative search window or extent too fine for its size");
  }
  if (o.max_points < 10) return absl::InvalidArgumentError("max_points must be >= 10");
  if (o.seeds_per_rotation < 1) {
    return absl::InvalidArgumentError("seeds_per_rotation must be >= 1");
  }
  if (!(o.min_score_fraction > 0.0 && o.min_score_fraction <= 1.0)) {
    return absl::InvalidArgumentError("min_score_fraction must be in (0, 1]");
  }
  return absl::OkStatus();
}

CorrelationGrid::CorrelationGrid(const ScanPoints& ref, const CorrelativeSearchOptions& o)
    : resolution_m_(o.resolution_m) {
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  int kept = 0;
  for (const Eigen::Vector2d& p : ref.xy) {
    if (!p.allFinite() || p.norm() > o.max_extent_m) continue;
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
    ++kept;
  }
  if (kept == 0) return;
  const double margin = 3.0 * o.sigma_m + resolution_m_;
  origin_ = lo - Eigen::Vector2d::Constant(margin);
  width_ = static_cast<int>(std::ceil((hi.x() - lo.x() + 2.0 * margin) / resolution_m_)) + 1;
  height_ = static_cast<int>(std::ceil((hi.y() - lo.y() + 2.0 * margin) / resolution_m_)) + 1;
  cells_.assign(static_cast<size_t>(width_) * height_, 0.0f);
  const int reach = static_cast<int>(std::ceil(3.0 * o.sigma_m / resolution_m_));
  const double inv_two_sigma2 = 1.0 / (2.0 * o.sigma_m * o.sigma_m);
  for (const Eigen::Vector2d& p : ref.xy) {
    if (!p.allFinite() || p.norm() > o.max_extent_m) continue;
    const Eigen::Vector2d c = (p - origin_) / resolution_m_;
    const int cx = static_cast<int>(std::floor(c.x())), cy = static_cast<int>(std::floor(c.y()));
    for (int y = std::max(0, cy - reach); y <= std::min(height_ - 1, cy + reach); ++y) {
      for (int x = std::max(0, cx - reach); x <= std::min(width_ - 1, cx + reach); ++x) {
        const Eigen::Vector2d center = origin_ + resolution_m_ * Eigen::Vector2d(x + 0.5, y + 0.5);
        const float v = static_cast<float>(std::exp(-(center - p).squaredNorm() * inv_two_sigma2));
        float& cell = cells_[static_cast<size_t>(y) * width_ + x];
        cell = std::max(cell, v);
      }
    }
  }
}

float CorrelationGrid::At(const Eigen::Vector2d& p) const {
  if (cells_.empty() || !p.allFinite()) return 0.0f;
  const Eigen::Vector2d c = (p - origin_) / resolution_m_;
  if (!(c.x() >= 0.0 && c.y() >= 0.0 && c.x() < width_ && c.y() < height_)) return 0.0f;
  return cells_[static_cast<size_t>(c.y()) * width_ + static_cast<size_t>(c.x())];
}

std::vector<Pose2> CorrelativeSeeds(const ScanPoints& test, const CorrelationGrid& grid,
                                    std::span<const double> rotations_rad,
                                    const Eigen::Vector2d& center,
                                    const CorrelativeSearchOptions& o) {
  std::vector<Pose2> seeds;
  if (grid.empty() || test.empty()) return seeds;
  const int half = static_cast<int>(std::round(o.window_m / o.resolution_m));
  const int side = 2 * half + 1;
  const int stride = std::max(1, (test.size() + o.max_points - 1) / o.max_points);
  std::vector<Eigen::Vector2d> rotated;
  std::vector<float> score(static_cast<size_t>(side) * side);
  const int separation = static_cast<int>(std::ceil(o.seed_separation_m / o.resolution_m));
  for (double phi : rotations_rad) {
    const Eigen::Matrix2d R = Pose2(0.0, 0.0, phi).rotation();
    rotated.clear();
    for (int i = 0; i < test.size(); i += stride) {
      if (test.xy[i].allFinite()) rotated.push_back(R * test.xy[i] + center);
    }
    // Score every translation of the window (grid steps, so each lookup is one cell).
    for (int iy = 0; iy < side; ++iy) {
      for (int ix = 0; ix < side; ++ix) {
        const Eigen::Vector2d t((ix - half) * o.resolution_m, (iy - half) * o.resolution_m);
        float s = 0.0f;
        for (const Eigen::Vector2d& p : rotated) s += grid.At(p + t);
        score[static_cast<size_t>(iy) * side + ix] = s;
      }
    }
    // The best local maxima, apart by the separation.
    float best = 0.0f;
    for (int k = 0; k < o.seeds_per_rotation; ++k) {
      size_t arg = 0;
      for (size_t c = 1; c < score.size(); ++c) {
        if (score[c] > score[arg]) arg = c;
      }
      const float s = score[arg];
      if (!(s > 0.0f)) break;
      if (k == 0) best = s;
      if (s < o.min_score_fraction * best) break;
      const int ax = static_cast<int>(arg % side), ay = static_cast<int>(arg / side);
      seeds.emplace_back(center + Eigen::Vector2d((ax - half) * o.resolution_m,
                                                  (ay - half) * o.resolution_m),
                         phi);
      for (int y = std::max(0, ay - separation); y <= std::min(side - 1, ay + separation); ++y) {
        for (int x = std::max(0, ax - separation); x <= std::min(side - 1, ax + separation); ++x) {
          score[static_cast<size_t>(y) * side + x] = -1.0f;
        }
      }
    }
  }
  return seeds;
}

}  // namespace panoloc::core

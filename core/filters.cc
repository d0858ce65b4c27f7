#include "core/filters.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <utility>
#include <vector>

#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

// The result of a filter that kept no point: one "no return" sample, so that the sensor info and
// the stamp survive (a Scan cannot be empty).
absl::StatusOr<Scan> NoPointScan(const Scan& scan) {
  std::vector<uint8_t> amplitudes;
  if (scan.has_amplitudes()) amplitudes.push_back(0);
  return Scan::Create(scan.sensor(), {scan.sensor().max_range_m}, {0.0}, std::move(amplitudes),
                      scan.stamp_s());
}

// The median of `values` (not empty; reordered). For an even count, of the two middle values the
// one closer to `own` (ties: the lower), so that the result is always one of the values.
double WindowMedian(std::vector<double>& values, double own) {
  const size_t m = values.size();
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(m / 2);
  std::nth_element(values.begin(), mid, values.end());
  const double upper = *mid;
  if (m % 2 == 1) return upper;
  const double lower = *std::max_element(values.begin(), mid);
  return std::abs(upper - own) < std::abs(lower - own) ? upper : lower;
}

}  // namespace

absl::Status Validate(const MedianFilterOptions& options) {
  if (options.window < 3 || options.window % 2 == 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MedianFilterOptions.window must be odd and >= 3, got %d", options.window));
  }
  return absl::OkStatus();
}

absl::Status Validate(const ReductionFilterOptions& options) {
  if (!std::isfinite(options.radius_m) || options.radius_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ReductionFilterOptions.radius_m must be finite and > 0, got %g", options.radius_m));
  }
  return absl::OkStatus();
}

absl::Status Validate(const ProjectionFilterOptions& options) {
  if (!std::isfinite(options.max_surface_gap_m) || options.max_surface_gap_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("ProjectionFilterOptions.max_surface_gap_m must be finite and > 0, got %g",
                        options.max_surface_gap_m));
  }
  if (!std::isfinite(options.occlusion_tolerance_m) || options.occlusion_tolerance_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ProjectionFilterOptions.occlusion_tolerance_m must be finite and >= 0, got %g",
        options.occlusion_tolerance_m));
  }
  return absl::OkStatus();
}

absl::StatusOr<Scan> MedianFilter(const Scan& scan, const MedianFilterOptions& options) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  if (scan.empty()) return scan;

  const int n = scan.size();
  const int half = options.window / 2;
  const bool cyclic = scan.IsPanoramic();
  std::vector<double> ranges = scan.ranges_m();
  std::vector<double> window_ranges;
  window_ranges.reserve(static_cast<size_t>(std::min(options.window, n)));
  for (int u = 0; u < n; ++u) {
    if (!scan.valid(u)) continue;
    window_ranges.clear();
    if (cyclic && options.window >= n) {
      // The window covers the whole cyclic scan; take every sample once.
      for (int v = 0; v < n; ++v) {
        if (scan.valid(v)) window_ranges.push_back(scan.range_m(v));
      }
    } else if (cyclic) {
      for (int k = -half; k <= half; ++k) {
        const int v = ((u + k) % n + n) % n;
        if (scan.valid(v)) window_ranges.push_back(scan.range_m(v));
      }
    } else {
      const int first = std::max(0, u - half);
      const int last = std::min(n - 1, u + half);
      for (int v = first; v <= last; ++v) {
        if (scan.valid(v)) window_ranges.push_back(scan.range_m(v));
      }
    }
    // The window always holds sample u itself, so it is never empty.
    ranges[u] = WindowMedian(window_ranges, scan.range_m(u));
  }
  return Scan::Create(scan.sensor(), std::move(ranges), scan.angles_rad(), scan.amplitudes(),
                      scan.stamp_s());
}

absl::StatusOr<Scan> ReductionFilter(const Scan& scan, const ReductionFilterOptions& options,
                                     std::vector<int>* group_first_indices) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  if (group_first_indices != nullptr) group_first_indices->clear();

  std::vector<int> indices;
  const std::vector<Eigen::Vector2d> points = scan.ValidPoints(&indices);
  if (points.empty()) return NoPointScan(scan);

  const double radius_sq = options.radius_m * options.radius_m;
  const int count = static_cast<int>(points.size());
  std::vector<double> ranges;
  std::vector<double> angles;
  std::vector<uint8_t> amplitudes;
  int seed = 0;
  while (seed < count) {
    // Grow the group from its seed; every member is visited once, so the pass is O(N).
    Eigen::Vector2d sum = points[seed];
    double amplitude_sum = scan.has_amplitudes() ? scan.amplitude(indices[seed]) : 0.0;
    int end = seed + 1;
    while (end < count && (points[end] - points[seed]).squaredNorm() <= radius_sq) {
      sum += points[end];
      if (scan.has_amplitudes()) amplitude_sum += scan.amplitude(indices[end]);
      ++end;
    }
    const int members = end - seed;
    const Eigen::Vector2d mean = sum / members;

    // The mean's angle, measured from the seed's direction so that it stays in the input's angle
    // convention (no atan2 wrap), and clamped to the members' angles: consecutive groups then
    // keep strictly ascending angles (4.1).
    const double first_angle = scan.angle_rad(indices[seed]);
    const double last_angle = scan.angle_rad(indices[end - 1]);
    const Eigen::Vector2d& seed_point = points[seed];
    const double offset = std::atan2(Cross(seed_point, mean), seed_point.dot(mean));
    const double angle = std::clamp(first_angle + offset, first_angle, last_angle);
    // Defensive: strict ascent follows from the clamp, but never hand Scan::Create equal angles.
    if (angles.empty() || angle > angles.back()) {
      ranges.push_back(mean.norm());
      angles.push_back(angle);
      if (scan.has_amplitudes()) {
        const double rounded = std::round(amplitude_sum / members);
        amplitudes.push_back(static_cast<uint8_t>(std::clamp(rounded, 0.0, 255.0)));
      }
      if (group_first_indices != nullptr) group_first_indices->push_back(indices[seed]);
    }
    seed = end;
  }
  return Scan::Create(scan.sensor(), std::move(ranges), std::move(angles), std::move(amplitudes),
                      scan.stamp_s());
}

absl::StatusOr<Scan> ProjectionFilter(const Scan& scan_at_a, const Pose2& T_a_b,
                                      const ProjectionFilterOptions& options) {
  if (absl::Status status = Validate(options); !status.ok()) return status;

  std::vector<int> indices;
  const std::vector<Eigen::Vector2d> points_a = scan_at_a.ValidPoints(&indices);
  const int count = static_cast<int>(points_a.size());
  if (count == 0) return NoPointScan(scan_at_a);

  const Pose2 T_b_a = T_a_b.inverse();
  std::vector<Eigen::Vector2d> points_b(points_a.size());
  for (int i = 0; i < count; ++i) points_b[i] = T_b_a * points_a[i];

  // Surface pieces: consecutive valid points closer than the gap; cyclic for a panoramic scan.
  struct Piece {
    int first;
    int second;
  };
  std::vector<Piece> pieces;
  pieces.reserve(points_a.size());
  const double gap_sq = options.max_surface_gap_m * options.max_surface_gap_m;
  const int last_first = scan_at_a.IsPanoramic() && count >= 3 ? count - 1 : count - 2;
  for (int i = 0; i <= last_first; ++i) {
    const int j = (i + 1) % count;
    if ((points_a[j] - points_a[i]).squaredNorm() < gap_sq) pieces.push_back({i, j});
  }

  // Seen from behind: the angular order of the piece's two points reverses from A to B, i.e. the
  // sign of their cross product flips (4.1). A point is invisible when all its pieces are.
  std::vector<int> num_pieces(points_a.size(), 0);
  std::vector<int> num_back_facing(points_a.size(), 0);
  for (const Piece& piece : pieces) {
    const double cross_a = Cross(points_a[piece.first], points_a[piece.second]);
    const double cross_b = Cross(points_b[piece.first], points_b[piece.second]);
    const bool back_facing = (cross_a > 0.0 && cross_b < 0.0) || (cross_a < 0.0 && cross_b > 0.0);
    for (const int k : {piece.first, piece.second}) {
      ++num_pieces[k];
      if (back_facing) ++num_back_facing[k];
    }
  }

  const SensorInfo& sensor = scan_at_a.sensor();
  struct Kept {
    double angle_rad;
    double range_m;
    uint8_t amplitude;
  };
  std::vector<Kept> kept;
  const double centre_rad =
      0.5 * (scan_at_a.angle_rad(0) + scan_at_a.angle_rad(scan_at_a.size() - 1));
  for (int k = 0; k < count; ++k) {
    if (num_pieces[k] > 0 && num_back_facing[k] == num_pieces[k]) continue;
    const Eigen::Vector2d& q = points_b[k];
    const double range = q.norm();
    if (!(range > sensor.min_range_m && range < sensor.max_range_m)) continue;

    // Screening: does the ray t * q, t in (0, 1), cross a piece [a, b] more than the tolerance
    // before q? The piece straddles the ray's line iff cross(q, a) and cross(q, b) differ in sign.
    bool screened = false;
    for (const Piece& piece : pieces) {
      if (piece.first == k || piece.second == k) continue;
      const Eigen::Vector2d& a = points_b[piece.first];
      const Eigen::Vector2d& b = points_b[piece.second];
      const double ca = Cross(q, a);
      const double cb = Cross(q, b);
      if ((ca > 0.0 && cb > 0.0) || (ca < 0.0 && cb < 0.0)) continue;
      const double denom = cb - ca;  // cross(q, b - a)
      if (denom == 0.0) continue;    // The piece lies along the ray: seen edge-on.
      const double t = Cross(a, b) / denom;
      if (t > 0.0 && (1.0 - t) * range > options.occlusion_tolerance_m) {
        screened = true;
        break;
      }
    }
    if (screened) continue;

    const double angle =
        centre_rad + NormalizeAngle(std::atan2(q.y(), q.x()) - centre_rad);  // [c - pi, c + pi)
    kept.push_back(
        {angle, range, scan_at_a.has_amplitudes() ? scan_at_a.amplitude(indices[k]) : uint8_t{0}});
  }

  std::sort(kept.begin(), kept.end(), [](const Kept& lhs, const Kept& rhs) {
    return lhs.angle_rad != rhs.angle_rad ? lhs.angle_rad < rhs.angle_rad
                                          : lhs.range_m < rhs.range_m;
  });
  std::vector<double> ranges;
  std::vector<double> angles;
  std::vector<uint8_t> amplitudes;
  for (const Kept& point : kept) {
    if (!angles.empty() && !(point.angle_rad > angles.back())) continue;  // Nearest one kept.
    // Rounding could in theory put a point exactly at c + pi; a Scan spans less than 2*pi.
    if (!angles.empty() && point.angle_rad - angles.front() >= kTwoPi) break;
    angles.push_back(point.angle_rad);
    ranges.push_back(point.range_m);
    if (scan_at_a.has_amplitudes()) amplitudes.push_back(point.amplitude);
  }
  if (angles.empty()) return NoPointScan(scan_at_a);
  return Scan::Create(sensor, std::move(ranges), std::move(angles), std::move(amplitudes),
                      scan_at_a.stamp_s());
}

}  // namespace panoloc::core

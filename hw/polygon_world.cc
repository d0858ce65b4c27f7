#include "hw/polygon_world.h"

#include <cmath>
#include <limits>
#include <numbers>

#include "absl/strings/str_format.h"

namespace panoloc::hw {
namespace {

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

}  // namespace

void PolygonWorld::AddWall(const Eigen::Vector2d& start, const Eigen::Vector2d& end) {
  walls_.push_back(Wall{start, end});
}

void PolygonWorld::AddPolyline(const std::vector<Eigen::Vector2d>& vertices, bool closed) {
  for (size_t i = 0; i + 1 < vertices.size(); ++i) AddWall(vertices[i], vertices[i + 1]);
  if (closed && vertices.size() > 2) AddWall(vertices.back(), vertices.front());
}

void PolygonWorld::AddRectangle(double x0, double y0, double x1, double y1) {
  AddPolyline({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}, /*closed=*/true);
}

double PolygonWorld::CastRay(const Eigen::Vector2d& origin, double angle_rad, double max_range_m,
                             int* hit_wall) const {
  const Eigen::Vector2d dir(std::cos(angle_rad), std::sin(angle_rad));
  double best = std::numeric_limits<double>::infinity();
  int best_wall = -1;
  for (size_t w = 0; w < walls_.size(); ++w) {
    // Solve origin + t * dir = start + s * edge for t >= 0 and s in [0, 1].
    const Eigen::Vector2d edge = walls_[w].end - walls_[w].start;
    const double denom = Cross(dir, edge);
    if (std::abs(denom) < 1e-15) continue;  // parallel
    const Eigen::Vector2d to_start = walls_[w].start - origin;
    const double t = Cross(to_start, edge) / denom;
    const double s = Cross(to_start, dir) / denom;
    if (t > 1e-9 && s >= 0.0 && s <= 1.0 && t < best) {
      best = t;
      best_wall = static_cast<int>(w);
    }
  }
  if (best > max_range_m) {
    best = std::numeric_limits<double>::infinity();
    best_wall = -1;
  }
  if (hit_wall != nullptr) *hit_wall = best_wall;
  return best;
}

PolygonWorld MakeFurnishedRoom() {
  PolygonWorld world;
  // Outer walls with an alcove in the lower right corner.
  world.AddPolyline({{0.0, 0.0}, {5.5, 0.0}, {5.5, 0.8}, {8.0, 0.8}, {8.0, 6.0}, {0.0, 6.0}},
                    /*closed=*/true);
  world.AddRectangle(0.6, 4.6, 2.2, 5.4);   // desk along the top wall
  world.AddRectangle(3.4, 0.4, 4.4, 1.2);   // desk along the bottom wall
  world.AddRectangle(6.4, 3.0, 6.8, 3.4);   // pillar
  world.AddWall({6.8, 5.7}, {7.7, 4.6});    // cabinet at an angle in a corner
  world.AddPolyline({{1.0, 1.6}, {1.6, 2.1}, {2.0, 1.6}}, /*closed=*/false);  // chair
  return world;
}

absl::Status Validate(const RenderOptions& options) {
  if (options.num_samples < 1 || options.num_samples > core::kMaxScanSamples) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RenderOptions.num_samples must be in [1, %d], got %d", core::kMaxScanSamples,
        options.num_samples));
  }
  if (!std::isfinite(options.field_of_view_rad) || options.field_of_view_rad <= 0.0 ||
      options.field_of_view_rad > 2.0 * std::numbers::pi + 1e-12) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RenderOptions.field_of_view_rad must be in (0, 2*pi], got %g", options.field_of_view_rad));
  }
  if (!std::isfinite(options.max_range_m) || options.max_range_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RenderOptions.max_range_m must be positive, got %g", options.max_range_m));
  }
  if (!std::isfinite(options.range_noise_sigma_m) || options.range_noise_sigma_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RenderOptions.range_noise_sigma_m must be >= 0, got %g", options.range_noise_sigma_m));
  }
  if (!std::isfinite(options.start_angle_rad)) {
    return absl::InvalidArgumentError("RenderOptions.start_angle_rad must be finite");
  }
  return absl::OkStatus();
}

absl::StatusOr<core::Scan> RenderScan(const PolygonWorld& world, const core::Pose2& T_world_sensor,
                                      const RenderOptions& options, std::mt19937_64& rng) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  const int n = options.num_samples;
  const bool full_turn = options.field_of_view_rad >= 2.0 * std::numbers::pi - 1e-12;
  const double step =
      full_turn ? options.field_of_view_rad / n : options.field_of_view_rad / std::max(1, n - 1);

  core::SensorInfo sensor;
  sensor.field_of_view_rad = options.field_of_view_rad;
  sensor.angular_resolution_rad = step;
  sensor.max_range_m = options.max_range_m;

  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<double> ranges(n);
  for (int u = 0; u < n; ++u) {
    const double angle = options.start_angle_rad + u * step;
    const double r =
        world.CastRay(T_world_sensor.translation(), T_world_sensor.phi() + angle, options.max_range_m);
    ranges[u] = std::isfinite(r) ? r + options.range_noise_sigma_m * noise(rng) : options.max_range_m;
  }
  return core::Scan::CreateUniform(sensor, std::move(ranges), options.start_angle_rad, step);
}

}  // namespace panoloc::hw

#include "hw/polygon_world.h"

#include <algorithm>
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

absl::Status Validate(const Surface& surface) {
  if (surface.kind != SurfaceKind::kDiffuse && surface.kind != SurfaceKind::kSpecular &&
      surface.kind != SurfaceKind::kGlass) {
    return absl::InvalidArgumentError("Surface.kind is not a known SurfaceKind");
  }
  if (!(surface.reflectivity >= 0.0 && surface.reflectivity <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Surface.reflectivity must be in [0, 1], got %g", surface.reflectivity));
  }
  if (!(surface.roughness_m >= 0.0 && surface.roughness_m <= 0.05)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Surface.roughness_m must be in [0, 0.05], got %g", surface.roughness_m));
  }
  return absl::OkStatus();
}

void PolygonWorld::AddWall(const Eigen::Vector2d& start, const Eigen::Vector2d& end,
                           const Surface& surface) {
  walls_.push_back(Wall{start, end, surface});
}

void PolygonWorld::AddPolyline(const std::vector<Eigen::Vector2d>& vertices, bool closed,
                               const Surface& surface) {
  for (size_t i = 0; i + 1 < vertices.size(); ++i) AddWall(vertices[i], vertices[i + 1], surface);
  if (closed && vertices.size() > 2) AddWall(vertices.back(), vertices.front(), surface);
}

void PolygonWorld::AddRectangle(double x0, double y0, double x1, double y1,
                                const Surface& surface) {
  AddPolyline({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}, /*closed=*/true, surface);
}

void PolygonWorld::AddCircle(const Eigen::Vector2d& center, double radius_m, int segments,
                             const Surface& surface) {
  std::vector<Eigen::Vector2d> vertices;
  const int n = std::max(3, segments);
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * std::numbers::pi * i / n;
    vertices.push_back(center + radius_m * Eigen::Vector2d(std::cos(a), std::sin(a)));
  }
  AddPolyline(vertices, /*closed=*/true, surface);
}

void PolygonWorld::Append(const PolygonWorld& other) {
  walls_.insert(walls_.end(), other.walls_.begin(), other.walls_.end());
}

RayHit PolygonWorld::Intersect(const Eigen::Vector2d& origin, const Eigen::Vector2d& direction,
                               double max_range_m, int ignore_wall) const {
  RayHit hit;
  double best = std::numeric_limits<double>::infinity();
  double best_s = 0.0;
  for (size_t w = 0; w < walls_.size(); ++w) {
    if (walls_[w].surface.kind == SurfaceKind::kGlass || static_cast<int>(w) == ignore_wall) {
      continue;
    }
    // Solve origin + t * dir = start + s * edge for t >= 0 and s in [0, 1].
    const Eigen::Vector2d edge = walls_[w].end - walls_[w].start;
    const double denom = Cross(direction, edge);
    if (std::abs(denom) < 1e-15) continue;  // parallel
    const Eigen::Vector2d to_start = walls_[w].start - origin;
    const double t = Cross(to_start, edge) / denom;
    const double s = Cross(to_start, direction) / denom;
    if (t > 1e-9 && s >= 0.0 && s <= 1.0 && t < best) {
      best = t;
      best_s = s;
      hit.wall = static_cast<int>(w);
    }
  }
  if (hit.wall < 0 || best > max_range_m) {
    hit = RayHit{};
    hit.range_m = std::numeric_limits<double>::infinity();
    return hit;
  }
  const Wall& wall = walls_[hit.wall];
  const Eigen::Vector2d edge = wall.end - wall.start;
  const double length = edge.norm();
  hit.range_m = best;
  hit.point = origin + best * direction;
  hit.along_m = best_s * length;
  hit.cos_incidence = length > 0.0 ? std::abs(Cross(direction, edge)) / length : 1.0;
  return hit;
}

double PolygonWorld::CastRay(const Eigen::Vector2d& origin, double angle_rad, double max_range_m,
                             int* hit_wall) const {
  const RayHit hit =
      Intersect(origin, Eigen::Vector2d(std::cos(angle_rad), std::sin(angle_rad)), max_range_m);
  if (hit_wall != nullptr) *hit_wall = hit.wall;
  return hit.range_m;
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

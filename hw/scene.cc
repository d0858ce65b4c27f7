#include "hw/scene.h"

#include <cmath>

#include "absl/strings/str_format.h"

namespace panoloc::hw {

absl::Status Validate(const Person& p) {
  if (!p.from.allFinite() || !p.to.allFinite() || (p.to - p.from).norm() < 1e-6) {
    return absl::InvalidArgumentError("Person: from and to must be finite and distinct");
  }
  if (!(p.speed_mps > 0.0 && p.speed_mps <= 5.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Person.speed_mps must be in (0, 5], got %g", p.speed_mps));
  }
  if (!(p.width_m > 0.0 && p.width_m < 5.0 && p.depth_m > 0.0 && p.depth_m < 5.0)) {
    return absl::InvalidArgumentError("Person width and depth must be in (0, 5) m");
  }
  if (!std::isfinite(p.phase_s)) return absl::InvalidArgumentError("Person.phase_s not finite");
  return Validate(p.surface);
}

Eigen::Vector2d Scene::PersonPosition(const Person& p, double t_s) {
  const Eigen::Vector2d d = p.to - p.from;
  const double length = d.norm();
  double s = std::fmod(p.speed_mps * (t_s + p.phase_s), 2.0 * length);
  if (s < 0.0) s += 2.0 * length;
  const Eigen::Vector2d dir = d / length;
  return s <= length ? Eigen::Vector2d(p.from + s * dir)
                     : Eigen::Vector2d(p.to - (s - length) * dir);
}

PolygonWorld Scene::At(double t_s) const {
  PolygonWorld out = world;
  for (const Person& p : people) {
    const Eigen::Vector2d c = PersonPosition(p, t_s);
    const Eigen::Vector2d along = (p.to - p.from).normalized();
    const Eigen::Vector2d across(-along.y(), along.x());
    const Eigen::Vector2d a = 0.5 * p.depth_m * along;
    const Eigen::Vector2d b = 0.5 * p.width_m * across;
    out.AddPolyline({c - a - b, c + a - b, c + a + b, c - a + b}, /*closed=*/true, p.surface);
  }
  return out;
}

}  // namespace panoloc::hw

#ifndef PANOLOC_HW_POLYGON_WORLD_H_
#define PANOLOC_HW_POLYGON_WORLD_H_

#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose2.h"
#include "core/scan.h"

namespace panoloc::hw {

// How a surface reflects the PLRF's 670 nm beam (3.2): on-disk values of the world format are the
// names "diffuse", "specular", "glass"; enum values are never renumbered.
enum class SurfaceKind : int {
  kDiffuse = 0,   // walls, furniture, concrete: a diffuse return whose strength is `reflectivity`.
  kSpecular = 1,  // polished metal, glossy paint, pipes: mirror-like; off the normal the beam may
                  // bounce on and read too far (3.2.6), else only a weak diffuse part returns.
  kGlass = 2,     // window panes: "completely invisible" (3.2); the beam passes through.
};

// The optical properties of a wall.
struct Surface {
  SurfaceKind kind = SurfaceKind::kDiffuse;
  // Diffuse reflectivity (albedo) at 670 nm, in [0, 1]. 0.85 is the white target of figure 3.3;
  // dark grey concrete is about 0.2. For kSpecular it is the weak diffuse part.
  double reflectivity = 0.85;
  // RMS depth of the surface texture, metres, in [0, 0.05]. Rough concrete about 0.002. Static:
  // the same spot of a wall always reads the same offset.
  double roughness_m = 0.0;
};

absl::Status Validate(const Surface& surface);

// One straight wall of a 2D world, from `start` to `end`, in world coordinates (metres).
struct Wall {
  Eigen::Vector2d start = Eigen::Vector2d::Zero();
  Eigen::Vector2d end = Eigen::Vector2d::Zero();
  Surface surface;
};

// The nearest wall along a ray.
struct RayHit {
  double range_m = 0.0;                             // +infinity when nothing is hit
  int wall = -1;                                    // index into walls(), -1 when nothing is hit
  Eigen::Vector2d point = Eigen::Vector2d::Zero();  // world coordinates of the hit
  double along_m = 0.0;                             // distance of the hit from the wall's start
  double cos_incidence = 1.0;  // |cos| of the angle between ray and wall normal, in [0, 1]
  bool hit() const { return wall >= 0; }
};

// A 2D world made of straight walls, for ray casting. Value type; thread-compatible: concurrent
// CastRay calls on a world that is not being modified are safe.
class PolygonWorld {
 public:
  void AddWall(const Eigen::Vector2d& start, const Eigen::Vector2d& end,
               const Surface& surface = {});
  // Adds the edges between consecutive vertices, and the closing edge when `closed`.
  void AddPolyline(const std::vector<Eigen::Vector2d>& vertices, bool closed,
                   const Surface& surface = {});
  // An axis-aligned rectangle with corners (x0, y0) and (x1, y1).
  void AddRectangle(double x0, double y0, double x1, double y1, const Surface& surface = {});
  // A regular polygon of `segments` >= 3 edges inscribed in a circle (pipes, round pillars).
  void AddCircle(const Eigen::Vector2d& center, double radius_m, int segments,
                 const Surface& surface = {});
  // Appends all walls of `other`.
  void Append(const PolygonWorld& other);

  const std::vector<Wall>& walls() const { return walls_; }

  // Distance from `origin` along the ray of world angle `angle_rad` to the nearest wall, or
  // +infinity when no wall is hit within max_range_m. `hit_wall`, if given, receives the index of
  // the wall hit (-1 when none). Glass walls are transparent and never hit.
  double CastRay(const Eigen::Vector2d& origin, double angle_rad, double max_range_m,
                 int* hit_wall = nullptr) const;
  // The same with the details of the hit; `direction` must be a unit vector. `ignore_wall` (if
  // >= 0) is skipped, for rays that leave a wall.
  RayHit Intersect(const Eigen::Vector2d& origin, const Eigen::Vector2d& direction,
                   double max_range_m, int ignore_wall = -1) const;

 private:
  std::vector<Wall> walls_;
};

// A furnished 8 m x 6 m room with an alcove, modelled on the laboratory of section 7.2: desks,
// a pillar, a cabinet at an angle and a chair. Not symmetric, so a scan of it has one correct
// match. World frame: the room spans x in [0, 8], y in [0, 6]; free space around (2..6, 2.5..4).
PolygonWorld MakeFurnishedRoom();

// How RenderScan samples a world.
struct RenderOptions {
  // Samples per scan, >= 1. 456 and 2344 are the two PLRF configurations of figure 3.2.
  int num_samples = 456;
  // Angle of the first sample in the sensor frame, radians.
  double start_angle_rad = -3.141592653589793;
  // Angular width covered, radians, in (0, 2*pi]. With 2*pi the samples are spaced 2*pi / N and
  // the scan is panoramic; otherwise they are spaced fov / (N - 1).
  double field_of_view_rad = 6.283185307179586;
  // Maximum range of the sensor, metres; walls beyond it give no return.
  double max_range_m = 15.0;
  // Standard deviation of the additive Gaussian range noise, metres, >= 0.
  double range_noise_sigma_m = 0.005;
};

absl::Status Validate(const RenderOptions& options);

// Renders one scan of `world` seen by a sensor at `T_world_sensor`. Misses become samples at
// max_range_m, which core::Scan flags invalid. Deterministic for a given `rng` state.
absl::StatusOr<core::Scan> RenderScan(const PolygonWorld& world, const core::Pose2& T_world_sensor,
                                      const RenderOptions& options, std::mt19937_64& rng);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_POLYGON_WORLD_H_

#ifndef PANOLOC_HW_SCENE_H_
#define PANOLOC_HW_SCENE_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "hw/polygon_world.h"

namespace panoloc::hw {

// A person walking through the scene (the thesis's environments have people in them), modelled
// as a box that walks back and forth between two points at a constant speed, facing its way.
struct Person {
  Eigen::Vector2d from = Eigen::Vector2d::Zero();  // world, metres
  Eigen::Vector2d to = Eigen::Vector2d::Zero();    // world, metres; != from
  double speed_mps = 1.0;                          // walking speed, m/s, in (0, 5]
  double width_m = 0.5;                            // across the walking direction, m, > 0
  double depth_m = 0.3;                            // along it, m, > 0
  double phase_s = 0.0;                            // time offset of the walk, seconds
  Surface surface = Surface{SurfaceKind::kDiffuse, 0.4, 0.0};  // clothes
};

absl::Status Validate(const Person& person);

// The static walls of a world and the people moving in it. Value type; thread-compatible.
struct Scene {
  PolygonWorld world;
  std::vector<Person> people;

  // The walls at time t: the static world followed by one box per person.
  PolygonWorld At(double t_s) const;
  // Centre of a person at time t.
  static Eigen::Vector2d PersonPosition(const Person& person, double t_s);
};

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SCENE_H_

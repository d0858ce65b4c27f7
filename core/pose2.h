#ifndef PANOLOC_CORE_POSE2_H_
#define PANOLOC_CORE_POSE2_H_

#include <ostream>
#include <string>

#include <Eigen/Core>

namespace panoloc::core {

// Wraps an angle into [-pi, pi).
double NormalizeAngle(double angle_rad);

// A rigid transform in the plane: a translation (x, y) in metres and a rotation phi in radians.
// `T_a_b` maps coordinates in frame b into frame a: p_a = T_a_b * p_b. phi is always kept in
// [-pi, pi). Value type; thread-compatible.
class Pose2 {
 public:
  Pose2() = default;
  Pose2(double x_m, double y_m, double phi_rad);
  Pose2(const Eigen::Vector2d& translation, double phi_rad);

  double x() const { return translation_.x(); }
  double y() const { return translation_.y(); }
  double phi() const { return phi_; }
  const Eigen::Vector2d& translation() const { return translation_; }
  Eigen::Matrix2d rotation() const;

  // T_a_c = T_a_b * T_b_c.
  Pose2 operator*(const Pose2& rhs) const;
  // p_a = T_a_b * p_b.
  Eigen::Vector2d operator*(const Eigen::Vector2d& point) const;
  Pose2 inverse() const;

  // The pose of `to` seen from `from`: from.inverse() * to.
  static Pose2 Between(const Pose2& from, const Pose2& to);

  // "[x=1.000 m, y=2.000 m, phi=90.000 deg]".
  std::string DebugString() const;

 private:
  Eigen::Vector2d translation_ = Eigen::Vector2d::Zero();
  double phi_ = 0.0;
};

std::ostream& operator<<(std::ostream& os, const Pose2& pose);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_POSE2_H_

#include "core/pose2.h"

#include <cmath>
#include <numbers>

#include "absl/strings/str_format.h"

namespace panoloc::core {

double NormalizeAngle(double angle_rad) {
  if (!std::isfinite(angle_rad)) return angle_rad;
  // Angles already in range are returned bit for bit, so that logged headings survive a read.
  if (angle_rad >= -std::numbers::pi && angle_rad < std::numbers::pi) return angle_rad;
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double wrapped = std::fmod(angle_rad + std::numbers::pi, kTwoPi);
  if (wrapped < 0.0) wrapped += kTwoPi;
  wrapped -= std::numbers::pi;
  // fmod can return exactly 2*pi - pi = pi after rounding; keep the half-open interval.
  if (wrapped >= std::numbers::pi) wrapped -= kTwoPi;
  return wrapped;
}

Pose2::Pose2(double x_m, double y_m, double phi_rad)
    : translation_(x_m, y_m), phi_(NormalizeAngle(phi_rad)) {}

Pose2::Pose2(const Eigen::Vector2d& translation, double phi_rad)
    : translation_(translation), phi_(NormalizeAngle(phi_rad)) {}

Eigen::Matrix2d Pose2::rotation() const {
  const double c = std::cos(phi_);
  const double s = std::sin(phi_);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}

Pose2 Pose2::operator*(const Pose2& rhs) const {
  return Pose2(translation_ + rotation() * rhs.translation_, phi_ + rhs.phi_);
}

Eigen::Vector2d Pose2::operator*(const Eigen::Vector2d& point) const {
  return translation_ + rotation() * point;
}

Pose2 Pose2::inverse() const {
  const Eigen::Matrix2d rt = rotation().transpose();
  return Pose2(-(rt * translation_), -phi_);
}

Pose2 Pose2::Between(const Pose2& from, const Pose2& to) { return from.inverse() * to; }

std::string Pose2::DebugString() const {
  return absl::StrFormat("[x=%.4f m, y=%.4f m, phi=%.4f deg]", x(), y(),
                         phi_ * 180.0 / std::numbers::pi);
}

std::ostream& operator<<(std::ostream& os, const Pose2& pose) {
  return os << pose.DebugString();
}

}  // namespace panoloc::core

#include "hw/odometry_interpolation.h"

#include <cmath>
#include <cstddef>

namespace panoloc::hw {
namespace {

bool UsableStamp(double stamp_s) { return std::isfinite(stamp_s) && stamp_s > 0.0; }

}  // namespace

bool IsTimeOrdered(std::span<const OdometryRecord> odometry) {
  for (size_t i = 0; i < odometry.size(); ++i) {
    if (!UsableStamp(odometry[i].timestamp_s)) return false;
    if (i > 0 && odometry[i].timestamp_s < odometry[i - 1].timestamp_s) return false;
  }
  return true;
}

std::optional<core::Pose2> InterpolateOdometry(std::span<const OdometryRecord> odometry,
                                               double stamp_s, double max_gap_s) {
  if (odometry.empty() || !UsableStamp(stamp_s) || !(max_gap_s > 0.0)) return std::nullopt;
  // The first record later than the stamp; a plain bisection, defined for any input, so that
  // input out of order yields a bracket that the checks below refuse rather than undefined
  // behaviour.
  size_t lo = 0;
  size_t hi = odometry.size();
  while (lo < hi) {
    const size_t mid = lo + (hi - lo) / 2;
    if (odometry[mid].timestamp_s <= stamp_s) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  if (lo == 0) return std::nullopt;  // before the first record
  const OdometryRecord& a = odometry[lo - 1];
  const double t_a = a.timestamp_s;
  if (!UsableStamp(t_a) || t_a > stamp_s) return std::nullopt;
  if (t_a == stamp_s) return a.pose;
  if (lo == odometry.size()) return std::nullopt;  // after the last record
  const OdometryRecord& b = odometry[lo];
  const double t_b = b.timestamp_s;
  if (!UsableStamp(t_b) || !(t_b > stamp_s)) return std::nullopt;
  if (t_b - t_a > max_gap_s) return std::nullopt;
  // A record out of order next to the bracket (the bisection stepped over it) would make the
  // bracket a wrong one: the neighbours must be in order too.
  if (lo >= 2 && !(odometry[lo - 2].timestamp_s <= t_a)) return std::nullopt;
  if (lo + 1 < odometry.size() && !(odometry[lo + 1].timestamp_s >= t_b)) return std::nullopt;
  const double f = (stamp_s - t_a) / (t_b - t_a);  // in (0, 1)
  const double dphi = core::NormalizeAngle(b.pose.phi() - a.pose.phi());
  // Pose2 wraps the heading into [-pi, pi).
  return core::Pose2(a.pose.x() + f * (b.pose.x() - a.pose.x()),
                     a.pose.y() + f * (b.pose.y() - a.pose.y()), a.pose.phi() + f * dphi);
}

bool LogsOdometry(LaserKind kind) {
  switch (kind) {
    case LaserKind::kFlaser:
    case LaserKind::kRlaser:
    case LaserKind::kRobotLaser1:
    case LaserKind::kRobotLaser2:
      return true;
    case LaserKind::kRawLaser1:
    case LaserKind::kRawLaser2:
    case LaserKind::kRawLaser3:
    case LaserKind::kRawLaser4:
      return false;
  }
  return false;
}

std::vector<OdometryRecord> TimeOrderedOdometry(const CarmenLog& log) {
  std::vector<OdometryRecord> odometry;
  for (const OdometryRecord* record : log.RecordsOf<OdometryRecord>()) {
    odometry.push_back(*record);
  }
  if (!IsTimeOrdered(odometry)) odometry.clear();
  return odometry;
}

std::optional<core::Pose2> LaserOdometry(const LaserRecord& laser,
                                         std::span<const OdometryRecord> odometry,
                                         double max_gap_s) {
  if (LogsOdometry(laser.kind)) return laser.odom_pose;
  return InterpolateOdometry(odometry, laser.timestamp_s, max_gap_s);
}

}  // namespace panoloc::hw

#include "core/line_segment.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>
#include <string>
#include <utility>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/pose2.h"
#include "core/symmetric_eigen2.h"

namespace panoloc::core {
namespace {

double Deg(double rad) { return rad * 180.0 / std::numbers::pi; }

absl::Status OutOfBounds(const std::string& name, double bound, double value) {
  return absl::InvalidArgumentError(
      absl::StrFormat("%s must be finite with magnitude <= %g, got %g", name, bound, value));
}

// Whether every value is finite and within `bound`; `bad` receives the first that is not.
bool Within(std::initializer_list<double> values, double bound, double* bad) {
  for (double v : values) {
    if (!(std::abs(v) <= bound)) {  // also false for NaN
      *bad = v;
      return false;
    }
  }
  return true;
}

}  // namespace

LineSegment FitLineSegment(std::span<const Eigen::Vector2d> points) {
  ABSL_RAW_CHECK(points.size() >= 2, "FitLineSegment needs at least two points");
  const int m_count = static_cast<int>(points.size());
  LineSegment seg;
  seg.num_points = m_count;

  // Mean (4.9).
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& p : points) mean += p;
  mean /= m_count;

  // (Co-)variances (4.7), two-pass for accuracy far from the origin.
  double sxx = 0.0, syy = 0.0, sxy = 0.0;
  for (const Eigen::Vector2d& p : points) {
    const Eigen::Vector2d d = p - mean;
    sxx += d.x() * d.x();
    syy += d.y() * d.y();
    sxy += d.x() * d.y();
  }
  const double norm = 1.0 / (m_count - 1);
  sxx *= norm;
  syy *= norm;
  sxy *= norm;

  // Eigenvalues (4.6) and the eigenvector of lambda2 (4.10), in closed form.
  const SymmetricEigen2 eig = EigenSymmetric2(sxx, syy, sxy);
  const double lambda1 = eig.lambda1;
  const double lambda2 = std::max(0.0, eig.lambda2);
  Eigen::Vector2d v2 = eig.v2_unnormalized;
  if (v2.squaredNorm() < 1e-300) {
    // Isotropic or degenerate distribution: the line through the first and last point.
    const Eigen::Vector2d chord = points.back() - points.front();
    v2 = chord.squaredNorm() > 0.0 ? Eigen::Vector2d(-chord.y(), chord.x()) : mean;
    if (v2.squaredNorm() == 0.0) v2 = Eigen::Vector2d::UnitX();
  }
  v2.normalize();

  // Refined tuple (4.11), with the sign chosen so that a >= 0.
  double a = v2.dot(mean);
  if (a < 0.0) {
    v2 = -v2;
    a = -a;
  }
  seg.a_m = a;
  seg.alpha_rad = NormalizeAngle(std::atan2(v2.y(), v2.x()));
  seg.v2 = v2;
  seg.v1 = Eigen::Vector2d(-v2.y(), v2.x());
  seg.mean = mean;
  seg.covariance << sxx, sxy, sxy, syy;
  seg.lambda1 = lambda1;
  seg.lambda2 = lambda2;

  // Extent: project the first and last point onto the line. Orient v1 from start to end so that
  // the segment "regards its direction"; when the line passes through the sensor (a ~ 0) the
  // normal's sign is free and is chosen to make that happen.
  const auto project = [&](const Eigen::Vector2d& p) {
    return Eigen::Vector2d(p - seg.v2 * seg.SignedDistance(p));
  };
  seg.start_point = project(points.front());
  seg.end_point = project(points.back());
  if ((seg.end_point - seg.start_point).dot(seg.v1) < 0.0 && a < 1e-9) {
    seg.v2 = -seg.v2;
    seg.v1 = -seg.v1;
    seg.alpha_rad = NormalizeAngle(seg.alpha_rad + std::numbers::pi);
  }
  seg.rho_s_rad = std::atan2(seg.start_point.y(), seg.start_point.x());
  double extent = NormalizeAngle(std::atan2(seg.end_point.y(), seg.end_point.x()) - seg.rho_s_rad);
  if (extent < 0.0) extent += 2.0 * std::numbers::pi;
  seg.rho_e_rad = seg.rho_s_rad + extent;
  return seg;
}

LineSegment TransformSegment(const LineSegment& segment, const Pose2& T_new_old) {
  LineSegment out = segment;
  const Eigen::Matrix2d rot = T_new_old.rotation();
  out.mean = T_new_old * segment.mean;
  out.covariance = rot * segment.covariance * rot.transpose();
  out.v1 = rot * segment.v1;
  out.v2 = rot * segment.v2;
  out.start_point = T_new_old * segment.start_point;
  out.end_point = T_new_old * segment.end_point;
  // The normal keeps the side from which the segment was observed, so a may become negative.
  out.a_m = out.v2.dot(out.mean);
  out.alpha_rad = NormalizeAngle(std::atan2(out.v2.y(), out.v2.x()));
  // Seen from the new origin the segment runs counter-clockwise from start to end when a >= 0
  // and clockwise otherwise; rho_s is the angle of whichever end comes first counter-clockwise.
  const double angle_start = std::atan2(out.start_point.y(), out.start_point.x());
  const double angle_end = std::atan2(out.end_point.y(), out.end_point.x());
  out.rho_s_rad = out.a_m >= 0.0 ? angle_start : angle_end;
  out.rho_e_rad = out.rho_s_rad + std::abs(NormalizeAngle(angle_end - angle_start));
  return out;
}

std::string LineSegment::DebugString() const {
  return absl::StrFormat(
      "Segment{a=%.4f m, alpha=%.3f deg, rho=[%.3f, %.3f] deg, M=%d, len=%.3f m, "
      "lambda=[%.3g, %.3g], idx=[%d, %d]}",
      a_m, Deg(alpha_rad), Deg(rho_s_rad), Deg(rho_e_rad), num_points, length_m(), lambda1,
      lambda2, first_index, last_index);
}

std::string Corner::DebugString() const {
  return absl::StrFormat("Corner{segments=(%d, %d), alpha=(%.3f, %.3f) deg, r=%.4f m, "
                         "rho=%.3f deg, point=(%.4f, %.4f)}",
                         first_segment, second_segment, Deg(alpha_first_rad),
                         Deg(alpha_second_rad), r_m, Deg(rho_rad), point.x(), point.y());
}

std::string SegmentScan::DebugString() const {
  return absl::StrFormat("SegmentScan{%d segments, %d corners, %s, stamp=%.6f}", segments.size(),
                         corners.size(), cyclic ? "cyclic" : "linear", stamp_s);
}

absl::Status Validate(const SegmentScan& scan) {
  if (absl::Status s = Validate(scan.sensor); !s.ok()) return s;
  if (!std::isfinite(scan.stamp_s)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("stamp_s must be finite, got %g", scan.stamp_s));
  }
  if (scan.segments.size() > static_cast<size_t>(kMaxScanSamples)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%d segments, more than the limit of %d", scan.segments.size(), kMaxScanSamples));
  }
  constexpr double kMaxAngleRad = 4.0 * std::numbers::pi;
  constexpr double kMaxVariance = kMaxCoordinateM * kMaxCoordinateM;
  // The beams of one turn as the engine's noise model counts them.
  const double step = scan.sensor.angular_resolution_rad;
  const int64_t beams =
      step > 0.0 ? std::max<int64_t>(1, std::llround(2.0 * std::numbers::pi / step))
                 : kMaxScanSamples;
  int64_t covered = 0;
  double bad = 0.0;
  for (size_t i = 0; i < scan.segments.size(); ++i) {
    const LineSegment& l = scan.segments[i];
    const std::string name = absl::StrCat("segments[", i, "]");
    if (!Within({l.a_m, l.mean.x(), l.mean.y(), l.start_point.x(), l.start_point.y(),
                 l.end_point.x(), l.end_point.y()},
                kMaxCoordinateM, &bad)) {
      return OutOfBounds(name + " lengths and coordinates (a_m, mean, start, end)",
                         kMaxCoordinateM, bad);
    }
    if (!Within({l.alpha_rad, l.rho_s_rad, l.rho_e_rad}, kMaxAngleRad, &bad)) {
      return OutOfBounds(name + " angles (alpha_rad, rho_s_rad, rho_e_rad)", kMaxAngleRad, bad);
    }
    if (!Within({l.lambda1, l.lambda2, l.covariance(0, 0), l.covariance(0, 1), l.covariance(1, 0),
                 l.covariance(1, 1)},
                kMaxVariance, &bad)) {
      return OutOfBounds(name + " variances (lambda1, lambda2, covariance)", kMaxVariance, bad);
    }
    if (!Within({l.v1.x(), l.v1.y(), l.v2.x(), l.v2.y()}, 1.0 + 1e-6, &bad)) {
      return OutOfBounds(name + " directions (v1, v2)", 1.0, bad);
    }
    if (l.rho_e_rad < l.rho_s_rad) {
      return absl::InvalidArgumentError(name + ".rho_e_rad must be >= rho_s_rad");
    }
    if (l.num_points < 2 || l.num_points > kMaxScanSamples) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s.num_points must be in [2, %d], got %d", name, kMaxScanSamples, l.num_points));
    }
    for (const auto& [field, index] :
         {std::pair{"first_index", l.first_index}, std::pair{"last_index", l.last_index}}) {
      if (index < 0 || index >= kMaxScanSamples) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "%s.%s must be in [0, %d), got %d", name, field, kMaxScanSamples, index));
      }
    }
    const int64_t first = std::min<int64_t>(l.first_index, beams - 1);
    covered += ((l.last_index - first) % beams + beams) % beams + 1;
  }
  if (covered > 2 * static_cast<int64_t>(kMaxScanSamples)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "the segments' sample runs (first_index to last_index) cover %d samples, more than %d: "
        "the segments of one scan cover disjoint runs of its samples",
        covered, 2 * kMaxScanSamples));
  }
  for (size_t i = 0; i < scan.corners.size(); ++i) {
    const Corner& c = scan.corners[i];
    const std::string name = absl::StrCat("corners[", i, "]");
    if (c.first_segment < 0 || c.first_segment >= scan.size() || c.second_segment < 0 ||
        c.second_segment >= scan.size()) {
      return absl::InvalidArgumentError(name + ": segment index out of range");
    }
    if (!Within({c.r_m, c.point.x(), c.point.y()}, kMaxCoordinateM, &bad)) {
      return OutOfBounds(name + " lengths and coordinates (r_m, point)", kMaxCoordinateM, bad);
    }
    if (!Within({c.alpha_first_rad, c.alpha_second_rad, c.rho_rad}, kMaxAngleRad, &bad)) {
      return OutOfBounds(name + " angles", kMaxAngleRad, bad);
    }
  }
  return absl::OkStatus();
}

}  // namespace panoloc::core

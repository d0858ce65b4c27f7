#include "core/line_segment.h"

#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(FitLineSegmentTest, MatchesClosedFormOnNoiselessLine) {
  // Points on x cos(a) + y sin(a) = 2 with alpha = 30 degrees.
  const double alpha = kPi / 6.0;
  const Eigen::Vector2d n(std::cos(alpha), std::sin(alpha));
  const Eigen::Vector2d d(-n.y(), n.x());
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < 11; ++i) points.push_back(2.0 * n + (-1.0 + 0.2 * i) * d);
  const LineSegment seg = FitLineSegment(points);
  EXPECT_NEAR(seg.a_m, 2.0, 1e-12) << seg.DebugString();
  EXPECT_NEAR(seg.alpha_rad, alpha, 1e-12);
  EXPECT_NEAR(seg.lambda2, 0.0, 1e-12);
  // Points spaced 0.2 m from -1 to 1: sample variance sum(t^2)/(M-1) = 4.4/10.
  EXPECT_NEAR(seg.lambda1, 0.44, 1e-12);
  EXPECT_EQ(seg.num_points, 11);
  EXPECT_NEAR((seg.mean - 2.0 * n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(seg.length_m(), 2.0, 1e-12);
  EXPECT_GT(seg.rho_e_rad, seg.rho_s_rad);
  EXPECT_NEAR(seg.v1.dot(seg.v2), 0.0, 1e-12);
  EXPECT_NEAR((seg.end_point - seg.start_point).normalized().dot(seg.v1), 1.0, 1e-12);
}

TEST(FitLineSegmentTest, TlsErrorIsMinus1TimesLambda2) {
  // (4.5): E_TLS = sum of squared perpendicular residuals = (M - 1) lambda2, and the fitted line
  // minimises it: rotating or shifting the line increases the sum.
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < 40; ++i) {
    points.emplace_back(3.0 + noise(rng), -1.0 + 0.05 * i + noise(rng));
  }
  const LineSegment seg = FitLineSegment(points);
  const auto e_tls = [&](double a, double alpha) {
    double sum = 0.0;
    for (const Eigen::Vector2d& p : points) {
      const double e = std::cos(alpha) * p.x() + std::sin(alpha) * p.y() - a;  // (4.4)
      sum += e * e;
    }
    return sum;
  };
  const double e_min = e_tls(seg.a_m, seg.alpha_rad);
  EXPECT_NEAR(e_min, seg.tls_error(), 1e-12);
  EXPECT_NEAR(e_min, (seg.num_points - 1) * seg.lambda2, 1e-12);
  for (double da : {-1e-3, 1e-3}) EXPECT_GT(e_tls(seg.a_m + da, seg.alpha_rad), e_min);
  for (double dal : {-1e-3, 1e-3}) EXPECT_GT(e_tls(seg.a_m, seg.alpha_rad + dal), e_min);
  // Eigen-decomposition of C agrees with (4.6) and (4.10).
  Eigen::Vector2d cv2 = seg.covariance * seg.v2;
  EXPECT_NEAR((cv2 - seg.lambda2 * seg.v2).norm(), 0.0, 1e-12);
  Eigen::Vector2d cv1 = seg.covariance * seg.v1;
  EXPECT_NEAR((cv1 - seg.lambda1 * seg.v1).norm(), 0.0, 1e-12);
  EXPECT_GE(seg.lambda1, seg.lambda2);
}

TEST(FitLineSegmentTest, NormalPointsAwayFromSensor) {
  // A wall behind the sensor: x = -2.
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < 5; ++i) points.emplace_back(-2.0, 1.0 - 0.5 * i);
  const LineSegment seg = FitLineSegment(points);
  EXPECT_NEAR(seg.a_m, 2.0, 1e-12);
  EXPECT_NEAR(std::abs(seg.alpha_rad), kPi, 1e-12);
  EXPECT_NEAR(seg.rho_e_rad - seg.rho_s_rad, 2.0 * std::atan(0.5), 1e-12);
}

TEST(FitLineSegmentTest, DegeneratePointsDoNotProduceNan) {
  std::vector<Eigen::Vector2d> points(4, Eigen::Vector2d(1.0, 1.0));
  const LineSegment seg = FitLineSegment(points);
  EXPECT_TRUE(std::isfinite(seg.a_m));
  EXPECT_TRUE(std::isfinite(seg.alpha_rad));
  EXPECT_TRUE(seg.v2.allFinite());
}

TEST(TransformSegmentTest, MatchesRefittingTransformedPoints) {
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < 9; ++i) points.emplace_back(2.0 + 0.01 * (i % 3), -1.0 + 0.25 * i);
  const LineSegment seg = FitLineSegment(points);
  const Pose2 T_new_old(0.4, -0.3, 0.6);
  std::vector<Eigen::Vector2d> moved;
  for (const Eigen::Vector2d& p : points) moved.push_back(T_new_old * p);
  const LineSegment refit = FitLineSegment(moved);
  const LineSegment out = TransformSegment(seg, T_new_old);
  EXPECT_NEAR(out.a_m, refit.a_m, 1e-12) << out.DebugString();
  EXPECT_NEAR(NormalizeAngle(out.alpha_rad - refit.alpha_rad), 0.0, 1e-12);
  EXPECT_NEAR((out.mean - refit.mean).norm(), 0.0, 1e-12);
  EXPECT_NEAR((out.covariance - refit.covariance).norm(), 0.0, 1e-12);
  EXPECT_NEAR(out.lambda2, refit.lambda2, 1e-15);
  EXPECT_NEAR(out.rho_s_rad, refit.rho_s_rad, 1e-12);
  EXPECT_NEAR(out.rho_e_rad, refit.rho_e_rad, 1e-12);
}

TEST(TransformSegmentTest, KeepsTheObservedFace) {
  // A wall at x = 1 seen from the origin, moved into a frame whose origin lies beyond the wall:
  // its normal must still point away from the original sensor (+x), so a becomes negative and the
  // far face of the same wall, seen from the new origin, stays distinguishable.
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < 5; ++i) points.emplace_back(1.0, -0.5 + 0.25 * i);
  const LineSegment seg = FitLineSegment(points);
  const LineSegment out = TransformSegment(seg, Pose2(-2.0, 0.0, 0.0));
  EXPECT_NEAR(out.v2.x(), 1.0, 1e-12);
  EXPECT_NEAR(out.a_m, -1.0, 1e-12);
  EXPECT_LT(out.rho_s_rad, out.rho_e_rad);
}

SegmentScan TwoWalls() {
  SegmentScan scan;
  scan.cyclic = true;
  scan.sensor.field_of_view_rad = 2.0 * kPi;
  scan.sensor.angular_resolution_rad = kPi / 180.0;
  for (int wall = 0; wall < 2; ++wall) {
    std::vector<Eigen::Vector2d> points;
    for (int i = 0; i < 5; ++i) points.push_back({2.0 + wall, -0.5 + 0.25 * i + 3.0 * wall});
    LineSegment s = FitLineSegment(points);
    s.first_index = 10 + 20 * wall;
    s.last_index = s.first_index + 4;
    scan.segments.push_back(s);
  }
  return scan;
}

TEST(ValidateSegmentScanTest, AcceptsExtractedLikeScans) {
  const SegmentScan scan = TwoWalls();
  EXPECT_TRUE(Validate(scan).ok()) << Validate(scan);
  // A segment across the seam of a panoramic scan wraps its indices.
  SegmentScan seam = scan;
  seam.segments[1].first_index = 355;
  seam.segments[1].last_index = 3;
  EXPECT_TRUE(Validate(seam).ok()) << Validate(seam);
}

// Issue 18, items 7a and 7g: values that overflow the arithmetic (a = 1e300 gave an infinite
// covariance) and sample runs that make the engine's per-segment work unbounded.
TEST(ValidateSegmentScanTest, RefusesUnboundedValuesIndicesAndWork) {
  const auto expect_invalid = [](const SegmentScan& scan, const std::string& what) {
    const absl::Status status = Validate(scan);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_NE(status.message().find(what), std::string::npos) << status;
  };
  SegmentScan scan = TwoWalls();
  scan.sensor.angular_resolution_rad = 3e-9;
  expect_invalid(scan, "angular_resolution_rad");
  scan = TwoWalls();
  scan.segments[0].a_m = 1e300;
  expect_invalid(scan, "segments[0] lengths");
  scan = TwoWalls();
  scan.segments[1].end_point.x() = std::nan("");
  expect_invalid(scan, "segments[1] lengths");
  scan = TwoWalls();
  scan.segments[0].lambda1 = 1e300;
  expect_invalid(scan, "segments[0] variances");
  scan = TwoWalls();
  scan.segments[0].rho_e_rad = 1e10;
  expect_invalid(scan, "segments[0] angles");
  scan = TwoWalls();
  scan.segments[1].num_points = 0;
  expect_invalid(scan, "segments[1].num_points");
  scan = TwoWalls();
  scan.segments[0].last_index = kMaxScanSamples;
  expect_invalid(scan, "segments[0].last_index");
  scan = TwoWalls();
  scan.segments[0].first_index = -5;
  expect_invalid(scan, "segments[0].first_index");
  // Three segments that each wrap around the whole turn of 100,000 beams.
  scan = TwoWalls();
  scan.sensor.angular_resolution_rad = 2.0 * kPi / 100000;
  scan.segments.resize(1);
  scan.segments[0].first_index = 1;
  scan.segments[0].last_index = 0;
  scan.segments.resize(3, scan.segments[0]);
  expect_invalid(scan, "sample runs");
  scan = TwoWalls();
  Corner corner;
  corner.first_segment = 0;
  corner.second_segment = 2;
  scan.corners.push_back(corner);
  expect_invalid(scan, "corners[0]");
}

}  // namespace
}  // namespace panoloc::core

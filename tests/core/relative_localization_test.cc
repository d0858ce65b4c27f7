#include "core/relative_localization.h"

#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Dense>

#include "core/line_segment.h"
#include "core/pose2.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;

double DegToRad(double deg) { return deg * kPi / 180.0; }

// A wall of the synthetic scene, in the reference frame, sampled at `points` evenly spaced
// positions.
struct Wall {
  Eigen::Vector2d from;
  Eigen::Vector2d to;
  int points = 50;
};

// A room with one oblique cabinet face; every sensor pose used below lies inside the room and
// on the same side of each wall, so every wall shows the same face to both sensors.
std::vector<Wall> Room() {
  return {{{-2.5, -2.0}, {4.0, -2.0}, 80},
          {{5.0, -1.5}, {5.0, 3.5}, 70},
          {{4.0, 4.0}, {-2.0, 4.0}, 60},
          {{-3.0, 3.0}, {-3.0, -1.0}, 50},
          {{1.0, 3.0}, {3.0, 3.6}, 30}};
}

// The room as seen by a sensor to which parts of the walls are hidden: the means of the test and
// the reference segments no longer coincide along the walls.
std::vector<Wall> RoomPartlyOccluded() {
  return {{{-2.5, -2.0}, {1.0, -2.0}, 40},
          {{5.0, 0.5}, {5.0, 3.5}, 40},
          {{4.0, 4.0}, {-2.0, 4.0}, 60},
          {{-3.0, 1.0}, {-3.0, -1.0}, 25},
          {{2.0, 3.3}, {3.0, 3.6}, 15}};
}

// Two parallel walls only: position along the corridor (x) is unobservable.
std::vector<Wall> Corridor() {
  return {{{-6.0, -1.0}, {6.0, -1.0}, 120}, {{6.0, 1.5}, {-6.0, 1.5}, 120}};
}

// The segments that a sensor at T_ref_sensor fits to the walls, with isotropic Gaussian point
// noise of sigma_m, in the sensor's frame.
SegmentScan Observe(const std::vector<Wall>& walls, const Pose2& T_ref_sensor, double sigma_m,
                    std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, 1.0);
  const Pose2 T_sensor_ref = T_ref_sensor.inverse();
  SegmentScan scan;
  for (const Wall& wall : walls) {
    std::vector<Eigen::Vector2d> points;
    for (int i = 0; i < wall.points; ++i) {
      const Eigen::Vector2d w = wall.from + (wall.to - wall.from) * (i / (wall.points - 1.0));
      Eigen::Vector2d p = T_sensor_ref * w;
      if (sigma_m > 0.0) p += sigma_m * Eigen::Vector2d(noise(*rng), noise(*rng));
      points.push_back(p);
    }
    scan.segments.push_back(FitLineSegment(points));
  }
  return scan;
}

std::vector<SegmentPair> IdentityPairs(int n) {
  std::vector<SegmentPair> pairs;
  for (int i = 0; i < n; ++i) pairs.push_back({i, i});
  return pairs;
}

std::vector<SegmentPair> Swapped(const std::vector<SegmentPair>& pairs) {
  std::vector<SegmentPair> out;
  for (const SegmentPair& p : pairs) out.push_back({p.ref, p.test});
  return out;
}

// Every number of the result is finite.
void ExpectFinite(const RelativePose& r) {
  EXPECT_TRUE(std::isfinite(r.T_ref_test.x())) << r.DebugString();
  EXPECT_TRUE(std::isfinite(r.T_ref_test.y())) << r.DebugString();
  EXPECT_TRUE(std::isfinite(r.T_ref_test.phi())) << r.DebugString();
  EXPECT_TRUE(r.covariance.allFinite()) << r.DebugString();
  EXPECT_TRUE(r.well_determined_direction.allFinite()) << r.DebugString();
  EXPECT_TRUE(std::isfinite(r.well_determined_offset_m)) << r.DebugString();
  EXPECT_TRUE(std::isfinite(r.well_determined_sigma_m)) << r.DebugString();
  EXPECT_TRUE(r.info_eigenvalues.allFinite()) << r.DebugString();
  EXPECT_TRUE(std::isfinite(r.delta_phi_sigma_rad)) << r.DebugString();
  for (double v : r.residuals) EXPECT_TRUE(std::isfinite(v)) << r.DebugString();
  // A covariance: symmetric with a non-negative diagonal.
  EXPECT_NEAR((r.covariance - r.covariance.transpose()).norm(), 0.0, 1e-9 * r.covariance.norm());
  for (int i = 0; i < 3; ++i) EXPECT_GE(r.covariance(i, i), 0.0);
}

// (e^T C^-1 e) of the estimate against the truth.
double Nees(const RelativePose& r, const Pose2& truth) {
  const Eigen::Vector3d e(r.T_ref_test.x() - truth.x(), r.T_ref_test.y() - truth.y(),
                          NormalizeAngle(r.T_ref_test.phi() - truth.phi()));
  return e.dot(r.covariance.ldlt().solve(e));
}

// Wilson-Hilferty approximation of the chi-square quantile with k degrees of freedom.
double ChiSquareQuantile(double k, double z) {
  const double h = 2.0 / (9.0 * k);
  return k * std::pow(1.0 - h + z * std::sqrt(h), 3.0);
}

// A segment given by its statistics, for the worked example: M points around `a_m * n` on the
// line with normal angle alpha, variance 1 m^2 along it and `sigma_perp_m`^2 across it.
LineSegment StatSegment(double a_m, double alpha_rad, double sigma_perp_m, int m = 50) {
  LineSegment s;
  s.num_points = m;
  s.a_m = a_m;
  s.alpha_rad = NormalizeAngle(alpha_rad);
  s.v2 = Eigen::Vector2d(std::cos(alpha_rad), std::sin(alpha_rad));
  s.v1 = Eigen::Vector2d(-s.v2.y(), s.v2.x());
  s.lambda1 = 1.0;
  s.lambda2 = sigma_perp_m * sigma_perp_m;
  s.covariance = s.lambda1 * s.v1 * s.v1.transpose() + s.lambda2 * s.v2 * s.v2.transpose();
  s.mean = a_m * s.v2;
  s.start_point = s.mean - s.v1;
  s.end_point = s.mean + s.v1;
  return s;
}

TEST(RelativeLocalizationOptionsTest, DefaultsArePinnedAndValid) {
  const RelativeLocalizationOptions options;
  EXPECT_EQ(options.uncertainty, UncertaintyModel::kStandardError);
  EXPECT_EQ(options.min_pairs, 1);
  EXPECT_DOUBLE_EQ(options.max_translation_sigma_m, 0.25);
  EXPECT_NEAR(options.max_rotation_sigma_rad, DegToRad(5.0), 1e-15);
  EXPECT_DOUBLE_EQ(options.min_point_sigma_m, 0.001);
  EXPECT_TRUE(Validate(options).ok());
}

TEST(RelativeLocalizationOptionsTest, RejectsOutOfRangeValues) {
  RelativeLocalizationOptions options;
  options.min_pairs = 0;
  EXPECT_FALSE(Validate(options).ok());
  for (double bad : {0.0, -1.0, std::nan(""), double{INFINITY}}) {
    options = {};
    options.max_translation_sigma_m = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
    options = {};
    options.max_rotation_sigma_rad = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
    options = {};
    options.min_point_sigma_m = bad;
    EXPECT_FALSE(Validate(options).ok()) << bad;
  }
}

// Section 6.2.2, (6.19) to (6.27), to the digits printed.
TEST(LocalizationSolveWeightedDisplacementTest, ReproducesTheWorkedExampleOfSection622) {
  Eigen::MatrixX2d a(2, 2);
  a << std::cos(DegToRad(240.0)), std::sin(DegToRad(240.0)),  //
      std::cos(DegToRad(241.0)), std::sin(DegToRad(241.0));   // (6.19)
  const Eigen::VectorXd b = Eigen::Vector2d(3.50 - 5.50, 2.10 - 4.05);
  const Eigen::VectorXd w = Eigen::Vector2d(1.0 / 0.01, 1.0 / 0.05);  // (6.20), (6.21)
  const WeightedDisplacement s = SolveWeightedDisplacement(a, b, w);
  EXPECT_EQ(s.rank, 2);
  // (6.23)
  EXPECT_NEAR(s.delta_x.x(), 3.47, 0.005);
  EXPECT_NEAR(s.delta_x.y(), 0.31, 0.005);
  // (6.24)
  EXPECT_NEAR(s.covariance(0, 0), 6.41, 0.005);
  EXPECT_NEAR(s.covariance(0, 1), -3.69, 0.005);
  EXPECT_NEAR(s.covariance(1, 0), -3.69, 0.005);
  EXPECT_NEAR(s.covariance(1, 1), 2.13, 0.005);
  // (6.25): lambda of C_dx are the reciprocals of those of C_dx^-1.
  EXPECT_NEAR(1.0 / s.info_eigenvalues(0), 8.54, 0.005);
  EXPECT_NEAR(1.0 / s.info_eigenvalues(1), 9.62e-5, 0.005e-5);
  const double sign_1 = s.info_eigenvectors(0, 0) < 0.0 ? 1.0 : -1.0;
  EXPECT_NEAR(sign_1 * s.info_eigenvectors(0, 0), -0.866, 0.0005);
  EXPECT_NEAR(sign_1 * s.info_eigenvectors(1, 0), 0.499, 0.0005);
  const Eigen::Vector2d v2 = s.info_eigenvectors.col(1);
  const double sign_2 = v2.x() < 0.0 ? 1.0 : -1.0;
  EXPECT_NEAR(sign_2 * v2.x(), -0.499, 0.0005);
  EXPECT_NEAR(sign_2 * v2.y(), -0.866, 0.0005);
  // Standard deviations 2.92 m and 9.81e-3 m (text after (6.25)).
  EXPECT_NEAR(std::sqrt(1.0 / s.info_eigenvalues(0)), 2.92, 0.005);
  EXPECT_NEAR(std::sqrt(1.0 / s.info_eigenvalues(1)), 9.81e-3, 0.005e-3);
  // (6.26), (6.27)
  EXPECT_NEAR(sign_2 * v2.dot(s.delta_x), -1.9981, 0.00005);
  // Exactly determined: the residual of (6.12) vanishes.
  ASSERT_EQ(s.residuals.size(), 2u);
  EXPECT_NEAR(s.residuals[0], 0.0, 1e-9);
  EXPECT_NEAR(s.residuals[1], 0.0, 1e-9);
}

TEST(LocalizationSolveWeightedDisplacementTest, MatchesNormalEquationsWhenOverdetermined) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::MatrixX2d a(7, 2);
  Eigen::VectorXd b(7), w(7);
  for (int k = 0; k < 7; ++k) {
    const double alpha = n01(rng);
    a.row(k) << std::cos(alpha), std::sin(alpha);
    b(k) = n01(rng);
    w(k) = 1.0 + std::abs(n01(rng));
  }
  const WeightedDisplacement s = SolveWeightedDisplacement(a, b, w);
  const Eigen::MatrixX2d a_w = w.asDiagonal() * a;
  const Eigen::Vector2d expected =
      (a_w.transpose() * a_w).ldlt().solve(a_w.transpose() * w.cwiseProduct(b));
  EXPECT_NEAR((s.delta_x - expected).norm(), 0.0, 1e-12);
  // (6.11): the residual is orthogonal to the columns of A_W.
  const Eigen::VectorXd r = Eigen::Map<const Eigen::VectorXd>(s.residuals.data(), 7);
  EXPECT_NEAR((a_w.transpose() * r).norm(), 0.0, 1e-12);
  EXPECT_NEAR((s.covariance - (a_w.transpose() * a_w).inverse()).norm(), 0.0, 1e-12);
}

TEST(LocalizationSolveWeightedDisplacementTest, RankDeficientSystemsStayFinite) {
  // Parallel rows: only the direction along the common normal is determined.
  Eigen::MatrixX2d a(3, 2);
  a << 0.0, 1.0, 0.0, 1.0, 0.0, -1.0;
  const Eigen::VectorXd b = Eigen::Vector3d(0.3, 0.31, -0.29);
  const WeightedDisplacement s = SolveWeightedDisplacement(a, b, Eigen::Vector3d(10, 10, 10));
  EXPECT_EQ(s.rank, 1);
  EXPECT_NEAR(s.delta_x.x(), 0.0, 1e-12);
  EXPECT_NEAR(s.delta_x.y(), 0.3, 1e-12);
  EXPECT_TRUE(s.covariance.allFinite());
  EXPECT_NEAR(s.covariance(0, 0), kUnknownTranslationVariance, 1.0);
  EXPECT_NEAR(s.covariance(1, 1), 1.0 / 300.0, 1e-12);
  // No rows at all, and rows whose weights are unusable.
  const WeightedDisplacement none =
      SolveWeightedDisplacement(Eigen::MatrixX2d(0, 2), Eigen::VectorXd(0), Eigen::VectorXd(0));
  EXPECT_EQ(none.rank, 0);
  EXPECT_TRUE(none.delta_x.isZero());
  EXPECT_TRUE(none.covariance.allFinite());
  const WeightedDisplacement bad_weights =
      SolveWeightedDisplacement(a, b, Eigen::Vector3d(std::nan(""), -1.0, INFINITY));
  EXPECT_EQ(bad_weights.rank, 0);
  EXPECT_TRUE(bad_weights.covariance.allFinite());
}

// The same example through LocalizeRelative with the thesis's uncertainty model: segments
// whose perpendicular spreads are those of (6.20) and whose offsets give the b of (6.19).
TEST(LocalizeRelativeTest, ReproducesTheWorkedExampleWithTheThesisModel) {
  SegmentScan test, ref;
  test.segments = {StatSegment(5.50, DegToRad(240.0), 0.01),
                   StatSegment(4.05, DegToRad(241.0), 0.05)};
  ref.segments = {StatSegment(3.50, DegToRad(240.0), 0.01),
                  StatSegment(2.10, DegToRad(241.0), 0.05)};
  RelativeLocalizationOptions options;
  options.uncertainty = UncertaintyModel::kThesisPointSpread;
  const std::vector<SegmentPair> pairs = IdentityPairs(2);
  const RelativePose r = LocalizeRelative(test, ref, pairs, options);
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kPartial) << r.DebugString();
  EXPECT_EQ(r.num_pairs, 2);
  EXPECT_NEAR(1.0 / r.info_eigenvalues(0), 8.54, 0.005);
  EXPECT_NEAR(1.0 / r.info_eigenvalues(1), 9.62e-5, 0.005e-5);
  // v_2 = -[-0.499, -0.866] with the x >= 0 sign convention, so delta_X2 changes sign too.
  EXPECT_NEAR(r.well_determined_direction.x(), 0.499, 0.0005) << r.DebugString();
  EXPECT_NEAR(r.well_determined_direction.y(), 0.866, 0.0005);
  EXPECT_NEAR(r.well_determined_offset_m, 1.9981, 0.00005);
  EXPECT_NEAR(r.well_determined_sigma_m, 9.81e-3, 0.005e-3);
  // Only the determined part of the translation is reported.
  EXPECT_NEAR(
      (r.T_ref_test.translation() - r.well_determined_offset_m * r.well_determined_direction)
          .norm(),
      0.0, 1e-12);
  EXPECT_NEAR(r.T_ref_test.phi(), 0.0, 1e-12);
  const Eigen::Matrix2d cov_t = r.covariance.topLeftCorner(2, 2);
  EXPECT_GE(cov_t.eigenvalues().real().maxCoeff(), 0.5 * kUnknownTranslationVariance);
}

struct PoseCase {
  std::string name;
  Pose2 T_ref_test;
};

class LocalizeRelativePoseTest : public ::testing::TestWithParam<PoseCase> {};

TEST_P(LocalizeRelativePoseTest, RecoversKnownPoseWithoutNoise) {
  const Pose2 truth = GetParam().T_ref_test;
  std::mt19937 rng(1);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.0, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.0, &rng);
  const std::vector<SegmentPair> pairs = IdentityPairs(ref.size());
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kComplete) << r.DebugString();
  EXPECT_EQ(r.num_pairs, 5);
  constexpr double kExact = 1e-9;
  EXPECT_NEAR(r.T_ref_test.x(), truth.x(), kExact) << r.DebugString();
  EXPECT_NEAR(r.T_ref_test.y(), truth.y(), kExact) << r.DebugString();
  EXPECT_NEAR(NormalizeAngle(r.T_ref_test.phi() - truth.phi()), 0.0, kExact) << r.DebugString();
  for (double v : r.residuals) EXPECT_NEAR(v, 0.0, 1e-5);
}

TEST_P(LocalizeRelativePoseTest, RecoversKnownPoseFromNoisySegments) {
  const Pose2 truth = GetParam().T_ref_test;
  std::mt19937 rng(2);
  constexpr double kNoiseM = 0.005;
  const SegmentScan ref = Observe(Room(), Pose2(), kNoiseM, &rng);
  const SegmentScan test = Observe(Room(), truth, kNoiseM, &rng);
  const std::vector<SegmentPair> pairs = IdentityPairs(ref.size());
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kComplete) << r.DebugString();
  constexpr double kTranslationTolM = 0.005;
  constexpr double kRotationTolRad = 0.001;
  EXPECT_NEAR(r.T_ref_test.x(), truth.x(), kTranslationTolM) << r.DebugString();
  EXPECT_NEAR(r.T_ref_test.y(), truth.y(), kTranslationTolM) << r.DebugString();
  EXPECT_NEAR(NormalizeAngle(r.T_ref_test.phi() - truth.phi()), 0.0, kRotationTolRad)
      << r.DebugString();
  // The error is plausible under the reported covariance (chi-square 3 dof, 99.99 %: 21.1).
  EXPECT_LT(Nees(r, truth), 21.1) << r.DebugString();
  // The reported uncertainty is of the right size: millimetres and hundredths of a degree.
  EXPECT_LT(std::sqrt(r.covariance(0, 0)), 0.003) << r.DebugString();
  EXPECT_GT(std::sqrt(r.covariance(0, 0)), 1e-5) << r.DebugString();
  EXPECT_LT(r.delta_phi_sigma_rad, DegToRad(0.1));
}

TEST_P(LocalizeRelativePoseTest, SwappingTestAndRefGivesTheInverse) {
  const Pose2 truth = GetParam().T_ref_test;
  std::mt19937 rng(3);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.005, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.005, &rng);
  const std::vector<SegmentPair> pairs = IdentityPairs(ref.size());
  const RelativePose forward = LocalizeRelative(test, ref, pairs, {});
  const RelativePose backward = LocalizeRelative(ref, test, Swapped(pairs), {});
  ASSERT_EQ(backward.status, LocalizationStatus::kComplete) << backward.DebugString();
  const Pose2 loop = forward.T_ref_test * backward.T_ref_test;
  constexpr double kLoopTolM = 0.002;
  constexpr double kLoopTolRad = 1e-4;
  EXPECT_NEAR(loop.x(), 0.0, kLoopTolM) << forward.DebugString() << backward.DebugString();
  EXPECT_NEAR(loop.y(), 0.0, kLoopTolM) << forward.DebugString() << backward.DebugString();
  EXPECT_NEAR(loop.phi(), 0.0, kLoopTolRad);
  // The rotation uncertainty is the same whichever scan is the reference.
  EXPECT_NEAR(forward.delta_phi_sigma_rad, backward.delta_phi_sigma_rad,
              0.05 * forward.delta_phi_sigma_rad);
}

INSTANTIATE_TEST_SUITE_P(
    Poses, LocalizeRelativePoseTest,
    ::testing::Values(PoseCase{"SmallMove", Pose2(0.7, -0.4, DegToRad(20.0))},
                      PoseCase{"LargeTurn", Pose2(-1.2, 1.5, DegToRad(-75.0))},
                      PoseCase{"NearPlusPi", Pose2(2.0, 0.5, DegToRad(178.0))},
                      PoseCase{"NearMinusPi", Pose2(0.3, 0.2, DegToRad(-179.5))},
                      PoseCase{"Identity", Pose2()}),
    [](const ::testing::TestParamInfo<PoseCase>& info) { return info.param.name; });

TEST(LocalizeRelativeTest, CorridorGivesPartialAcrossTheCorridor) {
  const Pose2 truth(0.8, 0.3, DegToRad(5.0));
  for (double noise_m : {0.0, 0.01}) {
    std::mt19937 rng(4);
    const SegmentScan ref = Observe(Corridor(), Pose2(), noise_m, &rng);
    const SegmentScan test = Observe(Corridor(), truth, noise_m, &rng);
    const std::vector<SegmentPair> pairs = IdentityPairs(2);
    const RelativePose r = LocalizeRelative(test, ref, pairs, {});
    ExpectFinite(r);
    EXPECT_EQ(r.status, LocalizationStatus::kPartial) << r.DebugString();
    // Across the corridor: +-y in the reference frame.
    EXPECT_NEAR(std::abs(r.well_determined_direction.y()), 1.0, 1e-4) << r.DebugString();
    EXPECT_NEAR(r.well_determined_offset_m, r.well_determined_direction.dot(truth.translation()),
                0.005)
        << r.DebugString();
    EXPECT_LT(r.well_determined_sigma_m, 0.005);
    EXPECT_NEAR(NormalizeAngle(r.T_ref_test.phi() - truth.phi()), 0.0, 0.002);
    // Nothing is claimed along the corridor.
    EXPECT_NEAR(r.T_ref_test.x(), 0.0, 1e-3) << r.DebugString();
    EXPECT_GE(r.covariance(0, 0), 0.5 * kUnknownTranslationVariance);
  }
}

// Mean NEES of (x, y, phi), of (x, y) and of phi over `trials` seeded noisy localizations in
// the room.
struct NeesMeans {
  double full = 0.0;
  double xy = 0.0;
  double phi = 0.0;
};

NeesMeans RoomNees(int trials, uint32_t first_seed, const RelativeLocalizationOptions& options,
                   const std::vector<Wall>& test_walls = Room()) {
  constexpr double kNoiseM = 0.01;
  const Pose2 truth(0.7, -0.4, DegToRad(20.0));
  const std::vector<SegmentPair> pairs = IdentityPairs(static_cast<int>(Room().size()));
  NeesMeans sums;
  for (int trial = 0; trial < trials; ++trial) {
    std::mt19937 rng(first_seed + trial);
    const SegmentScan ref = Observe(Room(), Pose2(), kNoiseM, &rng);
    const SegmentScan test = Observe(test_walls, truth, kNoiseM, &rng);
    const RelativePose r = LocalizeRelative(test, ref, pairs, options);
    EXPECT_EQ(r.status, LocalizationStatus::kComplete) << r.DebugString();
    sums.full += Nees(r, truth);
    const Eigen::Vector2d e_xy = r.T_ref_test.translation() - truth.translation();
    const Eigen::Matrix2d c_xy = r.covariance.topLeftCorner(2, 2);
    sums.xy += e_xy.dot(c_xy.ldlt().solve(e_xy));
    const double e_phi = NormalizeAngle(r.T_ref_test.phi() - truth.phi());
    sums.phi += e_phi * e_phi / r.covariance(2, 2);
  }
  return {sums.full / trials, sums.xy / trials, sums.phi / trials};
}

// Over 200 seeded noisy trials the normalised estimation error squared of (x, y, phi) must be
// chi-square with 3 degrees of freedom: its mean lies in the two-sided 95 % band of
// chi2(3 * 200) / 200.
TEST(LocalizeRelativeTest, CovarianceIsConsistent) {
  constexpr int kTrials = 200;
  const NeesMeans nees = RoomNees(kTrials, 1000, {});
  const double lower = ChiSquareQuantile(3.0 * kTrials, -1.96) / kTrials;
  const double upper = ChiSquareQuantile(3.0 * kTrials, 1.96) / kTrials;
  RecordProperty("nees_mean", std::to_string(nees.full));
  RecordProperty("nees_band", std::to_string(lower) + " .. " + std::to_string(upper));
  RecordProperty("nees_xy_mean", std::to_string(nees.xy));
  RecordProperty("nees_phi_mean", std::to_string(nees.phi));
  EXPECT_GT(nees.full, lower);
  EXPECT_LT(nees.full, upper);
}

// The marginals as well, 2 and 1 degrees of freedom, over more trials: the weights use
// estimated point variances, so single NEES values have heavier tails than chi-square and a
// 200-trial mean of a marginal leaves its band more often than 5 % of the time.
TEST(LocalizeRelativeTest, CovarianceMarginalsAreConsistent) {
  constexpr int kTrials = 2000;
  const NeesMeans nees = RoomNees(kTrials, 100000, {});
  RecordProperty("nees2000_mean", std::to_string(nees.full));
  RecordProperty("nees2000_xy_mean", std::to_string(nees.xy));
  RecordProperty("nees2000_phi_mean", std::to_string(nees.phi));
  for (const auto& [mean, dof] :
       {std::pair{nees.full, 3.0}, std::pair{nees.xy, 2.0}, std::pair{nees.phi, 1.0}}) {
    EXPECT_GT(mean, ChiSquareQuantile(dof * kTrials, -1.96) / kTrials) << dof;
    EXPECT_LT(mean, ChiSquareQuantile(dof * kTrials, 1.96) / kTrials) << dof;
  }
}

// With partly hidden walls the separation of the means along g enters var(b_op).
TEST(LocalizeRelativeTest, CovarianceIsConsistentWhenWallsArePartlyHidden) {
  constexpr int kTrials = 500;
  const NeesMeans nees = RoomNees(kTrials, 200000, {}, RoomPartlyOccluded());
  RecordProperty("nees_occluded_mean", std::to_string(nees.full));
  EXPECT_GT(nees.full, ChiSquareQuantile(3.0 * kTrials, -1.96) / kTrials);
  EXPECT_LT(nees.full, ChiSquareQuantile(3.0 * kTrials, 1.96) / kTrials);
}

TEST(LocalizeRelativeTest, ThesisModelIsConservative) {
  // w = 1 / s_perp rates the spread of the points, not the uncertainty of the fitted line, so
  // the thesis's covariance is larger than the actual scatter (NEES well below its dof).
  RelativeLocalizationOptions options;
  options.uncertainty = UncertaintyModel::kThesisPointSpread;
  const NeesMeans nees = RoomNees(50, 5000, options);
  RecordProperty("thesis_nees_mean", std::to_string(nees.full));
  EXPECT_LT(nees.full, 1.0);
}

TEST(LocalizeRelativeTest, NoPairsFail) {
  std::mt19937 rng(6);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.01, &rng);
  const RelativePose r = LocalizeRelative(ref, ref, {}, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kFailed);
  EXPECT_EQ(r.num_pairs, 0);
  EXPECT_GE(r.covariance(0, 0), 0.5 * kUnknownTranslationVariance);
  EXPECT_NEAR(r.covariance(2, 2), kUnknownRotationVariance, 1e-12);
  EXPECT_TRUE(r.residuals.empty());
  EXPECT_FALSE(r.DebugString().empty());
  // Two empty scans.
  const RelativePose empty = LocalizeRelative(SegmentScan{}, SegmentScan{}, {}, {});
  ExpectFinite(empty);
  EXPECT_EQ(empty.status, LocalizationStatus::kFailed);
}

TEST(LocalizeRelativeTest, OnePairIsPartialAcrossTheWall) {
  const Pose2 truth(0.7, -0.4, DegToRad(20.0));
  std::mt19937 rng(7);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.005, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.005, &rng);
  const std::vector<SegmentPair> pairs = {{1, 1}};  // the wall x = 5
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kPartial) << r.DebugString();
  EXPECT_EQ(r.num_pairs, 1);
  EXPECT_NEAR(r.well_determined_direction.x(), 1.0, 1e-3) << r.DebugString();
  EXPECT_NEAR(r.well_determined_offset_m, truth.x(), 0.005) << r.DebugString();
  EXPECT_NEAR(NormalizeAngle(r.T_ref_test.phi() - truth.phi()), 0.0, 0.003);
  ASSERT_EQ(r.residuals.size(), 1u);
}

TEST(LocalizeRelativeTest, AllParallelPairsArePartial) {
  // Three parallel faces of the room (y = -2 and y = 4, twice): x is unobservable.
  const Pose2 truth(0.5, 0.2, DegToRad(-10.0));
  std::mt19937 rng(8);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.005, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.005, &rng);
  const std::vector<SegmentPair> pairs = {{0, 0}, {2, 2}, {0, 0}};
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kPartial) << r.DebugString();
  EXPECT_NEAR(std::abs(r.well_determined_direction.y()), 1.0, 1e-3);
  EXPECT_NEAR(r.well_determined_offset_m, r.well_determined_direction.dot(truth.translation()),
              0.005);
}

TEST(LocalizeRelativeTest, TwoPerpendicularWallsAreComplete) {
  const Pose2 truth(0.5, 0.2, DegToRad(-10.0));
  std::mt19937 rng(9);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.005, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.005, &rng);
  const std::vector<SegmentPair> pairs = {{0, 0}, {1, 1}};
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kComplete) << r.DebugString();
  EXPECT_NEAR((r.T_ref_test.translation() - truth.translation()).norm(), 0.0, 0.01);
}

TEST(LocalizeRelativeTest, DegenerateSegmentsAndBadIndicesAreIgnored) {
  SegmentScan test, ref;
  // Zero-length segments (identical points) and two-point segments.
  test.segments.push_back(FitLineSegment(std::vector<Eigen::Vector2d>(5, {1.0, 1.0})));
  ref.segments.push_back(FitLineSegment(std::vector<Eigen::Vector2d>(5, {1.0, 1.2})));
  test.segments.push_back(FitLineSegment(std::vector<Eigen::Vector2d>{{2.0, 0.0}, {2.0, 1.0}}));
  ref.segments.push_back(FitLineSegment(std::vector<Eigen::Vector2d>{{2.1, 0.0}, {2.1, 1.0}}));
  const std::vector<SegmentPair> pairs = {{0, 0}, {1, 1}, {0, 7}, {-1, 0}, {5, 1}};
  const RelativePose r = LocalizeRelative(test, ref, pairs, {});
  ExpectFinite(r);
  EXPECT_EQ(r.status, LocalizationStatus::kFailed) << r.DebugString();
  EXPECT_EQ(r.num_pairs, 0);
  EXPECT_EQ(r.residuals.size(), pairs.size());

  // Mixed with good pairs, the degenerate ones do not disturb the result.
  const Pose2 truth(0.5, 0.2, DegToRad(-10.0));
  std::mt19937 rng(10);
  SegmentScan good_ref = Observe(Room(), Pose2(), 0.005, &rng);
  SegmentScan good_test = Observe(Room(), truth, 0.005, &rng);
  std::vector<SegmentPair> mixed = IdentityPairs(good_ref.size());
  good_test.segments.push_back(test.segments[0]);
  good_ref.segments.push_back(ref.segments[0]);
  mixed.push_back({5, 5});
  mixed.push_back({0, 99});
  const RelativePose m = LocalizeRelative(good_test, good_ref, mixed, {});
  ExpectFinite(m);
  EXPECT_EQ(m.status, LocalizationStatus::kComplete) << m.DebugString();
  EXPECT_EQ(m.num_pairs, 5);
  EXPECT_NEAR((m.T_ref_test.translation() - truth.translation()).norm(), 0.0, 0.01);
}

TEST(LocalizeRelativeTest, MinPairsIsHonoured) {
  const Pose2 truth(0.5, 0.2, DegToRad(-10.0));
  std::mt19937 rng(11);
  const SegmentScan ref = Observe(Room(), Pose2(), 0.005, &rng);
  const SegmentScan test = Observe(Room(), truth, 0.005, &rng);
  RelativeLocalizationOptions options;
  options.min_pairs = 3;
  const std::vector<SegmentPair> two = {{0, 0}, {1, 1}};
  EXPECT_EQ(LocalizeRelative(test, ref, two, options).status, LocalizationStatus::kFailed);
  const std::vector<SegmentPair> three = {{0, 0}, {1, 1}, {2, 2}};
  EXPECT_EQ(LocalizeRelative(test, ref, three, options).status, LocalizationStatus::kComplete);
}

TEST(ConcatenateTest, MatchesHandComputedCase) {
  PoseWithCovariance x{Pose2(1.0, 2.0, DegToRad(90.0)),
                       Eigen::Vector3d(0.01, 0.02, 0.001).asDiagonal()};
  PoseWithCovariance dx{Pose2(0.5, 0.0, 0.1), Eigen::Vector3d(0.04, 0.09, 0.0025).asDiagonal()};
  const PoseWithCovariance out = Concatenate(x, dx);
  // (6.28)
  EXPECT_NEAR(out.pose.x(), 1.0, 1e-12);
  EXPECT_NEAR(out.pose.y(), 2.5, 1e-12);
  EXPECT_NEAR(out.pose.phi(), DegToRad(90.0) + 0.1, 1e-12);
  // (6.29), (6.30): J1 has -0.5 in (0, 2); J2 is the rotation by 90 degrees.
  Eigen::Matrix3d expected;
  expected << 0.10025, 0.0, -0.0005,  //
      0.0, 0.06, 0.0,                 //
      -0.0005, 0.0, 0.0035;
  EXPECT_NEAR((out.covariance - expected).norm(), 0.0, 1e-12) << out.covariance;
}

TEST(ConcatenateTest, UncertaintyAccumulatesWhenStandingStill) {
  // The test case after (6.30): C_X = 0 at the start, dX = 0 measured each time: C_X grows
  // by C_dX per concatenation.
  Eigen::Matrix3d c_dx;
  c_dx << 1e-4, 2e-5, 0.0, 2e-5, 3e-4, 0.0, 0.0, 0.0, 1e-5;
  PoseWithCovariance x;
  const PoseWithCovariance dx{Pose2(), c_dx};
  for (int i = 0; i < 10; ++i) x = Concatenate(x, dx);
  EXPECT_NEAR((x.covariance - 10.0 * c_dx).norm(), 0.0, 1e-15);
}

TEST(ConcatenateTest, CovarianceMatchesMonteCarlo) {
  Eigen::Matrix3d c_x, c_dx;
  c_x << 4e-4, 1e-4, 5e-5,  //
      1e-4, 9e-4, -1e-4,    //
      5e-5, -1e-4, 4e-4;
  c_dx << 9e-4, -2e-4, 1e-4,  //
      -2e-4, 4e-4, 5e-5,      //
      1e-4, 5e-5, 1e-4;
  const PoseWithCovariance x{Pose2(1.0, -2.0, DegToRad(40.0)), c_x};
  const PoseWithCovariance dx{Pose2(2.0, 0.5, DegToRad(-30.0)), c_dx};
  const PoseWithCovariance predicted = Concatenate(x, dx);

  const Eigen::Matrix3d l_x = c_x.llt().matrixL();
  const Eigen::Matrix3d l_dx = c_dx.llt().matrixL();
  std::mt19937 rng(12);
  std::normal_distribution<double> n01(0.0, 1.0);
  constexpr int kSamples = 200000;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sum_sq = Eigen::Matrix3d::Zero();
  for (int i = 0; i < kSamples; ++i) {
    const Eigen::Vector3d ex = l_x * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    const Eigen::Vector3d ed = l_dx * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    const Pose2 xs(x.pose.x() + ex(0), x.pose.y() + ex(1), x.pose.phi() + ex(2));
    const Pose2 ds(dx.pose.x() + ed(0), dx.pose.y() + ed(1), dx.pose.phi() + ed(2));
    const Pose2 out = xs * ds;
    const Eigen::Vector3d d(out.x() - predicted.pose.x(), out.y() - predicted.pose.y(),
                            NormalizeAngle(out.phi() - predicted.pose.phi()));
    sum += d;
    sum_sq += d * d.transpose();
  }
  const Eigen::Vector3d mean = sum / kSamples;
  const Eigen::Matrix3d sample = sum_sq / kSamples - mean * mean.transpose();
  // Sampling error ~ sqrt(2 / N) = 0.3 %; linearisation error ~ s_phi^2 = 0.1 %.
  constexpr double kRelTol = 0.02;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      const double scale = std::sqrt(predicted.covariance(i, i) * predicted.covariance(j, j));
      EXPECT_NEAR(sample(i, j), predicted.covariance(i, j), kRelTol * scale)
          << i << "," << j << "\n"
          << sample << "\n"
          << predicted.covariance;
    }
  }
}

}  // namespace
}  // namespace panoloc::core

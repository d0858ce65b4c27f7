// Acceptance tests of chapter 7: the built-in scenarios of the simulator replayed through the
// engine against ground truth. Each test prints the quantities the thesis reports (C_X, s_X,
// s_Y, s_Phi, the pose on return to zero and the odometry's pose) beside its values.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/platform.h"
#include "hw/scenario.h"
#include "hw/sim_scanner.h"
#include "storage/map_store.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;

// The thresholds of issue 5, item 6.
constexpr double kReturnToZeroTolM = 0.01;
constexpr double kReturnToZeroTolRad = 0.5 * kDeg;
constexpr double kOdometryFactor = 10.0;
constexpr double kJitterSigmaM = 0.005;
constexpr double kJitterSigmaRad = 0.5 * kDeg;

// One scan of a replayed scenario: the segments, the truth and the odometry, both in the frame
// of the first scan (the engine's first frame).
using Step = testing::SimulatedStep;

// Simulates a built-in scenario once (seeded, deterministic) and caches its segment scans;
// `path_text`, if given, drives another path through the scenario's world.
const std::vector<Step>& Replay(const std::string& name, const std::string& path_text = "") {
  static auto* cache = new std::map<std::string, std::vector<Step>>();
  const std::string key = name + "\n" + path_text;
  if (auto it = cache->find(key); it != cache->end()) return it->second;
  return (*cache)[key] = testing::SimulateScenario(name, path_text);
}

Eigen::Vector3d Error(const Pose2& estimate, const Pose2& truth) {
  return Eigen::Vector3d(estimate.x() - truth.x(), estimate.y() - truth.y(),
                         NormalizeAngle(estimate.phi() - truth.phi()));
}

// Chi-square quantile by Wilson-Hilferty, accurate to < 1% for k >= 10.
double ChiSquareQuantile(double k, double z) {
  const double a = 2.0 / (9.0 * k);
  return k * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
}

// The 95% band of the mean NEES of n standing scans all localized against the same first scan:
// e_k = n_k - n_0 with the per-scan errors n iid N(0, S) and the reported C = 2 S, so that the
// errors share n_0 and the mean is not chi^2(3n) / n. Whitened, the statistic is
// (1/n) sum_k |z_k - z_0|^2 / 2 with z iid N(0, I_3), whatever S; its quantiles by Monte Carlo
// (fixed seed).
std::pair<double, double> SharedReferenceNeesBand(int n) {
  std::mt19937_64 rng(12345);
  std::normal_distribution<double> normal(0.0, 1.0);
  constexpr int kTrials = 20000;
  std::vector<double> means(kTrials);
  for (double& mean : means) {
    const Eigen::Vector3d z0(normal(rng), normal(rng), normal(rng));
    double sum = 0.0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector3d z(normal(rng), normal(rng), normal(rng));
      sum += 0.5 * (z - z0).squaredNorm();
    }
    mean = sum / n;
  }
  std::sort(means.begin(), means.end());
  return {means[kTrials * 25 / 1000], means[kTrials * 975 / 1000]};
}

struct EngineRun {
  std::vector<PoseEstimate> estimates;
  GraphMap map;
};

EngineRun RunEngine(const std::vector<Step>& steps, EngineOptions options, GraphMap map = {}) {
  EngineRun run;
  absl::StatusOr<Engine> engine = Engine::Create(options, std::move(map));
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (!engine.ok()) return run;
  for (const Step& step : steps) {
    absl::StatusOr<PoseEstimate> e = engine->Process(step.segments);
    EXPECT_TRUE(e.ok()) << e.status();
    if (!e.ok()) break;
    if (std::getenv("PANOLOC_SCENARIO_VERBOSE") != nullptr) {
      const Eigen::Vector3d err = Error(e->pose, step.truth);
      std::printf("    %3zu truth [%7.3f %7.3f %7.2f] err [%+.4f %+.4f %+.3f] seg %2d sim %.2f %s\n",
                  run.estimates.size(), step.truth.x(), step.truth.y(), step.truth.phi() / kDeg,
                  err.x(), err.y(), err.z() / kDeg, step.segments.size(),
                  e->q / std::max(1, step.segments.size()), e->DebugString().c_str());
    }
    run.estimates.push_back(*e);
  }
  run.map = std::move(*engine).ReleaseMap();
  return run;
}

void PrintCovariance(const char* label, const Eigen::Matrix3d& c) {
  std::printf("  %s C_X = [% .1e % .1e % .1e; % .1e % .1e % .1e; % .1e % .1e % .1e]\n", label,
              c(0, 0), c(0, 1), c(0, 2), c(1, 0), c(1, 1), c(1, 2), c(2, 0), c(2, 1), c(2, 2));
  std::printf("  %s s_X = %.4f m, s_Y = %.4f m, s_Phi = %.4f = %.2f deg\n", label,
              std::sqrt(std::max(0.0, c(0, 0))), std::sqrt(std::max(0.0, c(1, 1))),
              std::sqrt(std::max(0.0, c(2, 2))), std::sqrt(std::max(0.0, c(2, 2))) / kDeg);
}

std::string PoseString(const Pose2& p) {
  return absl::StrFormat("X = %+.4f m, Y = %+.4f m, Phi = %+.2f deg", p.x(), p.y(),
                         p.phi() / kDeg);
}

// Statistics of a standing-still run against the truth (scan 0 is the origin by definition).
struct Jitter {
  double s_x = 0, s_y = 0, s_phi = 0;  // standard deviation of the error
  double mean_nees = 0;                // mean of e^T C^-1 e over scans 1..N-1
  // The per-scan part: mean of (e - mean e)^T (C / 2)^-1 (e - mean e) over the same scans, times
  // n / (n - 1) (see SharedReferenceNeesBand).
  double centered_nees = 0;
  int n = 0;
  Eigen::Matrix3d last_covariance = Eigen::Matrix3d::Zero();
};

Jitter Analyse(const std::vector<Step>& steps, const EngineRun& run) {
  Jitter j;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero(), sum2 = Eigen::Vector3d::Zero();
  double nees = 0.0;
  for (size_t k = 1; k < run.estimates.size(); ++k) {
    const PoseEstimate& e = run.estimates[k];
    EXPECT_EQ(e.status, PoseStatus::kComplete) << k << ": " << e.DebugString();
    const Eigen::Vector3d err = Error(e.pose, steps[k].truth);
    sum += err;
    sum2 += err.cwiseProduct(err);
    const Eigen::Matrix3d c = 0.5 * (e.covariance + e.covariance.transpose());
    nees += err.dot(c.ldlt().solve(err));
    ++j.n;
  }
  if (j.n == 0) return j;
  const Eigen::Vector3d mean = sum / j.n;
  const Eigen::Vector3d var = sum2 / j.n - mean.cwiseProduct(mean);
  j.s_x = std::sqrt(std::max(0.0, var.x()));
  j.s_y = std::sqrt(std::max(0.0, var.y()));
  j.s_phi = std::sqrt(std::max(0.0, var.z()));
  j.mean_nees = nees / j.n;
  if (j.n > 1) {
    double centered = 0.0;
    for (size_t k = 1; k < run.estimates.size(); ++k) {
      const PoseEstimate& e = run.estimates[k];
      const Eigen::Vector3d d = Error(e.pose, steps[k].truth) - mean;
      const Eigen::Matrix3d half = 0.25 * (e.covariance + e.covariance.transpose());
      centered += d.dot(half.ldlt().solve(d));
    }
    j.centered_nees = centered / (j.n - 1);
  }
  j.last_covariance = run.estimates.back().covariance;
  return j;
}

void PrintJitter(const char* label, const Jitter& j) {
  std::printf("  %s jitter (std of the error over %d scans): %.4f m, %.4f m, %.3f deg; NEES %.2f, "
              "per-scan NEES %.2f\n",
              label, j.n, j.s_x, j.s_y, j.s_phi / kDeg, j.mean_nees, j.centered_nees);
  PrintCovariance(label, j.last_covariance);
}

EngineOptions Mode(EngineMode mode) {
  EngineOptions options;
  options.mode = mode;
  return options;
}

// 7.2.1 and 7.3.1: standing still, CHAINED against BEST_MATCH.
class StandingTest : public ::testing::TestWithParam<std::string> {};

TEST_P(StandingTest, BestMatchJitterIsSmallAndItsCovarianceConsistent) {
  const std::vector<Step>& steps = Replay(GetParam());
  ASSERT_GE(steps.size(), 30u);
  const EngineRun chained = RunEngine(steps, Mode(EngineMode::kChained));
  const EngineRun best = RunEngine(steps, Mode(EngineMode::kBestMatch));
  const Jitter jc = Analyse(steps, chained);
  const Jitter jb = Analyse(steps, best);
  std::printf("%s (%zu scans); thesis lab (7.1)-(7.4): CHAINED s = 2.4 cm, 3.4 cm, 11.4 deg; "
              "BEST_MATCH s = 5.6 mm, 6.2 mm, 3.2 deg\n",
              GetParam().c_str(), steps.size());
  PrintJitter("CHAINED   ", jc);
  PrintJitter("BEST_MATCH", jb);
  EXPECT_LT(jb.s_x, kJitterSigmaM);
  EXPECT_LT(jb.s_y, kJitterSigmaM);
  EXPECT_LT(jb.s_phi, kJitterSigmaRad);
  // The 95% band of the mean NEES. BEST_MATCH localizes (nearly) every scan against the first
  // one: e_k = n_k - n_0, and the reported C_k (6.18 with the sensor terms of ScanNoise, both
  // symmetric in the two scans) is S_k + S_0 = 2 S for scans of the same scene. The error n_0 of
  // the first scan is common to all e_k, so the mean NEES is not chi^2(3n) / n (printed for
  // comparison): whitened it is (1/n) sum |z_k - z_0|^2 / 2, mean 3, and its spread is dominated
  // by the single draw |z_0|^2 / 2 (variance 1.5), hence the wide band of
  // SharedReferenceNeesBand, which is exact for this structure. Its weakness: a covariance off
  // by a factor of about 2 still passes. Hence also the per-scan part, printed: the errors about
  // their mean, e_k - mean(e) = n_k - mean(n), under C_k / 2, times n / (n - 1), whose band is
  // chi^2(3 (n - 1)) / (n - 1) independent of n_0, asserted too. Measured (Release): lab NEES
  // 4.54 with per-scan 3.71, hall 1.94 with per-scan 2.51, per-scan band [2.27, 3.83]. The
  // high total of the lab is mostly its common part (the first scan's error and the laser drift
  // of 3.2.2, which grows from 0 at the first scan and is common to all later ones). The per-scan
  // x jitter used to exceed C (variance ratio 2.0 lab, 3.5 hall; per-scan NEES 3.92 and 5.56):
  // the angle warp of the free-running sampling clock (3.2.5) was taken at each segment's mean
  // point, where it vanishes for the wall across the seam at the index pulse (sensor -x), which
  // it really shifts along x by about kappa / 2 times its mean lateral extent; ScanNoise now
  // averages it over the samples. Over simulator seeds 1 to 9 the lab's per-scan NEES is 2.8 to
  // 3.7 and the hall's 2.1 to 2.6, below the band for 4 of the 9: its y and phi are reported
  // conservatively (variance ratios 0.3 to 0.9).
  const auto [lo, hi] = SharedReferenceNeesBand(jb.n);
  std::printf("  BEST_MATCH NEES %.2f, 95%% band [%.2f, %.2f] (independent errors: [%.2f, %.2f]); "
              "per-scan NEES %.2f, band [%.2f, %.2f]\n",
              jb.mean_nees, lo, hi, ChiSquareQuantile(3.0 * jb.n, -1.959964) / jb.n,
              ChiSquareQuantile(3.0 * jb.n, 1.959964) / jb.n, jb.centered_nees,
              ChiSquareQuantile(3.0 * (jb.n - 1), -1.959964) / (jb.n - 1),
              ChiSquareQuantile(3.0 * (jb.n - 1), 1.959964) / (jb.n - 1));
  EXPECT_GE(jb.mean_nees, lo);
  EXPECT_LE(jb.mean_nees, hi);
  EXPECT_GE(jb.centered_nees, ChiSquareQuantile(3.0 * (jb.n - 1), -1.959964) / (jb.n - 1));
  EXPECT_LE(jb.centered_nees, ChiSquareQuantile(3.0 * (jb.n - 1), 1.959964) / (jb.n - 1));
  // Chaining accumulates: its reported uncertainty at the end is far larger (7.1 vs 7.3).
  EXPECT_GT(std::sqrt(jc.last_covariance(0, 0)), 3.0 * std::sqrt(jb.last_covariance(0, 0)));
  EXPECT_GT(std::sqrt(jc.last_covariance(2, 2)), 3.0 * std::sqrt(jb.last_covariance(2, 2)));
}

INSTANTIATE_TEST_SUITE_P(Chapter7, StandingTest,
                         ::testing::Values("lab_standing", "hall_standing"));

// 7.2.2 and 7.3.2: drives that return to the zero position.
class ReturnToZeroTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ReturnToZeroTest, BestMatchReturnsToZeroAndBeatsOdometryAndChaining) {
  const std::vector<Step>& steps = Replay(GetParam());
  ASSERT_GE(steps.size(), 15u);
  const EngineRun chained = RunEngine(steps, Mode(EngineMode::kChained));
  const EngineRun best = RunEngine(steps, Mode(EngineMode::kBestMatch));
  ASSERT_EQ(best.estimates.size(), steps.size());
  ASSERT_EQ(chained.estimates.size(), steps.size());
  const Step& last = steps.back();
  std::printf("%s (%zu scans), truth at the end: %s\n", GetParam().c_str(), steps.size(),
              PoseString(last.truth).c_str());
  double worst_m = 0.0;
  for (size_t k = 0; k < steps.size(); ++k) {
    const PoseEstimate& e = best.estimates[k];
    EXPECT_EQ(e.status, PoseStatus::kComplete) << k << ": " << e.DebugString();
    worst_m = std::max(worst_m, Error(e.pose, steps[k].truth).head<2>().norm());
  }
  const PoseEstimate& b = best.estimates.back();
  const PoseEstimate& c = chained.estimates.back();
  std::printf("  CHAINED    X = %s\n", PoseString(c.pose).c_str());
  PrintCovariance("CHAINED   ", c.covariance);
  std::printf("  BEST_MATCH X = %s (worst error on the way %.3f m)\n", PoseString(b.pose).c_str(),
              worst_m);
  PrintCovariance("BEST_MATCH", b.covariance);
  std::printf("  odometry   X = %s\n", PoseString(last.odometry).c_str());
  const Eigen::Vector3d eb = Error(b.pose, last.truth);
  const Eigen::Vector3d ec = Error(c.pose, last.truth);
  const Eigen::Vector3d eo = Error(last.odometry, last.truth);
  EXPECT_LT(eb.head<2>().norm(), kReturnToZeroTolM);
  EXPECT_LT(std::abs(eb.z()), kReturnToZeroTolRad);
  EXPECT_GT(eo.head<2>().norm(), kOdometryFactor * eb.head<2>().norm());
  EXPECT_GT(std::abs(eo.z()), kOdometryFactor * std::abs(eb.z()));
  // Chaining is visibly worse: a larger actual error and a reported uncertainty an order of
  // magnitude larger (7.5 vs 7.9).
  EXPECT_GT(ec.head<2>().norm(), eb.head<2>().norm());
  const double trace_c = c.covariance.topLeftCorner(2, 2).trace();
  const double trace_b = b.covariance.topLeftCorner(2, 2).trace();
  EXPECT_GT(trace_c, 10.0 * trace_b);
}

INSTANTIATE_TEST_SUITE_P(Chapter7, ReturnToZeroTest,
                         ::testing::Values("lab_c_drive", "hall_o_drive"));

// 7.3.4: around the elevator shaft and through the doorway into the small room, BEST_MATCH:
// localization is correct throughout although the scene changes completely.
TEST(DoorwayTest, BestMatchLocalizesThroughout) {
  const std::vector<Step>& steps = Replay("hall_doorway");
  ASSERT_GE(steps.size(), 20u);
  const EngineRun best = RunEngine(steps, Mode(EngineMode::kBestMatch));
  ASSERT_EQ(best.estimates.size(), steps.size());
  double worst_m = 0.0, worst_rad = 0.0;
  for (size_t k = 0; k < steps.size(); ++k) {
    const PoseEstimate& e = best.estimates[k];
    EXPECT_EQ(e.status, PoseStatus::kComplete) << k << ": " << e.DebugString();
    EXPECT_EQ(e.frame, 0) << k;
    const Eigen::Vector3d err = Error(e.pose, steps[k].truth);
    worst_m = std::max(worst_m, err.head<2>().norm());
    worst_rad = std::max(worst_rad, std::abs(err.z()));
  }
  const PoseEstimate& last = best.estimates.back();
  std::printf("hall_doorway (%zu scans), BEST_MATCH; thesis (7.29): s = 0.24 m, 0.13 m, 5.5 deg\n",
              steps.size());
  std::printf("  end: X = %s, truth %s\n", PoseString(last.pose).c_str(),
              PoseString(steps.back().truth).c_str());
  std::printf("  odometry at the end: %s\n", PoseString(steps.back().odometry).c_str());
  std::printf("  worst error on the way: %.4f m, %.3f deg\n", worst_m, worst_rad / kDeg);
  PrintCovariance("BEST_MATCH", last.covariance);
  // Scans taken while turning on the spot at 45 deg/s are smeared by 2.1 deg over the
  // revolution (motion distortion, 3.2.6), which the laser alone cannot undo.
  constexpr double kDoorwayTolM = 0.05;
  constexpr double kDoorwayTolRad = 2.0 * kDeg;
  EXPECT_LT(worst_m, kDoorwayTolM);
  EXPECT_LT(worst_rad, kDoorwayTolRad);
}

// 6.4.2 with 7.3.4: MAPPING refines variably, densely where the scene changes (the doorway),
// sparsely in the open hall, and stays in one coordinate system, localizing as accurately as
// BEST_MATCH does (which records every scan).
TEST(DoorwayTest, MappingRefinesDenselyAtTheDoorway) {
  const std::vector<Step>& steps = Replay("hall_doorway");
  const EngineRun mapping = RunEngine(steps, Mode(EngineMode::kMapping));
  ASSERT_EQ(mapping.estimates.size(), steps.size());
  double worst_m = 0.0, worst_rad = 0.0;
  for (size_t k = 0; k < steps.size(); ++k) {
    const PoseEstimate& e = mapping.estimates[k];
    EXPECT_EQ(e.status, PoseStatus::kComplete) << k << ": " << e.DebugString();
    EXPECT_EQ(e.frame, 0) << k << ": " << e.DebugString();
    const Eigen::Vector3d err = Error(e.pose, steps[k].truth);
    worst_m = std::max(worst_m, err.head<2>().norm());
    worst_rad = std::max(worst_rad, std::abs(err.z()));
  }
  EXPECT_EQ(mapping.map.num_frames(), 1);
  // Node density (nodes per metre driven) near the door, x in [11, 13.5] in the world's frame,
  // against elsewhere: measured along the true path.
  double near_m = 0.0, far_m = 0.0;
  int near_nodes = 0, far_nodes = 0;
  const Pose2 T_world_first(3.0, 4.5, 0.0);
  for (size_t k = 0; k < steps.size(); ++k) {
    const double world_x = (T_world_first * steps[k].truth).x();
    const bool near = world_x > 11.0 && world_x < 13.5;
    const double d = k == 0 ? 0.0
                            : (steps[k].truth.translation() - steps[k - 1].truth.translation())
                                  .norm();
    // Scans turning on the spot are not counted: they refine the heading, not the path.
    if (k > 0 && d < 0.05 &&
        std::abs(NormalizeAngle(steps[k].truth.phi() - steps[k - 1].truth.phi())) > 0.1) {
      continue;
    }
    (near ? near_m : far_m) += d;
    if (mapping.estimates[k].new_node.has_value()) ++(near ? near_nodes : far_nodes);
  }
  std::printf(
      "hall_doorway MAPPING: %d nodes, %d edges, %d frames; at the door %d nodes over "
      "%.1f m (%.2f / m), elsewhere %d over %.1f m (%.2f / m); worst error %.4f m, "
      "%.3f deg\n",
      mapping.map.num_nodes(), mapping.map.num_edges(), mapping.map.num_frames(), near_nodes,
      near_m, near_nodes / near_m, far_nodes, far_m, far_nodes / far_m, worst_m, worst_rad / kDeg);
  ASSERT_GT(near_m, 0.5);
  ASSERT_GT(far_m, 0.5);
  // Measured (Release): 3 nodes over 2.4 m at the door (at x = 11.75, 12.05 and 13.1, where the
  // view changes from the hall to the room), 6 over 13.6 m elsewhere (at the start and along the
  // elevator shaft, whose faces come into and go out of view): 1.25 against 0.44 nodes per
  // metre, 2.8 times; worst error 4.2 cm, 1.5 deg. With the former absolute similarity
  // threshold (0.7) and 1.5 m: 15 and 49 nodes, 6.25 against 3.60 per metre, 1.7 times (71
  // nodes for 94 scans: the similarity of hall scans is 0.5 to 0.75 even from one spot).
  constexpr double kMinDensityRatio = 2.5;
  constexpr double kMaxHallNodesPerM = 0.75;
  EXPECT_GT(near_nodes / near_m, kMinDensityRatio * (far_nodes / far_m));
  EXPECT_LT(far_nodes / far_m, kMaxHallNodesPerM);
  // As BEST_MATCH (DoorwayTest.BestMatchLocalizesThroughout), from far fewer nodes.
  constexpr double kDoorwayTolM = 0.05;
  constexpr double kDoorwayTolRad = 2.0 * kDeg;
  EXPECT_LT(worst_m, kDoorwayTolM);
  EXPECT_LT(worst_rad, kDoorwayTolRad);
}

// 7.4 and 6.4.2: along the corridor only partial localization is possible (the direction
// along the wall is undetermined); at its end complete localization returns in a new
// coordinate system, linked to the old one by a topological edge (figure 6.6 b).
TEST(CorridorTest, PartialThenNewCoordinateSystem) {
  const std::vector<Step>& steps = Replay("corridor_drive");
  ASSERT_GE(steps.size(), 10u);
  const EngineRun mapping = RunEngine(steps, Mode(EngineMode::kMapping));
  ASSERT_EQ(mapping.estimates.size(), steps.size());
  std::printf("corridor_drive (%zu scans), MAPPING; thesis (7.30): s = 1.7 cm, 0.33 m, 0.2 deg\n",
              steps.size());
  int first_partial = -1, new_frame_at = -1;
  for (size_t k = 0; k < steps.size(); ++k) {
    const PoseEstimate& e = mapping.estimates[k];
    std::printf("  %2zu truth x %6.2f: %s\n", k, steps[k].truth.x(), e.DebugString().c_str());
    if (e.status == PoseStatus::kPartial && first_partial < 0) {
      first_partial = static_cast<int>(k);
      PrintCovariance("first PARTIAL", e.covariance);
      // The undetermined direction runs along the corridor (the truth's x axis).
      EXPECT_GT(std::abs(e.degenerate_direction.x()), 0.95) << e.DebugString();
    }
    if (e.new_frame.has_value() && k > 0 && new_frame_at < 0) new_frame_at = static_cast<int>(k);
  }
  EXPECT_EQ(mapping.estimates[0].status, PoseStatus::kComplete);
  EXPECT_EQ(mapping.estimates[1].status, PoseStatus::kComplete);
  ASSERT_GE(first_partial, 0) << "no partial localization along the corridor";
  ASSERT_GT(new_frame_at, first_partial) << "no new coordinate system after the corridor";
  // Complete again at the end, in a new frame, after the start area was left.
  EXPECT_EQ(mapping.estimates.back().status, PoseStatus::kComplete);
  EXPECT_NE(mapping.estimates.back().frame, 0);
  EXPECT_GE(mapping.map.num_frames(), 2);
  EXPECT_GT(steps[new_frame_at].truth.x(), 10.0);
  std::printf("  first PARTIAL at x = %.2f m, first new frame at x = %.2f m, %d frames\n",
              steps[first_partial].truth.x(), steps[new_frame_at].truth.x(),
              mapping.map.num_frames());
  // Each new frame is entered over a topological edge: follow the corridor (figure 6.6 b).
  int topological = 0;
  for (const Edge& edge : mapping.map.Edges()) {
    if (edge.attributes.kind == EdgeKind::kTopological) {
      EXPECT_EQ(edge.attributes.directive, TopologicalDirective::kFollowCorridor)
          << edge.DebugString();
      ++topological;
    }
  }
  EXPECT_EQ(topological, mapping.map.num_frames() - 1) << mapping.map.DebugString();
}

// 6.4.2, case 1, after 7.4: driving the corridor there and back. On the way out the corridor
// yields PARTIAL and a new frame at its end; on the way back, when complete localization returns
// near the start, the place is already mapped in the first frame: the engine rejoins it
// (EngineOptions::rejoin_similarity) instead of opening yet another coordinate system, and the
// pose it reports there agrees with the truth in that frame.
TEST(CorridorTest, ReturnRejoinsTheFirstCoordinateSystem) {
  constexpr char kThereAndBack[] = R"(start 1.5 1.25 0
speed 0.5 45
scan 2
scan_interval 2
forward 13.5
turn 2
forward 15
turn 180
forward 15
turn -2
forward 13.5
scan_interval 0
scan 2
)";
  const std::vector<Step>& steps = Replay("corridor_drive", kThereAndBack);
  ASSERT_GE(steps.size(), 20u);
  const EngineRun mapping = RunEngine(steps, Mode(EngineMode::kMapping));
  ASSERT_EQ(mapping.estimates.size(), steps.size());
  EngineOptions no_rejoin = Mode(EngineMode::kMapping);
  no_rejoin.rejoin_similarity = 1.0;
  const EngineRun fragmented = RunEngine(steps, no_rejoin);
  int rejoined_at = -1;
  for (size_t k = 1; k < steps.size(); ++k) {
    const PoseEstimate& e = mapping.estimates[k];
    if (e.status == PoseStatus::kComplete && e.frame == 0 &&
        mapping.estimates[k - 1].frame != 0 && rejoined_at < 0) {
      rejoined_at = static_cast<int>(k);
    }
  }
  std::printf("corridor there and back (%zu scans): with rejoining %d frames, %d nodes, "
              "frame 0 rejoined at scan %d; without %d frames, %d nodes, ends in frame %lld\n",
              steps.size(), mapping.map.num_frames(), mapping.map.num_nodes(), rejoined_at,
              fragmented.map.num_frames(), fragmented.map.num_nodes(),
              static_cast<long long>(fragmented.estimates.back().frame));
  ASSERT_GT(rejoined_at, 0) << "the first frame was never rejoined";
  // Without rejoining the start room is mapped a second time in the last frame.
  EXPECT_NE(fragmented.estimates.back().frame, 0);
  EXPECT_EQ(mapping.estimates.back().frame, 0);
  EXPECT_LT(mapping.map.num_nodes(), fragmented.map.num_nodes());
  // Frame 0 is the first scan's frame, so its poses are comparable with the truth directly.
  const PoseEstimate& e = mapping.estimates[rejoined_at];
  const Eigen::Vector3d err = Error(e.pose, steps[rejoined_at].truth);
  std::printf("  rejoined at truth x %.2f: error %.4f m, %.3f deg\n",
              steps[rejoined_at].truth.x(), err.head<2>().norm(), std::abs(err.z()) / kDeg);
  EXPECT_LT(err.head<2>().norm(), 0.05);
  EXPECT_LT(std::abs(err.z()), 1.0 * kDeg);
  // From there on every complete scan in frame 0 stays with the truth.
  for (size_t k = rejoined_at; k < steps.size(); ++k) {
    const PoseEstimate& ek = mapping.estimates[k];
    if (ek.status != PoseStatus::kComplete || ek.frame != 0) continue;
    EXPECT_LT(Error(ek.pose, steps[k].truth).head<2>().norm(), 0.05) << k;
  }
}

// A map built in MAPPING, saved to a real SQLite file, reopened and used in LOCALIZE_ONLY.
TEST(PersistenceTest, MapSurvivesSqliteRoundTripAndLocalizesAgain) {
  const std::vector<Step>& steps = Replay("lab_c_drive");
  ASSERT_GE(steps.size(), 15u);
  const EngineRun mapping = RunEngine(steps, Mode(EngineMode::kMapping));
  ASSERT_GT(mapping.map.num_nodes(), 1);
  const std::string path =
      (std::filesystem::path(::testing::TempDir()) / "engine_scenario_lab.sqlite").string();
  std::filesystem::remove(path);
  {
    absl::StatusOr<std::unique_ptr<storage::MapStore>> store = storage::MapStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    absl::StatusOr<storage::MapId> id = (*store)->CreateMap("lab");
    ASSERT_TRUE(id.ok()) << id.status();
    ASSERT_TRUE((*store)->SaveMap(*id, mapping.map).ok());
  }
  absl::StatusOr<std::unique_ptr<storage::MapStore>> store = storage::MapStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_TRUE((*store)->CheckIntegrity().ok());
  absl::StatusOr<storage::MapId> id = (*store)->FindMap("lab");
  ASSERT_TRUE(id.ok()) << id.status();
  absl::StatusOr<GraphMap> loaded = (*store)->LoadMap(*id);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->num_nodes(), mapping.map.num_nodes());
  EXPECT_EQ(loaded->num_edges(), mapping.map.num_edges());
  EXPECT_EQ(loaded->num_frames(), mapping.map.num_frames());
  const EngineRun localize = RunEngine(steps, Mode(EngineMode::kLocalizeOnly), *std::move(loaded));
  ASSERT_EQ(localize.estimates.size(), steps.size());
  EXPECT_EQ(localize.map.num_nodes(), mapping.map.num_nodes());
  EXPECT_EQ(localize.map.num_edges(), mapping.map.num_edges());
  double worst_m = 0.0;
  for (size_t k = 0; k < steps.size(); ++k) {
    const PoseEstimate& e = localize.estimates[k];
    EXPECT_EQ(e.status, PoseStatus::kComplete) << k << ": " << e.DebugString();
    EXPECT_FALSE(e.new_node.has_value());
    worst_m = std::max(worst_m, Error(e.pose, steps[k].truth).head<2>().norm());
  }
  std::printf("lab_c_drive: MAPPING %d nodes, %d edges, %d frames; LOCALIZE_ONLY after the "
              "SQLite round trip: worst error %.4f m, end %s\n",
              mapping.map.num_nodes(), mapping.map.num_edges(), mapping.map.num_frames(), worst_m,
              PoseString(localize.estimates.back().pose).c_str());
  EXPECT_LT(worst_m, 0.05);
}

}  // namespace
}  // namespace panoloc::core

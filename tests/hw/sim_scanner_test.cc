#include "hw/sim_scanner.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <numbers>
#include <set>
#include <vector>

#include "absl/strings/str_format.h"
#include "hw/scenario.h"

namespace panoloc::hw {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr absl::Duration kNoWait = absl::ZeroDuration();
// Relative tolerance of simulated statistics against the model (issue 4, item 7).
constexpr double kStatTolerance = 0.10;

// A scanner standing at `pose`, one scan per revolution.
SimScanner StandingScanner(const PolygonWorld& world, const PlrfOptions& plrf,
                           const core::Pose2& pose = {}) {
  SimScannerOptions options;
  options.plrf = plrf;
  return SimScanner(Scene{world, {}}, Drive::Standing(pose, 0.0, 0.0), options);
}

std::vector<core::Scan> TakeScans(SimScanner& scanner, int count) {
  EXPECT_TRUE(scanner.Open().ok());
  EXPECT_TRUE(scanner.Start().ok());
  std::vector<core::Scan> scans;
  for (int i = 0; i < count; ++i) {
    absl::StatusOr<ScanReading> r = scanner.NextScan(kNoWait);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) break;
    scans.push_back(r->scan);
  }
  return scans;
}

// A long white wall perpendicular to the x axis at x = d.
PolygonWorld FlatWall(double d, Surface surface = {}) {
  PolygonWorld world;
  world.AddWall({d, -30.0}, {d, 30.0}, surface);
  return world;
}

struct NoiseCase {
  double rate_hz, rpm, range_m, max_range_m;
};

class FlatWallNoiseTest : public ::testing::TestWithParam<NoiseCase> {};

// The white noise of 3.2 on a flat 85 % wall: residuals of a per-scan quadratic fit of range over
// the samples within 5 degrees of the normal (which absorbs the per-scan drift and the angular
// offset of (3.1)) have the model's standard deviation.
TEST_P(FlatWallNoiseTest, RangeNoiseMatchesModel) {
  const NoiseCase c = GetParam();
  PlrfOptions plrf;
  plrf.sampling_rate_hz = c.rate_hz;
  plrf.mirror_speed_rpm = c.rpm;
  plrf.max_range_m = c.max_range_m;
  plrf.seed = 7;
  SimScanner scanner = StandingScanner(FlatWall(c.range_m), plrf);
  const double n_rev = NominalSamplesPerRevolution(c.rate_hz, c.rpm);
  const int scans_needed = static_cast<int>(std::ceil(2500.0 / (n_rev * 10.0 / 360.0)));
  double ssr = 0.0;
  int dof = 0;
  for (const core::Scan& scan : TakeScans(scanner, scans_needed)) {
    std::vector<double> a, r;
    for (int u = 0; u < scan.size(); ++u) {
      if (scan.valid(u) && std::abs(scan.angle_rad(u)) < 5.0 * kDeg) {
        a.push_back(scan.angle_rad(u));
        r.push_back(scan.range_m(u));
      }
    }
    if (a.size() < 6) continue;
    Eigen::MatrixXd A(a.size(), 3);
    Eigen::VectorXd b(a.size());
    for (size_t i = 0; i < a.size(); ++i) {
      A(i, 0) = 1.0;
      A(i, 1) = a[i];
      A(i, 2) = a[i] * a[i];
      b(i) = r[i];
    }
    const Eigen::VectorXd x = A.colPivHouseholderQr().solve(b);
    ssr += (A * x - b).squaredNorm();
    dof += static_cast<int>(a.size()) - 3;
  }
  ASSERT_GT(dof, 1500);
  const double measured = std::sqrt(ssr / dof);
  const double model = RangeNoiseSigma(plrf, SignalStrength(plrf, 0.85, 1.0, c.range_m));
  EXPECT_NEAR(measured, model, kStatTolerance * model)
      << absl::StrFormat("rate %g rpm %g range %g max %g: measured %.4f mm, model %.4f mm",
                         c.rate_hz, c.rpm, c.range_m, c.max_range_m, 1e3 * measured, 1e3 * model);
}

INSTANTIATE_TEST_SUITE_P(
    RatesAndRanges, FlatWallNoiseTest,
    ::testing::Values(NoiseCase{16667.0, 2190.0, 2.5, 15.0}, NoiseCase{50000.0, 1280.0, 2.5, 15.0},
                      NoiseCase{50000.0, 1280.0, 6.0, 9.0}, NoiseCase{16667.0, 2190.0, 10.0, 15.0},
                      NoiseCase{8000.0, 600.0, 4.0, 15.0}, NoiseCase{25000.0, 1000.0, 1.0, 4.0}));

TEST(SimScannerTest, SampleCountsOfFigure32) {
  for (const auto& [rate, rpm, expected] :
       {std::tuple{16667.0, 2190.0, 456}, std::tuple{50000.0, 1280.0, 2344}}) {
    const double mean = NominalSamplesPerRevolution(rate, rpm);
    for (const double jitter : {0.0, PlrfOptions{}.mirror_speed_jitter}) {
      PlrfOptions plrf;
      plrf.sampling_rate_hz = rate;
      plrf.mirror_speed_rpm = rpm;
      plrf.mirror_speed_jitter = jitter;
      SimScanner scanner = StandingScanner(FlatWall(3.0), plrf);
      std::set<int> counts;
      double sum = 0.0;
      const std::vector<core::Scan> scans = TakeScans(scanner, 200);
      for (const core::Scan& scan : scans) {
        counts.insert(scan.size());
        sum += scan.size();
        // (3.1): the nominal angular resolution is 360 deg / N_nu.
        EXPECT_NEAR(scan.sensor().angular_resolution_rad, 2.0 * std::numbers::pi / scan.size(),
                    1e-12);
      }
      EXPECT_TRUE(counts.count(expected)) << "rate " << rate << " jitter " << jitter;
      EXPECT_NEAR(sum / scans.size(), mean, 0.3) << "rate " << rate << " jitter " << jitter;
      if (jitter == 0.0) {
        // A uniform mirror: the free-running sampling clock gives the floor or the ceiling.
        EXPECT_EQ(counts, (std::set<int>{static_cast<int>(std::floor(mean)),
                                         static_cast<int>(std::ceil(mean))}))
            << "rate " << rate;
      }
    }
  }
}

TEST(SimScannerTest, RailShadowsGiveNoReturns) {
  PolygonWorld room;
  room.AddCircle({0.0, 0.0}, 5.0, 360);
  SimScanner scanner = StandingScanner(room, PlrfOptions{});
  int shadow = 0, shadow_valid = 0, open = 0, open_valid = 0, total = 0;
  for (const core::Scan& scan : TakeScans(scanner, 10)) {
    const double margin = 2.0 * scan.sensor().angular_resolution_rad;
    for (int u = 0; u < scan.size(); ++u) {
      ++total;
      const double a = scan.angle_rad(u);
      const double d = std::min(std::abs(core::NormalizeAngle(a - std::numbers::pi / 2)),
                                std::abs(core::NormalizeAngle(a + std::numbers::pi / 2)));
      if (d < 2.5 * kDeg - margin) {
        ++shadow;
        shadow_valid += scan.valid(u);
      } else if (d > 2.5 * kDeg + margin) {
        ++open;
        open_valid += scan.valid(u);
      }
    }
  }
  EXPECT_EQ(shadow_valid, 0);
  EXPECT_GT(shadow, 0);
  EXPECT_GT(open_valid, 0.999 * open);
  // About 350 of 360 degrees are seen.
  EXPECT_NEAR(static_cast<double>(open_valid) / total, 350.0 / 360.0, 0.005);
  EXPECT_NEAR(scanner.device_info().field_of_view_rad, 350.0 * kDeg, 1e-9);
}

TEST(SimScannerTest, GlassIsInvisibleAndSeenThrough) {
  // A white wall at x = 3 behind a pane at x = 2 (|y| < 1); a pane at x = -2 with nothing behind.
  PolygonWorld world;
  const Surface glass{SurfaceKind::kGlass, 0.0, 0.0};
  world.AddWall({2.0, -1.0}, {2.0, 1.0}, glass);
  world.AddWall({3.0, -1.5}, {3.0, 1.5});
  world.AddWall({-2.0, -1.0}, {-2.0, 1.0}, glass);
  SimScanner scanner = StandingScanner(world, PlrfOptions{});
  int behind = 0, behind_valid = 0, pane = 0, pane_valid = 0;
  for (const core::Scan& scan : TakeScans(scanner, 5)) {
    for (int u = 0; u < scan.size(); ++u) {
      const double a = scan.angle_rad(u);
      if (std::abs(a) < 20.0 * kDeg) {
        ++behind;
        if (scan.valid(u)) {
          ++behind_valid;
          EXPECT_NEAR(scan.range_m(u) * std::cos(a), 3.0, 0.05);  // the wall, not the pane
        }
      }
      if (std::abs(core::NormalizeAngle(a - std::numbers::pi)) < 20.0 * kDeg) {
        ++pane;
        pane_valid += scan.valid(u);
      }
    }
  }
  EXPECT_EQ(pane_valid, 0);
  EXPECT_GT(pane, 100);
  EXPECT_GT(behind_valid, 0.99 * behind);
}

TEST(SimScannerTest, MixedPixelRateAsConfigured) {
  // Ten thin posts at x = 3 in front of a wall at x = 6: 20 range jumps per scan.
  PolygonWorld world;
  world.AddWall({6.0, -10.0}, {6.0, 10.0});
  int edges = 0;
  for (double y = -1.4; y < 1.4; y += 0.3) {
    world.AddWall({3.0, y}, {3.0, y + 0.1});
    edges += 2;
  }
  for (const double p : {0.2, 0.5}) {
    PlrfOptions plrf;
    plrf.mixed_pixel_probability = p;
    plrf.max_range_m = 9.0;
    SimScanner scanner = StandingScanner(world, plrf);
    const int num_scans = 100;
    int mixed = 0;
    for (const core::Scan& scan : TakeScans(scanner, num_scans)) {
      for (int u = 0; u < scan.size(); ++u) {
        const double a = scan.angle_rad(u);
        if (!scan.valid(u) || std::abs(a) > 30.0 * kDeg) continue;
        const double near = 3.0 / std::cos(a), far = 6.0 / std::cos(a);
        if (scan.range_m(u) > near + 0.05 && scan.range_m(u) < far - 0.05) ++mixed;
      }
    }
    // A mixed range w r0 + (1 - w) r1 with w ~ U(0, 1) lands within 5 cm of an end with
    // probability 0.1 / 3.
    const double expected = p * (1.0 - 0.1 / 3.0) * edges * num_scans;
    EXPECT_NEAR(mixed, expected, kStatTolerance * expected) << "p = " << p;
  }
}

TEST(SimScannerTest, SpecularOutlierRateAsConfigured) {
  // A metal wall at y = 2 and a white wall at y = -3; the sensor faces 45 degrees so that its
  // rail shadows point at 135 and -45 degrees.
  PolygonWorld world;
  world.AddWall({-20.0, 2.0}, {20.0, 2.0}, Surface{SurfaceKind::kSpecular, 0.15, 0.0});
  world.AddWall({-20.0, -3.0}, {20.0, -3.0});
  for (const double p : {0.3, 0.6}) {
    PlrfOptions plrf;
    plrf.specular_bounce_probability = p;
    plrf.dropout_signal_scale = 0.0;  // count bounces only
    plrf.mixed_pixel_probability = 0.0;
    SimScanner scanner = StandingScanner(world, plrf, core::Pose2(0.0, 0.0, 45.0 * kDeg));
    int trials = 0, too_far = 0, normal = 0, normal_ok = 0;
    for (const core::Scan& scan : TakeScans(scanner, 20)) {
      for (int u = 0; u < scan.size(); ++u) {
        const double world_angle = scan.angle_rad(u) + 45.0 * kDeg;
        const double deg = world_angle / kDeg;
        const double direct = 2.0 / std::sin(world_angle);
        if (std::abs(deg - 90.0) < 2.0) {
          ++normal;
          if (scan.valid(u) && std::abs(scan.range_m(u) - direct) < 0.05 &&
              scan.amplitude(u) == 255) {
            ++normal_ok;
          }
        }
        if (deg < 40.0 || deg > 125.0 || std::abs(deg - 90.0) < 4.0) continue;
        ++trials;
        if (scan.valid(u) && scan.range_m(u) > direct + 0.5) ++too_far;
      }
    }
    EXPECT_NEAR(too_far, p * trials, kStatTolerance * p * trials) << "p = " << p;
    EXPECT_EQ(normal_ok, normal);  // near the normal the mirror returns straight
  }
}

TEST(SimScannerTest, DropoutRateMatchesModelOnDarkFarWall) {
  const Surface concrete{SurfaceKind::kDiffuse, 0.2, 0.0};
  PlrfOptions plrf;
  plrf.mixed_pixel_probability = 0.0;
  SimScanner scanner = StandingScanner(FlatWall(8.0, concrete), plrf);
  int trials = 0, dropped = 0;
  for (const core::Scan& scan : TakeScans(scanner, 150)) {
    for (int u = 0; u < scan.size(); ++u) {
      if (std::abs(scan.angle_rad(u)) > 3.0 * kDeg) continue;
      ++trials;
      dropped += !scan.valid(u);
    }
  }
  const double expected = DropoutProbability(plrf, SignalStrength(plrf, 0.2, 1.0, 8.0)) * trials;
  EXPECT_NEAR(dropped, expected, kStatTolerance * expected);
}

TEST(SimScannerTest, ReflectivityBiasAndHostCorrection) {
  const Surface dark{SurfaceKind::kDiffuse, 0.2, 0.0};
  for (const bool correct : {false, true}) {
    PlrfOptions plrf;
    plrf.correct_reflectivity = correct;
    plrf.max_range_m = 9.0;
    SimScanner scanner = StandingScanner(FlatWall(5.0, dark), plrf);
    double sum = 0.0;
    int n = 0;
    int amplitude = -1;
    for (const core::Scan& scan : TakeScans(scanner, 30)) {
      for (int u = 0; u < scan.size(); ++u) {
        if (scan.valid(u) && std::abs(scan.angle_rad(u)) < 5.0 * kDeg) {
          sum += scan.range_m(u) * std::cos(scan.angle_rad(u)) - 5.0;
          ++n;
          amplitude = scan.amplitude(u);
        }
      }
    }
    ASSERT_GT(n, 1000);
    const double signal = SignalStrength(plrf, 0.2, 1.0, 5.0);
    EXPECT_NEAR(amplitude, AmplitudeOf(signal), 1);
    const double expected = correct ? 0.0 : ReflectivityBias(plrf, AmplitudeOf(signal));
    EXPECT_NEAR(sum / n, expected, 0.002) << "correct " << correct;
  }
}

TEST(SimScannerTest, MotionDistortionOfAMovingPlatform) {
  // 1 m/s along +x at 3000 rpm: a revolution takes 20 ms (3.2.6). The scan at t = 1 s starts at
  // x = 1, the centre of a round room of radius 4, so a standing scanner reads 4 m everywhere; the
  // moving one reads r = 4 - v t_u cos(rho_u), up to 2 cm more behind it by the end of the scan.
  PolygonWorld world;
  world.AddCircle({1.0, 0.0}, 4.0, 720);
  absl::StatusOr<Path> path = ParsePath("start 0 0 0\nspeed 1 90\nscan_interval 1\nforward 2\n");
  ASSERT_TRUE(path.ok()) << path.status();
  absl::StatusOr<Drive> drive = SimulateDrive(*path, DifferentialDriveOptions{});
  ASSERT_TRUE(drive.ok());
  ASSERT_EQ(drive->scan_times_s().size(), 3u);
  for (const bool distortion : {true, false}) {
    constexpr int kEnd = 100;  // samples averaged at each end of the scan
    double measured = 0.0, expected = 0.0;
    const int seeds = 5;
    for (int seed = 1; seed <= seeds; ++seed) {
      SimScannerOptions options;
      options.plrf.mirror_speed_rpm = 3000.0;
      options.plrf.max_range_m = 9.0;
      options.plrf.motion_distortion = distortion;
      options.plrf.seed = seed;
      SimScanner scanner(Scene{world, {}}, *drive, options);
      ASSERT_TRUE(scanner.Open().ok());
      ASSERT_TRUE(scanner.Start().ok());
      ASSERT_TRUE(scanner.NextScan(kNoWait).ok());
      absl::StatusOr<ScanReading> r = scanner.NextScan(kNoWait);
      ASSERT_TRUE(r.ok());
      ASSERT_NEAR(r->true_pose->x(), 1.0, 1e-9);
      const core::Scan& s = r->scan;
      auto model = [&](int u) {
        const double t = u / options.plrf.sampling_rate_hz;
        return distortion ? 4.0 - 1.0 * t * std::cos(s.angle_rad(u)) : 4.0;
      };
      double first = 0.0, last = 0.0, first_model = 0.0, last_model = 0.0;
      for (int u = 0; u < kEnd; ++u) {
        const int v = s.size() - 1 - u;
        ASSERT_TRUE(s.valid(u) && s.valid(v));
        first += s.range_m(u) / kEnd;
        last += s.range_m(v) / kEnd;
        first_model += model(u) / kEnd;
        last_model += model(v) / kEnd;
      }
      measured += (last - first) / seeds;
      expected += (last_model - first_model) / seeds;
    }
    if (distortion) {
      EXPECT_GT(expected, 0.015);
    }
    EXPECT_NEAR(measured, expected, 0.002) << "distortion " << distortion;
  }
}

TEST(SimScannerTest, LifecycleAndErrors) {
  SimScanner scanner = StandingScanner(FlatWall(3.0), PlrfOptions{});
  EXPECT_EQ(scanner.health().state, HealthState::kDown);
  EXPECT_TRUE(absl::IsFailedPrecondition(scanner.NextScan(kNoWait).status()));
  EXPECT_TRUE(absl::IsFailedPrecondition(scanner.Start()));
  ASSERT_TRUE(scanner.Open().ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(scanner.NextScan(kNoWait).status()));
  EXPECT_TRUE(absl::IsInvalidArgument(scanner.Configure({50001.0, 1280.0, 15.0, true})));
  EXPECT_TRUE(absl::IsInvalidArgument(scanner.Configure({50000.0, 3001.0, 15.0, true})));
  EXPECT_TRUE(absl::IsInvalidArgument(scanner.Configure({50000.0, 1280.0, 16.0, true})));
  ASSERT_TRUE(scanner.Configure({16667.0, 2190.0, 15.0, true}).ok());
  EXPECT_NEAR(scanner.device_info().samples_per_revolution, 456.6, 0.1);
  ASSERT_TRUE(scanner.Start().ok());
  EXPECT_EQ(scanner.health().state, HealthState::kOk);
  absl::StatusOr<ScanReading> r = scanner.NextScan(kNoWait);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->scan.size(), 456.6, 1.0);
  EXPECT_EQ(r->sequence, 0);

  ASSERT_TRUE(scanner.Configure({16667.0, 2190.0, 15.0, false}).ok());
  EXPECT_EQ(scanner.health().state, HealthState::kDegraded);
  r = scanner.NextScan(kNoWait);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->scan.num_valid(), 0);  // laser off

  scanner.InjectFault("cable unplugged");
  EXPECT_TRUE(absl::IsUnavailable(scanner.NextScan(kNoWait).status()));
  EXPECT_EQ(scanner.health().state, HealthState::kDown);
  EXPECT_EQ(scanner.health().reason, "cable unplugged");
  scanner.ClearFault();
  EXPECT_TRUE(scanner.NextScan(kNoWait).ok());
  EXPECT_TRUE(scanner.Stop().ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(scanner.NextScan(kNoWait).status()));
}

TEST(SimScannerTest, GoesDownAfterConfiguredScansAndEndsWithTheDrive) {
  SimScannerOptions options;
  options.fault_after_scans = 3;
  SimScanner faulty(Scene{FlatWall(3.0), {}}, Drive::Standing({}, 0.0, 0.0), options);
  ASSERT_TRUE(faulty.Open().ok());
  ASSERT_TRUE(faulty.Start().ok());
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(faulty.NextScan(kNoWait).ok());
  EXPECT_TRUE(absl::IsUnavailable(faulty.NextScan(kNoWait).status()));
  EXPECT_EQ(faulty.health().state, HealthState::kDown);

  SimScanner finite(Scene{FlatWall(3.0), {}}, Drive::Standing({}, 2.0, 1.0), SimScannerOptions{});
  ASSERT_TRUE(finite.Open().ok());
  ASSERT_TRUE(finite.Start().ok());
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(finite.NextScan(kNoWait).ok());
  EXPECT_TRUE(absl::IsOutOfRange(finite.NextScan(kNoWait).status()));
}

TEST(SimScannerTest, RealTimePacingWithAFakeClock) {
  absl::Time now = absl::UnixEpoch();
  ScannerClock clock{[&now] { return now; }, [&now](absl::Duration d) { now += d; }};
  SimScannerOptions options;
  options.real_time = true;
  SimScanner scanner(Scene{FlatWall(3.0), {}}, Drive::Standing({}, 10.0, 1.0), options, clock);
  ASSERT_TRUE(scanner.Open().ok());
  ASSERT_TRUE(scanner.Start().ok());
  const absl::Duration revolution = absl::Seconds(60.0 / 1280.0);
  ASSERT_TRUE(scanner.NextScan(absl::Seconds(1)).ok());  // the first revolution ends
  EXPECT_EQ(now - absl::UnixEpoch(), revolution);
  // The next scan starts 1 s later: a 0.5 s timeout expires first.
  EXPECT_TRUE(absl::IsDeadlineExceeded(scanner.NextScan(absl::Seconds(0.5)).status()));
  ASSERT_TRUE(scanner.NextScan(absl::Seconds(1)).ok());
  EXPECT_EQ(now - absl::UnixEpoch(), absl::Seconds(1) + revolution);
}

TEST(SimScannerTest, SameSeedSameScansPeopleMove) {
  absl::StatusOr<ScenarioSpec> spec = BuiltinScenario("hall_standing");
  ASSERT_TRUE(spec.ok());
  absl::StatusOr<Scene> scene = ParseWorld(spec->world_text);
  ASSERT_TRUE(scene.ok());
  ASSERT_FALSE(scene->people.empty());
  auto run = [&](uint64_t seed, bool people) {
    SimScannerOptions options;
    options.plrf.seed = seed;
    options.simulate_people = people;
    SimScanner scanner(*scene, Drive::Standing(core::Pose2(3.0, 4.5, 0.0), 3.0, 1.0), options);
    std::vector<std::vector<double>> ranges;
    for (const core::Scan& s : TakeScans(scanner, 4)) ranges.push_back(s.ranges_m());
    return ranges;
  };
  EXPECT_EQ(run(5, true), run(5, true));
  EXPECT_NE(run(5, true), run(6, true));
  EXPECT_NE(run(5, true), run(5, false));
}

}  // namespace
}  // namespace panoloc::hw

#include "core/dp_matcher.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <iostream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "core/line_segment.h"
#include "core/matcher_internal.h"
#include "core/pose2.h"
#include "core/reference_matcher.h"
#include "core/relative_localization.h"
#include "core/segment_extractor.h"
#include "hw/polygon_world.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
constexpr double kQRelTol = 1e-9;             // fast vs exhaustive Q_max
constexpr double kRecoveryTransTolM = 0.02;   // the brief: 2 cm
constexpr double kRecoveryRotTolRad = 0.5 * kDeg;
constexpr double kRangeNoiseM = 0.005;        // 5 mm

// ---------------------------------------------------------------------------------------------
// Synthetic segment scans built directly from noisy wall points (fast, any size).

struct WorldWall {
  Eigen::Vector2d a, b;
};

// A segment of `wall` seen from T_world_sensor: a random sub-extent sampled with noise across
// the wall, the points in counter-clockwise order as seen from the sensor.
bool SampleSegment(const WorldWall& wall, const Pose2& T_world_sensor, std::mt19937_64& rng,
                   LineSegment* out) {
  const Pose2 T_sensor_world = T_world_sensor.inverse();
  const Eigen::Vector2d a = T_sensor_world * wall.a;
  const Eigen::Vector2d b = T_sensor_world * wall.b;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double t0 = 0.3 * unit(rng);
  const double t1 = 1.0 - 0.3 * unit(rng);
  const int count = 12 + static_cast<int>(40 * unit(rng));
  const Eigen::Vector2d d = (b - a).normalized();
  const Eigen::Vector2d nrm(-d.y(), d.x());
  if (std::abs(nrm.dot(a)) < 0.3) return false;  // line (nearly) through the sensor
  std::normal_distribution<double> noise(0.0, kRangeNoiseM);
  std::vector<Eigen::Vector2d> pts;
  for (int u = 0; u < count; ++u) {
    const double t = t0 + (t1 - t0) * u / (count - 1);
    pts.push_back(a + t * (b - a) + noise(rng) * nrm);
  }
  // Counter-clockwise as seen from the sensor.
  const Eigen::Vector2d mid = 0.5 * (pts.front() + pts.back());
  const double ref_angle = std::atan2(mid.y(), mid.x());
  std::sort(pts.begin(), pts.end(), [&](const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    return NormalizeAngle(std::atan2(p.y(), p.x()) - ref_angle) <
           NormalizeAngle(std::atan2(q.y(), q.x()) - ref_angle);
  });
  *out = FitLineSegment(pts);
  return true;
}

SegmentScan SampleScan(const std::vector<WorldWall>& walls, const Pose2& T_world_sensor,
                       double keep_probability, int spurious, bool cyclic, std::mt19937_64& rng) {
  SegmentScan scan;
  scan.cyclic = cyclic;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const WorldWall& w : walls) {
    if (unit(rng) > keep_probability) continue;
    LineSegment seg;
    if (SampleSegment(w, T_world_sensor, rng, &seg)) scan.segments.push_back(seg);
  }
  std::uniform_real_distribution<double> coord(-5.0, 5.0);
  for (int s = 0; s < spurious; ++s) {
    const Eigen::Vector2d a(coord(rng), coord(rng));
    const double th = 2.0 * kPi * unit(rng);
    const WorldWall w{a, a + (0.5 + unit(rng)) * Eigen::Vector2d(std::cos(th), std::sin(th))};
    LineSegment seg;
    if (SampleSegment(w, Pose2(), rng, &seg)) scan.segments.push_back(seg);
  }
  std::sort(scan.segments.begin(), scan.segments.end(),
            [](const LineSegment& x, const LineSegment& y) { return x.rho_s_rad < y.rho_s_rad; });
  return scan;
}

// A random world: a few walls, some of them rectilinear (so that P_ij is not trivially small).
std::vector<WorldWall> RandomWalls(int count, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> coord(-6.0, 6.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<WorldWall> walls;
  for (int w = 0; w < count; ++w) {
    const Eigen::Vector2d a(coord(rng), coord(rng));
    const double th = unit(rng) < 0.5 ? 0.5 * kPi * std::floor(4.0 * unit(rng))
                                      : 2.0 * kPi * unit(rng);
    const double len = 1.0 + 3.0 * unit(rng);
    walls.push_back({a, a + len * Eigen::Vector2d(std::cos(th), std::sin(th))});
  }
  return walls;
}

Pose2 RandomPose(std::mt19937_64& rng, double radius_m) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double r = radius_m * std::sqrt(unit(rng));
  const double th = 2.0 * kPi * unit(rng);
  return Pose2(r * std::cos(th), r * std::sin(th), 2.0 * kPi * unit(rng));
}

std::string PairsString(const std::vector<SegmentPair>& pairs) {
  std::string s;
  for (const SegmentPair& p : pairs) absl::StrAppend(&s, "(", p.test, ",", p.ref, ")");
  return s;
}

void ExpectSameResult(const MatchResult& fast, const MatchResult& exhaustive,
                      const std::string& context) {
  ASSERT_EQ(fast.hypotheses.size(), exhaustive.hypotheses.size())
      << context << "\nfast: " << fast.DebugString() << "\nexhaustive: "
      << exhaustive.DebugString();
  for (size_t h = 0; h < fast.hypotheses.size(); ++h) {
    const MatchHypothesis& f = fast.hypotheses[h];
    const MatchHypothesis& e = exhaustive.hypotheses[h];
    EXPECT_NEAR(f.q, e.q, kQRelTol * e.q) << context << " hypothesis " << h;
    EXPECT_EQ(PairsString(f.pairs), PairsString(e.pairs)) << context << " hypothesis " << h;
    EXPECT_EQ(std::vector<int>({f.lock_i, f.lock_j, f.lock_k, f.lock_l}),
              std::vector<int>({e.lock_i, e.lock_j, e.lock_k, e.lock_l}))
        << context << " hypothesis " << h;
  }
  EXPECT_EQ(fast.ambiguous, exhaustive.ambiguous) << context;
}

struct RandomCase {
  SegmentScan test, ref;
  Pose2 T_ref_test;
};

RandomCase MakeRandomCase(uint64_t seed, int max_walls) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> walls_count(3, max_walls);
  const std::vector<WorldWall> walls = RandomWalls(walls_count(rng), rng);
  const Pose2 T_world_ref = RandomPose(rng, 1.0);
  const Pose2 T_world_test = RandomPose(rng, 3.0);
  const int mode = static_cast<int>(seed % 4);  // both cyclic, both linear, mixed
  RandomCase c;
  c.ref = SampleScan(walls, T_world_ref, 0.85, seed % 3 == 0 ? 1 : 0, mode != 1 && mode != 3,
                     rng);
  c.test = SampleScan(walls, T_world_test, 0.85, seed % 5 == 0 ? 1 : 0, mode != 1 && mode != 2,
                      rng);
  c.T_ref_test = T_world_ref.inverse() * T_world_test;
  return c;
}

TEST(DpMatcherTest, FastMatcherEqualsExhaustiveOnRandomizedScans) {
  const MatcherOptions options;
  int with_hypotheses = 0;
  for (uint64_t seed = 1; seed <= 300; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 9);
    const MatchResult fast = MatchScans(c.test, c.ref, options);
    const MatchResult exhaustive = MatchScansExhaustive(c.test, c.ref, options);
    ExpectSameResult(fast, exhaustive, absl::StrCat("seed ", seed));
    with_hypotheses += fast.empty() ? 0 : 1;
    EXPECT_LE(fast.stats.dp_runs, exhaustive.stats.dp_runs);
  }
  EXPECT_GT(with_hypotheses, 250);
}

TEST(DpMatcherTest, FastMatcherEqualsExhaustiveWithGeometricalMeasure) {
  MatcherOptions options;
  options.similarity.measure = SimilarityMeasure::kGeometrical;
  for (uint64_t seed = 1001; seed <= 1100; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 8);
    ExpectSameResult(MatchScans(c.test, c.ref, options),
                     MatchScansExhaustive(c.test, c.ref, options), absl::StrCat("seed ", seed));
  }
}

TEST(DpMatcherTest, FastMatcherEqualsExhaustiveWithPriorAndOtherOptions) {
  for (uint64_t seed = 2001; seed <= 2100; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 9);
    MatcherOptions options;
    options.max_hypotheses = 1 + static_cast<int>(seed % 4);
    options.min_hypothesis_ratio = seed % 2 == 0 ? 0.3 : 0.8;
    options.ambiguity_ratio = 0.85;
    options.angle_gate_rad = seed % 3 == 0 ? 20.0 * kDeg : 6.0 * kDeg;
    if (seed % 2 == 1) {
      MatcherPrior prior;
      prior.T_ref_test = c.T_ref_test * Pose2(0.2, -0.1, 0.05);
      prior.covariance = Eigen::Vector3d(0.25, 0.25, 0.04).asDiagonal();
      options.prior = prior;
    }
    ExpectSameResult(MatchScans(c.test, c.ref, options),
                     MatchScansExhaustive(c.test, c.ref, options), absl::StrCat("seed ", seed));
  }
}

// Adversarial worlds for the fast matcher's bounds (the relaxed supports of its first stage
// and the exact per-lock bounds): only axis-parallel walls, several collinear pieces per line
// and parallel lines a few centimetres to decimetres apart, so that many cells are admitted,
// nearly parallel to the first lock's line, and close to being active.
std::vector<WorldWall> RectilinearWallsWithCollinearPieces(int count, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<double> lines = {-4.0, -1.5, 0.0, 2.5, 4.0};
  for (double& c : lines) c += 0.3 * unit(rng);
  std::vector<WorldWall> walls;
  for (int w = 0; w < count; ++w) {
    const bool horizontal = unit(rng) < 0.5;
    double c = lines[static_cast<size_t>(unit(rng) * lines.size()) % lines.size()];
    if (unit(rng) < 0.3) c += (unit(rng) < 0.5 ? 1.0 : -1.0) * (0.03 + 0.2 * unit(rng));
    const double a = -5.0 + 7.0 * unit(rng);
    const double b = a + 0.8 + 2.0 * unit(rng);
    walls.push_back(horizontal ? WorldWall{{a, c}, {b, c}} : WorldWall{{c, a}, {c, b}});
  }
  return walls;
}

TEST(DpMatcherTest, FastMatcherEqualsExhaustiveOnRectilinearWorldsWithCollinearPieces) {
  int with_hypotheses = 0;
  for (uint64_t seed = 3001; seed <= 3100; ++seed) {
    std::mt19937_64 rng(seed);
    const std::vector<WorldWall> walls = RectilinearWallsWithCollinearPieces(6 + seed % 5, rng);
    const Pose2 T_world_ref = RandomPose(rng, 1.0);
    const Pose2 T_world_test = RandomPose(rng, 2.0);
    const bool cyclic = seed % 3 != 0;
    const SegmentScan ref = SampleScan(walls, T_world_ref, 0.9, 0, cyclic, rng);
    const SegmentScan test = SampleScan(walls, T_world_test, 0.9, 0, cyclic || seed % 2 == 0, rng);
    MatcherOptions options;
    options.min_hypothesis_ratio = seed % 2 == 0 ? 0.5 : 0.8;
    if (seed % 4 == 1) {
      MatcherPrior prior;
      prior.T_ref_test = (T_world_ref.inverse() * T_world_test) * Pose2(0.1, 0.1, -0.03);
      prior.covariance = Eigen::Vector3d(0.5, 0.5, 0.1).asDiagonal();
      options.prior = prior;
    }
    const MatchResult fast = MatchScans(test, ref, options);
    ExpectSameResult(fast, MatchScansExhaustive(test, ref, options), absl::StrCat("seed ", seed));
    with_hypotheses += fast.empty() ? 0 : 1;
  }
  EXPECT_GT(with_hypotheses, 80);
}

// The fast matcher's AVX2 kernels and its scalar ones compute the same operations in the same
// order, so with either the result is bitwise the same, and so is the work done (the stats
// count what the relaxed supports let through). The scalar kernels are also checked against the
// exhaustive matcher, since on a machine with AVX2 every other test runs the AVX2 ones.
class ScalarKernels {
 public:
  ScalarKernels() { matcher_internal::SetAvx2KernelsEnabled(false); }
  ~ScalarKernels() { matcher_internal::SetAvx2KernelsEnabled(true); }
};

void ExpectBitwiseSame(const MatchResult& a, const MatchResult& b, const std::string& context) {
  ASSERT_EQ(a.hypotheses.size(), b.hypotheses.size()) << context;
  for (size_t h = 0; h < a.hypotheses.size(); ++h) {
    const MatchHypothesis& x = a.hypotheses[h];
    const MatchHypothesis& y = b.hypotheses[h];
    EXPECT_EQ(x.q, y.q) << context << " hypothesis " << h;
    EXPECT_EQ(PairsString(x.pairs), PairsString(y.pairs)) << context << " hypothesis " << h;
    EXPECT_EQ(x.T_lock.x(), y.T_lock.x()) << context << " hypothesis " << h;
    EXPECT_EQ(x.T_lock.y(), y.T_lock.y()) << context << " hypothesis " << h;
    EXPECT_EQ(x.T_lock.phi(), y.T_lock.phi()) << context << " hypothesis " << h;
  }
  EXPECT_EQ(a.ambiguous, b.ambiguous) << context;
  EXPECT_EQ(a.stats.start_pairs, b.stats.start_pairs) << context;
  EXPECT_EQ(a.stats.modelled_start_pairs, b.stats.modelled_start_pairs) << context;
  EXPECT_EQ(a.stats.locks, b.stats.locks) << context;
  EXPECT_EQ(a.stats.gathered_locks, b.stats.gathered_locks) << context;
  EXPECT_EQ(a.stats.dp_runs, b.stats.dp_runs) << context;
}

TEST(DpMatcherTest, ScalarAndAvx2KernelsGiveBitwiseTheSameResultAndWork) {
  if (!matcher_internal::Avx2KernelsInUse()) GTEST_SKIP() << "this CPU has no AVX2";
  for (uint64_t seed = 5001; seed <= 5200; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 12);
    MatcherOptions options;
    if (seed % 4 == 0) options.angle_gate_rad = 60.0 * kDeg;
    if (seed % 7 == 0) options.similarity.r_th = 0.9;
    const MatchResult avx2 = MatchScans(c.test, c.ref, options);
    ASSERT_TRUE(matcher_internal::Avx2KernelsInUse());
    const ScalarKernels scalar;
    ASSERT_FALSE(matcher_internal::Avx2KernelsInUse());
    ExpectBitwiseSame(MatchScans(c.test, c.ref, options), avx2, absl::StrCat("seed ", seed));
  }
}

TEST(DpMatcherTest, FastMatcherWithScalarKernelsEqualsExhaustive) {
  const ScalarKernels scalar;
  for (uint64_t seed = 6001; seed <= 6100; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 9);
    MatcherOptions options;
    if (seed % 3 == 0) options.angle_gate_rad = 30.0 * kDeg;
    ExpectSameResult(MatchScans(c.test, c.ref, options),
                     MatchScansExhaustive(c.test, c.ref, options), absl::StrCat("seed ", seed));
  }
}

// A wide angle gate admits pairs whose axes differ by tens of degrees after the first lock (up
// to 60, where the relaxed model of the first stage leaves a cell unconstrained), and moved
// lines that pass behind the sensor (a < 0); a large r_th admits blob-like segments whose axes
// are ill-defined. All of it must stay exact.
TEST(DpMatcherTest, FastMatcherEqualsExhaustiveWithAWideGateAndLargeThreshold) {
  for (uint64_t seed = 4001; seed <= 4100; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 8);
    MatcherOptions options;
    options.angle_gate_rad = (seed % 2 == 0 ? 60.0 : 30.0) * kDeg;
    options.similarity.r_th = seed % 3 == 0 ? 0.9 : 0.35;
    options.min_hypothesis_ratio = 0.4;
    if (seed % 5 == 0) options.similarity.measure = SimilarityMeasure::kGeometrical;
    ExpectSameResult(MatchScans(c.test, c.ref, options),
                     MatchScansExhaustive(c.test, c.ref, options), absl::StrCat("seed ", seed));
  }
}

// ---------------------------------------------------------------------------------------------
// Rendered rooms: PolygonWorld + RenderScan + ExtractSegments.

struct Room {
  hw::PolygonWorld world;
  // Axis-aligned boxes (x0, y0, x1, y1) a sensor must stay out of, with a margin.
  std::vector<Eigen::Vector4d> obstacles;
  Eigen::Vector4d bounds;  // free area for sensor positions
};

void AddBox(Room& room, double x0, double y0, double x1, double y1) {
  room.world.AddRectangle(x0, y0, x1, y1);
  room.obstacles.push_back({x0, y0, x1, y1});
}

// An 9 m x 7 m room with an alcove, a slanted corner and furniture: no symmetry.
Room FurnishedRoom() {
  Room room;
  room.world.AddPolyline({{0.0, 0.0}, {9.0, 0.0}, {9.0, 5.0}, {7.8, 7.0}, {3.0, 7.0},
                          {3.0, 5.8}, {0.0, 5.8}},
                         /*closed=*/true);
  AddBox(room, 0.0, 2.2, 0.6, 3.4);    // cabinet on the west wall
  AddBox(room, 4.2, 0.0, 5.6, 0.5);    // sideboard on the south wall
  AddBox(room, 6.0, 3.0, 6.8, 3.6);    // pillar
  AddBox(room, 8.4, 1.0, 9.0, 1.8);    // shelf on the east wall
  room.world.AddWall({2.0, 4.6}, {3.4, 4.6});  // a free-standing partition
  room.obstacles.push_back({2.0, 4.5, 3.4, 4.7});
  room.bounds = {0.8, 0.8, 8.3, 5.2};
  return room;
}

bool Free(const Room& room, const Eigen::Vector2d& p, double margin_m) {
  if (p.x() < room.bounds[0] || p.y() < room.bounds[1] || p.x() > room.bounds[2] ||
      p.y() > room.bounds[3]) {
    return false;
  }
  for (const Eigen::Vector4d& b : room.obstacles) {
    if (p.x() > b[0] - margin_m && p.x() < b[2] + margin_m && p.y() > b[1] - margin_m &&
        p.y() < b[3] + margin_m) {
      return false;
    }
  }
  return true;
}

SegmentScan RenderSegments(const hw::PolygonWorld& world, const Pose2& T_world_sensor,
                           std::mt19937_64& rng, const hw::RenderOptions& render = {}) {
  const absl::StatusOr<Scan> scan = hw::RenderScan(world, T_world_sensor, render, rng);
  EXPECT_TRUE(scan.ok()) << scan.status();
  if (!scan.ok()) return {};
  const absl::StatusOr<SegmentScan> segs = ExtractSegments(*scan, {});
  EXPECT_TRUE(segs.ok()) << segs.status();
  return segs.ok() ? *segs : SegmentScan{};
}

double TransError(const Pose2& a, const Pose2& b) {
  return (a.translation() - b.translation()).norm();
}
double RotError(const Pose2& a, const Pose2& b) { return std::abs(NormalizeAngle(a.phi() - b.phi())); }

TEST(DpMatcherTest, RecoversDisplacementWithoutInitialGuess) {
  const Room room = FurnishedRoom();
  const MatcherOptions options;
  std::mt19937_64 rng(20240601);
  std::uniform_real_distribution<double> ux(room.bounds[0], room.bounds[2]);
  std::uniform_real_distribution<double> uy(room.bounds[1], room.bounds[3]);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  constexpr int kTrials = 500;
  int recovered = 0;
  std::string failures;
  for (int trial = 0; trial < kTrials; ++trial) {
    Eigen::Vector2d p_ref, p_test;
    do {
      p_ref = {ux(rng), uy(rng)};
    } while (!Free(room, p_ref, 0.3));
    do {
      const double r = 3.0 * std::sqrt(unit(rng));
      const double th = 2.0 * kPi * unit(rng);
      p_test = p_ref + r * Eigen::Vector2d(std::cos(th), std::sin(th));
    } while (!Free(room, p_test, 0.3));
    const Pose2 T_world_ref(p_ref, 2.0 * kPi * unit(rng));
    const Pose2 T_world_test(p_test, 2.0 * kPi * unit(rng));
    const Pose2 truth = T_world_ref.inverse() * T_world_test;
    const SegmentScan ref = RenderSegments(room.world, T_world_ref, rng);
    const SegmentScan test = RenderSegments(room.world, T_world_test, rng);
    const MatchResult result = MatchScans(test, ref, options);
    const bool ok = !result.empty() &&
                    result.hypotheses[0].relative.status == LocalizationStatus::kComplete &&
                    TransError(result.hypotheses[0].relative.T_ref_test, truth) <=
                        kRecoveryTransTolM &&
                    RotError(result.hypotheses[0].relative.T_ref_test, truth) <=
                        kRecoveryRotTolRad;
    if (ok) {
      ++recovered;
    } else if (failures.size() < 4000) {
      absl::StrAppend(&failures, "\ntrial ", trial, " truth ", truth.DebugString(),
                      " m=", test.size(), " n=", ref.size(), ": ", result.DebugString());
    }
  }
  RecordProperty("recovered", recovered);
  EXPECT_GE(recovered, 0.99 * kTrials) << failures;
  std::cout << "recovered " << recovered << " / " << kTrials << std::endl;
}

TEST(DpMatcherTest, FastMatcherEqualsExhaustiveOnRenderedRoomScans) {
  const Room room = FurnishedRoom();
  std::mt19937_64 rng(404);
  const MatcherOptions options;
  for (int trial = 0; trial < 3; ++trial) {
    const Pose2 T_world_ref(Eigen::Vector2d(1.5 + 2.0 * trial, 1.4 + 0.9 * trial), 1.1 * trial);
    const Pose2 T_world_test(Eigen::Vector2d(4.0 + 0.7 * trial, 2.2 + 0.5 * trial), -2.0 + trial);
    const SegmentScan ref = RenderSegments(room.world, T_world_ref, rng);
    const SegmentScan test = RenderSegments(room.world, T_world_test, rng);
    ExpectSameResult(MatchScans(test, ref, options), MatchScansExhaustive(test, ref, options),
                     absl::StrCat("rendered trial ", trial, " m=", test.size(), " n=", ref.size()));
  }
}

// A square room with four-fold symmetric furniture: four equally good transforms, so the
// n best and the ambiguity flag depend on locks whose Q differ only by noise.
TEST(DpMatcherTest, FastMatcherEqualsExhaustiveInASymmetricSquareRoom) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 6.0, 6.0);
  world.AddRectangle(1.0, 1.0, 1.5, 1.5);
  world.AddRectangle(4.5, 1.0, 5.0, 1.5);
  world.AddRectangle(1.0, 4.5, 1.5, 5.0);
  world.AddRectangle(4.5, 4.5, 5.0, 5.0);
  std::mt19937_64 rng(77);
  for (int trial = 0; trial < 3; ++trial) {
    const SegmentScan ref = RenderSegments(world, Pose2(2.6 + 0.2 * trial, 3.1, 0.4 * trial), rng);
    const SegmentScan test = RenderSegments(world, Pose2(3.3, 2.4 + 0.3 * trial, -1.0), rng);
    MatcherOptions options;
    options.max_hypotheses = 4;
    const MatchResult fast = MatchScans(test, ref, options);
    ExpectSameResult(fast, MatchScansExhaustive(test, ref, options),
                     absl::StrCat("square trial ", trial, " m=", test.size(), " n=", ref.size()));
    EXPECT_TRUE(fast.ambiguous) << fast.DebugString();
  }
}

TEST(DpMatcherTest, RectangularRoomGivesTwoAmbiguousHypothesesHalfATurnApart) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 7.0, 4.0);
  std::mt19937_64 rng(5);
  const Pose2 T_world_ref(2.5, 1.6, 0.3);
  const Pose2 T_world_test(4.1, 2.3, -1.2);
  const SegmentScan ref = RenderSegments(world, T_world_ref, rng);
  const SegmentScan test = RenderSegments(world, T_world_test, rng);
  const MatchResult result = MatchScans(test, ref, MatcherOptions{});
  ASSERT_GE(result.hypotheses.size(), 2u) << result.DebugString();
  EXPECT_TRUE(result.ambiguous) << result.DebugString();
  const Pose2 truth = T_world_ref.inverse() * T_world_test;
  // The twin: the test pose mirrored through the room's centre.
  const Pose2 mirror = Pose2(7.0, 4.0, kPi);  // (x, y) -> (7 - x, 4 - y), phi + pi
  const Pose2 twin = T_world_ref.inverse() * mirror * T_world_test;
  const Pose2& first = result.hypotheses[0].relative.T_ref_test;
  const Pose2& second = result.hypotheses[1].relative.T_ref_test;
  EXPECT_NEAR(std::abs(NormalizeAngle(first.phi() - second.phi())), kPi, 1.0 * kDeg)
      << result.DebugString();
  const bool first_is_truth = TransError(first, truth) < 0.05;
  const Pose2& t_hyp = first_is_truth ? first : second;
  const Pose2& w_hyp = first_is_truth ? second : first;
  EXPECT_LT(TransError(t_hyp, truth), 0.05) << result.DebugString();
  EXPECT_LT(TransError(w_hyp, twin), 0.05) << result.DebugString();
}

TEST(DpMatcherTest, SwappingTestAndReferenceGivesTheInverseTransform) {
  const Room room = FurnishedRoom();
  std::mt19937_64 rng(77);
  const MatcherOptions options;
  for (int trial = 0; trial < 10; ++trial) {
    const Pose2 T_world_a(Eigen::Vector2d(2.0 + 0.4 * trial, 1.5 + 0.2 * trial), 0.7 * trial);
    const Pose2 T_world_b(Eigen::Vector2d(5.5 - 0.2 * trial, 3.8 - 0.1 * trial), -0.4 * trial);
    const SegmentScan a = RenderSegments(room.world, T_world_a, rng);
    const SegmentScan b = RenderSegments(room.world, T_world_b, rng);
    const MatchResult ab = MatchScans(a, b, options);
    const MatchResult ba = MatchScans(b, a, options);
    ASSERT_FALSE(ab.empty());
    ASSERT_FALSE(ba.empty());
    const Pose2 T_b_a = ab.hypotheses[0].relative.T_ref_test;
    const Pose2 T_a_b = ba.hypotheses[0].relative.T_ref_test;
    const Pose2 round_trip = T_b_a * T_a_b;
    EXPECT_LT(round_trip.translation().norm(), 0.01) << ab.DebugString() << ba.DebugString();
    EXPECT_LT(std::abs(round_trip.phi()), 0.2 * kDeg);
    EXPECT_NEAR(ab.q_max(), ba.q_max(), 0.05 * ab.q_max());
  }
}

TEST(DpMatcherTest, LongCorridorGivesPartialLocalizationAcrossTheCorridor) {
  hw::PolygonWorld world;
  world.AddWall({-40.0, 0.0}, {40.0, 0.0});
  world.AddWall({-40.0, 2.2}, {40.0, 2.2});
  std::mt19937_64 rng(9);
  const Pose2 T_world_ref(0.0, 0.9, 0.2);
  const Pose2 T_world_test(1.5, 1.3, -0.3);
  const SegmentScan ref = RenderSegments(world, T_world_ref, rng);
  const SegmentScan test = RenderSegments(world, T_world_test, rng);
  const MatchResult result = MatchScans(test, ref, MatcherOptions{});
  ASSERT_FALSE(result.empty()) << result.DebugString();
  // Across the corridor = the world's y axis, seen in the reference frame.
  const Eigen::Vector2d across = T_world_ref.inverse().rotation() * Eigen::Vector2d::UnitY();
  const Pose2 truth = T_world_ref.inverse() * T_world_test;
  // Shifts along the corridor are undetermined, so they are one hypothesis; the corridor is also
  // symmetric under a half turn, which gives a second, equally good one.
  EXPECT_EQ(result.hypotheses.size(), 2u) << result.DebugString();
  EXPECT_TRUE(result.ambiguous) << result.DebugString();
  int with_true_rotation = 0;
  for (const MatchHypothesis& h : result.hypotheses) {
    EXPECT_EQ(h.relative.status, LocalizationStatus::kPartial) << result.DebugString();
    EXPECT_GT(std::abs(h.relative.well_determined_direction.dot(across)), std::cos(2.0 * kDeg))
        << result.DebugString();
    if (RotError(h.relative.T_ref_test, truth) > 0.5 * kDeg) continue;
    ++with_true_rotation;
    EXPECT_NEAR(h.relative.well_determined_offset_m,
                h.relative.well_determined_direction.dot(truth.translation()), 0.02)
        << result.DebugString();
  }
  EXPECT_EQ(with_true_rotation, 1) << result.DebugString();
}

SegmentScan ScanOfWalls(const std::vector<WorldWall>& walls, const Pose2& T_world_sensor,
                        uint64_t seed) {
  std::mt19937_64 rng(seed);
  return SampleScan(walls, T_world_sensor, 1.0, 0, true, rng);
}

void ExpectFiniteOrAbsent(const MatchResult& result) {
  for (const MatchHypothesis& h : result.hypotheses) {
    EXPECT_TRUE(std::isfinite(h.q));
    EXPECT_TRUE(std::isfinite(h.relative.T_ref_test.x()));
    EXPECT_TRUE(std::isfinite(h.relative.T_ref_test.y()));
    EXPECT_TRUE(std::isfinite(h.relative.T_ref_test.phi()));
    EXPECT_TRUE(h.relative.covariance.allFinite());
  }
}

TEST(DpMatcherTest, EmptyScansGiveNoHypothesis) {
  const SegmentScan empty;
  const SegmentScan some = ScanOfWalls({{{2, -1}, {2, 1}}, {{-1, 2}, {1, 2}}}, Pose2(), 1);
  const MatcherOptions options;
  EXPECT_TRUE(MatchScans(empty, empty, options).empty());
  EXPECT_TRUE(MatchScans(empty, some, options).empty());
  EXPECT_TRUE(MatchScans(some, empty, options).empty());
  EXPECT_TRUE(MatchScansExhaustive(empty, some, options).empty());
}

TEST(DpMatcherTest, OneSegmentGivesNoHypothesis) {
  const SegmentScan one = ScanOfWalls({{{2, -1}, {2, 1}}}, Pose2(), 2);
  const SegmentScan two = ScanOfWalls({{{2, -1}, {2, 1}}, {{-1, 2}, {1, 2}}}, Pose2(), 3);
  ASSERT_EQ(one.size(), 1);
  const MatcherOptions options;
  EXPECT_TRUE(MatchScans(one, one, options).empty());
  EXPECT_TRUE(MatchScans(one, two, options).empty());
  EXPECT_TRUE(MatchScansExhaustive(two, one, options).empty());
}

TEST(DpMatcherTest, AllParallelSegmentsGivePartialOrNothingAndNeverNaN) {
  const std::vector<WorldWall> walls = {
      {{-3, 1.5}, {-0.5, 1.5}}, {{0.5, 1.5}, {3, 1.5}}, {{-2, -1.0}, {2.5, -1.0}},
      {{-1, 3.0}, {1, 3.0}}};
  const SegmentScan ref = ScanOfWalls(walls, Pose2(0.0, 0.0, 0.4), 4);
  const SegmentScan test = ScanOfWalls(walls, Pose2(0.3, 0.1, -0.8), 5);
  const MatchResult result = MatchScans(test, ref, MatcherOptions{});
  ExpectFiniteOrAbsent(result);
  for (const MatchHypothesis& h : result.hypotheses) {
    EXPECT_NE(h.relative.status, LocalizationStatus::kComplete) << result.DebugString();
  }
  ExpectSameResult(result, MatchScansExhaustive(test, ref, MatcherOptions{}), "parallel");
}

TEST(DpMatcherTest, DegenerateSegmentsNeverCrashOrGiveNaN) {
  SegmentScan scan;
  scan.cyclic = true;
  for (int s = 0; s < 4; ++s) {
    LineSegment seg;  // zero extent, zero covariance, no points
    seg.alpha_rad = 0.5 * s;
    seg.v2 = Eigen::Vector2d(std::cos(seg.alpha_rad), std::sin(seg.alpha_rad));
    seg.v1 = Eigen::Vector2d(-seg.v2.y(), seg.v2.x());
    seg.a_m = 1.0;
    seg.num_points = s;
    scan.segments.push_back(seg);
  }
  const MatchResult fast = MatchScans(scan, scan, MatcherOptions{});
  ExpectFiniteOrAbsent(fast);
  ExpectSameResult(fast, MatchScansExhaustive(scan, scan, MatcherOptions{}), "degenerate");
}

TEST(DpMatcherTest, PriorRulesOutTheWrongOfTwoSymmetricHypotheses) {
  hw::PolygonWorld world;
  world.AddRectangle(0.0, 0.0, 7.0, 4.0);
  std::mt19937_64 rng(15);
  const Pose2 T_world_ref(2.5, 1.6, 0.3);
  const Pose2 T_world_test(4.1, 2.3, -1.2);
  const SegmentScan ref = RenderSegments(world, T_world_ref, rng);
  const SegmentScan test = RenderSegments(world, T_world_test, rng);
  const Pose2 truth = T_world_ref.inverse() * T_world_test;
  MatcherOptions options;
  MatcherPrior prior;
  prior.T_ref_test = truth * Pose2(0.3, -0.2, 0.1);  // a rough odometry guess
  prior.covariance = Eigen::Vector3d(0.5 * 0.5, 0.5 * 0.5, 0.2 * 0.2).asDiagonal();
  options.prior = prior;
  const Pose2 twin = T_world_ref.inverse() * Pose2(7.0, 4.0, kPi) * T_world_test;
  ASSERT_TRUE(MatchScans(test, ref, MatcherOptions{}).ambiguous);  // without the prior
  const MatchResult result = MatchScans(test, ref, options);
  ASSERT_FALSE(result.empty());
  EXPECT_FALSE(result.ambiguous) << result.DebugString();
  EXPECT_LT(TransError(result.hypotheses[0].relative.T_ref_test, truth), 0.02)
      << result.DebugString();
  for (const MatchHypothesis& h : result.hypotheses) {
    EXPECT_GT(RotError(h.T_lock, twin), 30.0 * kDeg) << result.DebugString();
  }
  ExpectSameResult(result, MatchScansExhaustive(test, ref, options), "prior");
}

TEST(DpMatcherTest, MatchAgainstReferencesRanksTheNearestPlaceFirst) {
  const Room room = FurnishedRoom();
  std::mt19937_64 rng(31);
  std::vector<SegmentScan> refs;
  const std::vector<Pose2> places = {Pose2(1.5, 1.5, 0.0), Pose2(7.5, 4.5, 1.0),
                                     Pose2(4.0, 3.0, 2.0), Pose2(7.0, 1.2, -1.0)};
  for (const Pose2& p : places) refs.push_back(RenderSegments(room.world, p, rng));
  // An unrelated place: a plain rectangle.
  hw::PolygonWorld other;
  other.AddRectangle(0, 0, 3, 12);
  refs.push_back(RenderSegments(other, Pose2(1.5, 6.0, 0.0), rng));
  std::vector<const SegmentScan*> ptrs;
  for (const SegmentScan& r : refs) ptrs.push_back(&r);
  ptrs.push_back(nullptr);
  const Pose2 T_world_test(4.3, 3.2, 2.5);
  const SegmentScan test = RenderSegments(room.world, T_world_test, rng);
  const std::vector<RankedMatch> ranked = MatchAgainstReferences(test, ptrs, MatcherOptions{});
  ASSERT_EQ(ranked.size(), ptrs.size());
  EXPECT_EQ(ranked[0].ref_index, 2);
  for (size_t r = 1; r < ranked.size(); ++r) EXPECT_LE(ranked[r].q_max(), ranked[r - 1].q_max());
  EXPECT_EQ(ranked.back().ref_index, 5);  // the null entry
  EXPECT_EQ(ranked.back().q_max(), 0.0);
  const Pose2 truth = places[2].inverse() * T_world_test;
  EXPECT_LT(TransError(ranked[0].result.hypotheses[0].relative.T_ref_test, truth), 0.02);
}

// MatchAgainstReferences shares a pruning floor across the set (dp_matcher.h): every reference
// within min_hypothesis_ratio of the best must come out exactly as MatchScans gives it (hence as
// the exhaustive matcher), and a reference flagged incomplete must really lie below the ratio.
// With several threads (the first reference alone, then the others shared out, each thread with
// its own running best) the same must hold and the ranking of the complete references must be
// that of one thread.
class MatchAgainstReferencesTest : public ::testing::TestWithParam<int> {};

TEST_P(MatchAgainstReferencesTest, ExactForEveryReferenceWithinTheRatioOfTheBest) {
  MatcherOptions options;
  options.num_threads = GetParam();
  MatcherOptions one_thread = options;
  one_thread.num_threads = 1;
  int incomplete = 0;
  for (uint64_t seed = 1; seed <= 40; ++seed) {
    const RandomCase c = MakeRandomCase(seed, 9);
    // The true reference, unrelated places, and the test scan itself (the best possible match)
    // in varying positions so that the floor rises at different times.
    std::vector<SegmentScan> refs = {MakeRandomCase(seed + 5000, 9).ref, c.ref,
                                     MakeRandomCase(seed + 7000, 6).ref};
    refs.insert(refs.begin() + static_cast<int>(seed % 4), c.test);
    std::vector<const SegmentScan*> ptrs;
    for (const SegmentScan& r : refs) ptrs.push_back(&r);
    const std::vector<RankedMatch> ranked = MatchAgainstReferences(c.test, ptrs, options);
    ASSERT_EQ(ranked.size(), refs.size());
    const double best = ranked.front().q_max();
    const std::vector<RankedMatch> sequential = MatchAgainstReferences(c.test, ptrs, one_thread);
    for (size_t r = 0; r < ranked.size() && sequential[r].complete; ++r) {
      ASSERT_TRUE(ranked[r].complete) << "seed " << seed << " rank " << r;
      EXPECT_EQ(ranked[r].ref_index, sequential[r].ref_index) << "seed " << seed << " rank " << r;
      EXPECT_EQ(ranked[r].q_max(), sequential[r].q_max()) << "seed " << seed << " rank " << r;
    }
    for (size_t r = 0; r < ranked.size(); ++r) {
      const RankedMatch& rm = ranked[r];
      const MatchResult alone = MatchScans(c.test, refs[rm.ref_index], options);
      const std::string context = absl::StrCat("seed ", seed, " ref ", rm.ref_index);
      if (r > 0) {
        EXPECT_LE(rm.q_max(), ranked[r - 1].q_max()) << context;
      }
      if (alone.q_max() >= options.min_hypothesis_ratio * best) {
        EXPECT_TRUE(rm.complete) << context;
      }
      if (rm.complete) {
        ExpectSameResult(rm.result, alone, context);
        EXPECT_EQ(rm.q_max_bound, rm.q_max()) << context;
      } else {
        ++incomplete;
        EXPECT_LT(alone.q_max(), options.min_hypothesis_ratio * best) << context;
        EXPECT_LE(alone.q_max(), rm.q_max_bound) << context;
        EXPECT_LE(rm.q_max(), alone.q_max()) << context;
      }
    }
    EXPECT_TRUE(ranked.front().complete) << "seed " << seed;
  }
  EXPECT_GT(incomplete, 0);  // the floor did cut some searches short
}

INSTANTIATE_TEST_SUITE_P(Threads, MatchAgainstReferencesTest, ::testing::Values(1, 2, 3),
                         [](const ::testing::TestParamInfo<int>& info) {
                           return absl::StrCat(info.param, "Threads");
                         });

TEST(DpMatcherTest, DefaultOptionsArePinnedAndValid) {
  const MatcherOptions options;
  EXPECT_TRUE(Validate(options).ok());
  EXPECT_DOUBLE_EQ(options.angle_gate_rad, 10.0 * kDeg);
  EXPECT_DOUBLE_EQ(options.min_lock_angle_rad, 5.0 * kDeg);
  EXPECT_EQ(options.max_hypotheses, 3);
  EXPECT_DOUBLE_EQ(options.min_hypothesis_ratio, 0.8);
  EXPECT_DOUBLE_EQ(options.ambiguity_ratio, 0.9);
  EXPECT_DOUBLE_EQ(options.distinct_translation_m, 0.25);
  EXPECT_DOUBLE_EQ(options.distinct_rotation_rad, 10.0 * kDeg);
  EXPECT_FALSE(options.prior.has_value());
  EXPECT_EQ(options.num_threads, 1);
  MatcherOptions no_threads;
  no_threads.num_threads = 0;
  EXPECT_EQ(Validate(no_threads).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(options.similarity.measure, SimilarityMeasure::kStatistical);
  EXPECT_NEAR(MatcherPrior{}.gate_chi2, 11.345, 1e-3);
}

TEST(DpMatcherTest, ValidateRejectsBadOptions) {
  const auto bad = [](auto mutate) {
    MatcherOptions o;
    mutate(o);
    return !Validate(o).ok();
  };
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.angle_gate_rad = 0.0; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.angle_gate_rad = 2.0; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.min_lock_angle_rad = -0.1; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.max_hypotheses = 0; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.min_hypothesis_ratio = 0.95; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.ambiguity_ratio = 1.5; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.distinct_translation_m = 0.0; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.distinct_rotation_rad = NAN; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) { o.similarity.r_th = -1.0; }));
  EXPECT_TRUE(bad([](MatcherOptions& o) {
    o.prior = MatcherPrior{};
    o.prior->covariance(2, 2) = -1.0;
  }));
  EXPECT_TRUE(bad([](MatcherOptions& o) {
    o.prior = MatcherPrior{};
    o.prior->gate_chi2 = 0.0;
  }));
}

}  // namespace
}  // namespace panoloc::core

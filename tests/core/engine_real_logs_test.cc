// The engine in MAPPING on real SICK logs (issue 5, item 7): the Radish CARMEN logs (the
// tests/data excerpts always; the full logs when the data directory is present). The laser is
// the only input, as in chapter 7; the log's SLAM-corrected poses are the reference.
//
// Keyframes. A keyframe is the first scan of the log and then every scan whose reference pose
// has moved at least kKeyframeDistanceM or turned at least kKeyframeAngleRad since the last
// keyframe. The intel and ACES logs are already thinned to keyframes (consecutive scans 0.55 m
// and 0.74 m, 18 and 15 degrees apart on average), so nearly every scan is one; Freiburg 079
// keeps every 9 cm, which the rule thins to about a third of its scans.
//
// The measure. For two consecutive keyframes that the engine localized completely in the same
// coordinate system, the displacement between their estimates, X_{k-1}^-1 X_k (6.28), is compared
// with that of the reference poses: E = D_ref^-1 D_est, the translation error |t(E)| and the
// rotation error |phi(E)|. Pairs across a new coordinate system (6.4.2, case 2) or with a
// partial or lost scan have no estimated displacement; they are counted, and at least
// kMinEvaluatedFraction of the pairs must be evaluated, so the test cannot pass by localizing
// nothing.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "tests/core/relocalization_testing.h"

namespace panoloc::core {
namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;
constexpr double kKeyframeDistanceM = 0.25;
constexpr double kKeyframeAngleRad = 10.0 * kDeg;
// A rejoin is wrong when the pose relative to the matched node misses the reference by more.
constexpr double kRejoinToleranceM = 0.5;
constexpr double kRejoinToleranceRad = 5.0 * kDeg;

// Bounds per log, from what was measured with SickMappingOptions (Release; printed by each
// test, and in the closing note of issue 5) with a margin of about 1.5: they catch a regression
// (a wrong match moves a keyframe by metres or tens of degrees and lifts the percentiles far
// above them), not noise. The evaluated fraction guards against passing by localizing little.
struct Bounds {
  double min_evaluated_fraction;
  double max_p95_translation_m;
  double max_p95_rotation_rad;
  double max_mean_translation_m;
  double max_mean_rotation_rad;
};

struct LogCase {
  std::string file;
  Bounds bounds;
};

std::ostream& operator<<(std::ostream& os, const LogCase& c) { return os << c.file; }

struct Keyframe {
  SegmentScan segments;
  Pose2 reference;  // the log's corrected laser pose
  int scan_index = 0;
};

struct LogKeyframes {
  int scans = 0;
  std::vector<Keyframe> keyframes;
};

// Reads a log and selects its keyframes (see the file comment); at most `max_keyframes`.
LogKeyframes LoadKeyframes(const std::string& path, int max_keyframes) {
  LogKeyframes out;
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  EXPECT_TRUE(log.ok()) << path << ": " << log.status();
  if (!log.ok()) return out;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    const int index = out.scans++;
    if (static_cast<int>(out.keyframes.size()) >= max_keyframes) continue;
    if (!out.keyframes.empty()) {
      const Pose2 moved = Pose2::Between(out.keyframes.back().reference, laser->laser_pose);
      if (moved.translation().norm() < kKeyframeDistanceM &&
          std::abs(moved.phi()) < kKeyframeAngleRad) {
        continue;
      }
    }
    absl::StatusOr<SegmentScan> segments = ExtractSegments(laser->scan);
    EXPECT_TRUE(segments.ok()) << path << " scan " << index << ": " << segments.status();
    if (!segments.ok()) continue;
    out.keyframes.push_back({*std::move(segments), laser->laser_pose, index});
  }
  return out;
}

double Percentile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const size_t i = std::min(values.size() - 1, static_cast<size_t>(p * values.size()));
  return values[i];
}

double Mean(const std::vector<double>& values) {
  double sum = 0.0;
  for (double v : values) sum += v;
  return values.empty() ? 0.0 : sum / values.size();
}

struct Evaluation {
  int scans = 0;
  int keyframes = 0;
  int complete = 0, partial = 0, lost = 0, predicted = 0, ambiguous = 0;
  int nodes = 0, frames = 0;
  int pairs = 0;          // consecutive keyframe pairs
  int new_frame_pairs = 0;  // the second keyframe started or switched coordinate system
  std::vector<double> translation_errors_m, rotation_errors_rad;
  // Switches to a frame that already existed (rejoining a mapped place, EngineOptions::
  // rejoin_similarity, or a global relocalization), and those whose pose relative to the matched
  // node disagrees with the reference by more than kRejoinTolerance*.
  int rejoins = 0, wrong_rejoins = 0;

  void Print(const std::string& name) const {
    std::printf(
        "%s: %d scans, %d keyframes (%d complete, %d partial, %d lost, %d predicted, %d "
        "ambiguous), %d nodes, %d frames; "
        "%zu of %d keyframe pairs evaluated (%d across frames); translation error mean %.4f m, "
        "p95 %.4f m, max %.4f m; rotation error mean %.3f deg, p95 %.3f deg, max %.3f deg; "
        "%d rejoins of existing frames, %d wrong\n",
        name.c_str(), scans, keyframes, complete, partial, lost, predicted, ambiguous, nodes,
        frames,
        translation_errors_m.size(), pairs, new_frame_pairs, Mean(translation_errors_m),
        Percentile(translation_errors_m, 0.95), Percentile(translation_errors_m, 1.0),
        Mean(rotation_errors_rad) / kDeg, Percentile(rotation_errors_rad, 0.95) / kDeg,
        Percentile(rotation_errors_rad, 1.0) / kDeg, rejoins, wrong_rejoins);
  }
};

// The engine configured for a 180 degree SICK with 0.5 to 1 degree resolution in cluttered
// office buildings, laser only. Measured on these logs with the matcher's defaults:
// - The normalised similarity Q / min(m, n) of correct matches of consecutive keyframes is 0.2
//   to 0.5 (clutter segments without a partner), not the 0.8 of the panoramic laboratory scans,
//   so the similarity thresholds of EngineOptions, chosen for the PLRF, recognize nothing and
//   every keyframe became a new coordinate system (Freiburg: 1306 frames for 1604 nodes).
// - With two or three segments per scan (the intel corridors) two-pair locks fit wrong places
//   by metres, and in rectilinear buildings the 90 degree twin can outscore the truth: at least
//   three pairs for a localization, and the plausibility gate (5.1.2) on the last pose with the
//   motion between keyframes (at most 1.2 m and about 30 degrees in these logs).
// The preset for 180 degree scanners; the bounds above were measured with it.
EngineOptions SickMappingOptions() {
  SensorInfo sick;
  sick.field_of_view_rad = 180.0 * kDeg;
  sick.angular_resolution_rad = 1.0 * kDeg;
  return EngineOptionsForSensor(sick, EngineMode::kMapping);
}

// MAPPING over the keyframes, laser only; every Process call must succeed.
Evaluation RunMapping(const LogKeyframes& log) {
  Evaluation ev;
  ev.scans = log.scans;
  ev.keyframes = static_cast<int>(log.keyframes.size());
  absl::StatusOr<Engine> engine = Engine::Create(SickMappingOptions());
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (!engine.ok()) return ev;
  const bool verbose = std::getenv("PANOLOC_REAL_LOG_VERBOSE") != nullptr;
  std::optional<PoseEstimate> previous;
  std::map<NodeId, size_t> keyframe_of_node;
  for (size_t k = 0; k < log.keyframes.size(); ++k) {
    const Keyframe& kf = log.keyframes[k];
    absl::StatusOr<PoseEstimate> e = engine->Process(kf.segments);
    EXPECT_TRUE(e.ok()) << "keyframe " << k << " (scan " << kf.scan_index << "): " << e.status();
    if (!e.ok()) break;
    switch (e->status) {
      case PoseStatus::kComplete:
        ++ev.complete;
        break;
      case PoseStatus::kPartial:
        ++ev.partial;
        break;
      case PoseStatus::kLost:
        ++ev.lost;
        break;
      case PoseStatus::kPredicted:
        ++ev.predicted;
        break;
      case PoseStatus::kAmbiguous:
        ++ev.ambiguous;
        break;
    }
    if (e->new_node.has_value()) keyframe_of_node[*e->new_node] = k;
    if (k > 0 && e->status == PoseStatus::kComplete && !e->new_frame.has_value() &&
        e->frame != previous->frame && keyframe_of_node.contains(e->node)) {
      // Against the node's own keyframe: X_node^-1 X_k against the references.
      ++ev.rejoins;
      const Node& node = *engine->map().FindNode(e->node);
      const Pose2 d_est = Pose2::Between(node.pose, e->pose);
      const Pose2 d_ref =
          Pose2::Between(log.keyframes[keyframe_of_node[e->node]].reference, kf.reference);
      const Pose2 err = d_ref.inverse() * d_est;
      const bool wrong = err.translation().norm() > kRejoinToleranceM ||
                         std::abs(err.phi()) > kRejoinToleranceRad;
      if (wrong) ++ev.wrong_rejoins;
      if (verbose) {
        std::printf("  kf %4zu rejoins node %lld (kf %zu): err %.3f m %.2f deg%s\n", k,
                    static_cast<long long>(e->node),
                    keyframe_of_node[e->node], err.translation().norm(),
                    std::abs(err.phi()) / kDeg, wrong ? " WRONG" : "");
      }
    }
    if (k > 0) {
      ++ev.pairs;
      if (e->new_frame.has_value() || e->frame != previous->frame) ++ev.new_frame_pairs;
      if (e->status == PoseStatus::kComplete && previous->status == PoseStatus::kComplete &&
          e->frame == previous->frame && !e->new_frame.has_value()) {
        const Pose2 d_est = Pose2::Between(previous->pose, e->pose);
        const Pose2 d_ref = Pose2::Between(log.keyframes[k - 1].reference, kf.reference);
        const Pose2 err = d_ref.inverse() * d_est;
        ev.translation_errors_m.push_back(err.translation().norm());
        ev.rotation_errors_rad.push_back(std::abs(err.phi()));
        if (verbose) {
          std::printf("  kf %4zu scan %4d seg %2d err %.4f m %.3f deg ref d %.3f m %.2f deg %s\n",
                      k, kf.scan_index, kf.segments.size(), err.translation().norm(),
                      std::abs(err.phi()) / kDeg, d_ref.translation().norm(),
                      d_ref.phi() / kDeg, e->DebugString().c_str());
        }
      } else if (verbose) {
        std::printf("  kf %4zu scan %4d seg %2d not evaluated: %s\n", k, kf.scan_index,
                    kf.segments.size(), e->DebugString().c_str());
      }
    }
    previous = *std::move(e);
  }
  ev.nodes = engine->map().num_nodes();
  ev.frames = engine->map().num_frames();
  return ev;
}

void ExpectAgreesWithReference(const Evaluation& ev, const std::string& name, const Bounds& b) {
  ev.Print(name);
  ASSERT_GT(ev.pairs, 0) << name;
  EXPECT_GE(static_cast<double>(ev.translation_errors_m.size()) / ev.pairs,
            b.min_evaluated_fraction)
      << name;
  EXPECT_LT(Percentile(ev.translation_errors_m, 0.95), b.max_p95_translation_m) << name;
  EXPECT_LT(Percentile(ev.rotation_errors_rad, 0.95), b.max_p95_rotation_rad) << name;
  EXPECT_LT(Mean(ev.translation_errors_m), b.max_mean_translation_m) << name;
  EXPECT_LT(Mean(ev.rotation_errors_rad), b.max_mean_rotation_rad) << name;
  EXPECT_GT(ev.nodes, 1) << name;
}

// The excerpts: the first 60 scans of each log.
class ExcerptMappingTest : public ::testing::TestWithParam<LogCase> {};

TEST_P(ExcerptMappingTest, KeyframeDisplacementsAgreeWithReference) {
  const LogKeyframes log =
      LoadKeyframes(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/" + GetParam().file, 1 << 30);
  ASSERT_EQ(log.scans, 60);
  ASSERT_GE(log.keyframes.size(), 15u);
  ExpectAgreesWithReference(RunMapping(log), GetParam().file, GetParam().bounds);
}

// Measured: intel 35 of 58 pairs, mean 0.080 m / 0.81 deg, p95 0.344 m / 2.95 deg; ACES 11 of
// 58 (a corridor: mostly partial), 0.136 m / 0.63 deg, 0.936 m / 1.55 deg; Freiburg 16 of 16,
// 0.022 m / 0.52 deg, 0.045 m / 1.20 deg. With 11 to 35 samples the p95 is nearly the maximum.
INSTANTIATE_TEST_SUITE_P(
    RadishExcerpts, ExcerptMappingTest,
    ::testing::Values(LogCase{"intel-excerpt.log.gz", {0.45, 0.5, 4.5 * kDeg, 0.15, 1.3 * kDeg}},
                      LogCase{"aces-excerpt.log.gz", {0.12, 1.4, 2.5 * kDeg, 0.2, 1.0 * kDeg}},
                      LogCase{"freiburg-079-excerpt.log.gz",
                              {0.8, 0.08, 2.0 * kDeg, 0.04, 0.8 * kDeg}}));

// The full logs, every keyframe: about 15 s in a Release build (Freiburg 12 s), so no limit is
// needed; PANOLOC_REAL_LOG_MAX_KEYFRAMES limits the keyframes for a quick look (the bounds are
// then not meaningful).
constexpr int kDefaultMaxKeyframes = 1 << 30;

class FullLogMappingTest : public ::testing::TestWithParam<LogCase> {};

TEST_P(FullLogMappingTest, KeyframeDisplacementsAgreeWithReference) {
  const std::filesystem::path path = std::filesystem::path(testing::DataDir()) / "radish" / GetParam().file;
  if (!std::filesystem::exists(path)) {
    GTEST_SKIP() << path << " is absent; set PANOLOC_DATA_DIR to the directory holding radish/";
  }
  int max_keyframes = kDefaultMaxKeyframes;
  if (const char* env = std::getenv("PANOLOC_REAL_LOG_MAX_KEYFRAMES"); env != nullptr) {
    max_keyframes = std::max(2, std::atoi(env));
  }
  const LogKeyframes log = LoadKeyframes(path.string(), max_keyframes);
  ASSERT_GT(log.scans, 400);
  ExpectAgreesWithReference(RunMapping(log), GetParam().file, GetParam().bounds);
}

// Measured: intel 584 of 904 pairs, mean 0.044 m / 0.64 deg, p95 0.139 m / 1.80 deg; ACES 155
// of 438 (long corridors: partial, and new frames after them), 0.095 m / 0.82 deg, 0.353 m /
// 2.78 deg; Freiburg 1175 of 1606, 0.036 m / 0.70 deg, 0.083 m / 1.87 deg.
INSTANTIATE_TEST_SUITE_P(
    Radish, FullLogMappingTest,
    ::testing::Values(LogCase{"intel-corrected.log.gz", {0.5, 0.25, 3.0 * kDeg, 0.08, 1.0 * kDeg}},
                      LogCase{"aces-corrected.log.gz", {0.25, 0.6, 4.5 * kDeg, 0.15, 1.3 * kDeg}},
                      LogCase{"freiburg-079-corrected.log.gz",
                              {0.6, 0.15, 3.0 * kDeg, 0.06, 1.1 * kDeg}}));

}  // namespace
}  // namespace panoloc::core

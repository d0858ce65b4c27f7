#include "tests/core/relocalization_testing.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "absl/time/time.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "hw/platform.h"
#include "hw/scenario.h"
#include "hw/sim_scanner.h"

namespace panoloc::core::testing {

std::string DataDir() {
  if (const char* env = std::getenv("PANOLOC_DATA_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return PANOLOC_SOURCE_DIR "/../shared/data";
}
namespace {

// RecallTable::same_place: the tolerances of "the same place".
constexpr double kSamePlaceM = 0.3;
constexpr double kSamePlaceRad = 0.08726646259971647;  // 5 degrees

}  // namespace

std::vector<SimulatedStep> SimulateScenario(const std::string& scenario,
                                            const std::string& path_text) {
  std::vector<SimulatedStep> steps;
  absl::StatusOr<hw::ScenarioSpec> spec = hw::BuiltinScenario(scenario);
  EXPECT_TRUE(spec.ok()) << spec.status();
  if (!spec.ok()) return steps;
  absl::StatusOr<hw::Scene> scene = hw::ParseWorld(spec->world_text);
  absl::StatusOr<hw::Path> path = hw::ParsePath(path_text.empty() ? spec->path_text : path_text);
  EXPECT_TRUE(scene.ok() && path.ok());
  if (!scene.ok() || !path.ok()) return steps;
  absl::StatusOr<hw::Drive> drive = hw::SimulateDrive(*path, {});
  EXPECT_TRUE(drive.ok()) << drive.status();
  if (!drive.ok()) return steps;
  hw::SimScannerOptions options;
  options.plrf.sampling_rate_hz = spec->sampling_rate_hz;
  options.plrf.mirror_speed_rpm = spec->mirror_speed_rpm;
  options.simulate_people = false;
  options.source = scenario;
  hw::SimScanner scanner(*scene, *drive, options);
  EXPECT_TRUE(scanner.Open().ok());
  EXPECT_TRUE(scanner.Start().ok());
  std::optional<Pose2> first_truth, first_odometry;
  while (true) {
    absl::StatusOr<hw::ScanReading> reading = scanner.NextScan(absl::Seconds(10));
    if (absl::IsOutOfRange(reading.status())) break;
    EXPECT_TRUE(reading.ok()) << reading.status();
    if (!reading.ok()) break;
    absl::StatusOr<SegmentScan> segments = ExtractSegments(reading->scan);
    EXPECT_TRUE(segments.ok()) << segments.status();
    if (!segments.ok()) break;
    if (!first_truth.has_value()) {
      first_truth = *reading->true_pose;
      first_odometry = *reading->odometry_pose;
    }
    steps.push_back({*std::move(segments), first_truth->inverse() * *reading->true_pose,
                     first_odometry->inverse() * *reading->odometry_pose});
  }
  return steps;
}

std::vector<SegmentScan> SimulatedScans(const std::string& scenario) {
  std::vector<SegmentScan> scans;
  for (SimulatedStep& step : SimulateScenario(scenario)) scans.push_back(std::move(step.segments));
  return scans;
}

std::vector<SegmentScan> LogScans(const std::string& path, int max_scans) {
  std::vector<SegmentScan> scans;
  absl::StatusOr<hw::CarmenLog> log = hw::ReadCarmenLog(path);
  EXPECT_TRUE(log.ok()) << path << ": " << log.status();
  if (!log.ok()) return scans;
  for (const hw::LaserRecord* laser : log->RecordsOf<hw::LaserRecord>()) {
    if (static_cast<int>(scans.size()) >= max_scans) break;
    absl::StatusOr<SegmentScan> segments = ExtractSegments(laser->scan);
    EXPECT_TRUE(segments.ok()) << segments.status();
    if (segments.ok()) scans.push_back(*std::move(segments));
  }
  return scans;
}

RelocalizationCase MakeCase(const std::vector<SegmentScan>& scans, const EngineOptions& options,
                            int query_stride) {
  RelocalizationCase c;
  absl::StatusOr<Engine> engine = Engine::Create(options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (!engine.ok()) return c;
  for (size_t k = 0; k < scans.size(); k += 2) {
    absl::StatusOr<PoseEstimate> e = engine->Process(scans[k]);
    EXPECT_TRUE(e.ok()) << e.status();
  }
  c.map = std::move(*engine).ReleaseMap();
  for (size_t k = 1; k < scans.size(); k += 2 * static_cast<size_t>(std::max(1, query_stride))) {
    c.queries.push_back(scans[k]);
  }
  return c;
}

RelocalizationOptions RelocalizationOptionsFor(const EngineOptions& engine) {
  RelocalizationOptions options;
  options.matcher = engine.matcher;
  options.min_similarity = engine.min_similarity;
  return options;
}

std::string RecallTable::ToString(const std::string& name) const {
  std::string s = absl::StrFormat("%s: %d queries, %d answered by the exhaustive search;", name,
                                  queries, answered);
  for (size_t i = 0; i < ks.size(); ++i) {
    absl::StrAppendFormat(&s, " K=%d %d (%.3f; same place %.3f)", ks[i], hits[i], recall(i),
                          place_recall(i));
  }
  if (!best_ranks.empty()) {
    std::vector<int> r = best_ranks;
    std::sort(r.begin(), r.end());
    absl::StrAppendFormat(&s, "; signature rank of the exhaustive best: median %d, p90 %d, max %d",
                          r[r.size() / 2], r[r.size() * 9 / 10], r.back());
  }
  return s;
}

RecallTable MeasureRecall(const RelocalizationCase& c, const RelocalizationOptions& options,
                          const std::vector<int>& ks) {
  RecallTable table;
  table.ks = ks;
  table.hits.assign(ks.size(), 0);
  table.same_place.assign(ks.size(), 0);
  RelocalizationOptions exhaustive = options;
  exhaustive.max_candidates = 0;
  for (const SegmentScan& query : c.queries) {
    ++table.queries;
    const RelocalizationResult truth = Relocalize(query, c.map, exhaustive);
    EXPECT_EQ(truth.nodes_matched, c.map.num_nodes());
    if (truth.hypotheses.empty()) continue;
    ++table.answered;
    const PoseHypothesis& best = truth.hypotheses.front();
    {
      // The rank of the exhaustive best node in the signature order (0 = first).
      const PlaceSignature q = ComputePlaceSignature(query, options.signature);
      const std::vector<NodeId> ids = c.map.NodeIds();
      std::vector<double> score(ids.size());
      size_t best_index = 0;
      for (size_t k = 0; k < ids.size(); ++k) {
        score[k] = PlaceSignatureScore(
            q, ComputePlaceSignature(c.map.FindNode(ids[k])->scan, options.signature),
            options.signature);
        if (ids[k] == best.node) best_index = k;
      }
      int rank = 0;
      for (size_t k = 0; k < ids.size(); ++k) {
        if (score[k] > score[best_index] || (score[k] == score[best_index] && k < best_index)) {
          ++rank;
        }
      }
      table.best_ranks.push_back(rank);
    }
    for (size_t i = 0; i < ks.size(); ++i) {
      RelocalizationOptions preselected = options;
      preselected.max_candidates = ks[i];
      const RelocalizationResult r = Relocalize(query, c.map, preselected);
      EXPECT_EQ(r.nodes_matched, std::min(ks[i], c.map.num_nodes()));
      EXPECT_EQ(r.map_nodes, c.map.num_nodes());
      if (r.hypotheses.empty()) continue;
      const PoseHypothesis& h = r.hypotheses.front();
      if (h.node == best.node && h.q == best.q && h.pose.x() == best.pose.x() &&
          h.pose.y() == best.pose.y() && h.pose.phi() == best.pose.phi()) {
        ++table.hits[i];
      } else if (h.frame == best.frame &&
                 (h.pose.translation() - best.pose.translation()).norm() < kSamePlaceM &&
                 std::abs(NormalizeAngle(h.pose.phi() - best.pose.phi())) < kSamePlaceRad) {
        ++table.same_place[i];
      }
    }
  }
  return table;
}

}  // namespace panoloc::core::testing

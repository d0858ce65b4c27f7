// Shared by the relocalization tests: maps and query scans from the simulator and from CARMEN
// logs, and the recall of the signature pre-selection of Relocalize against its exhaustive
// search.
#ifndef PANOLOC_TESTS_CORE_RELOCALIZATION_TESTING_H_
#define PANOLOC_TESTS_CORE_RELOCALIZATION_TESTING_H_

#include <string>
#include <vector>

#include "core/engine.h"
#include "core/place_signature.h"

namespace panoloc::core::testing {

// The data directory of the larger evaluations: PANOLOC_DATA_DIR, else ../shared/data beside the
// source tree. Tests that need it skip when it is absent.
std::string DataDir();

// A map built by an engine in `options.mode` from `map_scans`, and scans of the same places that
// did not make it: the queries of a relocalization without a prior.
struct RelocalizationCase {
  GraphMap map;
  std::vector<SegmentScan> queries;
};

// One simulated scan with the platform's true and odometry poses, both relative to those of the
// drive's first scan.
struct SimulatedStep {
  SegmentScan segments;
  Pose2 truth;
  Pose2 odometry;
};

// Every scan of a built-in simulator scenario (seeded, deterministic, no people); `path_text`,
// if given, drives another path through the scenario's world (hw/README.md).
std::vector<SimulatedStep> SimulateScenario(const std::string& scenario,
                                            const std::string& path_text = "");
// The same, the segment scans only.
std::vector<SegmentScan> SimulatedScans(const std::string& scenario);
// Every laser scan of a CARMEN log, at most `max_scans`; empty (and a test failure) if it cannot
// be read.
std::vector<SegmentScan> LogScans(const std::string& path, int max_scans = 1 << 30);

// The even scans build the map, the odd ones are the queries (every `query_stride`-th of them).
RelocalizationCase MakeCase(const std::vector<SegmentScan>& scans, const EngineOptions& options,
                            int query_stride = 1);

// The relocalization options matching an engine's (matcher, similarity threshold).
RelocalizationOptions RelocalizationOptionsFor(const EngineOptions& engine);

struct RecallTable {
  std::vector<int> ks;
  int queries = 0;
  int answered = 0;       // queries for which the exhaustive search found a hypothesis
  std::vector<int> hits;  // per k: the pre-selected search gives the same best node and pose
  // per k: the pre-selected best is at the place of the exhaustive best (same frame, within
  // 0.3 m and 5 degrees) without being the same hypothesis: another node of that place.
  std::vector<int> same_place;
  std::vector<int> best_ranks;  // per answered query: the exhaustive best node's signature rank
  double place_recall(size_t k_index) const {
    return answered > 0 ? static_cast<double>(hits[k_index] + same_place[k_index]) / answered : 0.0;
  }
  double recall(size_t k_index) const {
    return answered > 0 ? static_cast<double>(hits[k_index]) / answered : 0.0;
  }
  std::string ToString(const std::string& name) const;
};

// For each query: the exhaustive Relocalize (max_candidates = 0), then Relocalize with each k of
// `ks` as max_candidates; a hit when both give a first hypothesis with the same node, the same
// pose and the same Q. Each pre-selected run must report k nodes matched (or the map's size).
RecallTable MeasureRecall(const RelocalizationCase& c, const RelocalizationOptions& options,
                          const std::vector<int>& ks);

}  // namespace panoloc::core::testing

#endif  // PANOLOC_TESTS_CORE_RELOCALIZATION_TESTING_H_

#ifndef PANOLOC_TESTS_CORE_POSE_GRAPH_TESTING_H_
#define PANOLOC_TESTS_CORE_POSE_GRAPH_TESTING_H_

#include <cstdint>
#include <map>
#include <vector>

#include <Eigen/Core>

#include "core/graph_map.h"
#include "core/pose2.h"
#include "core/pose_graph.h"

namespace panoloc::core::testing {

// Synthetic pose graphs with known truth for the pose-graph tests and bench/pose_graph_bench.
// Measurements are the true relative poses plus zero-mean Gaussian noise drawn from exactly the
// covariance the edge carries (the error model of the optimiser), from a seeded generator.

struct NoiseModel {
  double sigma_xy_m = 0.02;     // per axis, frame of `from`
  double sigma_phi_rad = 0.01;  // about 0.57 degrees

  Eigen::Matrix3d Covariance() const;
};

struct SimulatedGraph {
  std::vector<Pose2> truth;  // truth[id], node ids 0 .. n-1 (plus id_offset)
  PoseGraph graph;           // nodes at the chained noisy odometry, node 0 (or id_offset) at
                             // its true pose; sequential edges, then loop closures
  int num_loops = 0;
};

// Drives a square of side `side_m`, one node every `step_m`, `laps` times, turning left by 90
// degrees at each corner, and closes a loop whenever it passes a node of an earlier lap (same
// place, same heading). Node ids start at id_offset.
SimulatedGraph SquareLoop(double side_m, double step_m, int laps, const NoiseModel& odometry,
                          const NoiseModel& loop, uint32_t seed, NodeId id_offset = 0);

// A random walk along the streets of a "Manhattan" grid: blocks of block_m (a multiple of
// step_m), num_blocks x num_blocks of them, one node every step_m, a random turn (or none) at
// every intersection. A loop closure joins each node to the first earlier node at the same
// place at least min_loop_gap nodes back, for every `loop_every`-th such revisit.
SimulatedGraph ManhattanWalk(int num_nodes, double block_m, double step_m, int num_blocks,
                             const NoiseModel& odometry, const NoiseModel& loop, uint32_t seed,
                             int min_loop_gap = 10, int loop_every = 1);

// Appends `count` false loop closures between nodes whose true positions are at least
// min_distance_m apart, each claiming that they are at the same place (identity relative pose),
// with the loop covariance. Returns the edge indices.
std::vector<int> AddFalseLoops(SimulatedGraph& sim, int count, double min_distance_m,
                               const NoiseModel& loop, uint32_t seed);

// Position error (metres) of `poses` against the truth: RMS and maximum over the nodes.
struct PositionError {
  double rms_m = 0.0;
  double max_m = 0.0;
};
PositionError ErrorAgainstTruth(const std::vector<Pose2>& truth, NodeId id_offset,
                                const std::map<NodeId, Pose2>& poses);
// The same for the input poses of the graph.
PositionError InitialErrorAgainstTruth(const SimulatedGraph& sim, NodeId id_offset = 0);

}  // namespace panoloc::core::testing

#endif  // PANOLOC_TESTS_CORE_POSE_GRAPH_TESTING_H_

#include "tests/core/pose_graph_testing.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <utility>

#include "absl/container/flat_hash_map.h"

namespace panoloc::core::testing {
namespace {

constexpr double kHalfPi = 0.5 * std::numbers::pi;

Pose2 Noisy(const Pose2& truth, const NoiseModel& noise, std::mt19937& rng) {
  std::normal_distribution<double> gauss(0.0, 1.0);
  const double nx = noise.sigma_xy_m * gauss(rng);
  const double ny = noise.sigma_xy_m * gauss(rng);
  const double nphi = noise.sigma_phi_rad * gauss(rng);
  return Pose2(truth.x() + nx, truth.y() + ny, truth.phi() + nphi);
}

PoseGraphEdge Measure(const std::vector<Pose2>& truth, NodeId id_offset, int from, int to,
                      ConstraintKind kind, const NoiseModel& noise, std::mt19937& rng) {
  PoseGraphEdge edge;
  edge.from = id_offset + from;
  edge.to = id_offset + to;
  edge.T_from_to = Noisy(Pose2::Between(truth[from], truth[to]), noise, rng);
  edge.covariance = noise.Covariance();
  edge.kind = kind;
  return edge;
}

// Nodes at the chained odometry (the sequential edges, which come first, in order).
SimulatedGraph Chain(std::vector<Pose2> truth, NodeId id_offset, const NoiseModel& odometry,
                     std::mt19937& rng) {
  SimulatedGraph sim;
  sim.truth = std::move(truth);
  const int n = static_cast<int>(sim.truth.size());
  Pose2 estimate = sim.truth.empty() ? Pose2() : sim.truth[0];
  for (int k = 0; k < n; ++k) {
    if (k > 0) {
      sim.graph.edges.push_back(Measure(sim.truth, id_offset, k - 1, k,
                                        ConstraintKind::kSequential, odometry, rng));
      estimate = estimate * sim.graph.edges.back().T_from_to;
    }
    sim.graph.nodes.push_back({.id = id_offset + k, .pose = estimate, .fixed = false});
  }
  return sim;
}

}  // namespace

Eigen::Matrix3d NoiseModel::Covariance() const {
  return Eigen::Vector3d(sigma_xy_m * sigma_xy_m, sigma_xy_m * sigma_xy_m,
                         sigma_phi_rad * sigma_phi_rad)
      .asDiagonal();
}

SimulatedGraph SquareLoop(double side_m, double step_m, int laps, const NoiseModel& odometry,
                          const NoiseModel& loop, uint32_t seed, NodeId id_offset) {
  std::mt19937 rng(seed);
  const int per_side = static_cast<int>(std::lround(side_m / step_m));
  const int per_lap = 4 * per_side;
  const std::array<Eigen::Vector2d, 4> corners = {
      Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(side_m, 0.0), Eigen::Vector2d(side_m, side_m),
      Eigen::Vector2d(0.0, side_m)};
  std::vector<Pose2> truth;
  for (int k = 0; k <= laps * per_lap; ++k) {
    const int m = k % per_lap;
    const int side = m / per_side;
    const double heading = side * kHalfPi;
    const double along = (m % per_side) * step_m;
    truth.emplace_back(corners[side] + along * Eigen::Vector2d(std::cos(heading),
                                                               std::sin(heading)),
                       heading);
  }
  SimulatedGraph sim = Chain(std::move(truth), id_offset, odometry, rng);
  for (int k = per_lap; k < static_cast<int>(sim.truth.size()); ++k) {
    sim.graph.edges.push_back(Measure(sim.truth, id_offset, k - per_lap, k,
                                      ConstraintKind::kLoopClosure, loop, rng));
    ++sim.num_loops;
  }
  return sim;
}

SimulatedGraph ManhattanWalk(int num_nodes, double block_m, double step_m, int num_blocks,
                             const NoiseModel& odometry, const NoiseModel& loop, uint32_t seed,
                             int min_loop_gap, int loop_every) {
  std::mt19937 rng(seed);
  const int block_steps = static_cast<int>(std::lround(block_m / step_m));
  const int extent = num_blocks * block_steps;
  constexpr std::array<std::array<int, 2>, 4> kDirections = {{{1, 0}, {0, 1}, {-1, 0}, {0, -1}}};
  std::vector<std::array<int, 2>> cells;
  std::vector<Pose2> truth;
  int x = 0;
  int y = 0;
  int heading = 0;
  const auto inside = [&](int dir) {
    const int nx = x + kDirections[dir][0];
    const int ny = y + kDirections[dir][1];
    return nx >= 0 && ny >= 0 && nx <= extent && ny <= extent;
  };
  std::uniform_int_distribution<int> turn_choice(0, 3);  // straight twice as likely
  for (int k = 0; k < num_nodes; ++k) {
    cells.push_back({x, y});
    truth.emplace_back(x * step_m, y * step_m, heading * kHalfPi);
    if (x % block_steps == 0 && y % block_steps == 0) {
      const int choice = turn_choice(rng);
      const int turned = choice == 2 ? (heading + 1) % 4 : choice == 3 ? (heading + 3) % 4
                                                                         : heading;
      if (inside(turned)) {
        heading = turned;
      } else if (!inside(heading)) {
        heading = inside((heading + 1) % 4) ? (heading + 1) % 4 : (heading + 3) % 4;
        if (!inside(heading)) heading = (heading + 2) % 4;
      }
    }
    x += kDirections[heading][0];
    y += kDirections[heading][1];
  }
  SimulatedGraph sim = Chain(std::move(truth), 0, odometry, rng);
  absl::flat_hash_map<int64_t, std::vector<int>> visits;
  int revisits = 0;
  for (int j = 0; j < num_nodes; ++j) {
    const int64_t key = static_cast<int64_t>(cells[j][0]) * (extent + 1) + cells[j][1];
    std::vector<int>& earlier = visits[key];
    for (const int i : earlier) {
      if (j - i < min_loop_gap) break;
      if (revisits++ % loop_every == 0) {
        sim.graph.edges.push_back(
            Measure(sim.truth, 0, i, j, ConstraintKind::kLoopClosure, loop, rng));
        ++sim.num_loops;
      }
      break;
    }
    earlier.push_back(j);
  }
  return sim;
}

std::vector<int> AddFalseLoops(SimulatedGraph& sim, int count, double min_distance_m,
                               const NoiseModel& loop, uint32_t seed) {
  std::mt19937 rng(seed);
  const int n = static_cast<int>(sim.truth.size());
  std::uniform_int_distribution<int> pick(0, n - 1);
  const NodeId id_offset = sim.graph.nodes.front().id;
  std::vector<int> added;
  while (static_cast<int>(added.size()) < count) {
    int i = pick(rng);
    int j = pick(rng);
    if (i == j) continue;
    if (i > j) std::swap(i, j);
    if ((sim.truth[i].translation() - sim.truth[j].translation()).norm() < min_distance_m) {
      continue;
    }
    PoseGraphEdge edge;
    edge.from = id_offset + i;
    edge.to = id_offset + j;
    edge.T_from_to = Pose2();  // "the same place": wrong by at least min_distance_m
    edge.covariance = loop.Covariance();
    edge.kind = ConstraintKind::kLoopClosure;
    added.push_back(static_cast<int>(sim.graph.edges.size()));
    sim.graph.edges.push_back(edge);
  }
  return added;
}

PositionError ErrorAgainstTruth(const std::vector<Pose2>& truth, NodeId id_offset,
                                const std::map<NodeId, Pose2>& poses) {
  PositionError error;
  double sum_sq = 0.0;
  int count = 0;
  for (const auto& [id, pose] : poses) {
    const double d = (pose.translation() - truth[id - id_offset].translation()).norm();
    sum_sq += d * d;
    error.max_m = std::max(error.max_m, d);
    ++count;
  }
  error.rms_m = count > 0 ? std::sqrt(sum_sq / count) : 0.0;
  return error;
}

PositionError InitialErrorAgainstTruth(const SimulatedGraph& sim, NodeId id_offset) {
  std::map<NodeId, Pose2> poses;
  for (const PoseGraphNode& node : sim.graph.nodes) poses.emplace(node.id, node.pose);
  return ErrorAgainstTruth(sim.truth, id_offset, poses);
}

}  // namespace panoloc::core::testing

#ifndef PANOLOC_CORE_POSE_GRAPH_OPTIMIZER_H_
#define PANOLOC_CORE_POSE_GRAPH_OPTIMIZER_H_

#include <map>
#include <span>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/graph_map.h"
#include "core/pose2.h"
#include "core/pose_graph.h"

namespace panoloc::core {

// Pose-graph optimisation with Ceres Solver (Levenberg-Marquardt over a sparse Cholesky
// factorisation). The method: nonlinear least squares over the SE(2) poses of the nodes of a
// PoseGraph (core/pose_graph.h), one residual per constraint,
//   e = [R(phi_from)^T (t_to - t_from) - t_meas ; wrap(phi_to - phi_from - phi_meas)],
// the relative pose predicted from the two node poses minus the measured one, expressed in the
// frame of `from` like the measurement and its covariance (6.28 read backwards: the predicted
// displacement is the one whose concatenation onto X_from gives X_to). It is whitened with the
// square root of the information, r = U e with U^T U = C^-1, so the cost is the sum of squared
// Mahalanobis distances. Angles live on the circle: the node's phi is updated with a wrapping
// manifold and the residual's angle is wrapped into [-pi, pi).
//
// False loop closures: each kLoopClosure constraint gets a switch variable s in [0, 1]
// (switchable constraints, Suenderhauf & Protzel, "Switchable constraints for robust pose graph
// SLAM", IROS 2012): its residual becomes s * r and a prior residual (1 - s) / sigma_s is
// added. At a stationary point s = 1 / (1 + sigma_s^2 chi2), chi2 = r^T r of the unswitched
// loop, so a loop that the rest of the graph contradicts switches itself off instead of bending
// the map. Optionally a Cauchy or Huber loss (ceres::LossFunction) acts on the loop residuals
// as well or instead.
//
// Gauge: the poses of a connected component are determined only up to a common rigid motion;
// nodes marked fixed are held constant, and a component without one gets its lowest id fixed.
//
// Stateless functions; safe to call concurrently on different graphs.

enum class LoopLoss : int {
  kNone = 0,
  kCauchy = 1,  // rho(q) = a^2 log(1 + q / a^2), q = r^T r, a = loop_loss_scale
  kHuber = 2,   // rho(q) = q for q <= a^2, 2 a sqrt(q) - a^2 beyond
};

enum class SparseBackend : int {
  kSuiteSparse = 0,  // CHOLMOD (Debian's Ceres is built with SuiteSparse)
  kEigenSparse = 1,  // Eigen's SimplicialLDLT, no external library
};

struct PoseGraphOptions {
  // Switchable constraints for kLoopClosure edges. false: loops are plain constraints (with the
  // loss below, if any).
  bool switchable_loops = true;
  // sigma_s of the switch prior (1 - s) / sigma_s, > 0. A loop is driven below the rejection
  // threshold of 0.5 when its unswitched chi2 exceeds about 1 / sigma_s^2: 0.25 puts that at
  // 16, the 99.9 % quantile of chi2 with 3 degrees of freedom, so a correct loop keeps s near 1.
  // Suenderhauf & Protzel use 1 (threshold chi2 1), which also switches off sound loops whose
  // covariance is a little optimistic.
  double switch_prior_sigma = 0.25;
  // A switch below this counts as a rejected loop, (0, 1).
  double switch_rejection_threshold = 0.5;
  // With switchable_loops: solve first with every switch held at its initial value and a robust
  // loss on the loops (loop_loss, or Cauchy when that is kNone), then start each switch at its
  // stationary value for the chi2 reached, 1 / (1 + sigma_s^2 chi2) (never above its initial
  // value), and solve with the switches free. Switchable constraints started metres from the
  // optimum take hundreds of iterations on 10,000 nodes and switch off true loops on the way.
  bool warm_start = true;
  // Robust loss on the (switched) loop residuals.
  LoopLoss loop_loss = LoopLoss::kNone;
  // Scale a of the loss, in standard deviations of the whitened residual, > 0.
  double loop_loss_scale = 3.0;

  // Levenberg-Marquardt iteration limit, >= 1. A solve that reaches it has not converged
  // (DeadlineExceeded).
  int max_iterations = 100;
  // Ceres's relative cost decrease at which it stops (converged), > 0.
  double function_tolerance = 1e-6;
  // Ceres's gradient (max norm) and relative step tolerances at which it stops, > 0.
  double gradient_tolerance = 1e-10;
  double parameter_tolerance = 1e-8;
  // Threads for the Jacobian evaluation and the linear solver, >= 1.
  int num_threads = 1;
  // Eigen's is the faster of the two on Debian 12 (bench/pose_graph_bench: CHOLMOD runs on the
  // reference/ATLAS BLAS there).
  SparseBackend sparse_backend = SparseBackend::kEigenSparse;
};

absl::Status Validate(const PoseGraphOptions& options);

struct PoseGraphEdgeResult {
  // e^T C^-1 e of the constraint at the returned poses, unswitched and without the loss.
  double chi2 = 0.0;
  // The switch of a kLoopClosure edge with switchable_loops; 1 otherwise.
  double switch_value = 1.0;
  // switch_value < switch_rejection_threshold.
  bool rejected = false;
  // The edge took part in the optimisation (a windowed run leaves out edges between two nodes
  // outside the window; their chi2 is still evaluated, their switch is initial_switch).
  bool optimized = false;
};

struct PoseGraphSummary {
  // Levenberg-Marquardt iterations, successful and not, of both solves with warm_start.
  int iterations = 0;
  // Ceres's cost, 1/2 the sum of squared (switched, robustified) residuals including the switch
  // priors: at the start of the first solve and at the end of the last (with warm_start they
  // differ in their loss).
  double initial_cost = 0.0;
  double final_cost = 0.0;
  double time_s = 0.0;  // wall time of the solves
  int num_free_nodes = 0;
  int num_constant_nodes = 0;  // gauges, and nodes held at the border of a window
  int num_residuals = 0;       // residual blocks of the last solve, switch priors included
  std::string solver_report;   // Ceres's one-line report of the last solve

  std::string DebugString() const;
};

struct PoseGraphResult {
  // Every node of the input, optimised or held; T_component_node.
  std::map<NodeId, Pose2> poses;
  // One per input edge, in input order.
  std::vector<PoseGraphEdgeResult> edges;
  // The nodes held constant as a gauge (given fixed, or chosen), ascending.
  std::vector<NodeId> gauge_nodes;
  // The connected components of the graph (ConnectedComponents).
  std::vector<std::vector<NodeId>> components;
  PoseGraphSummary summary;
};

// Optimises every node of the graph. InvalidArgument for a graph that fails Validate or bad
// options; DeadlineExceeded when Ceres stops at max_iterations without converging, Internal
// when it fails numerically; the message holds the solver's report. On any error no pose is
// returned (the caller keeps its input: a result is never half-updated).
absl::StatusOr<PoseGraphResult> OptimizePoseGraph(const PoseGraph& graph,
                                                  const PoseGraphOptions& options);

// Optimises only the nodes within `hops` edges of `seeds` (e.g. the two ends of the newest loop
// closure, for live mapping), holding every other node constant at its input pose: the edges
// with at least one end in the window are the problem, nodes outside it that those edges touch
// are constants at the border. A window component that touches no constant and no fixed node
// gets its lowest id fixed, as in OptimizePoseGraph. With hops covering the whole graph it is
// OptimizePoseGraph. Errors as OptimizePoseGraph, and InvalidArgument for an unknown seed or
// negative hops.
absl::StatusOr<PoseGraphResult> OptimizePoseGraphWindow(const PoseGraph& graph,
                                                        std::span<const NodeId> seeds, int hops,
                                                        const PoseGraphOptions& options);

}  // namespace panoloc::core

#endif  // PANOLOC_CORE_POSE_GRAPH_OPTIMIZER_H_

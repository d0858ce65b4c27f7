#include "core/pose_graph_optimizer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <memory>
#include <numbers>
#include <optional>

#include <Eigen/Core>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "ceres/ceres.h"

// Ceres (and its glog) is used in this file only: no header of panoloc includes it, so the
// glog macros never meet Abseil's in another translation unit.

namespace panoloc::core {
namespace {

// Wraps into [-pi, pi) for doubles and Jets alike (the floor has zero derivative).
template <typename T>
T WrapAngle(const T& angle_rad) {
  using std::floor;
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  return angle_rad - T(kTwoPi) * floor((angle_rad + T(std::numbers::pi)) / T(kTwoPi));
}

// The whitened SE(2) error of one constraint (see the header): r = U e with
// e = [R(phi_a)^T (t_b - t_a) - t_meas ; wrap(phi_b - phi_a - phi_meas)].
class RelativePoseError {
 public:
  RelativePoseError(const Pose2& T_a_b_measured, const Eigen::Matrix3d& sqrt_information)
      : measured_(T_a_b_measured), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    using std::cos;
    using std::sin;
    const T c = cos(a[2]);
    const T s = sin(a[2]);
    const T dx = b[0] - a[0];
    const T dy = b[1] - a[1];
    Eigen::Matrix<T, 3, 1> e;
    e(0) = c * dx + s * dy - T(measured_.x());
    e(1) = -s * dx + c * dy - T(measured_.y());
    e(2) = WrapAngle(b[2] - a[2] - T(measured_.phi()));
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = sqrt_information_.cast<T>() * e;
    return true;
  }

 private:
  Pose2 measured_;
  Eigen::Matrix3d sqrt_information_;
};

// A switchable loop constraint: s * r (Suenderhauf & Protzel 2012, linear switch function).
class SwitchedRelativePoseError {
 public:
  explicit SwitchedRelativePoseError(const RelativePoseError& error) : error_(error) {}

  template <typename T>
  bool operator()(const T* a, const T* b, const T* s, T* residual) const {
    error_(a, b, residual);
    for (int i = 0; i < 3; ++i) residual[i] *= s[0];
    return true;
  }

 private:
  RelativePoseError error_;
};

// The switch prior (gamma - s) / sigma_s with gamma = 1.
class SwitchPrior final : public ceres::SizedCostFunction<1, 1> {
 public:
  explicit SwitchPrior(double sigma) : inverse_sigma_(1.0 / sigma) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    residuals[0] = (1.0 - parameters[0][0]) * inverse_sigma_;
    if (jacobians != nullptr && jacobians[0] != nullptr) jacobians[0][0] = -inverse_sigma_;
    return true;
  }

 private:
  double inverse_sigma_;
};

// (x, y, phi) with phi on the circle. Ceres 2.1 has no AngleManifold (2.2 adds one), so the
// wrap is done here; the tangent space is R^3 and both Jacobians are the identity.
class Pose2Manifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 3; }
  int TangentSize() const override { return 3; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    x_plus_delta[0] = x[0] + delta[0];
    x_plus_delta[1] = x[1] + delta[1];
    x_plus_delta[2] = WrapAngle(x[2] + delta[2]);
    return true;
  }
  bool PlusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(jacobian).setIdentity();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    y_minus_x[0] = y[0] - x[0];
    y_minus_x[1] = y[1] - x[1];
    y_minus_x[2] = WrapAngle(y[2] - x[2]);
    return true;
  }
  bool MinusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(jacobian).setIdentity();
    return true;
  }
};

// Union-find over node indices, for the gauge of each part of the problem.
class DisjointSets {
 public:
  explicit DisjointSets(int n) : parent_(n) {
    for (int i = 0; i < n; ++i) parent_[i] = i;
  }
  int Find(int i) {
    while (parent_[i] != i) {
      parent_[i] = parent_[parent_[i]];
      i = parent_[i];
    }
    return i;
  }
  void Union(int a, int b) { parent_[Find(a)] = Find(b); }

 private:
  std::vector<int> parent_;
};

std::unique_ptr<ceres::LossFunction> MakeLoss(LoopLoss kind, double scale) {
  switch (kind) {
    case LoopLoss::kNone:
      return nullptr;
    case LoopLoss::kCauchy:
      return std::make_unique<ceres::CauchyLoss>(scale);
    case LoopLoss::kHuber:
      return std::make_unique<ceres::HuberLoss>(scale);
  }
  return nullptr;
}

// What one Ceres run needs besides the state: validated input and the plan of Solve.
struct SolvePlan {
  const PoseGraph& graph;
  const absl::flat_hash_map<NodeId, int>& index;
  const std::vector<bool>& free;      // by node index
  const std::vector<bool>& involved;  // touched by an active edge
  const std::vector<bool>& active;    // by edge index
  const std::vector<Eigen::Matrix3d>& sqrt_information;
};

double Chi2(const PoseGraphEdge& edge, const Eigen::Matrix3d& sqrt_information,
            const std::vector<std::array<double, 3>>& state,
            const absl::flat_hash_map<NodeId, int>& index) {
  const RelativePoseError error(edge.T_from_to, sqrt_information);
  std::array<double, 3> r;
  error(state[index.at(edge.from)].data(), state[index.at(edge.to)].data(), r.data());
  return r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
}

absl::Status FailureStatus(const ceres::Solver::Summary& summary) {
  return absl::InternalError(
      absl::StrCat("pose graph optimisation failed: ", summary.BriefReport(), " ", summary.message));
}

// One Levenberg-Marquardt solve over `state` (and `switches` when with_switches, for the
// switchable loops), the loops robustified by `loop_loss` (may be null). The status is an
// error only when Ceres refuses the options; its termination is in the summary.
absl::StatusOr<ceres::Solver::Summary> RunCeres(const SolvePlan& plan, bool with_switches,
                                                ceres::LossFunction* loop_loss,
                                                const PoseGraphOptions& options,
                                                std::vector<std::array<double, 3>>& state,
                                                std::vector<double>& switches) {
  const PoseGraph& graph = plan.graph;
  // Declared before the problem, which does not own it, so that it outlives it; so is the loss.
  Pose2Manifold manifold;
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  for (std::size_t i = 0; i < graph.nodes.size(); ++i) {
    if (!plan.involved[i]) continue;
    problem.AddParameterBlock(state[i].data(), 3, &manifold);
    if (!plan.free[i]) problem.SetParameterBlockConstant(state[i].data());
  }
  for (std::size_t e = 0; e < graph.edges.size(); ++e) {
    if (!plan.active[e]) continue;
    const PoseGraphEdge& edge = graph.edges[e];
    double* a = state[plan.index.at(edge.from)].data();
    double* b = state[plan.index.at(edge.to)].data();
    const RelativePoseError error(edge.T_from_to, plan.sqrt_information[e]);
    const bool loop = edge.kind == ConstraintKind::kLoopClosure;
    ceres::LossFunction* edge_loss = loop ? loop_loss : nullptr;
    if (loop && with_switches) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<SwitchedRelativePoseError, 3, 3, 3, 1>(
              new SwitchedRelativePoseError(error)),
          edge_loss, a, b, &switches[e]);
      problem.AddResidualBlock(new SwitchPrior(options.switch_prior_sigma), nullptr,
                               &switches[e]);
      problem.SetParameterLowerBound(&switches[e], 0, 0.0);
      problem.SetParameterUpperBound(&switches[e], 0, 1.0);
    } else if (loop && options.switchable_loops) {
      // Switch held (warm start): the residual scaled by its current value.
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<SwitchedRelativePoseError, 3, 3, 3, 1>(
              new SwitchedRelativePoseError(error)),
          edge_loss, a, b, &switches[e]);
      problem.SetParameterBlockConstant(&switches[e]);
    } else {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RelativePoseError, 3, 3, 3>(
                                   new RelativePoseError(error)),
                               edge_loss, a, b);
    }
  }

  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type =
      options.sparse_backend == SparseBackend::kSuiteSparse ? ceres::SUITE_SPARSE
                                                            : ceres::EIGEN_SPARSE;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.function_tolerance = options.function_tolerance;
  solver_options.gradient_tolerance = options.gradient_tolerance;
  solver_options.parameter_tolerance = options.parameter_tolerance;
  solver_options.num_threads = options.num_threads;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  std::string invalid;
  if (!solver_options.IsValid(&invalid)) {
    return absl::InternalError(absl::StrCat("pose graph solver options: ", invalid));
  }
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);
  return summary;
}

// The optimisation of the nodes marked in `free` (all of them for a full run). Validated input.
absl::StatusOr<PoseGraphResult> Solve(const PoseGraph& graph, std::vector<bool> free,
                                      const PoseGraphOptions& options) {
  const int num_nodes = static_cast<int>(graph.nodes.size());
  const int num_edges = static_cast<int>(graph.edges.size());
  absl::flat_hash_map<NodeId, int> index;
  index.reserve(num_nodes);
  for (int i = 0; i < num_nodes; ++i) index.emplace(graph.nodes[i].id, i);

  PoseGraphResult result;
  absl::StatusOr<std::vector<std::vector<NodeId>>> components = ConnectedComponents(graph);
  if (!components.ok()) return components.status();
  result.components = *std::move(components);

  std::vector<Eigen::Matrix3d> sqrt_information(num_edges);
  for (int e = 0; e < num_edges; ++e) {
    absl::StatusOr<Eigen::Matrix3d> u = SqrtInformation(graph.edges[e].covariance);
    if (!u.ok()) return u.status();  // Validate has refused these already
    sqrt_information[e] = *u;
  }

  // Fixed nodes are never free. An edge takes part when one of its ends is free.
  for (int i = 0; i < num_nodes; ++i) {
    if (graph.nodes[i].fixed) free[i] = false;
  }
  std::vector<bool> active(num_edges, false);
  std::vector<bool> involved(num_nodes, false);
  DisjointSets parts(num_nodes);
  for (int e = 0; e < num_edges; ++e) {
    const int a = index.at(graph.edges[e].from);
    const int b = index.at(graph.edges[e].to);
    if (!free[a] && !free[b]) continue;
    active[e] = true;
    involved[a] = involved[b] = true;
    parts.Union(a, b);
  }
  // Gauge: a part of the problem (connected by active edges) with no constant node gets its
  // lowest id held. A free node without active edges has nothing to move it and stays too.
  std::vector<bool> anchored(num_nodes, false);
  for (int i = 0; i < num_nodes; ++i) {
    if (involved[i] && !free[i]) anchored[parts.Find(i)] = true;
  }
  std::vector<int> lowest(num_nodes, -1);
  for (int i = 0; i < num_nodes; ++i) {
    if (!free[i]) continue;
    const int root = parts.Find(i);
    if (anchored[root]) continue;
    if (lowest[root] < 0 || graph.nodes[i].id < graph.nodes[lowest[root]].id) lowest[root] = i;
  }
  std::vector<bool> gauge(num_nodes, false);
  for (int i = 0; i < num_nodes; ++i) {
    if (graph.nodes[i].fixed) gauge[i] = true;
    if (lowest[i] >= 0) {
      gauge[lowest[i]] = true;
      free[lowest[i]] = false;
    }
  }
  for (int i = 0; i < num_nodes; ++i) {
    if (gauge[i]) result.gauge_nodes.push_back(graph.nodes[i].id);
  }
  std::sort(result.gauge_nodes.begin(), result.gauge_nodes.end());

  std::vector<std::array<double, 3>> state(num_nodes);
  for (int i = 0; i < num_nodes; ++i) {
    const Pose2& p = graph.nodes[i].pose;
    state[i] = {p.x(), p.y(), p.phi()};
  }
  std::vector<double> switches(num_edges, 1.0);
  const auto switchable = [&](int e) {
    return options.switchable_loops && graph.edges[e].kind == ConstraintKind::kLoopClosure;
  };
  for (int e = 0; e < num_edges; ++e) {
    if (switchable(e)) switches[e] = graph.edges[e].initial_switch;
  }
  for (int i = 0; i < num_nodes; ++i) {
    if (!involved[i]) continue;
    ++(free[i] ? result.summary.num_free_nodes : result.summary.num_constant_nodes);
  }

  const SolvePlan plan{.graph = graph,
                       .index = index,
                       .free = free,
                       .involved = involved,
                       .active = active,
                       .sqrt_information = sqrt_information};
  if (result.summary.num_free_nodes > 0) {
    const std::unique_ptr<ceres::LossFunction> loss = MakeLoss(options.loop_loss,
                                                              options.loop_loss_scale);
    std::vector<ceres::Solver::Summary> phases;
    if (options.switchable_loops && options.warm_start) {
      // Switchable constraints that start metres away converge slowly (hundreds of iterations
      // on 10,000 nodes) and switch off true loops on the way. So the poses are first brought
      // near the optimum with the switches held and a robust loss on the loops, and each
      // switch then starts at its stationary value for the chi2 it has there.
      const std::unique_ptr<ceres::LossFunction> warm_loss = MakeLoss(
          options.loop_loss == LoopLoss::kNone ? LoopLoss::kCauchy : options.loop_loss,
          options.loop_loss_scale);
      absl::StatusOr<ceres::Solver::Summary> warm =
          RunCeres(plan, /*with_switches=*/false, warm_loss.get(), options, state, switches);
      if (!warm.ok()) return warm.status();
      phases.push_back(*warm);
      if (warm->termination_type != ceres::CONVERGENCE &&
          warm->termination_type != ceres::NO_CONVERGENCE) {
        return FailureStatus(*warm);
      }
      const double sigma_sq = options.switch_prior_sigma * options.switch_prior_sigma;
      for (int e = 0; e < num_edges; ++e) {
        if (!active[e] || !switchable(e)) continue;
        const double chi2 = Chi2(graph.edges[e], sqrt_information[e], state, index);
        switches[e] = std::min(switches[e], 1.0 / (1.0 + sigma_sq * chi2));
      }
    }
    absl::StatusOr<ceres::Solver::Summary> final_phase = RunCeres(
        plan, /*with_switches=*/options.switchable_loops, loss.get(), options, state, switches);
    if (!final_phase.ok()) return final_phase.status();
    phases.push_back(*final_phase);
    for (const ceres::Solver::Summary& phase : phases) {
      result.summary.iterations += phase.num_successful_steps + phase.num_unsuccessful_steps;
      result.summary.time_s += phase.total_time_in_seconds;
    }
    result.summary.initial_cost = phases.front().initial_cost;
    result.summary.final_cost = phases.back().final_cost;
    result.summary.num_residuals = final_phase->num_residual_blocks;
    result.summary.solver_report = final_phase->BriefReport();
    if (final_phase->termination_type == ceres::NO_CONVERGENCE) {
      return absl::DeadlineExceededError(absl::StrFormat(
          "pose graph optimisation did not converge within %d iterations (cost %.6g -> %.6g): %s",
          options.max_iterations, final_phase->initial_cost, final_phase->final_cost,
          final_phase->BriefReport()));
    }
    if (final_phase->termination_type != ceres::CONVERGENCE ||
        !std::isfinite(final_phase->final_cost)) {
      return FailureStatus(*final_phase);
    }
    for (const std::array<double, 3>& x : state) {
      if (!std::isfinite(x[0]) || !std::isfinite(x[1]) || !std::isfinite(x[2])) {
        return absl::InternalError("pose graph optimisation produced a non-finite pose");
      }
    }
  }


  for (int i = 0; i < num_nodes; ++i) {
    result.poses.emplace(graph.nodes[i].id, Pose2(state[i][0], state[i][1], state[i][2]));
  }
  result.edges.resize(num_edges);
  for (int e = 0; e < num_edges; ++e) {
    const PoseGraphEdge& edge = graph.edges[e];
    PoseGraphEdgeResult& out = result.edges[e];
    out.chi2 = Chi2(edge, sqrt_information[e], state, index);
    out.switch_value = switches[e];
    out.rejected = switchable(e) && switches[e] < options.switch_rejection_threshold;
    out.optimized = active[e];
  }
  return result;
}

}  // namespace

absl::Status Validate(const PoseGraphOptions& options) {
  if (!(options.switch_prior_sigma > 0.0) || !std::isfinite(options.switch_prior_sigma)) {
    return absl::InvalidArgumentError("switch_prior_sigma must be > 0 and finite");
  }
  if (!(options.switch_rejection_threshold > 0.0 && options.switch_rejection_threshold < 1.0)) {
    return absl::InvalidArgumentError("switch_rejection_threshold must be in (0, 1)");
  }
  if (options.loop_loss != LoopLoss::kNone && options.loop_loss != LoopLoss::kCauchy &&
      options.loop_loss != LoopLoss::kHuber) {
    return absl::InvalidArgumentError("loop_loss is unknown");
  }
  if (!(options.loop_loss_scale > 0.0) || !std::isfinite(options.loop_loss_scale)) {
    return absl::InvalidArgumentError("loop_loss_scale must be > 0 and finite");
  }
  if (options.max_iterations < 1) return absl::InvalidArgumentError("max_iterations must be >= 1");
  if (!(options.function_tolerance > 0.0) || !(options.gradient_tolerance > 0.0) ||
      !(options.parameter_tolerance > 0.0)) {
    return absl::InvalidArgumentError("solver tolerances must be > 0");
  }
  if (options.num_threads < 1) return absl::InvalidArgumentError("num_threads must be >= 1");
  if (options.sparse_backend != SparseBackend::kSuiteSparse &&
      options.sparse_backend != SparseBackend::kEigenSparse) {
    return absl::InvalidArgumentError("sparse_backend is unknown");
  }
  return absl::OkStatus();
}

std::string PoseGraphSummary::DebugString() const {
  return absl::StrFormat(
      "PoseGraphSummary{iterations=%d, cost %.6g -> %.6g, %.3f s, %d free / %d constant nodes, "
      "%d residual blocks}",
      iterations, initial_cost, final_cost, time_s, num_free_nodes, num_constant_nodes,
      num_residuals);
}

absl::StatusOr<PoseGraphResult> OptimizePoseGraph(const PoseGraph& graph,
                                                  const PoseGraphOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (absl::Status s = Validate(graph); !s.ok()) return s;
  return Solve(graph, std::vector<bool>(graph.nodes.size(), true), options);
}

absl::StatusOr<PoseGraphResult> OptimizePoseGraphWindow(const PoseGraph& graph,
                                                        std::span<const NodeId> seeds, int hops,
                                                        const PoseGraphOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (absl::Status s = Validate(graph); !s.ok()) return s;
  absl::StatusOr<std::vector<NodeId>> window = NodesWithinHops(graph, seeds, hops);
  if (!window.ok()) return window.status();
  std::vector<bool> free(graph.nodes.size(), false);
  absl::flat_hash_map<NodeId, int> index;
  for (std::size_t i = 0; i < graph.nodes.size(); ++i) index.emplace(graph.nodes[i].id, i);
  for (const NodeId id : *window) free[index.at(id)] = true;
  return Solve(graph, std::move(free), options);
}

}  // namespace panoloc::core

#include "core/point_matcher.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <Eigen/Cholesky>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

Eigen::Vector2d Perp(const Eigen::Vector2d& v) { return {-v.y(), v.x()}; }

// Every k-th index so that at most `max_points` of `n` are taken.
int Stride(int n, int max_points) { return std::max(1, (n + max_points - 1) / max_points); }

// The normal of the neighbourhood of point i (its neighbours in scan order within the radius),
// when the neighbourhood is line-like.
bool NeighbourhoodNormal(const ScanPoints& s, int i, const PointMatchOptions& o,
                         Eigen::Vector2d& normal) {
  constexpr int kHalfWindow = 3;
  const int n = s.size();
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  Eigen::Matrix2d outer = Eigen::Matrix2d::Zero();
  int count = 0;
  const double r2 = o.normal_radius_m * o.normal_radius_m;
  for (int d = -kHalfWindow; d <= kHalfWindow; ++d) {
    int j = i + d;
    if (s.cyclic) {
      j = (j % n + n) % n;
    } else if (j < 0 || j >= n) {
      continue;
    }
    if ((s.xy[j] - s.xy[i]).squaredNorm() > r2) continue;
    sum += s.xy[j];
    outer += s.xy[j] * s.xy[j].transpose();
    ++count;
  }
  if (count < 3) return false;
  const Eigen::Vector2d mean = sum / count;
  const Eigen::Matrix2d c = outer / count - mean * mean.transpose();
  // Closed-form eigen-decomposition of the symmetric 2x2 scatter.
  const double tr = c(0, 0) + c(1, 1);
  const double det = c(0, 0) * c(1, 1) - c(0, 1) * c(0, 1);
  const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  const double large = 0.5 * tr + disc;
  const double small = 0.5 * tr - disc;
  if (!(large > 0.0) || small > o.max_normal_eigen_ratio * large) return false;
  // Eigenvector of the small eigenvalue.
  Eigen::Vector2d v(c(0, 1), small - c(0, 0));
  if (v.squaredNorm() < 1e-24) v = Eigen::Vector2d(small - c(1, 1), c(0, 1));
  if (v.squaredNorm() < 1e-24) return false;
  normal = v.normalized();
  return true;
}

// The evidence of `points` (of scan A, every `stride`-th) moved by T_b_a into scan B.
PointEvidence Evidence(const ScanPoints& points, const PointIndex& b, const Pose2& T_b_a,
                       const PointMatchOptions& o) {
  PointEvidence e;
  const double max_range = b.points().max_range_m;
  const int stride = Stride(points.size(), o.max_points);
  for (int i = 0; i < points.size(); i += stride) {
    ++e.points;
    const Eigen::Vector2d q = T_b_a * points.xy[i];
    const double r = q.norm();
    if (!(r > 0.0) || (max_range > 0.0 && r >= max_range)) continue;
    const double beam = b.BeamRange(std::atan2(q.y(), q.x()));
    if (beam < 0.0) continue;  // outside B's view
    const double margin = o.free_space_margin_m + o.range_margin_fraction * r;
    if (b.Nearest(q, o.inlier_distance_m) >= 0) {
      ++e.visible;
      ++e.inliers;
    } else if (beam > r + margin) {
      ++e.visible;
      ++e.violations;  // B's beam passed through q
    } else if (beam >= r - margin) {
      ++e.visible;  // near B's surface but not on it
    }
    // else: occluded in B, no evidence either way
  }
  return e;
}

void Score(const PointMatchOptions& o, PointMatchResult& r) {
  r.score = (r.forward.inliers + r.backward.inliers) -
            o.violation_weight * (r.forward.violations + r.backward.violations);
}

}  // namespace

absl::Status Validate(const PointMatchOptions& o) {
  if (o.max_points < 10) return absl::InvalidArgumentError("max_points must be >= 10");
  if (o.max_iterations < 1) return absl::InvalidArgumentError("max_iterations must be >= 1");
  if (!(o.initial_gate_m > 0.0) || !(o.final_gate_m > 0.0) || o.final_gate_m > o.initial_gate_m ||
      !std::isfinite(o.initial_gate_m)) {
    return absl::InvalidArgumentError("gates must satisfy 0 < final_gate_m <= initial_gate_m");
  }
  if (!(o.gate_shrink > 0.0 && o.gate_shrink <= 1.0)) {
    return absl::InvalidArgumentError("gate_shrink must be in (0, 1]");
  }
  if (!(o.robust_scale_m > 0.0) || !(o.normal_radius_m > 0.0) || !(o.inlier_distance_m > 0.0) ||
      !(o.free_space_margin_m > 0.0) || !std::isfinite(o.robust_scale_m) ||
      !std::isfinite(o.normal_radius_m) || !std::isfinite(o.inlier_distance_m) ||
      !std::isfinite(o.free_space_margin_m)) {
    return absl::InvalidArgumentError("point matcher distances must be finite and > 0");
  }
  if (!(o.max_normal_eigen_ratio > 0.0 && o.max_normal_eigen_ratio < 1.0)) {
    return absl::InvalidArgumentError("max_normal_eigen_ratio must be in (0, 1)");
  }
  if (!(o.range_margin_fraction >= 0.0) || !(o.violation_weight >= 0.0) ||
      !std::isfinite(o.range_margin_fraction) || !std::isfinite(o.violation_weight)) {
    return absl::InvalidArgumentError(
        "range_margin_fraction and violation_weight must be finite and >= 0");
  }
  return absl::OkStatus();
}

PointIndex::PointIndex(const ScanPoints& points, const PointMatchOptions& options)
    : points_(points) {
  const int n = points_.size();
  normals_.assign(n, Eigen::Vector2d::Zero());
  has_normal_.assign(n, 0);
  for (int i = 0; i < n; ++i) {
    if (!points_.xy[i].allFinite()) continue;
    has_normal_[i] = NeighbourhoodNormal(points_, i, options, normals_[i]) ? 1 : 0;
  }
  // The dense grid (counting sort of the points by cell).
  constexpr int kMaxCells = 1 << 18;
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const Eigen::Vector2d& p : points_.xy) {
    if (!p.allFinite()) continue;
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  if (lo.x() <= hi.x()) {
    const Eigen::Vector2d extent = hi - lo;
    while ((extent.x() / cell_m_ + 1.0) * (extent.y() / cell_m_ + 1.0) > kMaxCells) cell_m_ *= 2.0;
    origin_ = lo;
    width_ = static_cast<int>(extent.x() / cell_m_) + 1;
    height_ = static_cast<int>(extent.y() / cell_m_) + 1;
    cell_start_.assign(static_cast<size_t>(width_) * height_ + 1, 0);
    std::vector<int> cell_of(n, -1);
    for (int i = 0; i < n; ++i) {
      if (!points_.xy[i].allFinite()) continue;
      const Eigen::Vector2d c = (points_.xy[i] - origin_) / cell_m_;
      const int cx = std::min(width_ - 1, static_cast<int>(c.x()));
      const int cy = std::min(height_ - 1, static_cast<int>(c.y()));
      cell_of[i] = cy * width_ + cx;
      ++cell_start_[cell_of[i] + 1];
    }
    for (size_t c = 1; c < cell_start_.size(); ++c) cell_start_[c] += cell_start_[c - 1];
    cell_points_.resize(cell_start_.back());
    std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
    for (int i = 0; i < n; ++i) {
      if (cell_of[i] >= 0) cell_points_[fill[cell_of[i]]++] = i;
    }
  }
  step_rad_ = points_.angular_resolution_rad;
  if (!(step_rad_ > 0.0) && n > 1) {
    step_rad_ = (points_.bearing_rad.back() - points_.bearing_rad.front()) / (n - 1);
  }
}

int PointIndex::Nearest(const Eigen::Vector2d& p, double radius_m) const {
  if (cell_points_.empty() || !p.allFinite()) return -1;
  const Eigen::Vector2d c = (p - origin_) / cell_m_;
  const double r = radius_m / cell_m_;
  if (c.x() + r < 0.0 || c.y() + r < 0.0 || c.x() - r >= width_ || c.y() - r >= height_) {
    return -1;
  }
  const int x0 = std::max(0, static_cast<int>(std::floor(c.x() - r)));
  const int x1 = std::min(width_ - 1, static_cast<int>(std::floor(c.x() + r)));
  const int y0 = std::max(0, static_cast<int>(std::floor(c.y() - r)));
  const int y1 = std::min(height_ - 1, static_cast<int>(std::floor(c.y() + r)));
  double best = radius_m * radius_m;
  int best_i = -1;
  for (int y = y0; y <= y1; ++y) {
    const int row = y * width_;
    for (int k = cell_start_[row + x0]; k < cell_start_[row + x1 + 1]; ++k) {
      const int i = cell_points_[k];
      const double d2 = (points_.xy[i] - p).squaredNorm();
      if (d2 <= best) {
        best = d2;
        best_i = i;
      }
    }
  }
  return best_i;
}

double PointIndex::BeamRange(double bearing_rad) const {
  const std::vector<double>& b = points_.bearing_rad;
  if (b.empty() || !std::isfinite(bearing_rad)) return -1.0;
  double x = bearing_rad;
  if (points_.cyclic) {
    x = b.front() + std::fmod(x - b.front() + 4.0 * kTwoPi, kTwoPi);
  }
  const double tolerance = 1.5 * step_rad_;
  const auto it = std::lower_bound(b.begin(), b.end(), x);
  double best = tolerance;
  int best_i = -1;
  auto consider = [&](int i, double offset) {
    const double d = std::abs(b[i] + offset - x);
    if (d <= best) {
      best = d;
      best_i = i;
    }
  };
  const int n = static_cast<int>(b.size());
  const int k = static_cast<int>(it - b.begin());
  if (k < n) consider(k, 0.0);
  if (k > 0) consider(k - 1, 0.0);
  if (points_.cyclic) {
    consider(0, kTwoPi);
    consider(n - 1, -kTwoPi);
  }
  return best_i < 0 ? -1.0 : points_.range_m[best_i];
}

double PointMatchResult::InlierFraction() const {
  const int visible = forward.visible + backward.visible;
  return visible > 0 ? static_cast<double>(forward.inliers + backward.inliers) / visible : 0.0;
}

double PointMatchResult::ViolationFraction() const {
  const int visible = forward.visible + backward.visible;
  return visible > 0 ? static_cast<double>(forward.violations + backward.violations) / visible
                     : 0.0;
}

std::string PointMatchResult::DebugString() const {
  return absl::StrFormat(
      "PointMatch{T=%s, score=%.1f, inliers=%.3f, violations=%.3f, corr=%d, rms=%.4f m}",
      T_ref_test.DebugString(), score, InlierFraction(), ViolationFraction(), correspondences,
      rms_m);
}

PointMatchResult Verify(const PointIndex& test_index, const PointIndex& ref_index,
                        const Pose2& T_ref_test, const PointMatchOptions& options) {
  PointMatchResult r;
  r.T_ref_test = T_ref_test;
  r.forward = Evidence(test_index.points(), ref_index, T_ref_test, options);
  r.backward = Evidence(ref_index.points(), test_index, T_ref_test.inverse(), options);
  Score(options, r);
  return r;
}

PointMatchResult RefineAndVerify(const PointIndex& test_index, const PointIndex& ref_index,
                                 const Pose2& initial, const PointMatchOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid PointMatchOptions");
  const ScanPoints& test = test_index.points();
  const int stride = Stride(test.size(), options.max_points);
  Eigen::Vector3d x(initial.x(), initial.y(), initial.phi());
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  int correspondences = 0;
  double rms = 0.0;
  double gate = options.initial_gate_m;
  for (int it = 0; it < options.max_iterations && !ref_index.empty(); ++it) {
    const Pose2 T(x(0), x(1), x(2));
    const Eigen::Matrix2d R = T.rotation();
    // The robust scale follows the gate: while the pose may still be decimetres off, the few
    // points that bind the weak direction (door jambs in a corridor) must keep their weight.
    const double scale = std::max(options.robust_scale_m, options.robust_gate_fraction * gate);
    const double c2 = scale * scale;
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    double weighted_r2 = 0.0, weight_sum = 0.0;
    int used = 0;
    for (int i = 0; i < test.size(); i += stride) {
      const Eigen::Vector2d Rp = R * test.xy[i];
      const Eigen::Vector2d q = Rp + T.translation();
      const int j = ref_index.Nearest(q, gate);
      if (j < 0) continue;
      const Eigen::Vector2d d = q - ref_index.points().xy[j];
      const Eigen::Vector2d dq_dphi = Perp(Rp);
      if (ref_index.has_normal(j)) {
        // Point to line: r = n . (R p + t - q_j).
        const Eigen::Vector2d& nrm = ref_index.normal(j);
        const double r = nrm.dot(d);
        const double w = 1.0 / (1.0 + r * r / c2);  // Cauchy
        const Eigen::Vector3d J(nrm.x(), nrm.y(), nrm.dot(dq_dphi));
        H += w * J * J.transpose();
        g += w * r * J;
        weighted_r2 += w * r * r;
        weight_sum += w;
      } else {
        // Point to point, both coordinates.
        const double w = 1.0 / (1.0 + d.squaredNorm() / c2);
        const Eigen::Vector3d Jx(1.0, 0.0, dq_dphi.x());
        const Eigen::Vector3d Jy(0.0, 1.0, dq_dphi.y());
        H += w * (Jx * Jx.transpose() + Jy * Jy.transpose());
        g += w * (d.x() * Jx + d.y() * Jy);
        weighted_r2 += w * d.squaredNorm();
        weight_sum += 2.0 * w;
      }
      ++used;
    }
    correspondences = used;
    if (used < 6) break;
    rms = std::sqrt(weighted_r2 / std::max(1e-12, weight_sum));
    // Levenberg damping keeps the step finite along a direction without information (a
    // corridor): there the pose stays where the hypothesis put it.
    const double damping = 1e-6 * std::max(1.0, H.trace());
    const Eigen::Vector3d delta =
        -(H + damping * Eigen::Matrix3d::Identity()).ldlt().solve(g);
    if (!delta.allFinite()) break;
    x += delta;
    const double sigma2 = std::max(1e-8, weighted_r2 / std::max(1.0, weight_sum - 3.0));
    information = H / sigma2;
    const bool at_final = gate <= options.final_gate_m;
    gate = std::max(options.final_gate_m, gate * options.gate_shrink);
    if (at_final && delta.head<2>().norm() < 1e-4 && std::abs(delta(2)) < 1e-5) break;
  }
  PointMatchResult r = Verify(test_index, ref_index, Pose2(x(0), x(1), x(2)), options);
  r.information = information;
  r.correspondences = correspondences;
  r.rms_m = rms;
  return r;
}

}  // namespace panoloc::core

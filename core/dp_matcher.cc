#include "core/dp_matcher.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>
#include <vector>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_format.h"
#include "core/matcher_internal.h"
#include "core/second_shift.h"

namespace panoloc::core {
namespace {

using matcher_internal::FirstLock;
using matcher_internal::LockResult;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = std::numbers::pi;


// Relative and absolute slack added to the closed-form intervals below. The intervals only
// decide which cells are evaluated at all; the value of q itself is always computed exactly, so
// widening them never changes a result, it only keeps rounding from dropping a cell.
double Widen(double x) { return 1e-9 * (1.0 + std::abs(x)); }

// One cell (o, p) of P_ij, modelled as a function of the remaining shift s along l_j: after the
// first lock the test segment o has mean m0 + s u and a fixed covariance, so every quantity of
// (5.10)-(5.15) is either constant in s or, for b_go and b_gp (5.14), linear in it. q > 0 only
// for s in [lo, hi] (a superset of the exact set).
struct Cell {
  int o = 0, p = 0;    // original indices
  int ro = 0, rp = 0;  // re-sorted coordinates (figure 5.16)
  double lo = -kInf, hi = kInf;
  // Distance a_o(s) = a0 + s a1 of the moved line; TransformSegment flips the normal when it is
  // negative, and SegmentSimilarity then compares n_o . v2_p (dot0) with the flipped sign.
  double a0 = 0.0, a1 = 0.0, dot0 = 0.0;
  // (5.15): e(s) = v2* . (m_o(s) - m_p) = e0 + s gamma, b_go = w_p e, b_gp = -w_o e (5.14);
  // po, pp are the principal-axis variances across g and so, sp those along it (5.12); k_o, k_p
  // the factors of e^2 in (5.13), M_o / (M_o - 1) w_p^2 and M_p / (M_p - 1) w_o^2.
  double e0 = 0.0, gamma = 0.0;
  double k_o = 0.0, k_p = 0.0;
  double po = 0.0, so = 0.0, pp = 0.0, sp = 0.0;
  // (5.9): A(s) = ga0 + s ga1, B^2 = gb2.
  double ga0 = 0.0, ga1 = 0.0, gb2 = 0.0;
  // Upper bound of q over all s (its value where b_go = b_gp = 0, resp. A = 0).
  double q_ub = 0.0;
};

// The shift- and rotation-independent part of a pair (o, p), computed once per call.
struct PairConstants {
  double w_o = 0.5;            // M_o / (M_o + M_p) of (5.10), 0.5 without points
  double k_o = 0.0, k_p = 0.0;  // see Cell
  // Rotation-invariant upper bound of q(o, p) over every transform (see MakePairConstants).
  double q_bound = 1.0;
};

// A segment in the frame of (5.17) of the current first lock (x along l_j, y across it): its
// mean and its scatter (M - 1) C, so that a second lock only adds two of these.
struct ShiftFrameStats {
  double mx = 0.0, my = 0.0;
  double sxx = 0.0, syy = 0.0, sxy = 0.0;
};

ShiftFrameStats InShiftFrame(const Eigen::Vector2d& mean, const Eigen::Matrix2d& covariance,
                             int num_points, const Eigen::Vector2d& ex) {
  const Eigen::Vector2d ey(-ex.y(), ex.x());
  const double w = std::max(num_points - 1, 0);
  ShiftFrameStats f;
  f.mx = ex.dot(mean);
  f.my = ey.dot(mean);
  f.sxx = w * ex.dot(covariance * ex);
  f.syy = w * ey.dot(covariance * ey);
  f.sxy = w * ex.dot(covariance * ey);
  return f;
}

// (5.17) for test segment k after the first lock and reference segment l.
SecondShift ShiftOfLock(const ShiftFrameStats& k, const ShiftFrameStats& l, double min_angle) {
  return OptimalSecondShiftInFrame(k.mx - l.mx, k.my - l.my, k.sxx + l.sxx, k.syy + l.syy,
                                   k.sxy + l.sxy, min_angle);
}

// An admitted pair of the current start pair before its cell is modelled.
struct Admission {
  int o = 0, p = 0, ro = 0, rp = 0;
};

// An active cell of one lock, in DP order.
struct Active {
  int cell = 0;
  int ro = 0, rp = 0;
  int region = 0;  // 0: R0, 1: R1, 2: R2
  double q = 0.0;
  double Q = 0.0;
  int pred = -1;  // index into the active list, or one of the k* markers below
};
constexpr int kPredNone = -1;
constexpr int kPredA = -2;
constexpr int kPredB = -3;

class FastMatcher {
 public:
  // `q_floor` >= 0: locks with Q below it need not be found (MatchAgainstReferences); 0 gives
  // exactly the result of MatchScansExhaustive.
  FastMatcher(const SegmentScan& test, const SegmentScan& ref, const MatcherOptions& options,
              double q_floor = 0.0)
      : q_floor_(q_floor),
        test_(test),
        ref_(ref),
        options_(options),
        m_(test.size()),
        n_(ref.size()),
        cyclic_(matcher_internal::CyclicMode(test, ref)),
        prior_(options.prior),
        statistical_(options.similarity.measure == SimilarityMeasure::kStatistical),
        r_th_(options.similarity.r_th),
        r2_(options.similarity.r_th * options.similarity.r_th) {
    // For every test segment o, the rotations that make each reference segment parallel to it,
    // sorted and repeated at +-2 pi, so that P_ij is found by a window search around phi_ij.
    by_rotation_.resize(m_);
    pair_rotation_.resize(static_cast<size_t>(m_) * n_);
    for (int o = 0; o < m_; ++o) {
      auto& list = by_rotation_[o];
      for (int p = 0; p < n_; ++p) {
        const double r = matcher_internal::PairRotation(test.segments[o], ref.segments[p]);
        pair_rotation_[static_cast<size_t>(o) * n_ + p] = r;
        list.push_back({r, p});
        list.push_back({r - 2.0 * kPi, p});
        list.push_back({r + 2.0 * kPi, p});
      }
      std::sort(list.begin(), list.end());
    }
    pair_.resize(static_cast<size_t>(m_) * n_);
    for (int o = 0; o < m_; ++o) {
      for (int p = 0; p < n_; ++p) {
        pair_[static_cast<size_t>(o) * n_ + p] =
            MakePairConstants(test.segments[o], ref.segments[p]);
      }
    }
    mean0_.resize(m_);
    cov0_.resize(m_);
    frame_o_.resize(m_);
    frame_p_.resize(n_);
    normal0_.resize(m_);
    alpha0_.resize(m_);
    stamp_o_.assign(m_, 0);
    stamp_p_.assign(n_, 0);
    max_o_.assign(m_, 0.0);
    max_p_.assign(n_, 0.0);
    cells_.reserve(static_cast<size_t>(m_) * n_);
    admitted_.reserve(static_cast<size_t>(m_) * n_);
    locks_.reserve(static_cast<size_t>(m_) * n_);
    active_.reserve(static_cast<size_t>(m_) * n_);
  }

  MatchResult Run() {
    if (m_ < 2 || n_ < 2) return matcher_internal::FinalizeMatch(test_, ref_, {}, options_, {}, {});
    // Start pairs with long segments first: they are the most likely true correspondences, so
    // a good Q is found early and the bound prunes more of the rest. The order does not change
    // the result.
    std::vector<std::pair<double, int>> order;
    order.reserve(static_cast<size_t>(m_) * n_);
    for (int i = 0; i < m_; ++i) {
      for (int j = 0; j < n_; ++j) {
        const double len =
            std::min(test_.segments[i].length_m(), ref_.segments[j].length_m());
        order.push_back({-len, i * n_ + j});
      }
    }
    std::sort(order.begin(), order.end());

    std::vector<LockResult> candidates;
    for (const auto& [unused, ij] : order) {
      const int i = ij / n_;
      const int j = ij % n_;
      ProcessStartPair(i, j, candidates);
    }
    const auto path_of = [this](const LockResult& c) {
      std::vector<SegmentPair> path;
      EvaluateStored(c, &path);
      return path;
    };
    return matcher_internal::FinalizeMatch(test_, ref_, std::move(candidates), options_, path_of,
                                           stats_);
  }

 private:
  // Locks below this Q are not needed: below min_hypothesis_ratio times the best so far they are
  // dropped by FinalizeMatch anyway, and below q_floor_ the caller does not want them.
  double Threshold() const {
    return std::max(options_.min_hypothesis_ratio * best_q_, q_floor_);
  }

  // Smallest over all rotations of s_perp^2 / s_par^2 for a segment with covariance C (5.12):
  // after any rotation the variances along and across g lie between the eigenvalues of C, so
  // s_perp^2 >= lambda_min and s_par^2 <= lambda_max, and (5.13) only adds to s_perp^2.
  static double MinSpreadRatio(const Eigen::Matrix2d& c) {
    const double sxx = c(0, 0), syy = c(1, 1), sxy = 0.5 * (c(0, 1) + c(1, 0));
    const double mid = 0.5 * (sxx + syy);
    const double rad = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
    const double l_max = mid + rad;
    const double l_min = mid - rad;
    return l_max > 0.0 ? std::max(l_min, 0.0) / l_max : 0.0;
  }

  PairConstants MakePairConstants(const LineSegment& so, const LineSegment& sp) const {
    PairConstants pc;
    const double mo = std::max(so.num_points, 0);
    const double mp = std::max(sp.num_points, 0);
    pc.w_o = (mo + mp) > 0.0 ? mo / (mo + mp) : 0.5;
    const double w_p = 1.0 - pc.w_o;
    const double sf_o = so.num_points > 1 ? so.num_points / (so.num_points - 1.0) : 1.0;
    const double sf_p = sp.num_points > 1 ? sp.num_points / (sp.num_points - 1.0) : 1.0;
    pc.k_o = sf_o * w_p * w_p;
    pc.k_p = sf_p * pc.w_o * pc.w_o;
    if (statistical_) {
      // q = 1 - r_max / r_th (5.15) with r^2 >= MinSpreadRatio for both segments, whatever the
      // lock. The slack covers the rounding of the rotated covariances (sqrt of an absolute
      // error of 1e-16 lambda_max); the bound only decides what is evaluated, never a value.
      const double r2_min = std::max(MinSpreadRatio(so.covariance), MinSpreadRatio(sp.covariance));
      pc.q_bound = std::min(1.0, 1.0 - std::sqrt(r2_min) / r_th_ + 1e-6);
    }
    return pc;
  }

  // Collects P_ij in DP order (by re-sorted test index) into cells_ and returns the index of
  // the cell (i, j), or -1 when the start pair is ruled out before or after modelling its cells.
  int BuildCells(int i, int j, const FirstLock& first) {
    cells_.clear();
    admitted_.clear();
    const double phi = pair_rotation_[static_cast<size_t>(i) * n_ + j];
    const double gate = options_.angle_gate_rad;
    const double slack = 1e-9;
    ++stamp_;
    // Rotation-invariant bound over all locks of (i, j): a path uses every test and every
    // reference segment at most once, so Q <= the sum of the best q_bound per row (column).
    double sum_o = 0.0, sum_p = 0.0;
    for (int ro = 0; ro < m_; ++ro) {
      const int o = cyclic_ ? (i + ro) % m_ : ro;
      const auto& list = by_rotation_[o];
      auto it = std::lower_bound(list.begin(), list.end(),
                                 std::pair<double, int>{phi - gate - slack, -1});
      double row_max = 0.0;
      for (; it != list.end() && it->first <= phi + gate + slack; ++it) {
        const int p = it->second;
        const size_t op = static_cast<size_t>(o) * n_ + p;
        if (!matcher_internal::Admitted(pair_rotation_[op], phi, gate)) continue;  // (5.2)
        const int rp = cyclic_ ? (p - j + n_) % n_ : p;
        // In cyclic mode a cell in row or column 0 other than (i, j) lies on no path.
        if (cyclic_ && (ro == 0) != (rp == 0)) continue;
        admitted_.push_back({o, p, ro, rp});
        const double qb = pair_[op].q_bound;
        row_max = std::max(row_max, qb);
        if (stamp_p_[p] != stamp_) {
          stamp_p_[p] = stamp_;
          max_p_[p] = 0.0;
        }
        if (qb > max_p_[p]) {
          sum_p += qb - max_p_[p];
          max_p_[p] = qb;
        }
      }
      sum_o += row_max;
    }
    if (std::min(sum_o, sum_p) * (1.0 + 1e-9) < Threshold()) return -1;

    // The test segments after the first lock, as TransformSegment moves them.
    const Eigen::Matrix2d rot = first.T0.rotation();
    const Eigen::Vector2d t0 = first.T0.translation();
    for (int o = 0; o < m_; ++o) {
      const LineSegment& seg = test_.segments[o];
      mean0_[o] = t0 + rot * seg.mean;
      cov0_[o] = rot * seg.covariance * rot.transpose();
      normal0_[o] = rot * seg.v2;
      if (!statistical_) alpha0_[o] = NormalizeAngle(std::atan2(normal0_[o].y(), normal0_[o].x()));
      frame_o_[o] = InShiftFrame(mean0_[o], cov0_[o], seg.num_points, first.direction);
    }
    for (int p = 0; p < n_; ++p) {
      const LineSegment& seg = ref_.segments[p];
      frame_p_[p] = InShiftFrame(seg.mean, seg.covariance, seg.num_points, first.direction);
    }
    const Eigen::Vector2d& u = first.direction;
    int cell_a = -1;
    for (const Admission& ad : admitted_) {
      Cell& c = cells_.emplace_back();
      c.o = ad.o;
      c.p = ad.p;
      c.ro = ad.ro;
      c.rp = ad.rp;
      if (!ModelCell(c, u)) {
        cells_.pop_back();
        continue;
      }
      if (ad.o == i && ad.p == j) cell_a = static_cast<int>(cells_.size()) - 1;
    }
    if (cell_a < 0) return -1;

    // The same bound with the exact q_ub of the modelled cells.
    ++stamp_;
    sum_o = 0.0;
    sum_p = 0.0;
    for (const Cell& c : cells_) {
      if (stamp_o_[c.o] != stamp_) {
        stamp_o_[c.o] = stamp_;
        max_o_[c.o] = 0.0;
      }
      if (stamp_p_[c.p] != stamp_) {
        stamp_p_[c.p] = stamp_;
        max_p_[c.p] = 0.0;
      }
      if (c.q_ub > max_o_[c.o]) {
        sum_o += c.q_ub - max_o_[c.o];
        max_o_[c.o] = c.q_ub;
      }
      if (c.q_ub > max_p_[c.p]) {
        sum_p += c.q_ub - max_p_[c.p];
        max_p_[c.p] = c.q_ub;
      }
    }
    if (std::min(sum_o, sum_p) < Threshold()) return -1;
    return cell_a;
  }

  // Fills the closed-form model of cell c; false when q = 0 for every shift.
  bool ModelCell(Cell& c, const Eigen::Vector2d& u) const {
    const LineSegment& sp = ref_.segments[c.p];
    const Eigen::Vector2d& m0 = mean0_[c.o];
    const Eigen::Vector2d& n0 = normal0_[c.o];
    c.a0 = n0.dot(m0);
    c.a1 = n0.dot(u);
    c.dot0 = n0.dot(sp.v2);
    double lo = -kInf, hi = kInf;
    double q_ub = 0.0;
    if (statistical_) {
      const Eigen::Matrix2d& cov_o = cov0_[c.o];
      const PairConstants& pc = pair_[static_cast<size_t>(c.o) * n_ + c.p];
      c.k_o = pc.k_o;
      c.k_p = pc.k_p;
      // g of (5.11): the same closed-form eigenvector as CombineSegments.
      const Eigen::Matrix2d cstar = pc.w_o * cov_o + (1.0 - pc.w_o) * sp.covariance;
      const double sxx = cstar(0, 0);
      const double syy = cstar(1, 1);
      const double sxy = 0.5 * (cstar(0, 1) + cstar(1, 0));
      const double trace = sxx + syy;
      const double root = std::sqrt((sxx - syy) * (sxx - syy) + 4.0 * sxy * sxy);
      const double lambda2 = 0.5 * (trace - root);
      const Eigen::Vector2d v2a(sxy, lambda2 - sxx);
      const Eigen::Vector2d v2b(lambda2 - syy, sxy);
      Eigen::Vector2d v2 = v2a.squaredNorm() >= v2b.squaredNorm() ? v2a : v2b;
      const double norm = v2.norm();
      if (!(root > 1e-12 * std::abs(trace)) || !(norm > 0.0)) {
        v2 = n0.squaredNorm() > 0.0 ? n0 : sp.v2;
        if (!(v2.squaredNorm() > 0.0)) v2 = Eigen::Vector2d::UnitX();
        v2.normalize();
      } else {
        v2 /= norm;
      }
      const Eigen::Vector2d v1(-v2.y(), v2.x());
      c.so = std::max(0.0, v1.dot(cov_o * v1));
      c.sp = std::max(0.0, v1.dot(sp.covariance * v1));
      c.po = std::max(0.0, v2.dot(cov_o * v2));
      c.pp = std::max(0.0, v2.dot(sp.covariance * v2));
      c.e0 = v2.dot(m0 - sp.mean);
      c.gamma = v2.dot(u);
      if (!(c.so > 0.0) || !(c.sp > 0.0)) return false;
      // q > 0 <=> po + sf_o w_p^2 e^2 < r_th^2 so and pp + sf_p w_o^2 e^2 < r_th^2 sp (5.15).
      const double lim_o = r2_ * c.so - c.po;
      const double lim_p = r2_ * c.sp - c.pp;
      if (!(lim_o > 0.0) || !(lim_p > 0.0)) return false;
      const double k_o = c.k_o;
      const double k_p = c.k_p;
      // e^2 < min(lim_o / k_o, lim_p / k_p), the smaller ratio picked without dividing twice.
      double e2 = kInf;
      if (k_o > 0.0 && (!(k_p > 0.0) || lim_o * k_p <= lim_p * k_o)) {
        e2 = lim_o / k_o;
      } else if (k_p > 0.0) {
        e2 = lim_p / k_p;
      }
      if (std::isfinite(e2)) {
        const double e_max = std::sqrt(e2) * (1.0 + 1e-9) + 1e-12;
        if (c.gamma != 0.0) {
          const double inv_gamma = 1.0 / c.gamma;
          const double s1 = (-e_max - c.e0) * inv_gamma;
          const double s2 = (e_max - c.e0) * inv_gamma;
          lo = std::min(s1, s2);
          hi = std::max(s1, s2);
        } else if (!(std::abs(c.e0) < e_max)) {
          return false;
        }
      }
      q_ub = 1.0 - std::sqrt(std::max(c.po / c.so, c.pp / c.sp)) / r_th_;
    } else {
      const SimilarityOptions& sim = options_.similarity;
      c.ga0 = sim.c_a_per_m * (c.a0 - sp.a_m);
      c.ga1 = sim.c_a_per_m * c.a1;
      const double b = sim.c_alpha_per_rad * NormalizeAngle(alpha0_[c.o] - sp.alpha_rad);
      c.gb2 = b * b;
      const double min_q = sim.min_geometrical_similarity;
      if (min_q > 0.0) {
        // q >= min_q <=> A^2 <= 1 / min_q - 1 - B^2 (5.9).
        const double rhs = 1.0 / min_q - 1.0 - c.gb2;
        if (rhs < -1e-9) return false;
        const double a_max = std::sqrt(std::max(rhs, 0.0)) * (1.0 + 1e-9) + 1e-12;
        if (c.ga1 != 0.0) {
          const double s1 = (-a_max - c.ga0) / c.ga1;
          const double s2 = (a_max - c.ga0) / c.ga1;
          lo = std::min(s1, s2);
          hi = std::max(s1, s2);
        } else if (!(std::abs(c.ga0) <= a_max)) {
          return false;
        }
      }
      q_ub = 1.0 / (1.0 + c.gb2);
    }
    // The normal must not flip: a_o(s) >= 0 when dot0 > 0 (the only admitted case for a gate
    // below 90 degrees), a_o(s) < 0 when dot0 < 0.
    if (c.dot0 == 0.0) return false;
    const double sign = c.dot0 > 0.0 ? 1.0 : -1.0;
    const double a0 = sign * c.a0, a1 = sign * c.a1;
    if (a1 > 0.0) {
      lo = std::max(lo, -a0 / a1);
    } else if (a1 < 0.0) {
      hi = std::min(hi, -a0 / a1);
    } else if (!(a0 >= 0.0)) {
      return false;
    }
    lo -= Widen(lo);
    hi += Widen(hi);
    if (!(lo <= hi)) return false;
    c.lo = lo;
    c.hi = hi;
    c.q_ub = std::max(q_ub, 0.0);
    return c.q_ub > 0.0;
  }

  // q(o, p) of the cell at shift s: SegmentSimilarity of the moved segment o and p, in closed
  // form.
  double Eval(const Cell& c, double s) const {
    const double a = c.a0 + s * c.a1;
    const double dot = a < 0.0 ? -c.dot0 : c.dot0;
    if (!(dot > 0.0)) return 0.0;
    if (statistical_) {
      const double e = c.e0 + s * c.gamma;
      const double e2 = e * e;
      const double s2po = c.po + c.k_o * e2;  // (5.13) with b_go = w_p e, b_gp = -w_o e (5.14)
      const double s2pp = c.pp + c.k_p * e2;
      if (!(s2po < r2_ * c.so) || !(s2pp < r2_ * c.sp)) return 0.0;
      const double r2max = std::max(s2po / c.so, s2pp / c.sp);
      const double q = 1.0 - std::sqrt(r2max) / r_th_;  // (5.15)
      return q > 0.0 ? q : 0.0;
    }
    const double A = c.ga0 + s * c.ga1;
    const double q = 1.0 / (1.0 + A * A + c.gb2);  // (5.9)
    return q >= options_.similarity.min_geometrical_similarity && q > 0.0 ? q : 0.0;
  }

  void ProcessStartPair(int i, int j, std::vector<LockResult>& candidates) {
    ++stats_.start_pairs;
    const LineSegment& seg_i = test_.segments[i];
    const LineSegment& seg_j = ref_.segments[j];
    const FirstLock first = matcher_internal::MakeFirstLock(seg_i, seg_j);
    if (!prior_.RotationMayPass(first.T0.phi())) return;
    const int cell_a = BuildCells(i, j, first);
    if (cell_a < 0) return;
    const Cell& a = cells_[cell_a];
    ++stats_.modelled_start_pairs;
    // The second locks: their shifts xi_kl (5.17) and transforms.
    locks_.clear();
    double s_min = kInf, s_max = -kInf;
    for (int b = 0; b < static_cast<int>(cells_.size()); ++b) {
      if (b == cell_a) continue;
      const Cell& cb = cells_[b];
      if (!matcher_internal::LockOrderValid(cyclic_, i, j, cb.o, cb.p)) continue;
      const SecondShift shift =
          ShiftOfLock(frame_o_[cb.o], frame_p_[cb.p], options_.min_lock_angle_rad);  // (5.17)
      const double s = -shift.xi_m;
      // The start pair and the second lock must themselves have q > 0 to be on a path.
      if (s < cb.lo || s > cb.hi || s < a.lo || s > a.hi) continue;
      if (prior_.active() && !prior_.Passes(matcher_internal::LockTransform(first, s))) continue;
      ++stats_.locks;
      locks_.push_back({b, s});
      s_min = std::min(s_min, s);
      s_max = std::max(s_max, s);
    }
    if (locks_.empty()) return;

    // Exact bound per lock in O(1): the shift axis [s_min, s_max] is cut into bins, and each bin
    // holds the sum of q_ub over the cells whose interval overlaps it. Every cell of a path at s
    // has q > 0 there, so it overlaps the bin of s, and Q <= the bin's sum.
    const int num_bins = std::clamp(static_cast<int>(locks_.size()), 1, kMaxBins);
    const double width = (s_max - s_min) / num_bins;
    const double inv_width = width > 0.0 ? 1.0 / width : 0.0;
    const auto bin_of = [&](double s) {
      if (!(s > s_min)) return 0;
      if (!(s < s_max)) return num_bins - 1;
      return std::min(static_cast<int>((s - s_min) * inv_width), num_bins - 1);
    };
    std::fill(bins_.begin(), bins_.begin() + num_bins + 1, 0.0);
    for (const Cell& c : cells_) {
      if (c.hi < s_min || c.lo > s_max) continue;
      bins_[bin_of(c.lo)] += c.q_ub;
      bins_[bin_of(c.hi) + 1] -= c.q_ub;
    }
    for (int k = 1; k < num_bins; ++k) bins_[k] += bins_[k - 1];

    for (const PendingLock& lock : locks_) {
      // Slack for the rounding of the running sums.
      if (bins_[bin_of(lock.s)] * (1.0 + 1e-9) + 1e-9 < Threshold()) continue;
      const Cell& cb = cells_[lock.cell];
      const double Q = EvaluateLock(cell_a, lock.cell, lock.s, Threshold(), nullptr);
      if (Q > 0.0 && Q >= Threshold()) {
        candidates.push_back(
            {Q, i, j, cb.o, cb.p, matcher_internal::LockTransform(first, lock.s)});
        best_q_ = std::max(best_q_, Q);
      }
    }
  }

  // Q_max,ijkl of the lock (A = cells_[cell_a], B = cells_[cell_b]) at shift s; 0 when no path
  // exists or when an exact upper bound shows Q < tau. `path`, if given, receives P_opt,ijkl.
  double EvaluateLock(int cell_a, int cell_b, double s, double tau,
                      std::vector<SegmentPair>* path) {
    const Cell& ca = cells_[cell_a];
    const Cell& cb = cells_[cell_b];
    const double q_a = Eval(ca, s);
    const double q_b = Eval(cb, s);
    if (!(q_a > 0.0) || !(q_b > 0.0)) return 0.0;
    ++stats_.gathered_locks;
    // The lock that comes first in the (re-sorted) order is the DP's anchor "A".
    const bool a_first = cyclic_ || ca.ro < cb.ro;
    const Cell& lo_cell = a_first ? ca : cb;
    const Cell& hi_cell = a_first ? cb : ca;
    const double q_lo = a_first ? q_a : q_b;
    const double q_hi = a_first ? q_b : q_a;
    const int ao = lo_cell.ro, ap = lo_cell.rp, bo = hi_cell.ro, bp = hi_cell.rp;

    // Active cells of R0 (linear only), R1 and R2 (5.26), in DP order, with their q.
    active_.clear();
    ++stamp_;
    double sum_o = 0.0, sum_p = 0.0;
    for (int idx = 0; idx < static_cast<int>(cells_.size()); ++idx) {
      const Cell& c = cells_[idx];
      if (s < c.lo || s > c.hi || idx == cell_a || idx == cell_b) continue;
      int region;
      if (c.ro < ao && c.rp < ap) {
        region = 0;
      } else if (c.ro > ao && c.ro < bo && c.rp > ap && c.rp < bp) {
        region = 1;
      } else if (c.ro > bo && c.rp > bp) {
        region = 2;
      } else {
        continue;
      }
      const double q = Eval(c, s);
      if (!(q > 0.0)) continue;  // dropout
      active_.push_back({idx, c.ro, c.rp, region, q, 0.0, kPredNone});
      if (stamp_o_[c.o] != stamp_) {
        stamp_o_[c.o] = stamp_;
        max_o_[c.o] = 0.0;
      }
      if (stamp_p_[c.p] != stamp_) {
        stamp_p_[c.p] = stamp_;
        max_p_[c.p] = 0.0;
      }
      if (q > max_o_[c.o]) {
        sum_o += q - max_o_[c.o];
        max_o_[c.o] = q;
      }
      if (q > max_p_[c.p]) {
        sum_p += q - max_p_[c.p];
        max_p_[c.p] = q;
      }
    }
    // Exact bound: a path holds both locks and uses each segment at most once.
    if (q_lo + q_hi + std::min(sum_o, sum_p) < tau) return 0.0;
    ++stats_.dp_runs;

    // List-based DP (5.24) over the active cells only. The regions are visited in path order
    // R0 -> A -> R1 -> B -> R2; a cell's predecessors are the earlier cells of its own region
    // and the anchor that opens it.
    const int count = static_cast<int>(active_.size());
    double Q_lo = q_lo, Q_hi = 0.0;
    int pred_lo = kPredNone, pred_hi = kPredA;
    for (int region = 0; region < 3; ++region) {
      const double base = region == 0 ? 0.0 : (region == 1 ? Q_lo : Q_hi);
      const int base_pred = region == 0 ? kPredNone : (region == 1 ? kPredA : kPredB);
      double best_in_region = -1.0;
      int best_idx = -1;
      for (int x = 0; x < count; ++x) {
        Active& cx = active_[x];
        if (cx.region != region) continue;
        double best = base;
        int pred = base_pred;
        for (int y = 0; y < x; ++y) {
          const Active& cy = active_[y];
          if (cy.region != region || cy.ro >= cx.ro || cy.rp >= cx.rp) continue;
          if (cy.Q > best) {
            best = cy.Q;
            pred = y;
          }
        }
        cx.Q = best + cx.q;
        cx.pred = pred;
        if (cx.Q > best_in_region) {
          best_in_region = cx.Q;
          best_idx = x;
        }
      }
      if (region == 0) {
        if (best_idx >= 0) {
          Q_lo = q_lo + best_in_region;
          pred_lo = best_idx;
        }
        Q_hi = 0.0;
      } else if (region == 1) {
        Q_hi = q_hi + Q_lo;
        pred_hi = kPredA;
        if (best_idx >= 0 && best_in_region > Q_lo) {
          Q_hi = q_hi + best_in_region;
          pred_hi = best_idx;
        }
      } else {
        // End point (5.27): the best cell of R2, (k, l) included.
        double q_end = Q_hi;
        int end = kPredB;
        if (best_idx >= 0 && best_in_region > Q_hi) {
          q_end = best_in_region;
          end = best_idx;
        }
        if (path != nullptr) Backtrack(end, pred_lo, pred_hi, lo_cell, hi_cell, path);
        return q_end;
      }
    }
    return 0.0;  // unreachable
  }

  void Backtrack(int end, int pred_lo, int pred_hi, const Cell& lo_cell, const Cell& hi_cell,
                 std::vector<SegmentPair>* path) const {
    path->clear();
    int x = end;
    while (x != kPredNone) {
      if (x == kPredB) {
        path->push_back({hi_cell.o, hi_cell.p});
        x = pred_hi;
      } else if (x == kPredA) {
        path->push_back({lo_cell.o, lo_cell.p});
        x = pred_lo;
      } else {
        const Cell& c = cells_[active_[x].cell];
        path->push_back({c.o, c.p});
        x = active_[x].pred;
      }
    }
    std::reverse(path->begin(), path->end());
  }

  // Re-evaluates a stored lock with its path (same computation as during the search).
  void EvaluateStored(const LockResult& lock, std::vector<SegmentPair>* path) {
    const FirstLock first =
        matcher_internal::MakeFirstLock(test_.segments[lock.i], ref_.segments[lock.j]);
    const double saved_best = best_q_;
    const double saved_floor = q_floor_;
    best_q_ = 0.0;  // no pruning
    q_floor_ = 0.0;
    const int cell_a = BuildCells(lock.i, lock.j, first);
    best_q_ = saved_best;
    q_floor_ = saved_floor;
    path->clear();
    if (cell_a < 0) return;
    for (int b = 0; b < static_cast<int>(cells_.size()); ++b) {
      if (cells_[b].o != lock.k || cells_[b].p != lock.l) continue;
      const Cell& cb = cells_[b];
      const SecondShift shift =
          ShiftOfLock(frame_o_[cb.o], frame_p_[cb.p], options_.min_lock_angle_rad);
      EvaluateLock(cell_a, b, -shift.xi_m, -kInf, path);
      return;
    }
  }

  double q_floor_;
  const SegmentScan& test_;
  const SegmentScan& ref_;
  const MatcherOptions& options_;
  const int m_, n_;
  const bool cyclic_;
  const matcher_internal::PriorGate prior_;
  const bool statistical_;
  const double r_th_, r2_;

  std::vector<std::vector<std::pair<double, int>>> by_rotation_;
  std::vector<double> pair_rotation_;
  std::vector<Eigen::Vector2d> mean0_;
  std::vector<Eigen::Matrix2d> cov0_;
  std::vector<ShiftFrameStats> frame_o_, frame_p_;
  std::vector<Eigen::Vector2d> normal0_;
  std::vector<double> alpha0_;
  std::vector<PairConstants> pair_;
  std::vector<Admission> admitted_;
  std::vector<Cell> cells_;
  std::vector<Active> active_;
  struct PendingLock {
    int cell;
    double s;
  };
  static constexpr int kMaxBins = 256;
  std::vector<PendingLock> locks_;
  std::vector<double> bins_ = std::vector<double>(kMaxBins + 1, 0.0);
  std::vector<unsigned> stamp_o_, stamp_p_;
  std::vector<double> max_o_, max_p_;
  unsigned stamp_ = 0;
  double best_q_ = 0.0;
  MatchStats stats_;
};


}  // namespace

absl::Status Validate(const MatcherOptions& options) {
  if (absl::Status s = Validate(options.similarity); !s.ok()) return s;
  if (absl::Status s = Validate(options.localization); !s.ok()) return s;
  if (!(options.angle_gate_rad > 0.0 && options.angle_gate_rad < 0.5 * kPi)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatcherOptions.angle_gate_rad must be in (0, pi/2), got %g", options.angle_gate_rad));
  }
  if (!(options.min_lock_angle_rad >= 0.0 && options.min_lock_angle_rad < 0.5 * kPi)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MatcherOptions.min_lock_angle_rad must be in [0, pi/2), got %g",
                        options.min_lock_angle_rad));
  }
  if (options.max_hypotheses < 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatcherOptions.max_hypotheses must be >= 1, got %d", options.max_hypotheses));
  }
  if (!(options.ambiguity_ratio > 0.0 && options.ambiguity_ratio <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatcherOptions.ambiguity_ratio must be in (0, 1], got %g", options.ambiguity_ratio));
  }
  if (!(options.min_hypothesis_ratio > 0.0 &&
        options.min_hypothesis_ratio <= options.ambiguity_ratio)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatcherOptions.min_hypothesis_ratio must be in (0, ambiguity_ratio], got %g",
        options.min_hypothesis_ratio));
  }
  if (!(options.distinct_translation_m > 0.0) || !std::isfinite(options.distinct_translation_m)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MatcherOptions.distinct_translation_m must be finite and > 0, got %g",
                        options.distinct_translation_m));
  }
  if (!(options.distinct_rotation_rad > 0.0) || !std::isfinite(options.distinct_rotation_rad)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MatcherOptions.distinct_rotation_rad must be finite and > 0, got %g",
                        options.distinct_rotation_rad));
  }
  if (options.prior.has_value()) {
    const MatcherPrior& prior = *options.prior;
    const Eigen::Matrix3d& c = prior.covariance;
    if (!c.allFinite() || !c.isApprox(c.transpose(), 1e-12)) {
      return absl::InvalidArgumentError(
          "MatcherPrior.covariance must be finite and symmetric");
    }
    const Eigen::LLT<Eigen::Matrix3d> llt(c);
    if (llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError("MatcherPrior.covariance must be positive definite");
    }
    if (!(prior.gate_chi2 > 0.0)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "MatcherPrior.gate_chi2 must be > 0, got %g", prior.gate_chi2));
    }
  }
  return absl::OkStatus();
}

std::string MatchHypothesis::DebugString() const {
  std::string pairs_str;
  for (const SegmentPair& pr : pairs) absl::StrAppendFormat(&pairs_str, " (%d,%d)", pr.test, pr.ref);
  return absl::StrFormat(
      "Hypothesis{Q=%.6f, lock=(%d,%d)/(%d,%d), T_lock=%s, T_ref_test=%s, status=%s, "
      "pairs[%d]:%s}",
      q, lock_i, lock_j, lock_k, lock_l, T_lock.DebugString(),
      relative.T_ref_test.DebugString(), LocalizationStatusName(relative.status), pairs.size(),
      pairs_str);
}

std::string MatchResult::DebugString() const {
  std::string out = absl::StrFormat(
      "MatchResult{%d hypotheses, ambiguous=%s, start_pairs=%d, locks=%d, dp_runs=%d}",
      hypotheses.size(), ambiguous ? "yes" : "no", stats.start_pairs, stats.locks,
      stats.dp_runs);
  for (const MatchHypothesis& h : hypotheses) absl::StrAppend(&out, "\n  ", h.DebugString());
  return out;
}

MatchResult MatchScans(const SegmentScan& test, const SegmentScan& ref,
                       const MatcherOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid MatcherOptions");
  FastMatcher matcher(test, ref, options);
  return matcher.Run();
}

std::vector<RankedMatch> MatchAgainstReferences(const SegmentScan& test,
                                                std::span<const SegmentScan* const> refs,
                                                const MatcherOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid MatcherOptions");
  // Work shared across the references: with rho = min_hypothesis_ratio and B the best Q_max
  // found so far, a reference whose Q_max is >= rho B_final needs only its locks with
  // Q >= rho Q_max >= rho^2 B, so each reference is searched with the floor rho^2 B (see
  // RankedMatch::complete). The floor never exceeds what the reference's own pruning
  // (rho times its best so far) would need, so it can only save work.
  const double rho = options.min_hypothesis_ratio;
  std::vector<RankedMatch> ranked;
  ranked.reserve(refs.size());
  const SegmentScan empty;
  double best = 0.0;
  for (size_t t = 0; t < refs.size(); ++t) {
    RankedMatch r;
    r.ref_index = static_cast<int>(t);
    FastMatcher matcher(test, refs[t] != nullptr ? *refs[t] : empty, options, rho * rho * best);
    r.result = matcher.Run();
    best = std::max(best, r.result.q_max());
    ranked.push_back(std::move(r));
  }
  // B is now the exact best Q_max (its reference's best lock is above every floor). A reference
  // found below rho B has its true Q_max below rho B too: had it been >= rho B, its search would
  // have been exact.
  for (RankedMatch& r : ranked) {
    r.complete = r.result.q_max() >= rho * best;
    r.q_max_bound = r.complete ? r.result.q_max() : rho * best;
  }
  // (5.28): the most similar reference first. Complete references rank above all others.
  std::stable_sort(ranked.begin(), ranked.end(), [](const RankedMatch& a, const RankedMatch& b) {
    return a.q_max() > b.q_max();
  });
  return ranked;
}

}  // namespace panoloc::core

#include "core/dp_matcher.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <numbers>
#include <thread>
#include <utility>
#include <vector>

// The AVX2 kernels of the fast matcher (see RelaxAvx2), chosen at run time on x86-64 (define
// PANOLOC_NO_AVX2 to build the scalar loops alone).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(PANOLOC_NO_AVX2)
#define PANOLOC_MATCHER_AVX2 1
#else
#define PANOLOC_MATCHER_AVX2 0
#endif
#if PANOLOC_MATCHER_AVX2
#include <immintrin.h>
#endif

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_format.h"
#include "core/matcher_internal.h"
#include "core/second_shift.h"
#include "core/symmetric_eigen2.h"

namespace panoloc::core {
namespace {

using matcher_internal::FirstLock;
using matcher_internal::LockResult;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = std::numbers::pi;
// Bins of a start pair's shift range for the second row and column bound (ProcessStartPair), a
// power of 2.
constexpr int kLockBins = 4;


// Relative and absolute slack added to the closed-form intervals below. The intervals only
// decide which cells are evaluated at all; the value of q itself is always computed exactly, so
// widening them never changes a result, it only keeps rounding from dropping a cell.
double Widen(double x) { return 1e-9 * (1.0 + std::abs(x)); }

// Raises best[key] to at least v and adds the increase to `sum`, so that `sum` stays the sum of
// best[] (the row and column bounds: per segment the largest q of its cells). No branch: which
// cell raises a maximum is data-dependent.
void RaiseMax(double* best, int key, double v, double& sum) {
  const double m = std::max(best[key], v);
  sum += m - best[key];
  best[key] = m;
}

// The first index x in [0, n) with a[x] >= v (Less: a[x] < v fails), or n; with `upper`, the
// first with a[x] > v. Branch-free, because the searches over sorted shifts and rotations are
// unpredictable and a mispredicted step costs more than the whole comparison.
template <bool upper>
size_t BranchlessBound(const double* a, size_t n, double v) {
  if (n == 0) return 0;
  const double* base = a;
  while (n > 1) {
    const size_t half = n / 2;
    base = (upper ? base[half] <= v : base[half] < v) ? base + half : base;
    n -= half;
  }
  return static_cast<size_t>(base - a) + ((upper ? *base <= v : *base < v) ? 1 : 0);
}

// One cell (o, p) of P_ij, modelled as a function of the remaining shift s along l_j: after the
// first lock the test segment o has mean m0 + s u and a fixed covariance, so every quantity of
// (5.10)-(5.15) is either constant in s or, for b_go and b_gp (5.14), linear in it. q > 0 only
// for s in [lo, hi] (a superset of the exact set).
struct Cell {
  Cell(int o_in, int p_in, int ro_in, int rp_in) : o(o_in), p(p_in), ro(ro_in), rp(rp_in) {}
  int o = 0, p = 0;    // original indices
  int ro = 0, rp = 0;  // re-sorted coordinates (figure 5.16)
  double lo = -kInf, hi = kInf;
  // Distance a_o(s) = a0 + s a1 of the moved line (its sign is free, see TransformSegment), and
  // n_o . v2_p (dot0), which SegmentSimilarity requires to be > 0.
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
  // Rotation-invariant bound on |e| (see Cell) for q > 0 (5.13, 5.15), metres: +inf when it
  // does not apply, < 0 when q = 0 whatever the transform.
  double e_max = kInf;
  // How RelaxAll treats the pair: q = 0 whatever the transform, no constraint (the geometrical
  // measure, ill-defined axes, no finite e_max), or the cone model.
  enum Relax : unsigned char { kDead, kUnconstrained, kModel };
  Relax relax = kUnconstrained;
  // The same for RelaxAll's selects: 1 for kModel, else 0; the support of the cell when the
  // model does not apply, [-inf, inf] or empty (kDead).
  double model = 0.0;
  double fallback_lo = -kInf, fallback_hi = kInf;
};

// The relaxed model of an admitted cell: a superset of the shifts s at which q(o, p) > 0, as at
// most two intervals, and an upper bound of q. It costs no eigen-decomposition (see RelaxAll),
// so a start pair whose locks all fail the bound built from it is never modelled exactly.
struct Relaxed {
  double lo1 = -kInf, hi1 = kInf, lo2 = kInf, hi2 = -kInf;
  double q_bound = 1.0;
  // Non-short-circuit & and |: the outcomes are data-dependent, so branches would mispredict.
  bool Contains(double s) const {
    return ((s >= lo1) & (s <= hi1)) | ((s >= lo2) & (s <= hi2));
  }
  bool Overlaps(double lo, double hi) const {
    return ((lo1 <= hi) & (hi1 >= lo)) | ((lo2 <= hi) & (hi2 >= lo));
  }
  bool Dead() const { return !(lo1 <= hi1) & !(lo2 <= hi2); }
};

// The principal axes of one segment's covariance, computed once per call.
struct SegmentAxes {
  double lambda1 = 0.0, lambda2 = 0.0;  // eigenvalues (4.6), lambda2 clamped at 0
  Eigen::Vector2d minor = Eigen::Vector2d::UnitX();  // unit eigenvector of lambda2 (4.10)
  // The axes are well defined (lambda2 <= lambda1 / 2, finite): only then is the relaxed model
  // of RelaxAll used; otherwise the cell is taken as possibly active everywhere.
  bool line_like = false;
};

SegmentAxes AxesOf(const LineSegment& seg) {
  SegmentAxes axes;
  const SymmetricEigen2 eig = EigenSymmetric2(seg.covariance);
  axes.lambda1 = eig.lambda1;
  axes.lambda2 = std::max(eig.lambda2, 0.0);
  const double norm = eig.v2_unnormalized.norm();
  axes.line_like = std::isfinite(eig.lambda1) && eig.lambda1 > 0.0 &&
                   axes.lambda2 <= 0.5 * eig.lambda1 && norm > 0.0 && std::isfinite(norm) &&
                   seg.mean.allFinite();
  if (axes.line_like) axes.minor = eig.v2_unnormalized / norm;
  return axes;
}

// A segment in the frame of (5.17) of the current first lock (x along l_j, y across it): its
// mean and its scatter (M - 1) C, so that a second lock only adds two of these.
struct ShiftFrameStats {
  double mx = 0.0, my = 0.0;
  double sxx = 0.0, syy = 0.0, sxy = 0.0;
};

// A reference segment in the frame of (5.17) with x axis ex (the test segments are projected
// by TransformTest, from their own frame).
ShiftFrameStats InShiftFrame(const Eigen::Vector2d& mean, const Eigen::Matrix2d& covariance,
                             int num_points, const Eigen::Vector2d& ex) {
  const Eigen::Vector2d ey(-ex.y(), ex.x());
  const double w = std::max(num_points - 1, 0);
  ShiftFrameStats f;
  f.mx = ex.dot(mean);
  f.my = ey.dot(mean);
  const Eigen::Vector2d cx = covariance * ex;
  f.sxx = w * ex.dot(cx);
  f.syy = w * ey.dot(covariance * ey);
  f.sxy = w * ey.dot(cx);
  return f;
}

// (5.17) for test segment k after the first lock and reference segment l; min_sin is
// sin(MatcherOptions::min_lock_angle_rad).
[[gnu::always_inline]] inline SecondShift ShiftOfLock(const ShiftFrameStats& k,
                                                     const ShiftFrameStats& l, double min_sin) {
  return OptimalSecondShiftInFrameSin(k.mx - l.mx, k.my - l.my, k.sxx + l.sxx, k.syy + l.syy,
                                      k.sxy + l.sxy, min_sin);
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

#if PANOLOC_MATCHER_AVX2
[[gnu::target("avx2")]] inline __m256d AbsAvx2(__m256d x) {
  return _mm256_andnot_pd(_mm256_set1_pd(-0.0), x);
}
// a[i0], ..., a[i3] in lanes 0 to 3.
[[gnu::target("avx2")]] inline __m256d Lanes(const double* a, int i0, int i1, int i2, int i3) {
  return _mm256_set_pd(a[i3], a[i2], a[i1], a[i0]);
}
// The supports (lo1, hi1, lo2, hi2) of four relaxed models, one vector per end point.
[[gnu::target("avx2")]] inline void LoadSupportsAvx2(const Relaxed& a, const Relaxed& b,
                                                    const Relaxed& c, const Relaxed& d,
                                                    __m256d* lo1, __m256d* hi1, __m256d* lo2,
                                                    __m256d* hi2) {
  const __m256d r0 = _mm256_loadu_pd(&a.lo1);
  const __m256d r1 = _mm256_loadu_pd(&b.lo1);
  const __m256d r2 = _mm256_loadu_pd(&c.lo1);
  const __m256d r3 = _mm256_loadu_pd(&d.lo1);
  const __m256d u0 = _mm256_permute2f128_pd(r0, r2, 0x20);  // lo1 hi1 of a, c
  const __m256d u1 = _mm256_permute2f128_pd(r1, r3, 0x20);  // lo1 hi1 of b, d
  const __m256d u2 = _mm256_permute2f128_pd(r0, r2, 0x31);  // lo2 hi2 of a, c
  const __m256d u3 = _mm256_permute2f128_pd(r1, r3, 0x31);
  *lo1 = _mm256_unpacklo_pd(u0, u1);
  *hi1 = _mm256_unpackhi_pd(u0, u1);
  *lo2 = _mm256_unpacklo_pd(u2, u3);
  *hi2 = _mm256_unpackhi_pd(u2, u3);
}
// Relaxed::Contains on four shifts and four supports.
[[gnu::target("avx2")]] inline __m256d InSupportAvx2(__m256d s, __m256d lo1, __m256d hi1,
                                                    __m256d lo2, __m256d hi2) {
  return _mm256_or_pd(
      _mm256_and_pd(_mm256_cmp_pd(s, lo1, _CMP_GE_OQ), _mm256_cmp_pd(s, hi1, _CMP_LE_OQ)),
      _mm256_and_pd(_mm256_cmp_pd(s, lo2, _CMP_GE_OQ), _mm256_cmp_pd(s, hi2, _CMP_LE_OQ)));
}
#endif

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
        r2_(options.similarity.r_th * options.similarity.r_th),
        min_sin_(std::sin(options.min_lock_angle_rad)) {
    // The rotations that make each reference segment parallel to each test segment, repeated
    // at +-2 pi and sorted, so that P_ij is, before the exact gate test, one window of them
    // around phi_ij (Admit).
    pair_rotation_.resize(static_cast<size_t>(m_) * n_);
    std::vector<std::pair<double, int>> list;
    list.reserve(static_cast<size_t>(3) * m_ * n_);
    for (int o = 0; o < m_; ++o) {
      for (int p = 0; p < n_; ++p) {
        const int op = o * n_ + p;
        const double r = matcher_internal::PairRotation(test.segments[o], ref.segments[p]);
        pair_rotation_[op] = r;
        list.push_back({r, op});
      }
    }
    // The rotations lie in [-pi, pi), so the sorted copies at -2 pi and +2 pi are the sorted
    // list's own blocks before and after it: one sort of m n instead of 3 m n. Rounding at
    // the block edges (or NaN) is caught by the check, which then sorts the whole list.
    std::sort(list.begin(), list.end());
    const size_t base = list.size();
    list.resize(3 * base);
    for (size_t k = 0; k < base; ++k) {
      list[base + k] = list[k];
      list[k].first -= 2.0 * kPi;
      list[2 * base + k] = {list[base + k].first + 2.0 * kPi, list[base + k].second};
    }
    if (!std::is_sorted(list.begin(), list.end())) std::sort(list.begin(), list.end());
    rot_key_.resize(list.size());
    rot_op_.resize(list.size());
    for (size_t k = 0; k < list.size(); ++k) {
      rot_key_[k] = list[k].first;
      rot_op_[k] = list[k].second;
    }
    window_head_.assign(list.size() + 1, -1);
    window_fill_.resize(m_);
    std::vector<double> spread_o(m_), spread_p(n_);
    for (int o = 0; o < m_; ++o) spread_o[o] = MinSpreadRatio(test.segments[o].covariance);
    for (int p = 0; p < n_; ++p) spread_p[p] = MinSpreadRatio(ref.segments[p].covariance);
    pair_.resize(static_cast<size_t>(m_) * n_);
    for (int o = 0; o < m_; ++o) {
      for (int p = 0; p < n_; ++p) {
        pair_[static_cast<size_t>(o) * n_ + p] = MakePairConstants(
            test.segments[o], ref.segments[p], std::max(spread_o[o], spread_p[p]));
      }
    }
    axes_o_.resize(m_);
    axes_p_.resize(n_);
    for (int o = 0; o < m_; ++o) axes_o_[o] = AxesOf(test.segments[o]);
    for (int p = 0; p < n_; ++p) {
      axes_p_[p] = AxesOf(ref.segments[p]);
      const Eigen::Vector2d& c = axes_p_[p].minor;
      minor_px_.push_back(c.x());
      minor_py_.push_back(c.y());
      cm_p_.push_back(c.dot(ref.segments[p].mean));
      tm_p_.push_back(-c.y() * ref.segments[p].mean.x() + c.x() * ref.segments[p].mean.y());
    }
    for (int o = 0; o < m_; ++o) {
      for (int p = 0; p < n_; ++p) {
        PairConstants& pc = pair_[static_cast<size_t>(o) * n_ + p];
        pc.e_max = MakeEMax(o, p);
        if (!statistical_) {
          pc.relax = PairConstants::kUnconstrained;
        } else if (!(pc.q_bound > 0.0) || pc.e_max < 0.0) {
          pc.relax = PairConstants::kDead;
        } else if (!std::isfinite(pc.e_max) || !axes_o_[o].line_like || !axes_p_[p].line_like) {
          pc.relax = PairConstants::kUnconstrained;
        } else {
          pc.relax = PairConstants::kModel;
        }
        pc.model = pc.relax == PairConstants::kModel ? 1.0 : 0.0;
        pc.fallback_lo = pc.relax == PairConstants::kDead ? kInf : -kInf;
        pc.fallback_hi = pc.relax == PairConstants::kDead ? -kInf : kInf;
      }
    }
    PrecomputeReferenceFrames();
    raxis_o_.resize(m_);
    scatter_o_.resize(m_);
    for (int o = 0; o < m_; ++o) {
      const LineSegment& seg = test.segments[o];
      const double w = std::max(seg.num_points - 1, 0);
      scatter_o_[o] = {w * seg.covariance(0, 0), w * seg.covariance(0, 1), w * seg.covariance(1, 1)};
    }
    mean0_.resize(m_);
    cov0_.resize(m_);
    exact_of_.assign(m_, 0);
    frame_o_.resize(m_);
    normal0_.resize(m_);
    alpha0_.resize(m_);
    max_o_.assign(m_, 0.0);
    max_p_.assign(n_, 0.0);
    lock_max_o_.assign(m_, 0.0);
    lock_max_p_.assign(n_, 0.0);
    cells_.reserve(static_cast<size_t>(m_) * n_);
    admitted_.reserve(static_cast<size_t>(m_) * n_);
    locks_.reserve(static_cast<size_t>(m_) * n_);
    active_.resize(static_cast<size_t>(m_) * n_);
    chosen_.resize(static_cast<size_t>(m_) * n_);
    lock_stage_.resize(static_cast<size_t>(m_) * n_);
    sort_keys_.resize(static_cast<size_t>(m_) * n_);
    admit_stage_.resize(static_cast<size_t>(m_) * n_);
    range_cells_.resize(static_cast<size_t>(m_) * n_);
    items_.resize(static_cast<size_t>(2) * m_ * n_);
    item_order_.resize(static_cast<size_t>(4) * m_ * n_);
    base_o_.resize(m_);
    base_p_.resize(n_);
    row_add_.resize(static_cast<size_t>(m_) * n_);
    col_add_.resize(static_cast<size_t>(m_) * n_);
    bound_.resize(static_cast<size_t>(m_) * n_);
#if PANOLOC_MATCHER_AVX2
    lock_s_padded_.resize(static_cast<size_t>(m_) * n_ + 4);
#endif
  }

  MatchResult Run() {
    if (m_ < 2 || n_ < 2) return matcher_internal::FinalizeMatch(test_, ref_, {}, options_, {}, {});
    // Start pairs with long segments first: they are the most likely true correspondences, so
    // a good Q is found early and the bound prunes more of the rest. The order does not change
    // the result.
    // The pairs come in the order of min(length_i, length_j) without sorting all m n of them:
    // the segments of both scans are taken longest first, and each one taken pairs with those
    // of the other scan taken before it (in index order, as ties were ordered before).
    std::vector<std::pair<double, int>> segments;  // (-length, i) or (-length, m + j)
    segments.reserve(static_cast<size_t>(m_) + n_);
    for (int i = 0; i < m_; ++i) segments.push_back({-test_.segments[i].length_m(), i});
    for (int j = 0; j < n_; ++j) segments.push_back({-ref_.segments[j].length_m(), m_ + j});
    std::sort(segments.begin(), segments.end());
    std::vector<int> taken_test, taken_ref;  // sorted by index
    taken_test.reserve(m_);
    taken_ref.reserve(n_);
    std::vector<LockResult> candidates;
    for (const auto& [unused, id] : segments) {
      if (id < m_) {
        for (int j : taken_ref) ProcessStartPair(id, j, candidates);
        taken_test.insert(std::upper_bound(taken_test.begin(), taken_test.end(), id), id);
      } else {
        const int j = id - m_;
        for (int i : taken_test) ProcessStartPair(i, j, candidates);
        taken_ref.insert(std::upper_bound(taken_ref.begin(), taken_ref.end(), j), j);
      }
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
    const SymmetricEigen2 eig = EigenSymmetric2(c);
    return eig.lambda1 > 0.0 ? std::max(eig.lambda2, 0.0) / eig.lambda1 : 0.0;
  }

  // r2_min: the larger MinSpreadRatio of the two segments.
  PairConstants MakePairConstants(const LineSegment& so, const LineSegment& sp,
                                  double r2_min) const {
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
      pc.q_bound = std::min(1.0, 1.0 - std::sqrt(r2_min) / r_th_ + 1e-6);
    }
    return pc;
  }

  // |e| bound of the relaxed model (RelaxAll): q > 0 needs po + k_o e^2 < r_th^2 so (5.13,
  // 5.15), and whatever the lock so <= lambda1_o and po >= lambda2_o (the variances along and
  // across any direction lie between the eigenvalues), so k_o e^2 < r_th^2 lambda1_o -
  // lambda2_o; the same for p. The slack covers the rounding of the rotated covariances.
  double MakeEMax(int o, int p) const {
    if (!statistical_) return kInf;
    const PairConstants& pc = pair_[static_cast<size_t>(o) * n_ + p];
    double e2 = kInf;
    const auto limit = [&](const SegmentAxes& ax, double k) {
      const double num = r2_ * ax.lambda1 * (1.0 + 1e-9) - ax.lambda2 * (1.0 - 1e-9) +
                         1e-15 * std::abs(ax.lambda1);
      if (!(num > 0.0)) return -1.0;
      return k > 0.0 ? num / k : kInf;
    };
    const double lim_o = limit(axes_o_[o], pc.k_o);
    const double lim_p = limit(axes_p_[p], pc.k_p);
    if (lim_o < 0.0 || lim_p < 0.0) return -1.0;
    e2 = std::min(lim_o, lim_p);
    if (!std::isfinite(e2)) return kInf;
    return std::sqrt(e2) * (1.0 + 1e-6) + 1e-12;
  }

  // The pairs whose rotation keys lie in [begin, end) of rot_key_, grouped by test segment (in
  // key order within each, as the DP order needs only the rows sorted), with their per-row and
  // per-column maxima of q_bound. Start pairs of nearly equal rotation share one (a
  // rectilinear room has a few dozen for 400 start pairs), so each is built once per call.
  struct Window {
    int begin = 0, end = 0;
    int first_entry = 0;  // into window_entries_; its row o starts at window_row_start_[.. + o]
    int next = -1;        // the next window with the same begin
    double sum_o = 0.0, sum_p = 0.0;  // the row and column bounds of Admit, unfiltered
  };
  struct WindowEntry {
    int o = 0, p = 0;
    double q_bound = 0.0;
    double rotation = 0.0;  // PairRotation(o, p)
  };
  int WindowOf(int begin, int end) {
    for (int w = window_head_[begin]; w >= 0; w = windows_[w].next) {
      if (windows_[w].end == end) return w;
    }
    Window win;
    win.begin = begin;
    win.end = end;
    win.first_entry = static_cast<int>(window_entries_.size());
    win.next = window_head_[begin];
    const size_t rows = window_row_start_.size();
    window_row_start_.resize(rows + m_ + 1, 0);
    int* row_start = &window_row_start_[rows];
    for (int k = begin; k < end; ++k) ++row_start[rot_op_[k] / n_ + 1];
    for (int o = 0; o < m_; ++o) row_start[o + 1] += row_start[o];
    window_entries_.resize(win.first_entry + (end - begin));
    WindowEntry* entries = &window_entries_[win.first_entry];
    const size_t max_o = window_row_max_.size(), max_p = window_col_max_.size();
    window_row_max_.resize(max_o + m_, 0.0);
    window_col_max_.resize(max_p + n_, 0.0);
    double* row_max = &window_row_max_[max_o];
    double* col_max = &window_col_max_[max_p];
    int* fill = window_fill_.data();  // the next free entry of each row
    std::copy(row_start, row_start + m_, fill);
    for (int k = begin; k < end; ++k) {
      const int op = rot_op_[k];
      const int o = op / n_, p = op % n_;
      entries[fill[o]++] = {o, p, pair_[op].q_bound, pair_rotation_[op]};
      row_max[o] = std::max(row_max[o], pair_[op].q_bound);
      col_max[p] = std::max(col_max[p], pair_[op].q_bound);
    }
    for (int o = 0; o < m_; ++o) win.sum_o += row_max[o];
    for (int p = 0; p < n_; ++p) win.sum_p += col_max[p];
    window_head_[begin] = static_cast<int>(windows_.size());
    windows_.push_back(win);
    return static_cast<int>(windows_.size()) - 1;
  }

  // Collects P_ij (5.2 step 3) in DP order (by re-sorted test index) into admitted_ and returns
  // the index of (i, j) in it, or -1 when the start pair is ruled out by the rotation-invariant
  // bound: a path uses every test and every reference segment at most once, so Q <= the sum of
  // the best q_bound per row (column). The bound is taken over the window's pairs, a superset
  // of P_ij, so it costs nothing per pair.
  int Admit(int i, int j) {
    admitted_.clear();
    const double phi = pair_rotation_[static_cast<size_t>(i) * n_ + j];
    const double gate = options_.angle_gate_rad;
    const double slack = 1e-9;
    const double key_lo = phi - gate - slack, key_hi = phi + gate + slack;
    const size_t len = rot_key_.size();
    const int begin = static_cast<int>(BranchlessBound<false>(rot_key_.data(), len, key_lo));
    const int end = static_cast<int>(BranchlessBound<true>(rot_key_.data(), len, key_hi));
    const int w = WindowOf(begin, end);
    const Window& win = windows_[w];
    {
      // The same bound on the window's pairs, a superset of P_ij: in cyclic mode row i and
      // column j keep only (i, j) (see below), the other rows and columns can only lose pairs.
      const double q_ij = pair_[static_cast<size_t>(i) * n_ + j].q_bound;
      double sum_o = win.sum_o, sum_p = win.sum_p;
      if (cyclic_) {
        sum_o += q_ij - window_row_max_[static_cast<size_t>(w) * m_ + i];
        sum_p += q_ij - window_col_max_[static_cast<size_t>(w) * n_ + j];
      }
      if (std::min(sum_o, sum_p) * (1.0 + 1e-9) + 1e-9 < Threshold()) return -1;
    }
    int ad_a = -1;
    const int* row_start = &window_row_start_[static_cast<size_t>(w) * (m_ + 1)];
    const WindowEntry* entries = &window_entries_[win.first_entry];
    // Written always and kept when admitted, without branches on the data-dependent tests. The
    // rows from i on, then those before it (cyclic), are two contiguous runs of entries.
    Admission* stage = admit_stage_.data();
    int count = 0;
    const int split = cyclic_ ? row_start[i] : 0;
    const int total = row_start[m_];
    for (int pass = 0; pass < 2; ++pass) {
      const int e0 = pass == 0 ? split : 0;
      int e1 = pass == 0 ? total : split;
      int e = e0;
#if PANOLOC_MATCHER_AVX2
      if (use_avx2_) {
        const int run = (e1 - e0) - (e1 - e0) % 4;
        count = AdmitAvx2(entries + e0, run, i, j, phi, gate, stage, count, &ad_a);
        e += run;
      }
#endif
      for (; e < e1; ++e) {
        const WindowEntry& en = entries[e];
        const int o = en.o, p = en.p;
        int ro = o, rp = p;
        if (cyclic_) {
          ro = o - i;
          ro += ro < 0 ? m_ : 0;
          rp = p - j;
          rp += rp < 0 ? n_ : 0;
        }
        // (5.2); in cyclic mode a cell in row or column 0 other than (i, j) lies on no path.
        const bool keep = matcher_internal::Admitted(en.rotation, phi, gate) &
                          (!cyclic_ | ((ro == 0) == (rp == 0)));
        ad_a = ((o == i) & (p == j)) ? count : ad_a;
        stage[count] = {o, p, ro, rp};
        count += keep ? 1 : 0;
      }
    }
    admitted_.assign(stage, stage + count);
    return ad_a;
  }

#if PANOLOC_MATCHER_AVX2
  // Admit's loop over `num` entries (a multiple of 4), four at a time: the same tests as
  // matcher_internal::Admitted and the cyclic re-sorting, appended to `stage` from `count` on.
  // Returns the new count and sets *ad_a where (i, j) is written.
  [[gnu::target("avx2")]] int AdmitAvx2(const WindowEntry* entries, int num, int i, int j,
                                        double phi, double gate, Admission* stage, int count,
                                        int* ad_a) const {
    const __m256d phi_v = _mm256_set1_pd(phi);
    const __m256d gate_v = _mm256_set1_pd(gate);
    const __m256d pi = _mm256_set1_pd(kPi);
    const __m256d minus_pi = _mm256_set1_pd(-kPi);
    const __m256d two_pi = _mm256_set1_pd(2.0 * kPi);
    const __m128i zero = _mm_setzero_si128();
    const __m128i i_v = _mm_set1_epi32(cyclic_ ? i : 0), j_v = _mm_set1_epi32(cyclic_ ? j : 0);
    const __m128i m_v = _mm_set1_epi32(m_), n_v = _mm_set1_epi32(n_);
    int a = *ad_a;
    for (int e = 0; e < num; e += 4) {
      const WindowEntry* en = entries + e;
      // Admitted: one conditional wrap each way, in the same order.
      __m256d d = _mm256_sub_pd(
          _mm256_set_pd(en[3].rotation, en[2].rotation, en[1].rotation, en[0].rotation), phi_v);
      d = _mm256_blendv_pd(d, _mm256_sub_pd(d, two_pi), _mm256_cmp_pd(d, pi, _CMP_GE_OQ));
      d = _mm256_blendv_pd(d, _mm256_add_pd(d, two_pi), _mm256_cmp_pd(d, minus_pi, _CMP_LT_OQ));
      int keep = _mm256_movemask_pd(_mm256_cmp_pd(AbsAvx2(d), gate_v, _CMP_LE_OQ));
      const __m128i o = _mm_set_epi32(en[3].o, en[2].o, en[1].o, en[0].o);
      const __m128i p = _mm_set_epi32(en[3].p, en[2].p, en[1].p, en[0].p);
      __m128i ro = _mm_sub_epi32(o, i_v);
      __m128i rp = _mm_sub_epi32(p, j_v);
      if (cyclic_) {
        ro = _mm_add_epi32(ro, _mm_and_si128(_mm_cmplt_epi32(ro, zero), m_v));
        rp = _mm_add_epi32(rp, _mm_and_si128(_mm_cmplt_epi32(rp, zero), n_v));
        const __m128i same = _mm_cmpeq_epi32(_mm_cmpeq_epi32(ro, zero), _mm_cmpeq_epi32(rp, zero));
        keep &= _mm_movemask_ps(_mm_castsi128_ps(same));
      }
      // Transposed to (o, p, ro, rp) records.
      const __m128i t0 = _mm_unpacklo_epi32(o, p);    // o0 p0 o1 p1
      const __m128i t1 = _mm_unpackhi_epi32(o, p);    // o2 p2 o3 p3
      const __m128i t2 = _mm_unpacklo_epi32(ro, rp);  // ro0 rp0 ro1 rp1
      const __m128i t3 = _mm_unpackhi_epi32(ro, rp);
      const __m128i rec[4] = {_mm_unpacklo_epi64(t0, t2), _mm_unpackhi_epi64(t0, t2),
                              _mm_unpacklo_epi64(t1, t3), _mm_unpackhi_epi64(t1, t3)};
      for (int lane = 0; lane < 4; ++lane) {
        a = ((en[lane].o == i) & (en[lane].p == j)) ? count : a;
        _mm_storeu_si128(reinterpret_cast<__m128i*>(&stage[count]), rec[lane]);
        count += (keep >> lane) & 1;
      }
    }
    *ad_a = a;
    return count;
  }
#endif

  // The test segments after the first lock, as TransformSegment moves them, and the per-segment
  // quantities of the shift frame (5.17) and of RelaxAll.
  void TransformTest(const FirstLock& first) {
    const Eigen::Matrix2d rot = first.T0.rotation();
    rot_ = rot;
    const double c = rot(0, 0), sn = rot(1, 0);
    const double tx = first.T0.translation().x(), ty = first.T0.translation().y();
    // The shift frame (x along l_j, y across it) in the reference frame, and its x axis in the
    // test frame (e), where the scatter (M - 1) C of each segment is given: the covariances
    // need not be turned. With S = (M - 1) C and f = (-e_y, e_x), sxx = e' S e, syy = f' S f
    // and sxy = f' S e.
    const double ux = first.direction.x(), uy = first.direction.y();
    const double ex = c * ux + sn * uy, ey = -sn * ux + c * uy;
    const double xx = ex * ex, yy = ey * ey, xy = ex * ey;
    for (int o = 0; o < m_; ++o) {
      const LineSegment& seg = test_.segments[o];
      const double mx = tx + c * seg.mean.x() - sn * seg.mean.y();
      const double my = ty + sn * seg.mean.x() + c * seg.mean.y();
      mean0_[o] = Eigen::Vector2d(mx, my);
      const Eigen::Vector2d& minor = axes_o_[o].minor;
      raxis_o_[o] = Eigen::Vector2d(c * minor.x() - sn * minor.y(), sn * minor.x() + c * minor.y());
      const Scatter& sc = scatter_o_[o];
      ShiftFrameStats& f = frame_o_[o];
      f.mx = ux * mx + uy * my;
      f.my = -uy * mx + ux * my;
      f.sxx = sc.s00 * xx + 2.0 * sc.s01 * xy + sc.s11 * yy;
      f.syy = sc.s00 * yy - 2.0 * sc.s01 * xy + sc.s11 * xx;
      f.sxy = sc.s01 * (xx - yy) + (sc.s11 - sc.s00) * xy;
    }
  }

  // The reference side depends on j only (u = v1_j): computed once per call for every j.
  void PrecomputeReferenceFrames() {
    frame_pj_.resize(static_cast<size_t>(n_) * n_);
    a1_pj_.resize(static_cast<size_t>(n_) * n_);
    b1_pj_.resize(static_cast<size_t>(n_) * n_);
    inv_a1_pj_.resize(static_cast<size_t>(n_) * n_);
    inv_b1_pj_.resize(static_cast<size_t>(n_) * n_);
    for (int j = 0; j < n_; ++j) {
      const Eigen::Vector2d& u = ref_.segments[j].v1;  // FirstLock::direction
      for (int p = 0; p < n_; ++p) {
        const LineSegment& seg = ref_.segments[p];
        const size_t jp = static_cast<size_t>(j) * n_ + p;
        frame_pj_[jp] = InShiftFrame(seg.mean, seg.covariance, seg.num_points, u);
        const Eigen::Vector2d& c = axes_p_[p].minor;
        a1_pj_[jp] = c.dot(u);
        b1_pj_[jp] = -c.y() * u.x() + c.x() * u.y();
        // Reciprocals for RelaxAll; an infinite one (a1 = 0) is never selected there.
        inv_a1_pj_[jp] = 1.0 / a1_pj_[jp];
        inv_b1_pj_[jp] = 1.0 / b1_pj_[jp];
      }
    }
  }

  void SelectReference(int j) {
    frame_p_ = &frame_pj_[static_cast<size_t>(j) * n_];
    a1_p_ = &a1_pj_[static_cast<size_t>(j) * n_];
    b1_p_ = &b1_pj_[static_cast<size_t>(j) * n_];
    inv_a1_p_ = &inv_a1_pj_[static_cast<size_t>(j) * n_];
    inv_b1_p_ = &inv_b1_pj_[static_cast<size_t>(j) * n_];
  }

  // The relaxed model of every admitted cell (see Relaxed), into relaxed_. Exact: q > 0 needs
  // |e(s)| < e_max (MakeEMax) with e(s) = g . (m_o(s) - m_p), g the minor axis of C*_op (5.11,
  // 5.14). In the double-angle form the deviator of C*_op is the weighted sum of those of C_o
  // and C_p, so its axes lie between theirs: g is within beta of the minor axis c of C_p,
  // cos(beta) = |c . c_o| after the first lock's rotation. Writing g = cos(t) c + sin(t) c_perp,
  // |t| <= beta, gives |e| >= g(s) = cos(beta) |A(s)| - sin(beta) |B(s)| with A = c . d,
  // B = c_perp . d, d = m_o(s) - m_p, both linear in s. Two lower bounds of g follow, both
  // valid everywhere, so the support is within both:
  // (a) Around the zero s_A of A: |A| = |A1| |s - s_A| and |B| <= |B(s_A)| + |B1| |s - s_A|,
  //     so g < E needs |s - s_A| < (E + sb |B(s_A)|) / (cb |A1| - sb |B1|) when that is > 0.
  // (b) Around the zero s_B of B: |A| >= |A(s_B)| - |A1| |s - s_B|, so g < E needs
  //     |s - s_B| > (cb |A(s_B)| - E) / (cb |A1| + sb |B1|): a hole in the line.
  // Cells with beta > 45 degrees or ill-defined axes stay unconstrained. One loop over the
  // cells: the kind of a cell and which of the cases apply are data-dependent, so every case
  // is computed and the right one selected rather than branched to.
  void RelaxAll() {
    const size_t count = admitted_.size();
    relaxed_.resize(count);
    size_t done = 0;
#if PANOLOC_MATCHER_AVX2
    if (use_avx2_) done = RelaxAvx2(count);
#endif
    RelaxRange(done, count);
  }

  // RelaxAll's scalar loop over the cells [begin, end).
  void RelaxRange(size_t begin, size_t end) {
    constexpr double kMax = std::numeric_limits<double>::max();
    for (size_t k = begin; k < end; ++k) {
      const int o = admitted_[k].o, p = admitted_[k].p;
      const PairConstants& pc = pair_[static_cast<size_t>(o) * n_ + p];
      const double E = pc.e_max;
      const double cx = minor_px_[p], cy = minor_py_[p];
      const double wx = raxis_o_[o].x(), wy = raxis_o_[o].y();
      const double mx = mean0_[o].x(), my = mean0_[o].y();
      const double cb_raw = std::abs(wx * cx + wy * cy);
      // The cone is widened for rounding of the axes.
      const double cb = cb_raw - 1e-6;
      const double sb = std::abs(wx * cy - wy * cx) + 1e-6;
      const double A0 = cx * mx + cy * my - cm_p_[p];
      const double B0 = -cy * mx + cx * my - tm_p_[p];
      const double A1 = a1_p_[p];
      const double B1 = b1_p_[p];
      const double ka = cb * std::abs(A1);
      const double kb = sb * std::abs(B1);
      // (a): an interval around s_a when cb |A1| > sb |B1|. Every end point is widened by at
      // least 1e-9 (1 + |x|) for rounding (the intervals only decide what is evaluated; q
      // itself is always computed exactly).
      const double s_a = -A0 * inv_a1_p_[p];
      // Bounded iff ka > kb: the quotient is then > 0, otherwise < 0 (or +inf when ka = kb,
      // also the whole line). The widening keeps its sign, so that the test can be made on
      // the widened value, which the compiler then selects rather than branches on.
      const double raw = (E + sb * std::abs(B0 + B1 * s_a)) / (ka - kb);
      const double half = raw * (1.0 + 1e-9) + std::copysign(1e-9 * (1.0 + std::abs(s_a)), raw);
      const double h = half > 0.0 ? half : kInf;
      // s_a is infinite when A1 = 0 (p parallel to l_j, e.g. p = j in linear mode); the
      // interval is then the whole line, and must not turn NaN (that would also drop the hole).
      const double s_c = std::abs(s_a) <= kMax ? s_a : 0.0;
      double lo1 = s_c - h;
      double hi1 = s_c + h;
      // (b): a hole of radius rho around s_b (none when B1 = 0: rho is then NaN or not > 0).
      const double s_b = -B0 * inv_b1_p_[p];
      double rho = (cb * std::abs(A0 + A1 * s_b) - E) / (ka + kb);
      rho -= 1e-9 * (1.0 + std::abs(s_b) + std::abs(rho));
      const double rho_b = B1 != 0.0 ? rho : -1.0;
      const double hi = hi1;
      hi1 = rho_b > 0.0 ? std::min(hi, s_b - rho) : hi1;
      const double lo2 = rho_b > 0.0 ? std::max(lo1, s_b + rho) : kInf;
      const double hi2 = rho_b > 0.0 ? hi : -kInf;
      // The model applies to kModel pairs within 45 degrees, with finite inputs and results;
      // otherwise the cell gets its pair's fallback (unconstrained, or empty for kDead). Each
      // select tests one comparison, so that the compiler can select rather than branch.
      double model = pc.model;
      model = cb_raw >= 0.7 ? model : 0.0;
      model = std::abs(A0) <= kMax ? model : 0.0;
      model = std::abs(B0) <= kMax ? model : 0.0;
      model = lo1 == lo1 ? model : 0.0;
      model = hi1 == hi1 ? model : 0.0;
      model = lo2 == lo2 ? model : 0.0;
      model = hi2 == hi2 ? model : 0.0;
      Relaxed& r = relaxed_[k];
      r.q_bound = pc.q_bound;
      r.lo1 = model > 0.0 ? lo1 : pc.fallback_lo;
      r.hi1 = model > 0.0 ? hi1 : pc.fallback_hi;
      r.lo2 = model > 0.0 ? lo2 : kInf;
      r.hi2 = model > 0.0 ? hi2 : -kInf;
    }
  }

#if PANOLOC_MATCHER_AVX2
  // RelaxRange on four cells at a time with AVX2, for the first count - count % 4 cells; returns
  // how many it did. The same operations in the same order on each lane (no contraction into
  // FMA, no reassociation), so every end point is bitwise the one RelaxRange computes, and the
  // matcher's results do not depend on which of the two runs.
  [[gnu::target("avx2")]] size_t RelaxAvx2(size_t count) {
    const size_t full = count - count % 4;
    const __m256d sign = _mm256_set1_pd(-0.0);
    const __m256d zero = _mm256_setzero_pd();
    const __m256d one = _mm256_set1_pd(1.0);
    const __m256d eps = _mm256_set1_pd(1e-9);
    const __m256d axis_eps = _mm256_set1_pd(1e-6);
    const __m256d widen = _mm256_set1_pd(1.0 + 1e-9);
    const __m256d inf = _mm256_set1_pd(kInf);
    const __m256d minus_inf = _mm256_set1_pd(-kInf);
    const __m256d max_finite = _mm256_set1_pd(std::numeric_limits<double>::max());
    const __m256d cone = _mm256_set1_pd(0.7);
    const Admission* adm = admitted_.data();
    const PairConstants* pairs = pair_.data();
    const Eigen::Vector2d* raxis = raxis_o_.data();
    const Eigen::Vector2d* mean = mean0_.data();
    const double* cpx = minor_px_.data();
    const double* cpy = minor_py_.data();
    const double* cm = cm_p_.data();
    const double* tm = tm_p_.data();
    Relaxed* out = relaxed_.data();
    for (size_t k = 0; k < full; k += 4) {
      const int o0 = adm[k].o, o1 = adm[k + 1].o, o2 = adm[k + 2].o, o3 = adm[k + 3].o;
      const int p0 = adm[k].p, p1 = adm[k + 1].p, p2 = adm[k + 2].p, p3 = adm[k + 3].p;
      const PairConstants& c0 = pairs[static_cast<size_t>(o0) * n_ + p0];
      const PairConstants& c1 = pairs[static_cast<size_t>(o1) * n_ + p1];
      const PairConstants& c2 = pairs[static_cast<size_t>(o2) * n_ + p2];
      const PairConstants& c3 = pairs[static_cast<size_t>(o3) * n_ + p3];
      const __m256d E = _mm256_set_pd(c3.e_max, c2.e_max, c1.e_max, c0.e_max);
      const __m256d cx = Lanes(cpx, p0, p1, p2, p3), cy = Lanes(cpy, p0, p1, p2, p3);
      const __m256d wx = _mm256_set_pd(raxis[o3].x(), raxis[o2].x(), raxis[o1].x(), raxis[o0].x());
      const __m256d wy = _mm256_set_pd(raxis[o3].y(), raxis[o2].y(), raxis[o1].y(), raxis[o0].y());
      const __m256d mx = _mm256_set_pd(mean[o3].x(), mean[o2].x(), mean[o1].x(), mean[o0].x());
      const __m256d my = _mm256_set_pd(mean[o3].y(), mean[o2].y(), mean[o1].y(), mean[o0].y());
      const __m256d cb_raw = AbsAvx2(_mm256_add_pd(_mm256_mul_pd(wx, cx), _mm256_mul_pd(wy, cy)));
      const __m256d cb = _mm256_sub_pd(cb_raw, axis_eps);
      const __m256d sb = _mm256_add_pd(
          AbsAvx2(_mm256_sub_pd(_mm256_mul_pd(wx, cy), _mm256_mul_pd(wy, cx))), axis_eps);
      const __m256d A0 = _mm256_sub_pd(
          _mm256_add_pd(_mm256_mul_pd(cx, mx), _mm256_mul_pd(cy, my)), Lanes(cm, p0, p1, p2, p3));
      const __m256d B0 = _mm256_sub_pd(
          _mm256_add_pd(_mm256_mul_pd(_mm256_xor_pd(cy, sign), mx), _mm256_mul_pd(cx, my)),
          Lanes(tm, p0, p1, p2, p3));
      const __m256d A1 = Lanes(a1_p_, p0, p1, p2, p3);
      const __m256d B1 = Lanes(b1_p_, p0, p1, p2, p3);
      const __m256d ka = _mm256_mul_pd(cb, AbsAvx2(A1));
      const __m256d kb = _mm256_mul_pd(sb, AbsAvx2(B1));
      // (a)
      const __m256d s_a = _mm256_mul_pd(_mm256_xor_pd(A0, sign), Lanes(inv_a1_p_, p0, p1, p2, p3));
      const __m256d raw = _mm256_div_pd(
          _mm256_add_pd(E, _mm256_mul_pd(sb, AbsAvx2(_mm256_add_pd(B0, _mm256_mul_pd(B1, s_a))))),
          _mm256_sub_pd(ka, kb));
      const __m256d abs_sa = AbsAvx2(s_a);
      const __m256d pad = _mm256_mul_pd(eps, _mm256_add_pd(one, abs_sa));
      const __m256d half = _mm256_add_pd(
          _mm256_mul_pd(raw, widen), _mm256_or_pd(AbsAvx2(pad), _mm256_and_pd(sign, raw)));
      const __m256d h = _mm256_blendv_pd(inf, half, _mm256_cmp_pd(half, zero, _CMP_GT_OQ));
      const __m256d s_c =
          _mm256_blendv_pd(zero, s_a, _mm256_cmp_pd(abs_sa, max_finite, _CMP_LE_OQ));
      const __m256d lo1 = _mm256_sub_pd(s_c, h);
      __m256d hi1 = _mm256_add_pd(s_c, h);
      // (b)
      const __m256d s_b = _mm256_mul_pd(_mm256_xor_pd(B0, sign), Lanes(inv_b1_p_, p0, p1, p2, p3));
      __m256d rho = _mm256_div_pd(
          _mm256_sub_pd(_mm256_mul_pd(cb, AbsAvx2(_mm256_add_pd(A0, _mm256_mul_pd(A1, s_b)))), E),
          _mm256_add_pd(ka, kb));
      rho = _mm256_sub_pd(
          rho, _mm256_mul_pd(eps, _mm256_add_pd(_mm256_add_pd(one, AbsAvx2(s_b)), AbsAvx2(rho))));
      const __m256d rho_b =
          _mm256_blendv_pd(_mm256_set1_pd(-1.0), rho, _mm256_cmp_pd(B1, zero, _CMP_NEQ_UQ));
      const __m256d hole = _mm256_cmp_pd(rho_b, zero, _CMP_GT_OQ);
      const __m256d hi = hi1;
      hi1 = _mm256_blendv_pd(hi1, _mm256_min_pd(_mm256_sub_pd(s_b, rho), hi), hole);
      const __m256d lo2 =
          _mm256_blendv_pd(inf, _mm256_max_pd(_mm256_add_pd(s_b, rho), lo1), hole);
      const __m256d hi2 = _mm256_blendv_pd(minus_inf, hi, hole);
      // Where the model applies (see RelaxRange).
      __m256d ok = _mm256_cmp_pd(_mm256_set_pd(c3.model, c2.model, c1.model, c0.model), zero,
                                 _CMP_GT_OQ);
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(cb_raw, cone, _CMP_GE_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(AbsAvx2(A0), max_finite, _CMP_LE_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(AbsAvx2(B0), max_finite, _CMP_LE_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(lo1, lo1, _CMP_EQ_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(hi1, hi1, _CMP_EQ_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(lo2, lo2, _CMP_EQ_OQ));
      ok = _mm256_and_pd(ok, _mm256_cmp_pd(hi2, hi2, _CMP_EQ_OQ));
      const __m256d r_lo1 = _mm256_blendv_pd(
          _mm256_set_pd(c3.fallback_lo, c2.fallback_lo, c1.fallback_lo, c0.fallback_lo), lo1, ok);
      const __m256d r_hi1 = _mm256_blendv_pd(
          _mm256_set_pd(c3.fallback_hi, c2.fallback_hi, c1.fallback_hi, c0.fallback_hi), hi1, ok);
      const __m256d r_lo2 = _mm256_blendv_pd(inf, lo2, ok);
      const __m256d r_hi2 = _mm256_blendv_pd(minus_inf, hi2, ok);
      // Transposed to the cells' (lo1, hi1, lo2, hi2) records.
      const __m256d t0 = _mm256_unpacklo_pd(r_lo1, r_hi1);  // lanes 0 and 2
      const __m256d t1 = _mm256_unpackhi_pd(r_lo1, r_hi1);  // lanes 1 and 3
      const __m256d t2 = _mm256_unpacklo_pd(r_lo2, r_hi2);
      const __m256d t3 = _mm256_unpackhi_pd(r_lo2, r_hi2);
      _mm256_storeu_pd(&out[k].lo1, _mm256_permute2f128_pd(t0, t2, 0x20));
      _mm256_storeu_pd(&out[k + 1].lo1, _mm256_permute2f128_pd(t1, t3, 0x20));
      _mm256_storeu_pd(&out[k + 2].lo1, _mm256_permute2f128_pd(t0, t2, 0x31));
      _mm256_storeu_pd(&out[k + 3].lo1, _mm256_permute2f128_pd(t1, t3, 0x31));
      out[k].q_bound = c0.q_bound;
      out[k + 1].q_bound = c1.q_bound;
      out[k + 2].q_bound = c2.q_bound;
      out[k + 3].q_bound = c3.q_bound;
    }
    return full;
  }
#endif

#if PANOLOC_MATCHER_AVX2
  // ProcessStartPair's second-lock loop for the cells [0, count), count a multiple of 4, four
  // cells at a time: (5.17) as OptimalSecondShiftInFrameSin computes it, bitwise, and the same
  // validity tests. Writes the stage and returns its size.
  [[gnu::target("avx2")]] int SecondLocksAvx2(int count, int i, int j, int ad_a, bool check_a,
                                              bool check_order) {
    const Admission* adm = admitted_.data();
    const Relaxed* rel = relaxed_.data();
    const ShiftFrameStats* fo = frame_o_.data();
    const ShiftFrameStats* fp = frame_p_;
    PendingLock* stage = lock_stage_.data();
    const __m256d zero = _mm256_setzero_pd();
    const __m256d sign = _mm256_set1_pd(-0.0);
    const __m256d two = _mm256_set1_pd(2.0);
    const __m256d min_sin = _mm256_set1_pd(min_sin_);
    const __m256d max_finite = _mm256_set1_pd(std::numeric_limits<double>::max());
    const Relaxed& ra = rel[ad_a];
    const __m256d a_lo1 = _mm256_set1_pd(ra.lo1), a_hi1 = _mm256_set1_pd(ra.hi1);
    const __m256d a_lo2 = _mm256_set1_pd(ra.lo2), a_hi2 = _mm256_set1_pd(ra.hi2);
    int num_locks = 0;
    alignas(32) double s_lanes[4];
    for (int b = 0; b < count; b += 4) {
      const ShiftFrameStats& k0 = fo[adm[b].o];
      const ShiftFrameStats& k1 = fo[adm[b + 1].o];
      const ShiftFrameStats& k2 = fo[adm[b + 2].o];
      const ShiftFrameStats& k3 = fo[adm[b + 3].o];
      const ShiftFrameStats& l0 = fp[adm[b].p];
      const ShiftFrameStats& l1 = fp[adm[b + 1].p];
      const ShiftFrameStats& l2 = fp[adm[b + 2].p];
      const ShiftFrameStats& l3 = fp[adm[b + 3].p];
#define PANOLOC_LANES(field) _mm256_set_pd(k3.field, k2.field, k1.field, k0.field), \
                             _mm256_set_pd(l3.field, l2.field, l1.field, l0.field)
      const __m256d dx = _mm256_sub_pd(PANOLOC_LANES(mx));
      const __m256d dy = _mm256_sub_pd(PANOLOC_LANES(my));
      const __m256d sxx = _mm256_add_pd(PANOLOC_LANES(sxx));
      const __m256d syy = _mm256_add_pd(PANOLOC_LANES(syy));
      const __m256d sxy = _mm256_add_pd(PANOLOC_LANES(sxy));
#undef PANOLOC_LANES
      const __m256d a = _mm256_sub_pd(sxx, syy);
      const __m256d bb = _mm256_mul_pd(_mm256_set1_pd(-2.0), sxy);
      const __m256d r = _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(a, a), _mm256_mul_pd(bb, bb)));
      const __m256d a_pos = _mm256_cmp_pd(a, zero, _CMP_GE_OQ);
      const __m256d r_plus_a = _mm256_add_pd(r, a);
      const __m256d r_minus_a = _mm256_sub_pd(r, a);
      const __m256d minus_b = _mm256_xor_pd(bb, sign);
      const __m256d num = _mm256_blendv_pd(minus_b, r_plus_a, a_pos);
      const __m256d den = _mm256_blendv_pd(r_minus_a, minus_b, a_pos);
      const __m256d m2 = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(two, r), min_sin), min_sin);
      const __m256d lhs = _mm256_blendv_pd(r_minus_a, _mm256_mul_pd(bb, bb), a_pos);
      const __m256d rhs = _mm256_blendv_pd(m2, _mm256_mul_pd(m2, r_plus_a), a_pos);
      const __m256d well = _mm256_and_pd(_mm256_cmp_pd(lhs, rhs, _CMP_GE_OQ),
                                         _mm256_cmp_pd(lhs, zero, _CMP_GT_OQ));
      const __m256d cot = _mm256_div_pd(num, den);
      const __m256d xi_main =
          _mm256_blendv_pd(dx, _mm256_sub_pd(dx, _mm256_mul_pd(dy, cot)), well);
      // The isotropic case (r = 0) and a non-finite result both fall back to d_x, or 0.
      const __m256d dx_or_0 =
          _mm256_blendv_pd(zero, dx, _mm256_cmp_pd(AbsAvx2(dx), max_finite, _CMP_LE_OQ));
      const __m256d good = _mm256_and_pd(_mm256_cmp_pd(r, zero, _CMP_GT_OQ),
                                         _mm256_cmp_pd(AbsAvx2(xi_main), max_finite, _CMP_LE_OQ));
      const __m256d xi = _mm256_blendv_pd(dx_or_0, xi_main, good);
      const __m256d s_vec = _mm256_xor_pd(xi, sign);  // s = -xi
      // The cells' own supports.
      __m256d lo1, hi1, lo2, hi2;
      LoadSupportsAvx2(rel[b], rel[b + 1], rel[b + 2], rel[b + 3], &lo1, &hi1, &lo2, &hi2);
      __m256d valid = InSupportAvx2(s_vec, lo1, hi1, lo2, hi2);
      if (check_a) valid = _mm256_and_pd(valid, InSupportAvx2(s_vec, a_lo1, a_hi1, a_lo2, a_hi2));
      int mask = _mm256_movemask_pd(valid);
      if (check_order) {
        // matcher_internal::LockOrderValid in linear mode.
        const __m128i k = _mm_set_epi32(adm[b + 3].o, adm[b + 2].o, adm[b + 1].o, adm[b].o);
        const __m128i l = _mm_set_epi32(adm[b + 3].p, adm[b + 2].p, adm[b + 1].p, adm[b].p);
        const __m128i i_v = _mm_set1_epi32(i), j_v = _mm_set1_epi32(j);
        const __m128i same_side = _mm_cmpeq_epi32(_mm_cmpgt_epi32(k, i_v), _mm_cmpgt_epi32(l, j_v));
        const __m128i off = _mm_or_si128(_mm_cmpeq_epi32(k, i_v), _mm_cmpeq_epi32(l, j_v));
        mask &= _mm_movemask_ps(_mm_castsi128_ps(_mm_andnot_si128(off, same_side)));
      }
      // (i, j) itself is no second lock.
      const int own = ad_a - b;
      mask &= ((own >= 0) & (own < 4)) ? ~(1 << own) : ~0;
      _mm256_store_pd(s_lanes, s_vec);
      for (int lane = 0; lane < 4; ++lane) {
        stage[num_locks] = {b + lane, s_lanes[lane]};
        num_locks += (mask >> lane) & 1;
      }
    }
    return num_locks;
  }
#endif

  // Models the admitted cells exactly into cells_ (in admitted_ order, i.e. DP order) and
  // returns the index of the cell (i, j), or -1 when it has q = 0 everywhere or the exact
  // rotation-invariant bound rules the start pair out. With `relaxed`, only cells whose relaxed
  // support overlaps [s_lo, s_hi] are modelled: the others have q = 0 at every shift in it.
  int BuildExactCells(int ad_a, bool relaxed, double s_lo, double s_hi) {
    ++exact_stamp_;  // the test segments' turned covariances and normals are made on demand
    cells_.clear();
    cell_of_.assign(admitted_.size(), -1);
    int cell_a = -1;
    for (int k = 0; k < static_cast<int>(admitted_.size()); ++k) {
      if (relaxed && k != ad_a && !relaxed_[k].Overlaps(s_lo, s_hi)) continue;
      const Admission& ad = admitted_[k];
      if (exact_of_[ad.o] != exact_stamp_) {
        // Test segment o after the first lock, for ModelCell: once per start pair and segment.
        const LineSegment& seg = test_.segments[ad.o];
        cov0_[ad.o] = rot_ * seg.covariance * rot_.transpose();
        normal0_[ad.o] = rot_ * seg.v2;
        if (!statistical_) {
          alpha0_[ad.o] = NormalizeAngle(std::atan2(normal0_[ad.o].y(), normal0_[ad.o].x()));
        }
        exact_of_[ad.o] = exact_stamp_;
      }
      Cell& c = cells_.emplace_back(ad.o, ad.p, ad.ro, ad.rp);
      if (!ModelCell(c, dir_)) {
        cells_.pop_back();
        continue;
      }
      cell_of_[k] = static_cast<int>(cells_.size()) - 1;
      if (k == ad_a) cell_a = cell_of_[k];
    }
    if (cell_a < 0) return -1;
    cell_keys_.resize(cells_.size());
    for (size_t x = 0; x < cells_.size(); ++x) {
      cell_keys_[x] = {cells_[x].lo, cells_[x].hi, cells_[x].ro, cells_[x].rp};
    }

    // The same bound with the exact q_ub of the modelled cells.
    ResetMaxima();
    double sum_o = 0.0, sum_p = 0.0;
    for (const Cell& c : cells_) {
      RaiseMax(max_o_.data(), c.o, c.q_ub, sum_o);
      RaiseMax(max_p_.data(), c.p, c.q_ub, sum_p);
    }
    if (std::min(sum_o, sum_p) < Threshold()) return -1;
    return cell_a;
  }

  // Sorts locks_ by s. A start pair has a few dozen locks; a comparison sort mispredicts on
  // most of its comparisons there, so each lock's rank (the locks before it in the order: s
  // smaller, or equal and earlier) is counted without branches, in O(count^2), and the locks
  // are placed by rank. std::sort above 48 locks.
  void SortLocksByShift() {
    const int count = static_cast<int>(locks_.size());
    if (count > 48) {
      std::sort(locks_.begin(), locks_.end(),
                [](const PendingLock& x, const PendingLock& y) { return x.s < y.s; });
      return;
    }
    double* keys = sort_keys_.data();
    for (int x = 0; x < count; ++x) keys[x] = locks_[x].s;
    for (int x = 0; x < count; ++x) {
      const double v = keys[x];
      int rank = 0;  // one loop of fixed length per lock, so that its exit is predicted
      for (int y = 0; y < count; ++y) rank += (keys[y] < v) | ((keys[y] == v) & (y < x));
      lock_stage_[rank] = locks_[x];
    }
    std::copy(lock_stage_.begin(), lock_stage_.begin() + count, locks_.begin());
  }

  // Per-lock bounds over locks_ (sorted by s). Every cell of a lock's path has q > 0 at its s,
  // and a path uses each test and each reference segment at most once, so Q_max,ijkl (5.24) is
  // at most the sum over the test segments o of the largest weight among the supports of cells
  // (o, .) that contain s, and the same over the reference segments. bound_[x] is the smaller
  // of the two sums for locks_[x]. A cell may give AddToLocks several disjoint supports; a
  // support that contains at least three quarters of the locks counts as if it contained all
  // of them, which only loosens the bound.
  void ResetLockBounds() {
    lock_s_.resize(locks_.size());
    for (size_t x = 0; x < locks_.size(); ++x) lock_s_[x] = locks_[x].s;
    num_items_ = 0;
#if PANOLOC_MATCHER_AVX2
    // The shifts again, padded with +inf to whole vectors, for CountLocksAvx2.
    count_locks_ = use_avx2_ && locks_.size() <= kMaxCountedLocks;
    if (count_locks_) {
      const size_t padded = (locks_.size() + 3) & ~size_t{3};
      std::copy(lock_s_.begin(), lock_s_.end(), lock_s_padded_.begin());
      std::fill(lock_s_padded_.begin() + locks_.size(), lock_s_padded_.begin() + padded, kInf);
    }
#endif
  }
  // An empty or NaN interval gives first >= last and is not kept.
  void AddToLocks(double lo, double hi, double w, int o, int p) {
    const size_t count = lock_s_.size();
    int first, last;
#if PANOLOC_MATCHER_AVX2
    if (count_locks_) {
      CountLocksAvx2(lo, hi, &first, &last);
    } else
#endif
    {
      first = static_cast<int>(BranchlessBound<false>(lock_s_.data(), count, lo));
      last = static_cast<int>(BranchlessBound<true>(lock_s_.data(), count, hi));
    }
    items_[num_items_] = {first, last, w, o, p};
    num_items_ += ((first < last) & (w > 0.0) & (lo <= hi)) ? 1 : 0;
  }
#if PANOLOC_MATCHER_AVX2
  // The two searches of AddToLocks over the sorted shifts, as counts (the locks with s < lo,
  // and those with s <= hi): for a few dozen locks one pass of compares is faster than two
  // searches whose every step waits for the one before it. The same results: NaN counts none,
  // and the +inf padding counts only for hi = +inf, hence the clamp.
  static constexpr size_t kMaxCountedLocks = 64;
  [[gnu::target("avx2")]] void CountLocksAvx2(double lo, double hi, int* first, int* last) const {
    const int count = static_cast<int>(lock_s_.size());
    const double* s = lock_s_padded_.data();
    const __m256d lo_v = _mm256_set1_pd(lo), hi_v = _mm256_set1_pd(hi);
    __m256i below = _mm256_setzero_si256(), upto = _mm256_setzero_si256();
    for (int x = 0; x < count; x += 4) {
      const __m256d v = _mm256_loadu_pd(s + x);
      // A true compare is all ones, i.e. -1 in each 64-bit lane.
      below = _mm256_sub_epi64(below, _mm256_castpd_si256(_mm256_cmp_pd(v, lo_v, _CMP_LT_OQ)));
      upto = _mm256_sub_epi64(upto, _mm256_castpd_si256(_mm256_cmp_pd(v, hi_v, _CMP_LE_OQ)));
    }
    const __m128i b2 = _mm_add_epi64(_mm256_castsi256_si128(below),
                                     _mm256_extracti128_si256(below, 1));
    const __m128i u2 = _mm_add_epi64(_mm256_castsi256_si128(upto),
                                     _mm256_extracti128_si256(upto, 1));
    *first = static_cast<int>(_mm_cvtsi128_si64(_mm_add_epi64(b2, _mm_unpackhi_epi64(b2, b2))));
    *last = std::min(
        count, static_cast<int>(_mm_cvtsi128_si64(_mm_add_epi64(u2, _mm_unpackhi_epi64(u2, u2)))));
  }
#endif
  void FinishLockBounds() {
    const int count = static_cast<int>(lock_s_.size());
    // The long supports, then the short ones, split without branches (which items are long is
    // data-dependent).
    int* long_items = item_order_.data();
    int* short_items = item_order_.data() + num_items_;
    int num_long = 0, num_short = 0;
    for (int t = 0; t < num_items_; ++t) {
      const Item& it = items_[t];
      const bool is_long = 4 * (it.last - it.first) >= 3 * count;
      long_items[num_long] = t;
      short_items[num_short] = t;
      num_long += is_long ? 1 : 0;
      num_short += is_long ? 0 : 1;
    }
    // Per segment, the largest weight of its long supports.
    double* base_o = base_o_.data();
    double* base_p = base_p_.data();
    for (int o = 0; o < m_; ++o) base_o[o] = 0.0;
    for (int p = 0; p < n_; ++p) base_p[p] = 0.0;
    for (int x = 0; x < num_long; ++x) {
      const Item& it = items_[long_items[x]];
      base_o[it.o] = std::max(base_o[it.o], it.w);
      base_p[it.p] = std::max(base_p[it.p], it.w);
    }
    double sum_o = 0.0, sum_p = 0.0;
    for (int o = 0; o < m_; ++o) sum_o += base_o[o];
    for (int p = 0; p < n_; ++p) sum_p += base_p[p];
    // Per lock and segment, the largest excess of a short support over that base, kept in
    // (segment, lock) tables.
    double* row_add = row_add_.data();
    double* col_add = col_add_.data();
    for (int x = 0; x < count; ++x) row_add[x] = col_add[x] = 0.0;
    const size_t table = static_cast<size_t>(std::max(m_, n_)) * count;
    if (excess_o_.size() < table) {
      excess_o_.assign(table, 0.0);
      excess_p_.assign(table, 0.0);
    }
    // Branch-free maxima (a weight at or below the base adds nothing); the tables are zero
    // between calls.
    for (int y = 0; y < num_short; ++y) {
      const Item& it = items_[short_items[y]];
      const double wo = it.w - base_o[it.o];
      const double wp = it.w - base_p[it.p];
      double* eo = &excess_o_[static_cast<size_t>(it.o) * count];
      double* ep = &excess_p_[static_cast<size_t>(it.p) * count];
      for (int x = it.first; x < it.last; ++x) {
        const double no = std::max(eo[x], wo);
        row_add[x] += no - eo[x];
        eo[x] = no;
        const double np = std::max(ep[x], wp);
        col_add[x] += np - ep[x];
        ep[x] = np;
      }
    }
    for (int y = 0; y < num_short; ++y) {
      const Item& it = items_[short_items[y]];
      double* eo = &excess_o_[static_cast<size_t>(it.o) * count];
      double* ep = &excess_p_[static_cast<size_t>(it.p) * count];
      for (int x = it.first; x < it.last; ++x) eo[x] = ep[x] = 0.0;
    }
    double* bound = bound_.data();
    for (int x = 0; x < count; ++x) bound[x] = std::min(sum_o + row_add[x], sum_p + col_add[x]);
  }

  // The smaller of the sums over test and over reference segments of the largest q_bound among
  // the cells whose relaxed support meets [lo, hi]: over every admitted cell, keeping those
  // that meet it in range_cells_ (RangeBoundAll), or over range_cells_ alone (RangeBound, for
  // sub-ranges of the same locks: a cell that misses the locks' range contains none of them).
  double RangeBoundAll(double lo, double hi) { return RangeBoundOver</*kAll=*/true>(lo, hi); }
  double RangeBound(double lo, double hi) { return RangeBoundOver</*kAll=*/false>(lo, hi); }
  template <bool kAll>
  double RangeBoundOver(double lo, double hi) {
    ResetMaxima();
    double sum_o = 0.0, sum_p = 0.0;
    double* max_o = max_o_.data();
    double* max_p = max_p_.data();
    const Relaxed* rel = relaxed_.data();
    const Admission* adm = admitted_.data();
    int* cells = range_cells_.data();
    const int n = kAll ? static_cast<int>(admitted_.size()) : num_range_cells_;
    int count = 0;
    int x = 0;
#if PANOLOC_MATCHER_AVX2
    if (use_avx2_) {
      x = n - n % 4;
      count = RangeMaximaAvx2<kAll>(x, lo, hi);
    }
#endif
    for (; x < n; ++x) {
      const int k = kAll ? x : cells[x];
      const Relaxed& r = rel[k];
      // range_cells_ holds only cells with q_bound > 0.
      const bool meets = kAll ? r.Overlaps(lo, hi) & (r.q_bound > 0.0) : r.Overlaps(lo, hi);
      const double qb = r.q_bound * static_cast<double>(meets);
      // The maxima only; summed once at the end, so that the loop carries no sum.
      max_o[adm[k].o] = std::max(max_o[adm[k].o], qb);
      max_p[adm[k].p] = std::max(max_p[adm[k].p], qb);
      if constexpr (kAll) {
        cells[count] = k;
        count += meets ? 1 : 0;
      }
    }
    if constexpr (kAll) num_range_cells_ = count;
    for (int o = 0; o < m_; ++o) sum_o += max_o[o];
    for (int p = 0; p < n_; ++p) sum_p += max_p[p];
    return std::min(sum_o, sum_p);
  }

#if PANOLOC_MATCHER_AVX2
  // RangeBoundOver's loop over its first n cells (a multiple of 4): the overlap tests four at a
  // time, the maxima per cell as there. Returns the number of cells kept (kAll).
  template <bool kAll>
  [[gnu::target("avx2")]] int RangeMaximaAvx2(int n, double lo, double hi) {
    double* max_o = max_o_.data();
    double* max_p = max_p_.data();
    const Relaxed* rel = relaxed_.data();
    const Admission* adm = admitted_.data();
    int* cells = range_cells_.data();
    const __m256d lo_v = _mm256_set1_pd(lo), hi_v = _mm256_set1_pd(hi);
    const __m256d zero = _mm256_setzero_pd();
    int count = 0;
    alignas(32) double qb[4];
    for (int x = 0; x < n; x += 4) {
      int k[4];
      for (int lane = 0; lane < 4; ++lane) k[lane] = kAll ? x + lane : cells[x + lane];
      __m256d lo1, hi1, lo2, hi2;
      LoadSupportsAvx2(rel[k[0]], rel[k[1]], rel[k[2]], rel[k[3]], &lo1, &hi1, &lo2, &hi2);
      // Relaxed::Overlaps.
      __m256d meets = _mm256_or_pd(
          _mm256_and_pd(_mm256_cmp_pd(lo1, hi_v, _CMP_LE_OQ),
                        _mm256_cmp_pd(hi1, lo_v, _CMP_GE_OQ)),
          _mm256_and_pd(_mm256_cmp_pd(lo2, hi_v, _CMP_LE_OQ),
                        _mm256_cmp_pd(hi2, lo_v, _CMP_GE_OQ)));
      const __m256d q = _mm256_set_pd(rel[k[3]].q_bound, rel[k[2]].q_bound, rel[k[1]].q_bound,
                                      rel[k[0]].q_bound);
      if constexpr (kAll) meets = _mm256_and_pd(meets, _mm256_cmp_pd(q, zero, _CMP_GT_OQ));
      // q_bound where the cell meets the range, +0 elsewhere (as q_bound * 0 there).
      _mm256_store_pd(qb, _mm256_and_pd(q, meets));
      const int mask = _mm256_movemask_pd(meets);
      for (int lane = 0; lane < 4; ++lane) {
        const Admission& a = adm[k[lane]];
        max_o[a.o] = std::max(max_o[a.o], qb[lane]);
        max_p[a.p] = std::max(max_p[a.p], qb[lane]);
        if constexpr (kAll) {
          cells[count] = k[lane];
          count += (mask >> lane) & 1;
        }
      }
    }
    return count;
  }
#endif

  // Zeroes the per-segment maxima of the row and column bounds.
  void ResetMaxima() {
    std::fill(max_o_.begin(), max_o_.end(), 0.0);
    std::fill(max_p_.begin(), max_p_.end(), 0.0);
  }

  bool BoundMayReach(size_t x) const {
    // Slack for the rounding of the running sums.
    return bound_[x] * (1.0 + 1e-9) + 1e-9 >= Threshold();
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
      const SymmetricEigen2 eig = EigenSymmetric2(cstar);
      Eigen::Vector2d v2 = eig.v2_unnormalized;
      const double norm = v2.norm();
      if (!eig.anisotropic() || !(norm > 0.0)) {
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
    // Faces looking at each other never match (SegmentSimilarity). TransformSegment keeps the
    // observed side of the normal, so n_o . v2_p does not depend on the shift (a_o(s) may turn
    // negative when the moved line passes behind the sensor; that does not change q).
    if (!(c.dot0 > 0.0)) return false;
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
    if (!(c.dot0 > 0.0)) return 0.0;  // see ModelCell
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
    const int ad_a = Admit(i, j);
    if (ad_a < 0) return;
    dir_ = first.direction;
    SelectReference(j);
    TransformTest(first);

    // Stage 1, relaxed: supports and bounds without eigen-decompositions (RelaxAll).
    RelaxAll();
    const Relaxed& ra = relaxed_[ad_a];
    if (ra.Dead()) return;
    // The second locks (k, l) in P_ij \ {(i, j)}: their shifts xi_kl (5.17) and transforms.
    // Written always and kept when valid, without branches on the data-dependent tests.
    // The start cell's support is usually the whole line, and in cyclic mode Admit already
    // left out the pairs that break the order (row i and column j), so both tests are made
    // only when needed (the conditions hold for the whole loop).
    const bool check_a = !(ra.lo1 == -kInf && ra.hi1 == kInf);
    const bool check_order = !cyclic_;
    const int count = static_cast<int>(admitted_.size());
    const Admission* adm = admitted_.data();
    const Relaxed* rel = relaxed_.data();
    const ShiftFrameStats* frame_o = frame_o_.data();
    const ShiftFrameStats* frame_p = frame_p_;
    PendingLock* stage = lock_stage_.data();
    int num_locks = 0;
    int first_b = 0;
#if PANOLOC_MATCHER_AVX2
    if (use_avx2_) {
      first_b = count - count % 4;
      num_locks = SecondLocksAvx2(first_b, i, j, ad_a, check_a, check_order);
    }
#endif
    for (int b = first_b; b < count; ++b) {
      const Admission& ab = adm[b];
      const SecondShift shift = ShiftOfLock(frame_o[ab.o], frame_p[ab.p], min_sin_);  // (5.17)
      const double s = -shift.xi_m;
      // The start pair and the second lock must themselves have q > 0 to be on a path.
      bool valid = (b != ad_a) & rel[b].Contains(s);
      if (check_a) valid &= ra.Contains(s);
      if (check_order) valid &= matcher_internal::LockOrderValid(cyclic_, i, j, ab.o, ab.p);
      stage[num_locks] = {b, s};
      num_locks += valid ? 1 : 0;
    }
    locks_.assign(lock_stage_.begin(), lock_stage_.begin() + num_locks);
    if (prior_.active()) {
      size_t kept_by_prior = 0;
      for (const PendingLock& lock : locks_) {
        if (prior_.Passes(matcher_internal::LockTransform(first, lock.s))) {
          locks_[kept_by_prior++] = lock;
        }
      }
      locks_.resize(kept_by_prior);
    }
    if (locks_.empty()) return;
    // Rows and columns once more, now with the cells whose support reaches the locks' shifts:
    // over the whole shift range, its halves and its quarters (kLockBins equal bins). A lock's
    // Q is at most the bound of every range that holds it, so the locks of a bin below the
    // threshold, or of a half or the whole range below it, are dropped; no bin left, no start
    // pair.
    {
      double s_min = kInf, s_max = -kInf;
      for (const PendingLock& lock : locks_) {
        s_min = std::min(s_min, lock.s);
        s_max = std::max(s_max, lock.s);
      }
      const double width = (s_max - s_min) / kLockBins;
      const double inv_width = width > 0.0 ? 1.0 / width : 0.0;
      const auto bin_of = [&](double s) {
        // Any bin is right when the range is below rounding (every bin's range then holds every
        // lock); the comparisons keep NaN and infinity out of the conversion.
        const double t = (s - s_min) * inv_width;
        return t < kLockBins ? (t > 0.0 ? static_cast<int>(t) : 0) : kLockBins - 1;
      };
      if (RangeBoundAll(s_min, s_max) * (1.0 + 1e-9) + 1e-9 < Threshold()) return;
      bool bin_used[kLockBins] = {};
      for (const PendingLock& lock : locks_) bin_used[bin_of(lock.s)] = true;
      // Halves of the range, then halves of those that reach the threshold, down to single
      // bins: a range is tested only when the range it halves reaches the threshold.
      bool reaches[2 * kLockBins] = {};  // heap order: node 1 is the whole range
      reaches[1] = true;
      bool any = false;
      for (int node = 2; node < 2 * kLockBins; ++node) {
        if (!reaches[node / 2]) continue;
        int depth = 0;
        while ((2 << depth) <= node) ++depth;  // node in [2^depth, 2^(depth+1))
        const int span = kLockBins >> depth;
        const int b0 = (node - (1 << depth)) * span, b1 = b0 + span;
        bool used = false;
        for (int bin = b0; bin < b1; ++bin) used |= bin_used[bin];
        if (!used) continue;
        const double lo = b0 == 0 ? s_min : s_min + b0 * width - Widen(s_min + b0 * width);
        const double edge = s_min + b1 * width;
        const double hi = b1 == kLockBins ? s_max : edge + Widen(edge);
        reaches[node] = RangeBound(lo, hi) * (1.0 + 1e-9) + 1e-9 >= Threshold();
      }
      bool bin_reaches[kLockBins] = {};
      for (int bin = 0; bin < kLockBins; ++bin) {
        bin_reaches[bin] = reaches[kLockBins + bin];
        any |= bin_reaches[bin];
      }
      if (!any) return;
      size_t kept_in_bins = 0;
      for (const PendingLock& lock : locks_) {
        if (bin_reaches[bin_of(lock.s)]) locks_[kept_in_bins++] = lock;
      }
      locks_.resize(kept_in_bins);
    }
    SortLocksByShift();  // the per-lock bounds search the shifts
    ResetLockBounds();
    for (int x = 0; x < num_range_cells_; ++x) {
      const int k = range_cells_[x];  // the others contain no lock
      const Relaxed& r = relaxed_[k];  // empty intervals add nothing
      AddToLocks(r.lo1, r.hi1, r.q_bound, admitted_[k].o, admitted_[k].p);
      AddToLocks(r.lo2, r.hi2, r.q_bound, admitted_[k].o, admitted_[k].p);
    }
    FinishLockBounds();
    size_t kept = 0;
    for (size_t x = 0; x < locks_.size(); ++x) {
      if (BoundMayReach(x)) locks_[kept++] = locks_[x];
    }
    locks_.resize(kept);
    if (locks_.empty()) return;

    // Stage 2, exact: the cells that can be active at one of the remaining shifts.
    const int cell_a = BuildExactCells(ad_a, /*relaxed=*/true, locks_.front().s, locks_.back().s);
    if (cell_a < 0) return;
    ++stats_.modelled_start_pairs;
    const Cell& a = cells_[cell_a];
    kept = 0;
    for (const PendingLock& lock : locks_) {
      const int b = cell_of_[lock.cell];
      if (b < 0) continue;
      const Cell& cb = cells_[b];
      if (lock.s < cb.lo || lock.s > cb.hi || lock.s < a.lo || lock.s > a.hi) continue;
      ++stats_.locks;
      locks_[kept++] = {b, lock.s};
    }
    locks_.resize(kept);
    if (locks_.empty()) return;
    ResetLockBounds();
    for (const Cell& c : cells_) AddToLocks(c.lo, c.hi, c.q_ub, c.o, c.p);
    FinishLockBounds();
    for (size_t x = 0; x < locks_.size(); ++x) {
      if (!BoundMayReach(x)) continue;
      const PendingLock& lock = locks_[x];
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
    // The selection is computed without branches (write always, advance when kept): which
    // cells pass is data-dependent.
    int* chosen = chosen_.data();
    int kept = 0;
    const CellKey* keys = cell_keys_.data();
    const int num_cells = static_cast<int>(cell_keys_.size());
    for (int idx = 0; idx < num_cells; ++idx) {
      const CellKey& c = keys[idx];
      const bool r0 = (c.ro < ao) & (c.rp < ap);
      const bool r1 = (c.ro > ao) & (c.ro < bo) & (c.rp > ap) & (c.rp < bp);
      const bool r2 = (c.ro > bo) & (c.rp > bp);
      const bool keep = (s >= c.lo) & (s <= c.hi) & (idx != cell_a) & (idx != cell_b) &
                        (r0 | r1 | r2);
      chosen[kept] = idx;
      kept += keep ? 1 : 0;
    }
    Active* active = active_.data();
    int count_active = 0;
    double sum_o = 0.0, sum_p = 0.0;
    for (int x = 0; x < kept; ++x) {
      const int idx = chosen[x];
      const Cell& c = cells_[idx];
      const double q = Eval(c, s);
      const int region = ((c.ro > ao) & (c.ro < bo)) ? 1 : (c.ro > bo ? 2 : 0);
      active[count_active] = {idx, c.ro, c.rp, region, q, 0.0, kPredNone};
      count_active += q > 0.0 ? 1 : 0;  // dropouts are left out
      const double q_pos = q > 0.0 ? q : 0.0;
      RaiseMax(lock_max_o_.data(), c.o, q_pos, sum_o);
      RaiseMax(lock_max_p_.data(), c.p, q_pos, sum_p);
    }
    num_active_ = count_active;
    for (int x = 0; x < count_active; ++x) {
      lock_max_o_[cells_[active[x].cell].o] = 0.0;
      lock_max_p_[cells_[active[x].cell].p] = 0.0;
    }
    // Exact bound: a path holds both locks and uses each segment at most once.
    if (q_lo + q_hi + std::min(sum_o, sum_p) < tau) return 0.0;
    ++stats_.dp_runs;

    // List-based DP (5.24) over the active cells only. The regions are visited in path order
    // R0 -> A -> R1 -> B -> R2; a cell's predecessors are the earlier cells of its own region
    // and the anchor that opens it. The list is in re-sorted test order and the regions are
    // ranges of it (R0 below the row of A, R1 between A and B, R2 beyond B), so each region is
    // one contiguous block.
    const int count = num_active_;
    int block[4] = {0, 0, 0, count};
    for (int region = 1; region < 3; ++region) {
      int x = block[region - 1];
      while (x < count && active_[x].region < region) ++x;
      block[region] = x;
    }
    double Q_lo = q_lo, Q_hi = 0.0;
    int pred_lo = kPredNone, pred_hi = kPredA;
    for (int region = 0; region < 3; ++region) {
      const double base = region == 0 ? 0.0 : (region == 1 ? Q_lo : Q_hi);
      const int base_pred = region == 0 ? kPredNone : (region == 1 ? kPredA : kPredB);
      double best_in_region = -1.0;
      int best_idx = -1;
      for (int x = block[region]; x < block[region + 1]; ++x) {
        Active& cx = active_[x];
        double best = base;
        int pred = base_pred;
        for (int y = block[region]; y < x; ++y) {
          const Active& cy = active_[y];
          const bool better = (cy.ro < cx.ro) & (cy.rp < cx.rp) & (cy.Q > best);
          best = better ? cy.Q : best;
          pred = better ? y : pred;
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
    path->clear();
    const int ad_a = Admit(lock.i, lock.j);
    int cell_a = -1;
    if (ad_a >= 0) {
      dir_ = first.direction;
      SelectReference(lock.j);
      TransformTest(first);
      cell_a = BuildExactCells(ad_a, /*relaxed=*/false, -kInf, kInf);
    }
    best_q_ = saved_best;
    q_floor_ = saved_floor;
    if (cell_a < 0) return;
    for (int b = 0; b < static_cast<int>(cells_.size()); ++b) {
      if (cells_[b].o != lock.k || cells_[b].p != lock.l) continue;
      const Cell& cb = cells_[b];
      const SecondShift shift =
          ShiftOfLock(frame_o_[cb.o], frame_p_[cb.p], min_sin_);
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
  const double min_sin_;  // sin(min_lock_angle_rad)

  // The rotations PairRotation(o, p) of all pairs, repeated at +-2 pi and sorted (rot_key_),
  // with their o n + p (rot_op_); the windows of it met so far (WindowOf), with the windows
  // of each begin chained from window_head_.
  std::vector<double> rot_key_;
  std::vector<int> rot_op_;
  std::vector<int> window_head_;
  std::vector<Window> windows_;
  std::vector<WindowEntry> window_entries_;
  std::vector<int> window_row_start_;
  std::vector<double> window_row_max_, window_col_max_;
  std::vector<int> window_fill_;  // WindowOf's scratch, one per test segment
  std::vector<double> pair_rotation_;
  std::vector<Eigen::Vector2d> mean0_;
  std::vector<Eigen::Matrix2d> cov0_;
  // cov0_, normal0_ and alpha0_ of segment o are current when exact_of_[o] == exact_stamp_.
  std::vector<long> exact_of_;
  long exact_stamp_ = 0;
  std::vector<ShiftFrameStats> frame_o_;
  std::vector<Eigen::Vector2d> normal0_;
  std::vector<double> alpha0_;
  std::vector<PairConstants> pair_;
  std::vector<Admission> admitted_;
  std::vector<Cell> cells_;
  // EvaluateLock's active cells (the first num_active_; a fixed-size buffer) and the cells it
  // chose before evaluating them; per cell of cells_, the fields its selection reads.
  std::vector<Active> active_;
  int num_active_ = 0;
  std::vector<int> chosen_;
  struct CellKey {
    double lo = 0.0, hi = 0.0;
    int ro = 0, rp = 0;
  };
  std::vector<CellKey> cell_keys_;
  struct PendingLock {
    int cell;
    double s;
  };
  std::vector<PendingLock> locks_;
  std::vector<double> lock_s_, bound_;
#if PANOLOC_MATCHER_AVX2
  std::vector<double> lock_s_padded_;  // lock_s_ padded with +inf (CountLocksAvx2)
  bool count_locks_ = false;
#endif
  // A support of a cell as a range [first, last) of locks_, with its weight (an upper bound of
  // the cell's q) and the cell's segments.
  struct Item {
    int first = 0, last = 0;
    double w = 0.0;
    int o = 0, p = 0;
  };
  std::vector<Item> items_;  // the first num_items_ are current (a fixed-size buffer)
  std::vector<int> item_order_;  // FinishLockBounds' long and short items
  int num_items_ = 0;
  std::vector<PendingLock> lock_stage_;  // the second locks before they are filtered
  std::vector<double> sort_keys_;        // SortLocksByShift's keys
  std::vector<Admission> admit_stage_;   // Admit's pairs before they are filtered
  // The admitted cells whose relaxed support meets the current locks' range (RangeBoundAll).
  std::vector<int> range_cells_;
  int num_range_cells_ = 0;
  std::vector<double> base_o_, base_p_, row_add_, col_add_;
  std::vector<double> excess_o_, excess_p_;
  std::vector<SegmentAxes> axes_o_, axes_p_;
  std::vector<double> cm_p_, tm_p_;  // c . m_p and c_perp . m_p per reference segment
  std::vector<double> minor_px_, minor_py_;  // c, the minor axis of each reference segment
  // Per (j, p): the shift frame of p, c . u and c_perp . u for u = v1_j; the pointers select j.
  std::vector<ShiftFrameStats> frame_pj_;
  std::vector<double> a1_pj_, b1_pj_, inv_a1_pj_, inv_b1_pj_;
  const ShiftFrameStats* frame_p_ = nullptr;
  const double* a1_p_ = nullptr;
  const double* b1_p_ = nullptr;
  const double* inv_a1_p_ = nullptr;
  const double* inv_b1_p_ = nullptr;
  std::vector<Eigen::Vector2d> raxis_o_;  // minor axes of the test segments after it
  // (M - 1) C of each test segment, in its own frame (TransformTest).
  struct Scatter {
    double s00 = 0.0, s01 = 0.0, s11 = 0.0;
  };
  std::vector<Scatter> scatter_o_;
  std::vector<Relaxed> relaxed_;          // parallel to admitted_
  std::vector<int> cell_of_;              // admitted_ index -> cells_ index or -1
  Eigen::Vector2d dir_ = Eigen::Vector2d::UnitY();  // shift direction of the current first lock
  Eigen::Matrix2d rot_ = Eigen::Matrix2d::Identity();  // its rotation
  std::vector<double> max_o_, max_p_;
  // EvaluateLock's per-segment maxima: zero between calls (it clears what it set).
  std::vector<double> lock_max_o_, lock_max_p_;
  double best_q_ = 0.0;
  MatchStats stats_;
  const bool use_avx2_ = matcher_internal::Avx2KernelsInUse();
};


}  // namespace

namespace matcher_internal {
namespace {
std::atomic<bool> avx2_kernels_enabled{true};
}  // namespace

void SetAvx2KernelsEnabled(bool enabled) { avx2_kernels_enabled.store(enabled); }

bool Avx2KernelsInUse() {
#if PANOLOC_MATCHER_AVX2
  static const bool supported = __builtin_cpu_supports("avx2");
  return supported && avx2_kernels_enabled.load(std::memory_order_relaxed);
#else
  return false;
#endif
}
}  // namespace matcher_internal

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
  if (options.num_threads < 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatcherOptions.num_threads must be >= 1, got %d", options.num_threads));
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
  std::vector<RankedMatch> ranked(refs.size());
  const SegmentScan empty;
  // Matches reference t with the floor of the running best `best` and raises it.
  const auto match = [&](size_t t, double& best) {
    RankedMatch& r = ranked[t];
    r.ref_index = static_cast<int>(t);
    FastMatcher matcher(test, refs[t] != nullptr ? *refs[t] : empty, options, rho * rho * best);
    r.result = matcher.Run();
    best = std::max(best, r.result.q_max());
  };
  const size_t threads =
      std::min(static_cast<size_t>(std::max(options.num_threads, 1)),
               refs.size() > 1 ? refs.size() - 1 : size_t{1});
  double best = 0.0;
  if (threads <= 1) {
    for (size_t t = 0; t < refs.size(); ++t) match(t, best);
  } else {
    match(0, best);
    std::vector<double> bests(threads, best);
    const auto share = [&](size_t k) {
      for (size_t t = 1 + k; t < refs.size(); t += threads) match(t, bests[k]);
    };
    std::vector<std::thread> workers;
    workers.reserve(threads - 1);
    for (size_t k = 1; k < threads; ++k) workers.emplace_back(share, k);
    share(0);
    for (std::thread& w : workers) w.join();
    for (double b : bests) best = std::max(best, b);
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

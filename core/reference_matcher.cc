#include "core/reference_matcher.h"

#include <algorithm>
#include <limits>
#include <vector>

#include "absl/base/internal/raw_logging.h"
#include "core/matcher_internal.h"
#include "core/second_shift.h"
#include "core/similarity.h"

namespace panoloc::core {
namespace {

using matcher_internal::LockResult;

enum Region : signed char { kNone, kR0, kA, kR1, kB, kR2 };

// The dense search matrix of one lock in re-sorted coordinates (figure 5.16): row ro is test
// segment (ro + offset_o) mod m, column rp reference segment (rp + offset_p) mod n.
class DenseDp {
 public:
  DenseDp(int m, int n, bool cyclic, int i, int j, int k, int l) : m_(m), n_(n) {
    if (cyclic) {
      // Figure 5.16: both sequences re-sorted to start at the start pair (i, j).
      offset_o_ = i;
      offset_p_ = j;
      a_o_ = 0;
      a_p_ = 0;
      b_o_ = Mod(k - i, m);
      b_p_ = Mod(l - j, n);
    } else {
      // Linear sequences: plain order; A is the lock that comes first.
      offset_o_ = 0;
      offset_p_ = 0;
      a_o_ = std::min(i, k);
      a_p_ = std::min(j, l);
      b_o_ = std::max(i, k);
      b_p_ = std::max(j, l);
    }
  }

  int TestIndex(int ro) const { return Mod(ro + offset_o_, m_); }
  int RefIndex(int rp) const { return Mod(rp + offset_p_, n_); }

  Region RegionOf(int ro, int rp) const {
    if (ro == a_o_ && rp == a_p_) return kA;
    if (ro == b_o_ && rp == b_p_) return kB;
    if (ro < a_o_ && rp < a_p_) return kR0;
    if (ro > a_o_ && ro < b_o_ && rp > a_p_ && rp < b_p_) return kR1;  // (5.26)
    if (ro > b_o_ && rp > b_p_) return kR2;                            // (5.26)
    return kNone;
  }

  // (5.24) with the regions of (5.26) and the end point of (5.27). `q(o, p)` are the similarities
  // in original indices (0 for dropouts). Returns Q_max,ijkl, 0 when no path exists; `path`, if
  // given, receives P_opt,ijkl in path order.
  double Run(const std::vector<double>& q, std::vector<SegmentPair>* path) {
    const double kUndefined = -1.0;
    Q_.assign(static_cast<size_t>(m_) * n_, kUndefined);
    pred_.assign(static_cast<size_t>(m_) * n_, -1);
    for (int ro = 0; ro < m_; ++ro) {
      for (int rp = 0; rp < n_; ++rp) {
        const Region region = RegionOf(ro, rp);
        if (region == kNone) continue;
        const double q_op = q[static_cast<size_t>(TestIndex(ro)) * n_ + RefIndex(rp)];
        if (!(q_op > 0.0)) continue;  // dropout: ruled out (section 5.5.2)
        // Before the first lock (linear sequences only) a path may start anywhere.
        double best = (region == kR0 || region == kA) ? 0.0 : kUndefined;
        int best_pred = -1;
        // Every predecessor (ro - r, rp - s), 0 < r <= ro, 0 < s <= rp (5.24).
        for (int po = 0; po < ro; ++po) {
          for (int pp = 0; pp < rp; ++pp) {
            const double Qp = Q_[Index(po, pp)];
            if (Qp == kUndefined || !PredecessorAllowed(region, RegionOf(po, pp))) continue;
            if (Qp > best) {
              best = Qp;
              best_pred = Index(po, pp);
            }
          }
        }
        if (best == kUndefined) continue;
        Q_[Index(ro, rp)] = best + q_op;
        pred_[Index(ro, rp)] = best_pred;
      }
    }
    // End point (5.27): the best cell of R2, which includes (k, l).
    double q_end = 0.0;
    int end = -1;
    for (int ro = 0; ro < m_; ++ro) {
      for (int rp = 0; rp < n_; ++rp) {
        const Region region = RegionOf(ro, rp);
        if (region != kB && region != kR2) continue;
        const double Qc = Q_[Index(ro, rp)];
        if (Qc != kUndefined && Qc > q_end) {
          q_end = Qc;
          end = Index(ro, rp);
        }
      }
    }
    if (path != nullptr) {
      path->clear();
      for (int c = end; c >= 0; c = pred_[c]) {
        path->push_back({TestIndex(c / n_), RefIndex(c % n_)});
      }
      std::reverse(path->begin(), path->end());
    }
    return end >= 0 ? q_end : 0.0;
  }

 private:
  static int Mod(int a, int b) { return ((a % b) + b) % b; }
  int Index(int ro, int rp) const { return ro * n_ + rp; }
  static bool PredecessorAllowed(Region to, Region from) {
    switch (to) {
      case kR0:
      case kA:
        return from == kR0;
      case kR1:
      case kB:
        return from == kA || from == kR1;
      case kR2:
        return from == kB || from == kR2;
      default:
        return false;
    }
  }

  int m_, n_;
  int offset_o_ = 0, offset_p_ = 0;
  int a_o_ = 0, a_p_ = 0, b_o_ = 0, b_p_ = 0;
  std::vector<double> Q_;
  std::vector<int> pred_;
};

// Similarities of the admitted pairs under T (5.3); 0 elsewhere.
void ComputeSimilarities(const SegmentScan& test, const SegmentScan& ref, const Pose2& T,
                         const std::vector<char>& admitted, const SimilarityOptions& options,
                         std::vector<LineSegment>& moved, std::vector<double>& q) {
  const int m = test.size();
  const int n = ref.size();
  for (int o = 0; o < m; ++o) moved[o] = TransformSegment(test.segments[o], T);
  q.assign(static_cast<size_t>(m) * n, 0.0);
  for (int o = 0; o < m; ++o) {
    for (int p = 0; p < n; ++p) {
      const size_t c = static_cast<size_t>(o) * n + p;
      if (admitted[c]) q[c] = SegmentSimilarity(moved[o], ref.segments[p], options);
    }
  }
}

}  // namespace

MatchResult MatchScansExhaustive(const SegmentScan& test, const SegmentScan& ref,
                                 const MatcherOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid MatcherOptions");
  const int m = test.size();
  const int n = ref.size();
  const bool cyclic = matcher_internal::CyclicMode(test, ref);
  const matcher_internal::PriorGate prior(options.prior);

  MatchStats stats;
  std::vector<LockResult> locks;
  std::vector<char> admitted(static_cast<size_t>(m) * n);
  std::vector<LineSegment> after_first(m), moved(m);
  std::vector<double> q;
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < n; ++j) {
      ++stats.start_pairs;
      const LineSegment& seg_i = test.segments[i];
      const LineSegment& seg_j = ref.segments[j];
      const matcher_internal::FirstLock first = matcher_internal::MakeFirstLock(seg_i, seg_j);
      const double phi = matcher_internal::PairRotation(seg_i, seg_j);
      for (int o = 0; o < m; ++o) {
        after_first[o] = TransformSegment(test.segments[o], first.T0);
        for (int p = 0; p < n; ++p) {
          admitted[static_cast<size_t>(o) * n + p] = matcher_internal::Admitted(
              matcher_internal::PairRotation(test.segments[o], ref.segments[p]), phi,
              options.angle_gate_rad);
        }
      }
      for (int k = 0; k < m; ++k) {
        for (int l = 0; l < n; ++l) {
          if (!admitted[static_cast<size_t>(k) * n + l]) continue;  // (5.2)
          if (!matcher_internal::LockOrderValid(cyclic, i, j, k, l)) continue;
          const SecondShift shift = OptimalSecondShift(after_first[k], ref.segments[l],
                                                       first.direction,
                                                       options.min_lock_angle_rad);  // (5.17)
          const Pose2 T = matcher_internal::LockTransform(first, -shift.xi_m);
          if (!prior.Passes(T)) continue;
          ++stats.locks;
          ComputeSimilarities(test, ref, T, admitted, options.similarity, moved, q);
          ++stats.dp_runs;
          DenseDp dp(m, n, cyclic, i, j, k, l);
          const double Q = dp.Run(q, nullptr);
          if (Q > 0.0) locks.push_back({Q, i, j, k, l, T});
        }
      }
    }
  }

  const auto path_of = [&](const LockResult& c) {
    std::vector<char> adm(static_cast<size_t>(m) * n);
    const double phi =
        matcher_internal::PairRotation(test.segments[c.i], ref.segments[c.j]);
    for (int o = 0; o < m; ++o) {
      for (int p = 0; p < n; ++p) {
        adm[static_cast<size_t>(o) * n + p] = matcher_internal::Admitted(
            matcher_internal::PairRotation(test.segments[o], ref.segments[p]), phi,
            options.angle_gate_rad);
      }
    }
    std::vector<LineSegment> mv(m);
    std::vector<double> qq;
    ComputeSimilarities(test, ref, c.T, adm, options.similarity, mv, qq);
    DenseDp dp(m, n, cyclic, c.i, c.j, c.k, c.l);
    std::vector<SegmentPair> path;
    dp.Run(qq, &path);
    return path;
  };
  return matcher_internal::FinalizeMatch(test, ref, std::move(locks), options, path_of, stats);
}

}  // namespace panoloc::core

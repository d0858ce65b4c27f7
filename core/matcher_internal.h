#ifndef PANOLOC_CORE_MATCHER_INTERNAL_H_
#define PANOLOC_CORE_MATCHER_INTERNAL_H_

// Pieces shared by the fast matcher (dp_matcher.cc) and the exhaustive reference matcher
// (reference_matcher.cc), so that both take every discrete decision (admission, lock geometry,
// prior gate, tie-breaking, hypothesis selection) in exactly the same way. Not part of the API.

#include <cmath>
#include <functional>
#include <numbers>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <optional>

#include "core/dp_matcher.h"
#include "core/line_segment.h"
#include "core/pose2.h"

namespace panoloc::core::matcher_internal {

// The fast matcher's AVX2 kernels: used where the CPU has AVX2 unless switched off (for tests,
// which run the scalar kernels too). Both give bitwise the same results.
void SetAvx2KernelsEnabled(bool enabled);
bool Avx2KernelsInUse();

// NormalizeAngle(alpha_p - alpha_o): the rotation that makes o parallel to p.
inline double PairRotation(const LineSegment& o, const LineSegment& p) {
  return NormalizeAngle(p.alpha_rad - o.alpha_rad);
}

// (o, p) in P_ij (5.2 step 3): its normals agree within the gate after turning the test scan by
// phi_ij. `pair_rotation` = PairRotation(o, p).
inline bool Admitted(double pair_rotation, double phi_ij, double gate_rad) {
  // Both angles lie in [-pi, pi), so one conditional wrap normalizes their difference.
  double d = pair_rotation - phi_ij;
  if (d >= std::numbers::pi) d -= 2.0 * std::numbers::pi;
  if (d < -std::numbers::pi) d += 2.0 * std::numbers::pi;
  return std::abs(d) <= gate_rad;
}

// The first lock (5.2 step 2): turn by alpha_j - alpha_i and shift across l_j so that l_i lies
// on l_j. The test scan may then still slide along `direction` = v1_j.
struct FirstLock {
  Pose2 T0;
  Eigen::Vector2d direction = Eigen::Vector2d::UnitY();
};
FirstLock MakeFirstLock(const LineSegment& seg_i, const LineSegment& seg_j);

// The full lock transform: the first lock followed by the shift s = -xi along l_j (step 4).
inline Pose2 LockTransform(const FirstLock& first, double shift_m) {
  return Pose2(first.T0.translation() + shift_m * first.direction, first.T0.phi());
}

// Mahalanobis gate of MatcherPrior. An unset prior passes everything.
class PriorGate {
 public:
  explicit PriorGate(const std::optional<MatcherPrior>& prior);
  bool active() const { return active_; }
  // Squared Mahalanobis distance of T from the prior.
  double Distance2(const Pose2& T) const;
  bool Passes(const Pose2& T) const { return !active_ || Distance2(T) <= gate_; }
  // A necessary condition on the rotation alone: the marginal of phi. False only when every
  // transform with rotation phi fails the full gate (with a margin for rounding).
  bool RotationMayPass(double phi_rad) const;

 private:
  bool active_ = false;
  Pose2 mean_;
  Eigen::LDLT<Eigen::Matrix3d> ldlt_;
  double var_phi_ = 1.0;
  double gate_ = 0.0;
};

// Both sequences are treated as cyclic when at least one of them is (see dp_matcher.h).
inline bool CyclicMode(const SegmentScan& test, const SegmentScan& ref) {
  return test.cyclic || ref.cyclic;
}

// The lock (i, j, k, l) can lie on one order-preserving path: in cyclic mode k != i and l != j
// (the re-sorted coordinates of (k, l) are both > 0); otherwise (k - i)(l - j) > 0.
inline bool LockOrderValid(bool cyclic, int i, int j, int k, int l) {
  return cyclic ? (k != i && l != j) : ((k - i) > 0) == ((l - j) > 0) && k != i && l != j;
}

// One evaluated lock.
struct LockResult {
  double q = 0.0;
  int i = 0, j = 0, k = 0, l = 0;
  Pose2 T;
};

// Strict weak order "a is a better hypothesis than b": higher q, ties to the smaller lock.
bool Better(const LockResult& a, const LockResult& b);

// Builds the MatchResult from the evaluated locks: keeps those with q >= min_hypothesis_ratio
// times the best, sorts by Better, keeps the first max_hypotheses with pairwise distinct
// transforms (greedy, best first), and for each calls `path_of` for its P_opt and runs the
// relative localization. `candidates` may contain locks below the final threshold; it must
// contain every lock at or above it.
MatchResult FinalizeMatch(const SegmentScan& test, const SegmentScan& ref,
                          std::vector<LockResult> candidates, const MatcherOptions& options,
                          const std::function<std::vector<SegmentPair>(const LockResult&)>& path_of,
                          const MatchStats& stats);

}  // namespace panoloc::core::matcher_internal

#endif  // PANOLOC_CORE_MATCHER_INTERNAL_H_

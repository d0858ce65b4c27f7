#include "core/segment_extractor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>
#include <vector>

#include "absl/strings/str_format.h"
#include "core/pose2.h"

namespace panoloc::core {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Per-thread working storage, reused from one extraction to the next. Allocating and freeing the
// O(N) buffers on every call makes the allocator return the memory to the system and take page
// faults again on the next scan, which costs more than the extraction itself for 2344 samples.
// `Tag` tells apart buffers of the same type that are alive at the same time.
template <typename T, int Tag>
std::vector<T>& ThreadBuffer() {
  thread_local std::vector<T> buffer;
  return buffer;
}

// A run [first, last] (inclusive) of consecutive valid points.
struct Run {
  int first;
  int last;
};

// The split stage of 4.4.1 over the valid points of one scan, in extraction order.
class Splitter {
 public:
  Splitter(std::span<const Eigen::Vector2d> points, const SegmentExtractorOptions& options)
      : points_(points),
        options_(options),
        d_par_sq_(options.d_par_m * options.d_par_m),
        step_sq_(ThreadBuffer<double, 0>()),
        stack_(ThreadBuffer<Run, 0>()) {
    step_sq_.assign(points.size(), 0.0);
    for (size_t u = 0; u + 1 < points.size(); ++u) {
      step_sq_[u] = (points[u + 1] - points[u]).squaredNorm();
    }
  }

  // Splits [first, last] (figure 4.5) and appends the unsplittable runs in order. The recursion
  // of the thesis is run on an explicit stack, left part first, so that no input can exhaust the
  // call stack.
  void Split(int first, int last, std::vector<Run>& runs) {
    stack_.clear();
    stack_.push_back({first, last});
    while (!stack_.empty()) {
      const Run run = stack_.back();
      stack_.pop_back();
      if (run.last - run.first < 2) {
        runs.push_back(run);
        continue;
      }
      const int split_after = FindSplit(run.first, run.last);
      if (split_after < 0) {
        runs.push_back(run);
        continue;
      }
      stack_.push_back({split_after + 1, run.last});
      stack_.push_back({run.first, split_after});
    }
  }

 private:
  // Returns u such that the run is split between u and u + 1, or -1 when it is one line. The
  // first consecutive pair whose distance parallel to the chord exceeds d_par splits there
  // (figure 4.7); otherwise the point farthest from the chord, when farther than d_perp, ends the
  // first line.
  int FindSplit(int first, int last) const {
    const Eigen::Vector2d& a = points_[first];
    Eigen::Vector2d dir = points_[last] - a;
    const double len = dir.norm();
    dir = len > 1e-12 ? Eigen::Vector2d(dir / len) : Eigen::Vector2d::UnitX();
    const Eigen::Vector2d normal(-dir.y(), dir.x());
    int split_perp = -1;
    double max_perp = options_.d_perp_m;
    for (int u = first; u < last; ++u) {
      // Only a step longer than d_par can have a component along the chord longer than d_par.
      if (step_sq_[u] > d_par_sq_ &&
          std::abs(dir.dot(points_[u + 1] - points_[u])) > options_.d_par_m) {
        return u;
      }
      if (u > first) {
        const double d = std::abs(normal.dot(points_[u] - a));
        if (d > max_perp) {
          max_perp = d;
          split_perp = u;
        }
      }
    }
    return split_perp;
  }

  std::span<const Eigen::Vector2d> points_;
  const SegmentExtractorOptions& options_;
  double d_par_sq_;
  std::vector<double>& step_sq_;  // squared distance from point u to point u + 1
  std::vector<Run>& stack_;
};

// Fits the TLS line to `count` points starting at `first` (indices modulo n).
LineSegment FitRun(std::span<const Eigen::Vector2d> points, int first, int count,
                   std::vector<Eigen::Vector2d>& scratch) {
  const int n = static_cast<int>(points.size());
  scratch.clear();
  for (int k = 0; k < count; ++k) scratch.push_back(points[(first + k) % n]);
  return FitLineSegment(scratch);
}

// Prefix sums of the point coordinates and their products, so that the TLS line of any run of
// consecutive points (4.6 to 4.11) costs O(1) in the merge and refinement stages.
class PointMoments {
 public:
  // The TLS line of a run: unit normal, unit direction and distance from the origin.
  struct Line {
    Eigen::Vector2d normal;
    Eigen::Vector2d direction;
    double a;
    double Distance(const Eigen::Vector2d& p) const { return normal.dot(p) - a; }
  };

  explicit PointMoments(std::span<const Eigen::Vector2d> points)
      : sums_(ThreadBuffer<Sums, 0>()) {
    sums_.assign(points.size() + 1, Sums{});
    for (size_t u = 0; u < points.size(); ++u) {
      const Eigen::Vector2d& p = points[u];
      sums_[u + 1] = sums_[u] + Sums{p.x(), p.y(), p.x() * p.x(), p.x() * p.y(), p.y() * p.y()};
    }
  }

  // `count` >= 2 points starting at `first`, indices modulo the number of points.
  Line Fit(int first, int count) const {
    const int n = static_cast<int>(sums_.size()) - 1;
    Sums t;
    if (first + count <= n) {
      t = sums_[first + count] - sums_[first];
    } else {
      t = (sums_[n] - sums_[first]) + sums_[first + count - n];
    }
    const double m = count;
    const double mx = t.x / m;
    const double my = t.y / m;
    const double sxx = t.xx - m * mx * mx;
    const double sxy = t.xy - m * mx * my;
    const double syy = t.yy - m * my * my;
    // Direction of the principal axis v1; v2 is perpendicular to it (4.10).
    const double theta = 0.5 * std::atan2(2.0 * sxy, sxx - syy);
    Line line;
    line.direction = Eigen::Vector2d(std::cos(theta), std::sin(theta));
    line.normal = Eigen::Vector2d(-line.direction.y(), line.direction.x());
    line.a = line.normal.x() * mx + line.normal.y() * my;
    return line;
  }

 private:
  struct Sums {
    double x = 0.0, y = 0.0, xx = 0.0, xy = 0.0, yy = 0.0;
    Sums operator+(const Sums& o) const { return {x + o.x, y + o.y, xx + o.xx, xy + o.xy, yy + o.yy}; }
    Sums operator-(const Sums& o) const { return {x - o.x, y - o.y, xx - o.xx, xy - o.xy, yy - o.yy}; }
  };
  std::vector<Sums>& sums_;
};

// The merge test of split-and-merge: true when the `count` points starting at `first` (indices
// modulo n) lie within d_perp of their own TLS line and have no gap along it above d_par.
bool FitsOneLine(std::span<const Eigen::Vector2d> points, const PointMoments& moments, int first,
                 int count, const SegmentExtractorOptions& options) {
  const int n = static_cast<int>(points.size());
  const PointMoments::Line line = moments.Fit(first, count);
  for (int k = 0; k < count; ++k) {
    const Eigen::Vector2d& p = points[(first + k) % n];
    if (std::abs(line.Distance(p)) > options.d_perp_m) return false;
    if (k + 1 < count &&
        std::abs(line.direction.dot(points[(first + k + 1) % n] - p)) > options.d_par_m) {
      return false;
    }
  }
  return true;
}

// Fits a segment to `count` points starting at `first` (indices modulo n) and records the scan
// sample indices of its ends.
LineSegment MakeSegment(std::span<const Eigen::Vector2d> points, std::span<const int> sample_index,
                        int first, int count, std::vector<Eigen::Vector2d>& scratch) {
  const int n = static_cast<int>(points.size());
  LineSegment seg = FitRun(points, first, count, scratch);  // (4.4) to (4.11)
  seg.first_index = sample_index[first % n];
  seg.last_index = sample_index[(first + count - 1) % n];
  return seg;
}

void Rotate(std::vector<Eigen::Vector2d>& points, std::vector<int>& sample_index, int offset) {
  std::rotate(points.begin(), points.begin() + offset, points.end());
  std::rotate(sample_index.begin(), sample_index.begin() + offset, sample_index.end());
}

// A point near a corner can lie within d_perp of both walls, and the split may give it to the
// wrong one. Between two touching runs, hand boundary points over to the other run while they
// are closer to its line than to their own.
void RefineBoundaries(std::span<const Eigen::Vector2d> points, const PointMoments& moments,
                      bool cyclic, std::vector<std::pair<int, int>>& runs) {
  constexpr int kMaxMoves = 8;
  const int n = static_cast<int>(points.size());
  const size_t pairs = cyclic && runs.size() > 2 ? runs.size() : runs.size() - 1;
  for (size_t i = 0; i < pairs && runs.size() >= 2; ++i) {
    auto& a = runs[i];
    auto& b = runs[(i + 1) % runs.size()];
    if ((a.first + a.second) % n != b.first % n || a.second < 3 || b.second < 3) continue;
    const PointMoments::Line line_a = moments.Fit(a.first, a.second);
    const PointMoments::Line line_b = moments.Fit(b.first, b.second);
    for (int moves = 0; moves < kMaxMoves && a.second > 2; ++moves) {
      const Eigen::Vector2d& p = points[(a.first + a.second - 1) % n];
      if (std::abs(line_b.Distance(p)) >= std::abs(line_a.Distance(p))) break;
      --a.second;
      b.first = (b.first + n - 1) % n;
      ++b.second;
    }
    for (int moves = 0; moves < kMaxMoves && b.second > 2; ++moves) {
      const Eigen::Vector2d& p = points[b.first % n];
      if (std::abs(line_a.Distance(p)) >= std::abs(line_b.Distance(p))) break;
      ++a.second;
      b.first = (b.first + 1) % n;
      --b.second;
    }
  }
}

// The point of a cyclic sequence that lies deepest inside a straight stretch: the one closest to
// the chord between its neighbours min_points before and after it, relative to the chord length.
int StraightestPoint(std::span<const Eigen::Vector2d> points, const SegmentExtractorOptions& options) {
  const int n = static_cast<int>(points.size());
  const int k = std::max(1, std::min(options.min_points, (n - 1) / 2));
  int best = 0;
  double best_score = std::numeric_limits<double>::infinity();
  for (int u = 0; u < n; ++u) {
    const Eigen::Vector2d& before = points[(u - k + n) % n];
    const Eigen::Vector2d& after = points[(u + k) % n];
    const Eigen::Vector2d chord = after - before;
    const double len = chord.norm();
    if (len < 1e-9) continue;
    const Eigen::Vector2d d = points[u] - before;
    const double score = std::abs(chord.x() * d.y() - chord.y() * d.x()) / (len * len);
    if (score < best_score) {
      best_score = score;
      best = u;
    }
  }
  return best;
}

// The split stage per group followed by the merge stage; returns the runs as (first, count).
std::vector<std::pair<int, int>> SplitAndMerge(std::span<const Eigen::Vector2d> valid,
                                               const PointMoments& moments,
                                               const SegmentExtractorOptions& options,
                                               bool cyclic) {
  const int n = static_cast<int>(valid.size());
  // Split per group; the last run of a group is not established but re-split together with the
  // next group (figure 4.6), so a wall is never cut at a group boundary.
  Splitter splitter(valid, options);
  std::vector<Run> established;
  std::vector<Run> runs;
  const int groups = std::min(options.num_groups, n);
  int first = 0;
  for (int g = 0; g < groups; ++g) {
    const int group_last = static_cast<int>((static_cast<int64_t>(n) * (g + 1)) / groups) - 1;
    if (group_last < first) continue;
    runs.clear();
    splitter.Split(first, group_last, runs);
    const bool last_group = g + 1 == groups;
    const size_t keep = last_group ? runs.size() : runs.size() - 1;
    established.insert(established.end(), runs.begin(), runs.begin() + keep);
    if (!last_group) first = runs.back().first;
  }

  // Merge stage: neighbouring runs that together still form one line are joined, so that a
  // split point chosen by noise, or the seam of a panoramic scan, does not cut a wall in two.
  std::vector<std::pair<int, int>> kept;  // (first, count) in rotated indices
  for (const Run& run : established) kept.emplace_back(run.first, run.last - run.first + 1);
  bool merged = true;
  while (merged) {
    merged = false;
    for (size_t i = 0; i + 1 < kept.size(); ++i) {
      const int count = kept[i].second + kept[i + 1].second;
      if (kept[i].first + kept[i].second == kept[i + 1].first &&
          FitsOneLine(valid, moments, kept[i].first, count, options)) {
        kept[i].second = count;
        kept.erase(kept.begin() + static_cast<std::ptrdiff_t>(i) + 1);
        merged = true;
      }
    }
  }
  if (cyclic && kept.size() >= 2 && kept.front().first == 0 &&
      kept.back().first + kept.back().second == n &&
      FitsOneLine(valid, moments, kept.back().first, kept.back().second + kept.front().second,
                  options)) {
    kept.back().second += kept.front().second;
    kept.erase(kept.begin());
  }
  return kept;
}

// Corners between successive segments (4.12), with the intersection of (4.13).
std::vector<Corner> ExtractCorners(const std::vector<LineSegment>& segments, bool cyclic,
                                   const SegmentExtractorOptions& options) {
  std::vector<Corner> corners;
  const int n = static_cast<int>(segments.size());
  const int pairs = cyclic ? (n >= 2 ? n : 0) : std::max(0, n - 1);
  for (int i = 0; i < pairs; ++i) {
    const LineSegment& s0 = segments[i];
    const LineSegment& s1 = segments[(i + 1) % n];
    const double d_alpha = NormalizeAngle(s1.alpha_rad - s0.alpha_rad);
    const double abs_d = std::abs(d_alpha);
    // Directions differ by more than the threshold, counting anti-parallel lines as parallel.
    if (abs_d <= options.corner_min_angle_rad ||
        abs_d >= std::numbers::pi - options.corner_min_angle_rad) {
      continue;
    }
    // Intersection of cos(alpha) x + sin(alpha) y = a for both lines (Cramer's rule). Its range
    // and angle are those of (4.13); solving the 2x2 system avoids the quadrant ambiguity of the
    // arctan there.
    const double det = std::sin(s1.alpha_rad - s0.alpha_rad);
    const double x = (s0.a_m * std::sin(s1.alpha_rad) - s1.a_m * std::sin(s0.alpha_rad)) / det;
    const double y = (s1.a_m * std::cos(s0.alpha_rad) - s0.a_m * std::cos(s1.alpha_rad)) / det;
    const Eigen::Vector2d p(x, y);
    if ((p - s0.end_point).norm() > options.corner_max_gap_m ||
        (p - s1.start_point).norm() > options.corner_max_gap_m) {
      continue;
    }
    Corner c;
    c.first_segment = i;
    c.second_segment = (i + 1) % n;
    c.alpha_first_rad = s0.alpha_rad;
    c.alpha_second_rad = s1.alpha_rad;
    c.point = p;
    c.r_m = p.norm();
    c.rho_rad = std::atan2(y, x);
    corners.push_back(c);
  }
  return corners;
}

}  // namespace

absl::Status Validate(const SegmentExtractorOptions& options) {
  if (!(options.d_perp_m > 0.0) || !std::isfinite(options.d_perp_m)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SegmentExtractorOptions.d_perp_m must be > 0, got %g", options.d_perp_m));
  }
  if (!(options.d_par_m > 0.0) || !std::isfinite(options.d_par_m)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SegmentExtractorOptions.d_par_m must be > 0, got %g", options.d_par_m));
  }
  if (options.min_points < 2) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SegmentExtractorOptions.min_points must be >= 2, got %d", options.min_points));
  }
  if (options.num_groups < 1 || options.num_groups > 10) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SegmentExtractorOptions.num_groups must be in [1, 10], got %d", options.num_groups));
  }
  if (!(options.corner_min_angle_rad > 0.0) ||
      !(options.corner_min_angle_rad <= std::numbers::pi / 2.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SegmentExtractorOptions.corner_min_angle_rad must be in (0, pi/2], got %g",
                        options.corner_min_angle_rad));
  }
  if (!(options.corner_max_gap_m > 0.0) || !std::isfinite(options.corner_max_gap_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SegmentExtractorOptions.corner_max_gap_m must be > 0, got %g", options.corner_max_gap_m));
  }
  return absl::OkStatus();
}

absl::StatusOr<SegmentScan> ExtractSegments(const Scan& scan,
                                            const SegmentExtractorOptions& options) {
  if (absl::Status status = Validate(options); !status.ok()) return status;
  SegmentScan result;
  result.cyclic = scan.IsPanoramic();
  result.sensor = scan.sensor();
  result.stamp_s = scan.stamp_s();
  result.points = MakeScanPoints(scan);

  std::vector<int>& sample_index = ThreadBuffer<int, 0>();
  std::vector<Eigen::Vector2d>& valid = ThreadBuffer<Eigen::Vector2d, 0>();
  scan.ValidPoints(valid, &sample_index);
  const int n = static_cast<int>(valid.size());
  if (n < options.min_points) return result;

  // A panoramic scan has no natural start. Start after the widest gap between cyclically
  // consecutive points, where a wall is least likely to continue. When even that gap is small (a
  // closed room) a start next to a corner would leave a fragment there, so start instead in the
  // straightest stretch of wall, which the seam merge below rejoins.
  if (result.cyclic) {
    double widest = -1.0;
    int offset = 0;
    for (int u = 0; u < n; ++u) {
      const double gap = (valid[(u + 1) % n] - valid[u]).squaredNorm();
      if (gap > widest) {
        widest = gap;
        offset = (u + 1) % n;
      }
    }
    if (widest <= options.d_par_m * options.d_par_m) offset = StraightestPoint(valid, options);
    Rotate(valid, sample_index, offset);
  }
  std::vector<Eigen::Vector2d>& scratch = ThreadBuffer<Eigen::Vector2d, 1>();
  const PointMoments moments(valid);
  std::vector<std::pair<int, int>> kept = SplitAndMerge(valid, moments, options, result.cyclic);
  if (!kept.empty()) RefineBoundaries(valid, moments, result.cyclic, kept);
  std::erase_if(kept, [&](const std::pair<int, int>& run) {
    return run.second < options.min_points;  // clutter
  });

  result.segments.reserve(kept.size());
  const double angle0 = scan.angle_rad(0);
  for (const auto& [seg_first, count] : kept) {
    LineSegment seg = MakeSegment(valid, sample_index, seg_first, count, scratch);
    // Express rho_s in [angle0, angle0 + 2 pi) so that the order of (4.2) follows the scan.
    double rho_s = angle0 + std::fmod(seg.rho_s_rad - angle0 + 4.0 * kTwoPi, kTwoPi);
    if (rho_s >= angle0 + kTwoPi) rho_s -= kTwoPi;
    seg.rho_e_rad = rho_s + (seg.rho_e_rad - seg.rho_s_rad);
    seg.rho_s_rad = rho_s;
    result.segments.push_back(seg);
  }
  std::stable_sort(result.segments.begin(), result.segments.end(),
                   [](const LineSegment& a, const LineSegment& b) {
                     return a.rho_s_rad < b.rho_s_rad;
                   });
  result.corners = ExtractCorners(result.segments, result.cyclic, options);
  return result;
}

}  // namespace panoloc::core

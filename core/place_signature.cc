#include "core/place_signature.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <span>

#include "absl/base/internal/raw_logging.h"
#include "absl/strings/str_format.h"

namespace panoloc::core {
namespace {

constexpr double kPi = std::numbers::pi;

// Adds `weight` at the continuous bin coordinate `x` (bin k covers [k, k + 1), its centre at
// k + 0.5), split linearly between the two nearest bin centres, so that a value moving by noise
// across a bin border moves its weight gradually instead of jumping to the next bin. Values
// outside the range are clamped into the first or last bin.
void AddSoft(std::span<double> histogram, double x, double weight) {
  const int n = static_cast<int>(histogram.size());
  const double c = std::clamp(x - 0.5, 0.0, static_cast<double>(n - 1));
  const int lo = std::min(static_cast<int>(c), n - 1);
  const double f = c - lo;
  histogram[lo] += (1.0 - f) * weight;
  if (lo + 1 < n) histogram[lo + 1] += f * weight;
}

void Normalize(std::vector<double>& histogram) {
  double sum = 0.0;
  for (double v : histogram) sum += v;
  if (!(sum > 0.0) || !std::isfinite(sum)) {
    std::fill(histogram.begin(), histogram.end(), 0.0);
    return;
  }
  for (double& v : histogram) v /= sum;
}

double Intersection(const std::vector<double>& a, const std::vector<double>& b) {
  ABSL_RAW_CHECK(a.size() == b.size(), "signatures of different options");
  double s = 0.0;
  for (size_t k = 0; k < a.size(); ++k) s += std::min(a[k], b[k]);
  return s;
}

}  // namespace

absl::Status Validate(const PlaceSignatureOptions& o) {
  if (!(o.min_segment_length_m >= 0.0) || !std::isfinite(o.min_segment_length_m)) {
    return absl::InvalidArgumentError("min_segment_length_m must be finite and >= 0");
  }
  if (!(o.parallel_tolerance_rad > 0.0 && o.parallel_tolerance_rad < kPi / 4.0)) {
    return absl::InvalidArgumentError("parallel_tolerance_rad must be in (0, pi/4)");
  }
  if (!(o.min_separation_m >= 0.0) || !std::isfinite(o.min_separation_m)) {
    return absl::InvalidArgumentError("min_separation_m must be finite and >= 0");
  }
  if (!(o.separation_bin_m > 0.0) || !std::isfinite(o.separation_bin_m)) {
    return absl::InvalidArgumentError("separation_bin_m must be finite and > 0");
  }
  if (!(o.length_bin_factor > 1.0) || !std::isfinite(o.length_bin_factor)) {
    return absl::InvalidArgumentError("length_bin_factor must be finite and > 1");
  }
  if (o.num_separation_bins < 1 || o.num_angle_bins < 1 || o.num_length_bins < 1) {
    return absl::InvalidArgumentError("the numbers of bins must be >= 1");
  }
  const double weights[] = {o.separation_weight, o.angle_weight, o.length_weight};
  for (double w : weights) {
    if (!(w >= 0.0) || !std::isfinite(w)) {
      return absl::InvalidArgumentError("the histogram weights must be finite and >= 0");
    }
  }
  if (!(o.separation_weight + o.angle_weight + o.length_weight > 0.0)) {
    return absl::InvalidArgumentError("at least one histogram weight must be > 0");
  }
  return absl::OkStatus();
}

std::string PlaceSignature::DebugString() const {
  return absl::StrFormat("PlaceSignature{%d segments, %zu/%zu/%zu bins}", num_segments,
                         separation.size(), angle.size(), length.size());
}

PlaceSignature ComputePlaceSignature(const SegmentScan& scan,
                                     const PlaceSignatureOptions& options) {
  ABSL_RAW_CHECK(Validate(options).ok(), "invalid PlaceSignatureOptions");
  PlaceSignature s;
  s.separation.assign(2 * static_cast<size_t>(options.num_separation_bins), 0.0);
  s.angle.assign(options.num_angle_bins, 0.0);
  s.length.assign(options.num_length_bins, 0.0);

  // The usable segments: long enough and numerically sound (extraction never yields NaN, but
  // the signature must stay total for hand-made scans).
  struct Usable {
    double length_m;
    Eigen::Vector2d normal;
    Eigen::Vector2d mean;
  };
  std::vector<Usable> segments;
  segments.reserve(scan.segments.size());
  for (const LineSegment& l : scan.segments) {
    const double length = l.length_m();
    if (!std::isfinite(length) || length < options.min_segment_length_m || length <= 0.0) continue;
    if (!std::isfinite(l.alpha_rad) || !l.mean.allFinite()) continue;
    segments.push_back(
        {length, Eigen::Vector2d(std::cos(l.alpha_rad), std::sin(l.alpha_rad)), l.mean});
  }
  s.num_segments = static_cast<int>(segments.size());

  const double min_length = std::max(options.min_segment_length_m, 1e-3);
  const double log_factor = std::log(options.length_bin_factor);
  const double angle_bin_rad = (kPi / 2.0) / options.num_angle_bins;
  for (size_t i = 0; i < segments.size(); ++i) {
    const Usable& a = segments[i];
    AddSoft(s.length, std::log(a.length_m / min_length) / log_factor, a.length_m);
    for (size_t j = i + 1; j < segments.size(); ++j) {
      const Usable& b = segments[j];
      // The shorter segment bounds how much of the pair is seen from any viewpoint.
      const double weight = std::min(a.length_m, b.length_m);
      // Angle between the normals in [0, pi]; between the (undirected) lines in [0, pi/2].
      const double normal_angle = std::acos(std::clamp(a.normal.dot(b.normal), -1.0, 1.0));
      const double line_angle = std::min(normal_angle, kPi - normal_angle);
      AddSoft(s.angle, line_angle / angle_bin_rad, weight);
      if (line_angle > options.parallel_tolerance_rad) continue;
      // Distance between the two lines: b's mean projected on the normal of a, and the other
      // way round, averaged so that the measure is symmetric in a and b.
      const double separation =
          0.5 * (std::abs(a.normal.dot(b.mean - a.mean)) + std::abs(b.normal.dot(a.mean - b.mean)));
      if (!std::isfinite(separation) || separation < options.min_separation_m) continue;
      // Normals point away from the sensor: opposite normals are walls on opposite sides.
      const bool facing = normal_angle > kPi / 2.0;
      const std::span<double> half(s.separation.data() + (facing ? 0 : options.num_separation_bins),
                                   options.num_separation_bins);
      AddSoft(half, separation / options.separation_bin_m, weight);
    }
  }
  Normalize(s.separation);
  Normalize(s.angle);
  Normalize(s.length);
  return s;
}

double PlaceSignatureScore(const PlaceSignature& a, const PlaceSignature& b,
                           const PlaceSignatureOptions& options) {
  const double total = options.separation_weight + options.angle_weight + options.length_weight;
  if (!(total > 0.0)) return 0.0;
  const double score = options.separation_weight * Intersection(a.separation, b.separation) +
                       options.angle_weight * Intersection(a.angle, b.angle) +
                       options.length_weight * Intersection(a.length, b.length);
  const double normalised = score / total;

  return std::isfinite(normalised) ? std::clamp(normalised, 0.0, 1.0) : 0.0;
}

}  // namespace panoloc::core

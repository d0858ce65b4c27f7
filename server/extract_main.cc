// panoloc-extract: reads a CARMEN laser log and prints the line segments (4.4.1) and corners
// (4.4.2) extracted from its scans, for inspecting logs.
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_format.h"
#include "core/filters.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"

ABSL_FLAG(std::string, log, "tests/data/intel-excerpt.log.gz",
          "CARMEN log to read (plain or gzip-compressed)");
ABSL_FLAG(int, scan, 0, "index of the first laser scan to print, in file order");
ABSL_FLAG(int, count, 1, "number of scans to print");
ABSL_FLAG(int, median_window, 0, "median filter window W (4.3.1) applied first; 0 = off");
ABSL_FLAG(double, d_perp, 0.05, "d_perp threshold of the split stage, metres");
ABSL_FLAG(double, d_par, 0.25, "d_par threshold of the split stage, metres");
ABSL_FLAG(int, min_points, 6, "minimum number of points per segment");
ABSL_FLAG(bool, summary, false, "print one line per scan instead of every segment");

namespace {

double Deg(double rad) { return rad * 180.0 / std::numbers::pi; }

int Run() {
  const std::string path = absl::GetFlag(FLAGS_log);
  absl::StatusOr<panoloc::hw::CarmenLog> log = panoloc::hw::ReadCarmenLog(path);
  if (!log.ok()) {
    std::fprintf(stderr, "panoloc-extract: %s\n", std::string(log.status().message()).c_str());
    return 1;
  }
  const std::vector<const panoloc::hw::LaserRecord*> lasers =
      log->RecordsOf<panoloc::hw::LaserRecord>();
  const int first = absl::GetFlag(FLAGS_scan);
  const int count = absl::GetFlag(FLAGS_count);
  if (first < 0 || first >= static_cast<int>(lasers.size()) || count < 1) {
    std::fprintf(stderr, "panoloc-extract: --scan must be in [0, %zu) and --count >= 1\n",
                 lasers.size());
    return 1;
  }
  panoloc::core::SegmentExtractorOptions options;
  options.d_perp_m = absl::GetFlag(FLAGS_d_perp);
  options.d_par_m = absl::GetFlag(FLAGS_d_par);
  options.min_points = absl::GetFlag(FLAGS_min_points);
  std::printf("# %s: %zu laser scans\n", path.c_str(), lasers.size());
  const int last = std::min<int>(first + count, static_cast<int>(lasers.size()));
  for (int k = first; k < last; ++k) {
    panoloc::core::Scan scan = lasers[k]->scan;
    if (const int w = absl::GetFlag(FLAGS_median_window); w > 0) {
      absl::StatusOr<panoloc::core::Scan> filtered =
          panoloc::core::MedianFilter(scan, panoloc::core::MedianFilterOptions{.window = w});
      if (!filtered.ok()) {
        std::fprintf(stderr, "panoloc-extract: %s\n",
                     std::string(filtered.status().message()).c_str());
        return 1;
      }
      scan = *std::move(filtered);
    }
    absl::StatusOr<panoloc::core::SegmentScan> segments =
        panoloc::core::ExtractSegments(scan, options);
    if (!segments.ok()) {
      std::fprintf(stderr, "panoloc-extract: %s\n",
                   std::string(segments.status().message()).c_str());
      return 1;
    }
    const panoloc::core::Pose2& pose = lasers[k]->laser_pose;
    std::printf("scan %d stamp=%.3f samples=%d valid=%d pose=(%.3f, %.3f, %.2f deg) "
                "segments=%d corners=%zu\n",
                k, lasers[k]->timestamp_s, scan.size(), scan.num_valid(), pose.x(), pose.y(),
                Deg(pose.phi()), segments->size(), segments->corners.size());
    if (absl::GetFlag(FLAGS_summary)) continue;
    std::printf("  %3s %9s %9s %9s %9s %5s %8s %10s\n", "i", "a[m]", "alpha[d]", "rho_s[d]",
                "rho_e[d]", "M", "len[m]", "sigma[mm]");
    for (int i = 0; i < segments->size(); ++i) {
      const panoloc::core::LineSegment& s = segments->segments[i];
      std::printf("  %3d %9.4f %9.3f %9.3f %9.3f %5d %8.3f %10.2f\n", i, s.a_m, Deg(s.alpha_rad),
                  Deg(s.rho_s_rad), Deg(s.rho_e_rad), s.num_points, s.length_m(),
                  1000.0 * std::sqrt(s.lambda2));
    }
    for (const panoloc::core::Corner& c : segments->corners) {
      std::printf("  corner segments=(%d, %d) r=%.4f m rho=%.3f deg at (%.4f, %.4f)\n",
                  c.first_segment, c.second_segment, c.r_m, Deg(c.rho_rad), c.point.x(),
                  c.point.y());
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Prints the line segments and corners extracted from the scans of a CARMEN log.\n"
      "  panoloc-extract --log=FILE [--scan=N] [--count=K] [--summary]");
  absl::ParseCommandLine(argc, argv);
  return Run();
}

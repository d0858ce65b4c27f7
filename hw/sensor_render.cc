#include "hw/sensor_render.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace panoloc::hw {
namespace {

// Smallest range jump within one beam's footprint that can mix, metres (as the PLRF's 3.2.6).
constexpr double kMixedPixelMinJumpM = 0.05;

}  // namespace

absl::StatusOr<core::Scan> RenderSensorScan(const SensorModel& model, const PolygonWorld& world,
                                            const Drive& drive, double t0_s, double max_range_m,
                                            bool laser_on, bool motion_distortion,
                                            std::mt19937_64& rng,
                                            std::vector<SampleOutcome>* outcomes) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  const int n = model.num_samples;
  const double step = model.angular_resolution_rad;
  const double sweep_s = model.sweep_fraction / model.scan_rate_hz;
  const core::Pose2 start_pose = drive.StateAt(t0_s).true_pose;
  std::vector<double> ranges(n, max_range_m);
  std::vector<uint8_t> amplitudes(n, 0);
  outcomes->assign(n, SampleOutcome::kNoTarget);
  for (int u = 0; u < n; ++u) {
    if (!laser_on) {
      (*outcomes)[u] = SampleOutcome::kLaserOff;
      continue;
    }
    const core::Pose2 pose =
        motion_distortion ? drive.StateAt(t0_s + sweep_s * u / n).true_pose : start_pose;
    const double angle = pose.phi() + model.BeamAngle(u);
    const Eigen::Vector2d origin = pose.translation();
    const RayHit hit = world.Intersect(origin, {std::cos(angle), std::sin(angle)}, max_range_m);
    if (!hit.hit()) continue;
    const Surface& surface = world.walls()[hit.wall].surface;
    // A mirror-like surface returns its diffuse part, except straight back along its normal.
    const double reflectivity = surface.kind == SurfaceKind::kSpecular && hit.cos_incidence > 0.9986
                                    ? 1.0
                                    : surface.reflectivity;
    if (hit.range_m > model.Reach(reflectivity, hit.cos_incidence)) {
      (*outcomes)[u] = SampleOutcome::kTooWeak;
      continue;
    }
    double range = hit.range_m;
    SampleOutcome outcome = SampleOutcome::kReturn;
    if (model.mixed_pixel_probability > 0.0) {
      const double a0 = angle - 0.5 * step;
      const double a1 = angle + 0.5 * step;
      const RayHit h0 = world.Intersect(origin, {std::cos(a0), std::sin(a0)}, max_range_m);
      const RayHit h1 = world.Intersect(origin, {std::cos(a1), std::sin(a1)}, max_range_m);
      if (h0.hit() && h1.hit() && std::abs(h0.range_m - h1.range_m) > kMixedPixelMinJumpM &&
          uniform(rng) < model.mixed_pixel_probability) {
        const double w = uniform(rng);
        range = w * h0.range_m + (1.0 - w) * h1.range_m;
        outcome = SampleOutcome::kMixed;
      }
    }
    if (model.dropout_probability > 0.0 && uniform(rng) < model.dropout_probability) {
      (*outcomes)[u] = SampleOutcome::kDropout;
      continue;
    }
    double measured = range + model.RangeSigma(range) * normal(rng);
    if (model.range_resolution_m > 0.0) {
      // Divide by the reciprocal so that the steps print short (4.77, not 4.7700000000000005).
      measured = std::round(measured / model.range_resolution_m) / (1.0 / model.range_resolution_m);
    }
    if (!(measured > model.min_range_m) || measured >= max_range_m) {
      (*outcomes)[u] =
          hit.range_m <= model.min_range_m ? SampleOutcome::kTooWeak : SampleOutcome::kNoTarget;
      continue;
    }
    ranges[u] = measured;
    amplitudes[u] = static_cast<uint8_t>(std::clamp(
        std::lround(255.0 * std::clamp(reflectivity * hit.cos_incidence, 0.0, 1.0)), 1L, 255L));
    (*outcomes)[u] = outcome;
  }
  core::SensorInfo sensor = model.sensor_info();
  sensor.max_range_m = max_range_m;
  return core::Scan::CreateUniform(sensor, std::move(ranges), model.start_angle_rad, step,
                                   std::move(amplitudes), t0_s);
}

}  // namespace panoloc::hw

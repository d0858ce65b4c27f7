#ifndef PANOLOC_HW_SENSOR_RENDER_H_
#define PANOLOC_HW_SENSOR_RENDER_H_

#include <random>
#include <vector>

#include "absl/status/statusor.h"
#include "core/scan.h"
#include "hw/platform.h"
#include "hw/polygon_world.h"
#include "hw/sensor_models.h"
#include "hw/sim_scanner.h"

// The line-scanner model of sensor_models.h (every model but the PLRF), used by SimScanner.

namespace panoloc::hw {

// One scan of `model` (is_plrf false) taken from the true platform pose of `drive`, starting at
// t0_s. Beam u is cast at the model's angle u from the pose at t0_s + u / num_samples *
// sweep_fraction / scan_rate_hz (at t0_s for all beams without motion_distortion); glass is
// invisible. A hit farther than model.Reach(reflectivity, cos incidence) or than max_range_m is
// no return; a beam whose footprint (one angular step) straddles a jump of more than 5 cm reads a
// mixed range with mixed_pixel_probability; a return drops out with dropout_probability; the rest
// read range + N(0, RangeSigma(range)) quantized to range_resolution_m. No-return samples are
// stored at max_range_m with amplitude 0 (invalid in the scan), returns with the remission
// max(1, round(255 * reflectivity * cos incidence)). The scan's SensorInfo is the model's with
// max_range_m. `outcomes` receives one SampleOutcome per beam. All draws come from `rng`.
absl::StatusOr<core::Scan> RenderSensorScan(const SensorModel& model, const PolygonWorld& world,
                                            const Drive& drive, double t0_s, double max_range_m,
                                            bool laser_on, bool motion_distortion,
                                            std::mt19937_64& rng,
                                            std::vector<SampleOutcome>* outcomes);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SENSOR_RENDER_H_

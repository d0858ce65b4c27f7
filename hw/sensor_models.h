#ifndef PANOLOC_HW_SENSOR_MODELS_H_
#define PANOLOC_HW_SENSOR_MODELS_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/scan.h"

// Named models of the laser scanners the simulator can render: the panoramic PLRF of chapter 3
// (rendered by the full model of plrf_model.h) and common commercial 2D scanners (SICK LMS,
// Hokuyo, RPLIDAR), rendered by a simpler line-scanner model (sim_scanner.h): equally spaced beams
// over the field of view, Gaussian range noise sigma(r) = hypot(range_sigma_m,
// range_sigma_fraction * r), quantized to range_resolution_m, a reach that falls with surface
// reflectivity, mixed pixels at range jumps and random dropouts.

namespace panoloc::hw {

// The name of the default model, the PLRF of chapter 3.
inline constexpr char kPlrfSensorName[] = "plrf";

// One scanner model. The in-class defaults describe the PLRF at the PlrfOptions defaults (50000
// samples/s at 1280 rpm, 15 m); for the PLRF only name, description and is_plrf matter to the
// simulator, which then renders from PlrfOptions (the rest describes it).
struct SensorModel {
  // Registry name, e.g. "sick-lms-1deg"; one token.
  std::string name = kPlrfSensorName;
  // One line: the device and the sources of its figures.
  std::string description = "panoramic laser range finder of chapter 3 (AccuRange 4000-LV)";
  // Rendered by the PLRF model of chapter 3 (PlrfOptions) instead of the fields below.
  bool is_plrf = true;

  // Angular width covered by the beams, radians, in (0, 2 pi]. A full turn (2 pi) has num_samples
  // beams angular_resolution_rad = 2 pi / num_samples apart; otherwise the first and the last beam
  // lie field_of_view_rad apart: num_samples = fov / resolution + 1 (181 for 180 deg at 1 deg).
  double field_of_view_rad = 6.283185307179586;
  // Angle between consecutive beams, radians, > 0. PLRF: 2 pi / 2343.75.
  double angular_resolution_rad = 6.283185307179586 / 2343.75;
  // Beams per scan, in [2, core::kMaxScanSamples]. PLRF: 2343 or 2344 per revolution.
  int num_samples = 2344;
  // Sensor-frame angle of the first beam, radians (counter-clockwise from x forward).
  double start_angle_rad = -3.141592653589793;
  // Readings at or below this range are invalid, metres, >= 0.
  double min_range_m = 0.0;
  // Largest range the device reports, metres, > min_range_m; farther targets give no return.
  double max_range_m = 15.0;
  // Reach on a target of reference_reflectivity at normal incidence, metres, > 0 (the datasheet's
  // "range at 10 % reflectivity"). A surface of reflectivity rho at incidence angle i is seen up
  // to reference_range_m * sqrt(rho cos(i) / reference_reflectivity), at most max_range_m.
  double reference_range_m = 15.0;
  // Reflectivity of the datasheet's reference target, in (0, 1].
  double reference_reflectivity = 0.85;
  // Constant part of the range noise standard deviation, metres, >= 0.
  double range_sigma_m = 1.27e-3;
  // Part of the range noise standard deviation proportional to the range, >= 0 (0.01 = 1 %).
  double range_sigma_fraction = 0.0;
  // Quantization step of the reported range, metres, >= 0 (0 = none).
  double range_resolution_m = 0.0;
  // Scans per second, Hz, > 0. PLRF: 1280 rpm / 60.
  double scan_rate_hz = 1280.0 / 60.0;
  // Fraction of the scan period during which the beams are taken, in (0, 1]: the scan's beams are
  // cast from the platform pose at stamp + u / num_samples * sweep_fraction / scan_rate_hz (motion
  // distortion). A mirror that turns a full circle for a 180 degree window sweeps half the period.
  double sweep_fraction = 1.0;
  // Probability that a beam straddling a range jump of more than 5 cm reads a range between the
  // two surfaces (mixed pixel), in [0, 1].
  double mixed_pixel_probability = 0.5;
  // Probability that an otherwise valid return is lost, in [0, 1].
  double dropout_probability = 0.0;
  // CARMEN laser_type of the logs (carmen_log.h: kCarmenSickLms, kCarmenHokuyoUrg, ...).
  int carmen_laser_type = 3;

  // What a scan of this model says about its scanner: field of view, angular resolution and
  // range limits (at the model's max range). For the PLRF the angular resolution of a real scan
  // is 2 pi / N_nu of its revolution.
  core::SensorInfo sensor_info() const;
  // Standard deviation of the Gaussian range noise at a range, metres.
  double RangeSigma(double range_m) const;
  // Standard deviation of the reported range including the quantization (step^2 / 12), metres.
  double EffectiveRangeSigma(double range_m) const;
  // Reach on a surface of this reflectivity and cos(incidence), metres, at most max_range_m.
  double Reach(double reflectivity, double cos_incidence) const;
  // Sensor-frame angle of beam u.
  double BeamAngle(int u) const { return start_angle_rad + u * angular_resolution_rad; }
};

// Checks the ranges documented above, and that field of view, resolution and beam count agree
// (within 1e-6 rad).
absl::Status Validate(const SensorModel& model);

// The registered names, in a fixed order: "plrf", "sick-lms-1deg", "sick-lms-0.5deg",
// "hokuyo-ust", "rplidar".
std::vector<std::string> SensorModelNames();

// The model of that name; InvalidArgument naming it and listing the known ones otherwise.
absl::StatusOr<SensorModel> FindSensorModel(std::string_view name);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_SENSOR_MODELS_H_

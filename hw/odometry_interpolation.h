#ifndef PANOLOC_HW_ODOMETRY_INTERPOLATION_H_
#define PANOLOC_HW_ODOMETRY_INTERPOLATION_H_

#include <optional>
#include <span>
#include <vector>

#include "core/pose2.h"
#include "hw/carmen_log.h"

// The odometry pose at a laser scan's stamp for logs whose laser lines carry none (RAWLASER
// lines), interpolated between the ODOM lines around the stamp. Used alike by the batch upload
// of a log (server/batch_service.cc) and by ReplayScanner.

namespace panoloc::hw {

// ODOM lines further apart than this around a stamp are a gap in the odometry (a logger dropout,
// a paused robot that stopped publishing), across which nothing is interpolated, seconds. CARMEN
// logs ODOM at 10 to 50 Hz, so 0.5 s spans a few lost lines.
inline constexpr double kDefaultMaxOdometryGapS = 0.5;

// Whether `odometry` can be searched by time: every stamp finite and positive (CARMEN writes 0
// for a missing stamp) and none earlier than the one before it. Equal stamps are allowed.
bool IsTimeOrdered(std::span<const OdometryRecord> odometry);

// The odometry pose at `stamp_s`, linear between the two records around it: x and y linearly,
// the heading along the shorter arc (so 179 deg and -179 deg meet at 180 deg, not at 0). A stamp
// equal to a record's gives that record's pose. `odometry` must be in time order (IsTimeOrdered);
// nullopt rather than a made-up pose when:
//   - stamp_s is not finite or not positive (missing), or `odometry` is empty;
//   - stamp_s lies before the first or after the last record (no extrapolation);
//   - the two records around it are more than max_gap_s apart (max_gap_s > 0, else nullopt);
//   - the two records around it, or their neighbours, are not in time order or have missing
//     stamps (what unordered input looks like where it is searched; input out of order
//     elsewhere is not detected here, which is why logs go through TimeOrderedOdometry).
// A jump of the odometry between two records (wheel slip) is interpolated like any motion.
// O(log n).
std::optional<core::Pose2> InterpolateOdometry(std::span<const OdometryRecord> odometry,
                                               double stamp_s,
                                               double max_gap_s = kDefaultMaxOdometryGapS);

// Whether laser lines of `kind` log the robot's odometry pose themselves: FLASER, RLASER,
// ROBOTLASER1 and ROBOTLASER2 do (the Radish "corrected" logs too, where it is the corrected
// pose), RAWLASER1..4 do not.
bool LogsOdometry(LaserKind kind);

// The ODOM records of `log` in file order when they are IsTimeOrdered, else none: odometry whose
// stamps go backwards cannot say where the robot was at a given time.
std::vector<OdometryRecord> TimeOrderedOdometry(const CarmenLog& log);

// The odometry of one laser line: its own odometry pose when its kind logs one (LogsOdometry),
// else InterpolateOdometry(odometry, laser.timestamp_s, max_gap_s), where `odometry` is the log's
// TimeOrderedOdometry.
std::optional<core::Pose2> LaserOdometry(const LaserRecord& laser,
                                         std::span<const OdometryRecord> odometry,
                                         double max_gap_s = kDefaultMaxOdometryGapS);

}  // namespace panoloc::hw

#endif  // PANOLOC_HW_ODOMETRY_INTERPOLATION_H_

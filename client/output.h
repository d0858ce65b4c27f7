#ifndef PANOLOC_CLIENT_OUTPUT_H_
#define PANOLOC_CLIENT_OUTPUT_H_

#include <string>

#include "panoloc/v1/localization.pb.h"

// Text forms of poses for files and terminals, shared by the CLI and tests.

namespace panoloc::client {

// "COMPLETE", "PARTIAL", "LOST", "PREDICTED", "AMBIGUOUS"; "UNSPECIFIED" for anything else.
std::string PoseStatusName(panoloc::v1::PoseStatus status);
// One TUM trajectory line "stamp x y z qx qy qz qw" (z = 0, rotation about z), no newline.
std::string TumLine(const panoloc::v1::PoseUpdate& pose);
// One JSON line with stamp, x, y, theta, cov (9 numbers, row-major), status, frame, node, q,
// ambiguous, seq, epoch, dropped, alternatives (the pose's alternative hypotheses, best first,
// each {x, y, theta, q, frame, node}; [] when none), and odometry / truth ([x, y, theta]) when
// the pose carries them; no newline.
std::string JsonLine(const panoloc::v1::PoseUpdate& pose);
// A human-readable line.
std::string PrettyLine(const panoloc::v1::PoseUpdate& pose);

}  // namespace panoloc::client

#endif  // PANOLOC_CLIENT_OUTPUT_H_

#include "client/output.h"

#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"

namespace panoloc::client {
namespace {

double Stamp(const panoloc::v1::PoseUpdate& pose) {
  return static_cast<double>(pose.scan_stamp().seconds()) + 1e-9 * pose.scan_stamp().nanos();
}

}  // namespace

std::string PoseStatusName(panoloc::v1::PoseStatus status) {
  switch (status) {
    case panoloc::v1::POSE_STATUS_COMPLETE:
      return "COMPLETE";
    case panoloc::v1::POSE_STATUS_PARTIAL:
      return "PARTIAL";
    case panoloc::v1::POSE_STATUS_LOST:
      return "LOST";
    case panoloc::v1::POSE_STATUS_PREDICTED:
      return "PREDICTED";
    case panoloc::v1::POSE_STATUS_AMBIGUOUS:
      return "AMBIGUOUS";
    default:
      return "UNSPECIFIED";
  }
}

std::string TumLine(const panoloc::v1::PoseUpdate& pose) {
  const double half = 0.5 * pose.pose().theta_rad();
  return absl::StrFormat("%.6f %.6f %.6f 0 0 0 %.9f %.9f", Stamp(pose), pose.pose().x_m(),
                         pose.pose().y_m(), std::sin(half), std::cos(half));
}

std::string JsonLine(const panoloc::v1::PoseUpdate& pose) {
  std::vector<std::string> cov;
  for (int i = 0; i < 9; ++i) {
    const double v = i < pose.covariance().values_size() ? pose.covariance().values(i) : 0.0;
    cov.push_back(absl::StrFormat("%.9g", std::isfinite(v) ? v : 0.0));
  }
  std::vector<std::string> alternatives;
  for (const panoloc::v1::Hypothesis& h : pose.alternatives()) {
    alternatives.push_back(absl::StrFormat(
        "{\"x\":%.6f,\"y\":%.6f,\"theta\":%.6f,\"q\":%.6g,\"frame\":%d,\"node\":%d}",
        h.pose().x_m(), h.pose().y_m(), h.pose().theta_rad(), h.q(), h.frame(), h.node()));
  }
  std::string extra;
  if (pose.has_odometry()) {
    absl::StrAppendFormat(&extra, ",\"odometry\":[%.6f,%.6f,%.6f]", pose.odometry().x_m(),
                          pose.odometry().y_m(), pose.odometry().theta_rad());
  }
  if (pose.has_truth()) {
    absl::StrAppendFormat(&extra, ",\"truth\":[%.6f,%.6f,%.6f]", pose.truth().x_m(),
                          pose.truth().y_m(), pose.truth().theta_rad());
  }
  return absl::StrFormat(
      "{\"stamp\":%.6f,\"x\":%.6f,\"y\":%.6f,\"theta\":%.6f,\"cov\":[%s],\"status\":\"%s\","
      "\"frame\":%d,\"node\":%d,\"q\":%.6g,\"ambiguous\":%s,\"seq\":%d,\"epoch\":%d,"
      "\"dropped\":%d,\"alternatives\":[%s]%s}",
      Stamp(pose), pose.pose().x_m(), pose.pose().y_m(), pose.pose().theta_rad(),
      absl::StrJoin(cov, ","), PoseStatusName(pose.status()), pose.frame(), pose.node(), pose.q(),
      pose.ambiguous() ? "true" : "false", pose.scan_sequence(), pose.epoch(),
      pose.dropped_before(), absl::StrJoin(alternatives, ","), extra);
}

std::string PrettyLine(const panoloc::v1::PoseUpdate& pose) {
  const auto& c = pose.covariance().values();
  const double sx = c.size() == 9 ? std::sqrt(std::max(0.0, c[0])) : 0.0;
  const double sy = c.size() == 9 ? std::sqrt(std::max(0.0, c[4])) : 0.0;
  return absl::StrFormat(
      "#%-6d t=%.3f %-8s x=%8.3f y=%8.3f th=%7.2f deg  sx=%.3f sy=%.3f frame=%d node=%d q=%.2f "
      "epoch=%d",
      pose.scan_sequence(), Stamp(pose), PoseStatusName(pose.status()), pose.pose().x_m(),
      pose.pose().y_m(), pose.pose().theta_rad() * 180.0 / M_PI, sx, sy, pose.frame(),
      pose.node(), pose.q(), pose.epoch());
}

}  // namespace panoloc::client

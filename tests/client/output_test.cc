#include "client/output.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

namespace panoloc::client {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

TEST(OutputTest, EveryPoseStatusHasItsName) {
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_COMPLETE), "COMPLETE");
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_PARTIAL), "PARTIAL");
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_LOST), "LOST");
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_PREDICTED), "PREDICTED");
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_AMBIGUOUS), "AMBIGUOUS");
  EXPECT_EQ(PoseStatusName(v1::POSE_STATUS_UNSPECIFIED), "UNSPECIFIED");
  EXPECT_EQ(PoseStatusName(static_cast<v1::PoseStatus>(99)), "UNSPECIFIED");
}

TEST(OutputTest, JsonLineNamesTheNewStatusesAndListsTheAlternatives) {
  v1::PoseUpdate pose;
  pose.set_status(v1::POSE_STATUS_PREDICTED);
  EXPECT_THAT(JsonLine(pose), HasSubstr("\"status\":\"PREDICTED\""));
  EXPECT_THAT(JsonLine(pose), HasSubstr("\"alternatives\":[]"));

  pose.set_status(v1::POSE_STATUS_AMBIGUOUS);
  pose.set_ambiguous(true);
  v1::Hypothesis* a = pose.add_alternatives();
  a->mutable_pose()->set_x_m(1.5);
  a->mutable_pose()->set_y_m(-2.25);
  a->mutable_pose()->set_theta_rad(0.125);
  a->set_q(7.5);
  a->set_frame(2);
  a->set_node(17);
  v1::Hypothesis* b = pose.add_alternatives();
  b->mutable_pose()->set_x_m(-3.0);
  b->set_q(6.0);
  b->set_frame(0);
  b->set_node(4);
  const std::string line = JsonLine(pose);
  EXPECT_THAT(line, HasSubstr("\"status\":\"AMBIGUOUS\""));
  EXPECT_THAT(line, HasSubstr("\"ambiguous\":true"));
  EXPECT_THAT(line,
              HasSubstr("\"alternatives\":[{\"x\":1.500000,\"y\":-2.250000,\"theta\":0.125000,"
                        "\"q\":7.5,\"frame\":2,\"node\":17},{\"x\":-3.000000,\"y\":0.000000,"
                        "\"theta\":0.000000,\"q\":6,\"frame\":0,\"node\":4}]"));
  EXPECT_EQ(line.front(), '{');
  EXPECT_EQ(line.back(), '}');
  EXPECT_THAT(PrettyLine(pose), HasSubstr("AMBIGUOUS"));
}

}  // namespace
}  // namespace panoloc::client

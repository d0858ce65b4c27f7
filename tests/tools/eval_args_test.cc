#include "tools/eval_args.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace panoloc::tools {
namespace {

using testing::HasSubstr;

TEST(ParsePairsCommandTest, DefaultsAreZeroOdometryChainedAllScansText) {
  absl::StatusOr<PairsCommand> command = ParsePairsCommand({"a.log"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "a.log");
  EXPECT_EQ(command->options.odometry, OdometrySource::kZero);
  EXPECT_EQ(command->options.mode, core::EngineMode::kChained);
  EXPECT_EQ(command->options.max_scans, 0);
  EXPECT_FALSE(command->json);
}

TEST(ParsePairsCommandTest, TakesSeparateAndJoinedValuesInAnyOrder) {
  absl::StatusOr<PairsCommand> command = ParsePairsCommand(
      {"--odometry", "raw", "--mode=best-match", "b.log.gz", "--max-scans", "25", "--json"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->log, "b.log.gz");
  EXPECT_EQ(command->options.odometry, OdometrySource::kRaw);
  EXPECT_EQ(command->options.mode, core::EngineMode::kBestMatch);
  EXPECT_EQ(command->options.max_scans, 25);
  EXPECT_TRUE(command->json);

  command = ParsePairsCommand({"--max_scans=3", "--odometry=reference", "--mode", "mapping", "c"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->options.odometry, OdometrySource::kReference);
  EXPECT_EQ(command->options.mode, core::EngineMode::kMapping);
  EXPECT_EQ(command->options.max_scans, 3);
  EXPECT_TRUE(command->pairs_out.empty());

  command = ParsePairsCommand({"d.log", "--pairs-out", "/tmp/pairs.tsv"});
  ASSERT_TRUE(command.ok()) << command.status();
  EXPECT_EQ(command->pairs_out, "/tmp/pairs.tsv");
}

TEST(ParsePairsCommandTest, ErrorsNameTheFlag) {
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {{"a.log", "--odometry", "wheels"}, "--odometry"},
      {{"a.log", "--odometry"}, "--odometry needs a value"},
      {{"a.log", "--mode=localize-only"}, "--mode"},
      {{"a.log", "--max_scans", "-1"}, "--max_scans"},
      {{"a.log", "--max_scans=ten"}, "--max_scans"},
      {{"a.log", "--speed=2"}, "unknown flag --speed=2"},
      {{"a.log", "--json=maybe"}, "--json"},
      {{"a.log", "--pairs_out="}, "--pairs_out needs a file name"},
      {{"a.log", "--pairs_out"}, "--pairs_out needs a value"},
      {{"a.log", "b.log"}, "one LOG only"},
      {{"--json"}, "LOG missing"},
  };
  for (const Case& c : cases) {
    absl::StatusOr<PairsCommand> command = ParsePairsCommand(c.args);
    ASSERT_FALSE(command.ok()) << testing::PrintToString(c.args);
    EXPECT_EQ(command.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(command.status().message()), HasSubstr(c.message));
  }
}

}  // namespace
}  // namespace panoloc::tools

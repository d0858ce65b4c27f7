#include "tests/client/cli_testing.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace panoloc::cli_testing {

std::string TempPath(std::string_view prefix, const std::string& suffix) {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = absl::StrCat(::testing::TempDir(), "/panoloc_", std::string(prefix),
                                        "_", getpid(), "_", info->name(), suffix);
  for (const char* extra : {"", "-wal", "-shm"}) std::remove((path + extra).c_str());
  return path;
}

int RunCli(const std::string& args, const std::string& stderr_path) {
  const std::string command = stderr_path.empty()
                                  ? absl::StrCat(PANOLOC_CLI, " ", args)
                                  : absl::StrCat(PANOLOC_CLI, " ", args, " 2>", stderr_path);
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

void WriteAll(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

}  // namespace panoloc::cli_testing

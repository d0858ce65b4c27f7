#ifndef PANOLOC_TESTS_CLIENT_CLI_TESTING_H_
#define PANOLOC_TESTS_CLIENT_CLI_TESTING_H_

#include <string>
#include <string_view>

// Files and the `panoloc` command line for the CLI's end-to-end tests (client_test, which
// defines PANOLOC_CLI as the path of the built CLI).
namespace panoloc::cli_testing {

// A path in the test temporary directory unique to the process and the running test:
// panoloc_<prefix>_<pid>_<test name><suffix>; the file and its SQLite -wal / -shm removed. The
// process id because the test runs of several build directories share that directory.
std::string TempPath(std::string_view prefix, const std::string& suffix);

// Runs `panoloc ARGS` through the shell (stderr to `stderr_path` when given); its exit status,
// -1 when it did not exit.
int RunCli(const std::string& args, const std::string& stderr_path = "");

std::string ReadAll(const std::string& path);
void WriteAll(const std::string& path, const std::string& bytes);

}  // namespace panoloc::cli_testing

#endif  // PANOLOC_TESTS_CLIENT_CLI_TESTING_H_

// Crash safety: a writer process is killed with SIGKILL at random moments; the database must
// always open, pass PRAGMA integrity_check, and have lost at most the write in progress.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <random>
#include <set>
#include <thread>

#include "storage/map_store.h"
#include "tests/storage/test_util.h"

namespace panoloc::storage {
namespace {

using ::panoloc::storage::testing::MakeNode;
using ::panoloc::storage::testing::MakeRawScan;
using ::panoloc::storage::testing::TempDbPath;

constexpr int kIterations = 20;
constexpr uint32_t kSeed = 20010601;
constexpr char kMapName[] = "crash";
constexpr int64_t kReady = -1;  // sent by the writer once the map is loaded

// The child: continues the stored map, appending one node (with its raw scan, so that writes
// span several pages) plus the edge from its predecessor per transaction, and reports each
// committed id on `fd`. Never returns.
[[noreturn]] void RunWriter(const std::string& path, int fd) {
  absl::StatusOr<std::unique_ptr<MapStore>> store = MapStore::Open(path);
  if (!store.ok()) _exit(2);
  absl::StatusOr<MapId> map = (*store)->FindOrCreateMap(kMapName);
  if (!map.ok()) _exit(3);
  absl::StatusOr<core::GraphMap> graph = (*store)->LoadMap(*map);
  if (!graph.ok()) _exit(4);
  const int64_t ready = kReady;
  if (write(fd, &ready, sizeof(ready)) != sizeof(ready)) _exit(8);
  for (int step = 0; step < 100000; ++step) {
    MapUpdate update;
    const core::NodeId id = graph->next_node_id();
    core::Node node = MakeNode(core::kNoNode, 0, 0.1 * id, static_cast<int>(id % 50));
    node.raw_scan = MakeRawScan(static_cast<int>(id));
    if (graph->empty()) {
      if (!graph->AddInitialNode(node).ok()) _exit(5);
      update.frames.push_back(*graph->FindFrame(0));
    } else {
      if (!graph->AddNode(node).ok() || !graph->AddEdge({id - 1, id, {}}).ok()) _exit(6);
      update.edges.push_back(*graph->FindEdge(id - 1, id));
    }
    update.nodes.push_back(*graph->FindNode(id));
    if (!(*store)->Write(*map, update).ok()) _exit(7);
    const int64_t committed = id;
    if (write(fd, &committed, sizeof(committed)) != sizeof(committed)) _exit(8);
  }
  _exit(0);
}

TEST(MapStoreCrashTest, SigkilledWriterLosesAtMostTheWriteInProgress) {
  const std::string path = TempDbPath("crash");
  std::mt19937 rng(kSeed);
  // Every fourth kill lands at a random moment of start-up (open, migration, load); the others
  // at a random moment after the writer started writing.
  std::uniform_int_distribution<int> startup_delay_ms(0, 30);
  std::uniform_int_distribution<int> write_delay_ms(0, 100);
  std::set<int64_t> reported;  // ids whose commit returned in the child
  int kills_with_progress = 0;
  for (int iteration = 0; iteration < kIterations; ++iteration) {
    SCOPED_TRACE(::testing::Message() << "iteration " << iteration);
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      close(fds[0]);
      RunWriter(path, fds[1]);
    }
    close(fds[1]);
    const size_t before = reported.size();
    int64_t id = 0;
    if (iteration % 4 == 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(startup_delay_ms(rng)));
    } else {
      // Blocks until the writer is ready (or has died, which the wait status reports).
      if (read(fds[0], &id, sizeof(id)) == sizeof(id) && id != kReady) reported.insert(id);
      std::this_thread::sleep_for(std::chrono::milliseconds(write_delay_ms(rng)));
    }
    ASSERT_EQ(kill(pid, SIGKILL), 0);
    int wstatus = 0;
    ASSERT_EQ(waitpid(pid, &wstatus, 0), pid);
    // Killed by us, not exited on an error of its own.
    ASSERT_TRUE(WIFSIGNALED(wstatus)) << "writer exited with " << WEXITSTATUS(wstatus);
    while (read(fds[0], &id, sizeof(id)) == sizeof(id)) {
      if (id != kReady) reported.insert(id);
    }
    close(fds[0]);
    if (reported.size() > before) ++kills_with_progress;

    absl::StatusOr<std::unique_ptr<MapStore>> store = MapStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    const absl::Status integrity = (*store)->CheckIntegrity();
    ASSERT_TRUE(integrity.ok()) << integrity;
    absl::StatusOr<MapId> map = (*store)->FindMap(kMapName);
    if (!map.ok()) {
      // Killed before the map was created: nothing can have been committed.
      ASSERT_TRUE(reported.empty());
      continue;
    }
    absl::StatusOr<core::GraphMap> graph = (*store)->LoadMap(*map, {.raw_scans = true});
    ASSERT_TRUE(graph.ok()) << graph.status();
    // Every committed node is there ...
    for (int64_t committed : reported) ASSERT_NE(graph->FindNode(committed), nullptr) << committed;
    // ... and beyond them at most the one write whose report the kill interrupted; the ids
    // form a chain without holes.
    const int64_t max_reported = reported.empty() ? -1 : *reported.rbegin();
    ASSERT_LE(graph->LastNode(), max_reported + 1);
    ASSERT_EQ(graph->num_nodes(), graph->LastNode() + 1);
    ASSERT_EQ(graph->num_edges(), std::max(0, graph->num_nodes() - 1));
    if (graph->LastNode() == max_reported + 1) reported.insert(max_reported + 1);
    for (core::NodeId n : graph->NodeIds()) ASSERT_TRUE(graph->FindNode(n)->raw_scan.has_value());
  }
  // The random delays must actually have interrupted a writer that was making progress.
  EXPECT_GE(kills_with_progress, kIterations / 4);
  EXPECT_GT(reported.size(), static_cast<size_t>(kIterations));
  std::printf("crash loop: %d kills, %d with progress, %zu nodes committed\n", kIterations,
              kills_with_progress, reported.size());
}

}  // namespace
}  // namespace panoloc::storage

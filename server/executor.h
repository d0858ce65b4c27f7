#ifndef PANOLOC_SERVER_EXECUTOR_H_
#define PANOLOC_SERVER_EXECUTOR_H_

#include <deque>
#include <functional>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

namespace panoloc::server {

// A fixed pool of worker threads for request work that may block (SQLite, matching), so that
// gRPC reactions never do. Thread-safe. The destructor runs the queued tasks and joins.
class Executor {
 public:
  explicit Executor(int num_threads);
  ~Executor();
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  // False (and the task is not run) after Shutdown began.
  bool Schedule(std::function<void()> task);
  // Runs what is queued, then joins the workers. Idempotent.
  void Shutdown();

 private:
  void Work();

  absl::Mutex mu_;
  std::deque<std::function<void()>> tasks_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> threads_;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_EXECUTOR_H_

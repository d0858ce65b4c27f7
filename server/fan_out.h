#ifndef PANOLOC_SERVER_FAN_OUT_H_
#define PANOLOC_SERVER_FAN_OUT_H_

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

namespace panoloc::server {

// Fan-out of published items (poses, scans) to any number of subscribers. Every subscriber has a
// bounded queue that keeps the newest items: when it is full the oldest is dropped and counted,
// so a slow or stalled subscriber never slows the publisher. Publish never blocks on a
// subscriber; it calls each subscriber's `on_ready` (outside every fan-out lock) so that a
// stream reactor can start its next write.
//
// Thread-safe. After Unsubscribe (or Close) returns, `on_ready` of that subscription is neither
// running nor called again, so the owner of the callback may be destroyed.
template <typename T>
class FanOut {
 public:
  class Subscription {
   public:
    Subscription(size_t capacity, std::function<void()> on_ready)
        : capacity_(capacity < 1 ? 1 : capacity), on_ready_(std::move(on_ready)) {}

    // The oldest queued item, nullopt when none; `dropped_before` receives the items lost to the
    // full queue since the previous Pop.
    std::optional<T> Pop(int64_t* dropped_before) {
      absl::MutexLock lock(&mu_);
      if (queue_.empty()) return std::nullopt;
      T item = std::move(queue_.front());
      queue_.pop_front();
      if (dropped_before != nullptr) *dropped_before = dropped_since_pop_;
      dropped_since_pop_ = 0;
      return item;
    }
    // True once the fan-out was closed: no more items will be queued.
    bool closed() const {
      absl::MutexLock lock(&mu_);
      return closed_;
    }
    int64_t dropped_total() const {
      absl::MutexLock lock(&mu_);
      return dropped_total_;
    }

   private:
    friend class FanOut;
    // Returns false when closed.
    bool Push(const T& item) {
      absl::MutexLock lock(&mu_);
      if (closed_) return false;
      if (queue_.size() >= capacity_) {
        queue_.pop_front();
        ++dropped_since_pop_;
        ++dropped_total_;
      }
      queue_.push_back(item);
      return true;
    }
    void MarkClosed() {
      absl::MutexLock lock(&mu_);
      closed_ = true;
    }
    void Notify() {
      absl::MutexLock lock(&callback_mu_);
      if (on_ready_) on_ready_();
    }
    void Detach() {
      absl::MutexLock lock(&callback_mu_);
      on_ready_ = nullptr;
    }

    const size_t capacity_;
    mutable absl::Mutex mu_;
    std::deque<T> queue_ ABSL_GUARDED_BY(mu_);
    int64_t dropped_since_pop_ ABSL_GUARDED_BY(mu_) = 0;
    int64_t dropped_total_ ABSL_GUARDED_BY(mu_) = 0;
    bool closed_ ABSL_GUARDED_BY(mu_) = false;
    // Held while on_ready_ runs, so that Detach waits for a running callback.
    absl::Mutex callback_mu_;
    std::function<void()> on_ready_ ABSL_GUARDED_BY(callback_mu_);
  };

  // A new subscriber. On a closed fan-out the subscription is closed from the start.
  std::shared_ptr<Subscription> Subscribe(size_t capacity, std::function<void()> on_ready) {
    auto subscription = std::make_shared<Subscription>(capacity, std::move(on_ready));
    absl::MutexLock lock(&mu_);
    if (closed_) {
      subscription->MarkClosed();
    } else {
      subscribers_.push_back(subscription);
    }
    return subscription;
  }

  // Removes the subscriber; its callback is not called after this returns. Must not be called
  // from inside that subscriber's own callback.
  void Unsubscribe(const std::shared_ptr<Subscription>& subscription) {
    {
      absl::MutexLock lock(&mu_);
      for (auto it = subscribers_.begin(); it != subscribers_.end(); ++it) {
        if (*it == subscription) {
          dropped_by_gone_ += subscription->dropped_total();
          subscribers_.erase(it);
          break;
        }
      }
    }
    subscription->Detach();
  }

  void Publish(const T& item) {
    std::vector<std::shared_ptr<Subscription>> targets;
    {
      absl::MutexLock lock(&mu_);
      if (closed_) return;
      ++published_;
      targets = subscribers_;
    }
    for (const auto& s : targets) {
      if (s->Push(item)) s->Notify();
    }
  }

  // No more items: every subscription is marked closed and notified once, so that streams can
  // finish after their last write.
  void Close() {
    std::vector<std::shared_ptr<Subscription>> targets;
    {
      absl::MutexLock lock(&mu_);
      closed_ = true;
      targets = subscribers_;
    }
    for (const auto& s : targets) {
      s->MarkClosed();
      s->Notify();
    }
  }

  int num_subscribers() const {
    absl::MutexLock lock(&mu_);
    return static_cast<int>(subscribers_.size());
  }
  int64_t published() const {
    absl::MutexLock lock(&mu_);
    return published_;
  }
  // Items dropped over all subscribers, past and present.
  int64_t dropped() const {
    absl::MutexLock lock(&mu_);
    int64_t total = dropped_by_gone_;
    for (const auto& s : subscribers_) total += s->dropped_total();
    return total;
  }

 private:
  mutable absl::Mutex mu_;
  std::vector<std::shared_ptr<Subscription>> subscribers_ ABSL_GUARDED_BY(mu_);
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
  int64_t published_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t dropped_by_gone_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_FAN_OUT_H_

#pragma once
/// @file cancellation.hpp
/// Cooperative cancellation and the time source of the task layer.
///
/// A CancellationToken is a cheap, copyable view of one cancellation flag; long computations
/// (planner stages, ICP iterations, motion planning) check it between granules of work and
/// return early. Setting it never interrupts a thread. Thread-safe.
/// Time is an input: tasks never read a clock; the executor is given a TimeSource.

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>

namespace drystone::tasks {

using Time = std::chrono::nanoseconds;  ///< since the epoch of the TimeSource (= hal::Time)
using Duration = std::chrono::nanoseconds;

/// Thread-safe monotonic time.
class TimeSource {
 public:
  virtual ~TimeSource() = default;
  virtual Time now() const = 0;
};

/// A time source advanced explicitly (tests, lockstep simulation). Thread-safe.
class ManualTime final : public TimeSource {
 public:
  explicit ManualTime(Time start = Time{0}) : ns_(start.count()) {}
  Time now() const override { return Time{ns_.load(std::memory_order_acquire)}; }
  void advance(Duration d) { ns_.fetch_add(d.count(), std::memory_order_acq_rel); }
  void set(Time t) { ns_.store(t.count(), std::memory_order_release); }

 private:
  std::atomic<std::int64_t> ns_;
};

class CancellationToken {
 public:
  /// A token that is never cancelled (for calls outside a task graph).
  CancellationToken() : state_(std::make_shared<State>()) {}
  bool cancelled() const { return state_->flag.load(std::memory_order_acquire); }
  /// The reason given to cancel(), empty while not cancelled.
  std::string reason() const {
    std::lock_guard lock(state_->mutex);
    return state_->reason;
  }
  /// Sets the flag (first reason wins). Every copy of this token sees it.
  void cancel(std::string why) const {
    std::lock_guard lock(state_->mutex);
    if (state_->flag.load(std::memory_order_relaxed)) return;
    state_->reason = std::move(why);
    state_->flag.store(true, std::memory_order_release);
  }

 private:
  struct State {
    std::atomic<bool> flag{false};
    mutable std::mutex mutex;
    std::string reason;
  };
  std::shared_ptr<State> state_;  // shared: copies handed to tasks and services see one flag
};

}  // namespace drystone::tasks

#pragma once
/// @file time.hpp
/// Time as an input: every HAL update and protocol check takes the current time as an argument.
///
/// Time is std::chrono::nanoseconds since the epoch of the Clock that produced it (monotonic for
/// SteadyClock, simulated seconds for ManualClock). Protocol and driver logic never read a clock
/// themselves; the caller passes `now`. Transports may stamp received frames with their own clock.

#include <chrono>
#include <cstdint>

namespace drystone::hal {

using Duration = std::chrono::nanoseconds;
/// A point in time: nanoseconds since the epoch of the clock in use.
using Time = std::chrono::nanoseconds;

/// Seconds as double, for logging and physics.
constexpr double to_seconds(Duration d) {
  return std::chrono::duration<double>(d).count();
}
constexpr Duration from_seconds(double seconds) {
  return std::chrono::duration_cast<Duration>(std::chrono::duration<double>(seconds));
}

/// The HAL's clock. Implementations must be monotonic. Thread-safety: per implementation.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual Time now() const = 0;
};

/// std::chrono::steady_clock; thread-safe.
class SteadyClock final : public Clock {
 public:
  Time now() const override {
    return std::chrono::duration_cast<Time>(std::chrono::steady_clock::now().time_since_epoch());
  }
};

/// A clock advanced explicitly (tests, lockstep simulation). Not thread-safe.
class ManualClock final : public Clock {
 public:
  explicit ManualClock(Time start = Time{0}) : now_(start) {}
  Time now() const override { return now_; }
  void advance(Duration step) { now_ += step; }
  void set(Time t) { now_ = t; }

 private:
  Time now_{0};
};

}  // namespace drystone::hal

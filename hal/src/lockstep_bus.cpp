#include "drystone/hal/lockstep_bus.hpp"

#include <poll.h>

namespace drystone::hal {

IoStatus LockstepBus::send(const CanFrame& frame) {
  const IoStatus status = inner_.send(frame);
  if (status == IoStatus::Ok) ++sent_;
  return status;
}

IoStatus LockstepBus::receive(CanFrame& frame) {
  if (!queued_.empty()) {
    frame = queued_.front();
    queued_.pop_front();
    return IoStatus::Ok;
  }
  const IoStatus status = inner_.receive(frame);
  if (status == IoStatus::Ok) ++received_;
  return status;
}

bool LockstepBus::await_received(std::uint64_t total, std::chrono::milliseconds timeout) {
  // The wall clock bounds the wait only: which frames arrive, and in which order, does not
  // depend on it.
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (received_ < total) {
    CanFrame frame;
    const IoStatus status = inner_.receive(frame);
    if (status == IoStatus::Ok) {
      ++received_;
      queued_.push_back(frame);
      continue;
    }
    if (status == IoStatus::Error) return false;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    if (inner_.native_handle() >= 0) {
      pollfd p{inner_.native_handle(), POLLIN, 0};
      (void)::poll(&p, 1, static_cast<int>(std::min<long long>(left.count(), 100)));
    }
  }
  return true;
}

}  // namespace drystone::hal

#pragma once
/// @file lockstep_bus.hpp
/// A CanBus wrapper for running two processes in lockstep over a datagram transport
/// (cannelloni/UDP): it counts the frames it sends and receives, and can wait until a given
/// number of frames has arrived, so that a simulator steps only once it holds every frame the
/// controller sent before asking for the step, and the controller cycles only once it holds
/// every frame the simulator sent during it. The counts travel beside the transport (the
/// simulator's step command and reply); the frames themselves are untouched.
///
/// await_received() is the only call that blocks: it polls the wrapped bus's native handle
/// (or spins on receive() where there is none) until the total is reached or `timeout` of
/// wall-clock time has passed. Frames read while waiting are queued and handed out by receive()
/// in arrival order. Not thread-safe (one thread, as every CanBus).

#include <chrono>
#include <cstdint>
#include <deque>
#include <string>

#include "drystone/hal/can_bus.hpp"

namespace drystone::hal {

class LockstepBus final : public CanBus {
 public:
  /// `inner` must outlive this wrapper.
  explicit LockstepBus(CanBus& inner) : inner_(inner) {}

  IoStatus send(const CanFrame& frame) override;
  IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return inner_.last_error(); }
  std::string name() const override { return "lockstep(" + inner_.name() + ")"; }
  int native_handle() const override { return inner_.native_handle(); }

  /// Frames handed to the transport so far (Ok sends only).
  std::uint64_t frames_sent() const { return sent_; }
  /// Frames taken from the transport so far (queued or already handed out).
  std::uint64_t frames_received() const { return received_; }
  /// Reads from the transport until frames_received() >= total. False when the timeout passed
  /// first (frames lost, or the peer stopped) or the transport reported an error.
  bool await_received(std::uint64_t total, std::chrono::milliseconds timeout);

 private:
  CanBus& inner_;
  std::deque<CanFrame> queued_;
  std::uint64_t sent_{0};
  std::uint64_t received_{0};
};

}  // namespace drystone::hal

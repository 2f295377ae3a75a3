#pragma once
/// @file can_bus.hpp
/// The one interface every CAN transport implements (SocketCAN, cannelloni/UDP, in-process,
/// candump replay, fault injection).
///
/// Contract: send() and receive() never block and never throw. EAGAIN/ENOBUFS-like conditions
/// are IoStatus::WouldBlock, not errors. On IoStatus::Error, last_error() says why. Opening a
/// transport (its constructor or factory) throws CanBusError on bad configuration or when the
/// OS refuses (e.g. no AF_CAN in the kernel).
/// Thread-safety: one CanBus object is used by one thread unless its class says otherwise.

#include <stdexcept>
#include <string>

#include "drystone/hal/can_frame.hpp"
#include "drystone/hal/io_status.hpp"

namespace drystone::hal {

/// Thrown when a transport cannot be opened; what() names the transport, interface and cause.
class CanBusError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class CanBus {
 public:
  virtual ~CanBus() = default;

  /// Queues one frame for transmission. Ok: handed to the transport.
  [[nodiscard]] virtual IoStatus send(const CanFrame& frame) = 0;
  /// Takes the next received frame, if any. Ok: frame filled; WouldBlock: nothing pending.
  [[nodiscard]] virtual IoStatus receive(CanFrame& frame) = 0;
  /// Human-readable description of the last Error, empty if none.
  virtual std::string last_error() const = 0;
  /// The transport's name, e.g. "socketcan:can0".
  virtual std::string name() const = 0;
  /// A file descriptor that becomes readable when frames arrive, or -1 (poll-less transports).
  virtual int native_handle() const { return -1; }
};

}  // namespace drystone::hal

#pragma once
/// @file socketcan_bus.hpp
/// Linux SocketCAN (raw AF_CAN socket), for the real machine.
///
/// Non-blocking; received frames are stamped from SO_TIMESTAMP (CLOCK_REALTIME, ns since the Unix
/// epoch). EAGAIN/ENOBUFS are WouldBlock. Where the kernel has no CAN (socket(AF_CAN) fails with
/// EAFNOSUPPORT) or the interface does not exist, the constructor throws CanBusError naming the
/// interface, the failing call and errno. Classic frames only (CAN FD frames are not enabled).

#include <string>

#include "drystone/hal/can_bus.hpp"

namespace drystone::hal {

class SocketCanBus final : public CanBus {
 public:
  explicit SocketCanBus(const std::string& interface_name);
  ~SocketCanBus() override;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;

  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return last_error_; }
  std::string name() const override { return "socketcan:" + interface_; }
  int native_handle() const override { return fd_; }

 private:
  std::string interface_;
  int fd_{-1};
  std::string last_error_;
};

}  // namespace drystone::hal

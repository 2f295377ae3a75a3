#pragma once
/// @file inproc_bus.hpp
/// An in-process CAN network for deterministic tests and single-process simulation.
///
/// An InprocNetwork holds named buses; every endpoint opened on a name sees the frames the other
/// endpoints of that name send (not its own, like SocketCAN without recv_own_msgs), in send order.
/// Frames are delivered unmodified, timestamp included. No singletons: the network object is
/// injected wherever `inproc:NAME` must resolve. The network must outlive its endpoints.
/// Thread-safety: endpoints of one network may be used from different threads (one mutex).

#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "drystone/hal/can_bus.hpp"

namespace drystone::hal {

class InprocNetwork;

class InprocBus final : public CanBus {
 public:
  ~InprocBus() override;
  InprocBus(const InprocBus&) = delete;
  InprocBus& operator=(const InprocBus&) = delete;

  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return last_error_; }
  std::string name() const override { return "inproc:" + bus_name_; }
  /// Frames waiting for this endpoint.
  std::size_t pending() const;

 private:
  friend class InprocNetwork;
  InprocBus(InprocNetwork& network, std::string bus_name, std::size_t queue_limit);

  InprocNetwork& network_;
  std::string bus_name_;
  std::size_t queue_limit_{0};
  std::deque<CanFrame> queue_;  // guarded by network_.mutex_
  std::string last_error_;
};

class InprocNetwork {
 public:
  /// queue_limit: frames buffered per endpoint; when full, send() returns WouldBlock (ENOBUFS).
  explicit InprocNetwork(std::size_t queue_limit = 4096) : queue_limit_(queue_limit) {}
  InprocNetwork(const InprocNetwork&) = delete;
  InprocNetwork& operator=(const InprocNetwork&) = delete;

  /// A new endpoint on bus `bus_name` (created on first use). Throws CanBusError on an empty name.
  std::unique_ptr<InprocBus> open(const std::string& bus_name);

 private:
  friend class InprocBus;
  mutable std::mutex mutex_;
  std::size_t queue_limit_{0};
  std::map<std::string, std::vector<InprocBus*>> buses_;
};

}  // namespace drystone::hal

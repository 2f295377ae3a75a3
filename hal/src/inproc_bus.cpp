#include "drystone/hal/inproc_bus.hpp"

#include <algorithm>

namespace drystone::hal {

InprocBus::InprocBus(InprocNetwork& network, std::string bus_name, std::size_t queue_limit)
    : network_(network), bus_name_(std::move(bus_name)), queue_limit_(queue_limit) {}

InprocBus::~InprocBus() {
  std::lock_guard lock(network_.mutex_);
  auto& members = network_.buses_[bus_name_];
  members.erase(std::remove(members.begin(), members.end(), this), members.end());
}

IoStatus InprocBus::send(const CanFrame& frame) {
  if (!frame.well_formed()) {
    last_error_ = "inproc:" + bus_name_ + ": malformed frame " + to_string(frame);
    return IoStatus::Error;
  }
  std::lock_guard lock(network_.mutex_);
  auto& members = network_.buses_[bus_name_];
  // All-or-nothing like a real bus: if any receiver is full, nobody gets the frame.
  for (InprocBus* peer : members) {
    if (peer != this && peer->queue_.size() >= peer->queue_limit_) return IoStatus::WouldBlock;
  }
  for (InprocBus* peer : members) {
    if (peer != this) peer->queue_.push_back(frame);
  }
  return IoStatus::Ok;
}

IoStatus InprocBus::receive(CanFrame& frame) {
  std::lock_guard lock(network_.mutex_);
  if (queue_.empty()) return IoStatus::WouldBlock;
  frame = queue_.front();
  queue_.pop_front();
  return IoStatus::Ok;
}

std::size_t InprocBus::pending() const {
  std::lock_guard lock(network_.mutex_);
  return queue_.size();
}

std::unique_ptr<InprocBus> InprocNetwork::open(const std::string& bus_name) {
  if (bus_name.empty()) throw CanBusError("inproc: bus name must not be empty");
  std::unique_ptr<InprocBus> bus(new InprocBus(*this, bus_name, queue_limit_));
  std::lock_guard lock(mutex_);
  buses_[bus_name].push_back(bus.get());
  return bus;
}

}  // namespace drystone::hal

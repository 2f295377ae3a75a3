#include "drystone/hal/fault_injecting_bus.hpp"

namespace drystone::hal {

FaultInjectingBus::FaultInjectingBus(CanBus& inner, const Clock& clock, FaultInjectionConfig config)
    : inner_(inner), clock_(clock), config_(config), rng_(config.seed) {}

bool FaultInjectingBus::fires(FaultSpec& spec, const CanFrame& frame, std::uint64_t& used) {
  if (spec.probability <= 0.0) return false;
  if (spec.only_id && *spec.only_id != frame.id) return false;
  if (spec.max_events && used >= *spec.max_events) return false;
  // Always draw for a matching frame so the random stream does not depend on earlier outcomes.
  const bool hit = std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < spec.probability;
  if (hit) ++used;
  return hit;
}

void FaultInjectingBus::inject(const CanFrame& input, std::deque<Queued>& out) {
  const Time now = clock_.now();
  CanFrame frame = input;
  // A frame held back for reordering goes out right after the next frame of its id.
  auto release_held = [&](const CanFrame& passed) {
    if (held_for_reorder_ && held_for_reorder_->id == passed.id) {
      out.push_back({*held_for_reorder_, now});
      held_for_reorder_.reset();
    }
  };
  if (fires(config_.insert, frame, budget_used_.inserted)) {
    CanFrame extra;
    extra.id = config_.insert_id;
    extra.length = 8;
    for (auto& b : extra.data) b = static_cast<std::uint8_t>(rng_());
    out.push_back({extra, now});
    ++counts_.inserted;
  }
  if (fires(config_.drop, frame, budget_used_.dropped)) {
    ++counts_.dropped;
    return;
  }
  if (fires(config_.corrupt, frame, budget_used_.corrupted) && frame.length > 0) {
    const auto bit = std::uniform_int_distribution<unsigned>(0, frame.length * 8U - 1)(rng_);
    frame.data[bit / 8] = static_cast<std::uint8_t>(frame.data[bit / 8] ^ (1U << (bit % 8)));
    ++counts_.corrupted;
  }
  if (fires(config_.masquerade, frame, budget_used_.masqueraded)) {
    frame.id = config_.masquerade_id;
    ++counts_.masqueraded;
  }
  if (!held_for_reorder_ && fires(config_.reorder, frame, budget_used_.reordered)) {
    held_for_reorder_ = frame;
    ++counts_.reordered;
    return;
  }
  Time release = now;
  if (fires(config_.delay, frame, budget_used_.delayed)) {
    release = now + config_.delay_by;
    ++counts_.delayed;
  }
  out.push_back({frame, release});
  if (fires(config_.repeat, frame, budget_used_.repeated)) {
    out.push_back({frame, release});
    ++counts_.repeated;
  }
  release_held(frame);
}

IoStatus FaultInjectingBus::send(const CanFrame& frame) {
  if (!config_.apply_to_send) return inner_.send(frame);
  inject(frame, tx_queue_);
  const Time now = clock_.now();
  // Send what is due; a delayed frame holds back the ones behind it (a FIFO link).
  while (!tx_queue_.empty() && tx_queue_.front().release <= now) {
    const IoStatus status = inner_.send(tx_queue_.front().frame);
    if (status != IoStatus::Ok) return status;
    tx_queue_.pop_front();
  }
  return IoStatus::Ok;
}

IoStatus FaultInjectingBus::receive(CanFrame& frame) {
  const Time now = clock_.now();
  while (true) {
    if (!rx_queue_.empty() && rx_queue_.front().release <= now) {
      frame = rx_queue_.front().frame;
      rx_queue_.pop_front();
      return IoStatus::Ok;
    }
    CanFrame incoming;
    const IoStatus status = inner_.receive(incoming);
    if (status != IoStatus::Ok) return status;
    inject(incoming, rx_queue_);
  }
}

}  // namespace drystone::hal

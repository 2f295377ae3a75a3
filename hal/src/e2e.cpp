#include "drystone/hal/e2e.hpp"

#include <algorithm>

#include "drystone/hal/crc8.hpp"
#include "drystone/model/assert.hpp"

namespace drystone::hal {

ProtocolConfig ProtocolConfig::from_dbc(const Dbc& dbc) {
  ProtocolConfig config;
  const std::int64_t deadman_ms = dbc.integer_attribute("DrystoneDeadmanTimeMs");
  if (deadman_ms <= 0) {
    throw DbcError(dbc.source_name(), 0,
                   "DrystoneDeadmanTimeMs must be > 0, is " + std::to_string(deadman_ms));
  }
  config.deadman = std::chrono::milliseconds(deadman_ms);
  return config;
}

std::string_view to_string(FrameVerdict verdict) {
  switch (verdict) {
    case FrameVerdict::kAccepted:
      return "accepted";
    case FrameVerdict::kUnknownId:
      return "unknown id";
    case FrameVerdict::kImpersonation:
      return "impersonation";
    case FrameVerdict::kRemoteFrame:
      return "remote frame";
    case FrameVerdict::kWrongLength:
      return "wrong length";
    case FrameVerdict::kBadCrc:
      return "bad crc";
    case FrameVerdict::kRepeated:
      return "repeated";
    case FrameVerdict::kWrongSequence:
      return "wrong sequence";
    case FrameVerdict::kOutOfRange:
      return "out of range";
  }
  return "?";
}

std::uint8_t e2e_frame_crc(const CanFrame& frame, std::size_t crc_byte) {
  std::array<std::uint8_t, 4 + kCanMaxDataLength> buffer{};
  std::size_t n = 0;
  const int id_bytes = frame.extended ? 4 : 2;
  for (int i = 0; i < id_bytes; ++i) buffer[n++] = static_cast<std::uint8_t>(frame.id >> (8 * i));
  for (std::size_t i = 0; i < frame.length && i < kCanMaxDataLength; ++i) {
    if (i != crc_byte) buffer[n++] = frame.data[i];
  }
  return crc8_j1850(std::span<const std::uint8_t>(buffer.data(), n));
}

E2eEndpoint::Layout E2eEndpoint::resolve(const MessageDef& message) const {
  Layout layout;
  layout.message = &message;
  layout.counter = message.find_signal("Counter");
  layout.crc = message.find_signal("Crc8");
  if ((layout.counter == nullptr) != (layout.crc == nullptr)) {
    throw DbcError(dbc_.source_name(), message.source_line,
                   "message " + message.name + " has only one of Counter and Crc8");
  }
  if (layout.counter != nullptr) {
    if (layout.counter->length != 4 || layout.counter->is_signed) {
      throw DbcError(dbc_.source_name(), layout.counter->source_line,
                     "message " + message.name + ": Counter must be a 4-bit unsigned signal");
    }
    const SignalDef& crc = *layout.crc;
    if (crc.length != 8 || crc.is_signed || crc.byte_order != ByteOrder::kIntel ||
        crc.start_bit % 8 != 0 || crc.factor != 1.0 || crc.offset != 0.0) {
      throw DbcError(dbc_.source_name(), crc.source_line,
                     "message " + message.name +
                         ": Crc8 must be an 8-bit unsigned byte-aligned Intel signal, scale 1");
    }
    layout.crc_byte = crc.start_bit / 8;
  }
  return layout;
}

E2eEndpoint::E2eEndpoint(const Dbc& dbc, std::string_view own_node, ProtocolConfig config)
    : dbc_(dbc), config_(config) {
  for (const auto& m : dbc.messages()) {
    const Layout layout = resolve(m);
    if (m.sender == own_node) {
      tx_layout_.emplace(key(m.id, m.extended), layout);
      tx_counter_.emplace(key(m.id, m.extended), 0);
    } else {
      RxState state;
      state.layout = layout;
      rx_.emplace(key(m.id, m.extended), state);
    }
  }
}

CanFrame E2eEndpoint::blank_frame(const MessageDef& message) {
  CanFrame frame;
  frame.id = message.id;
  frame.extended = message.extended;
  frame.length = static_cast<std::uint8_t>(message.dlc);
  return frame;
}

void E2eEndpoint::protect(const MessageDef& message, CanFrame& frame) {
  const auto k = key(message.id, message.extended);
  auto it = tx_layout_.find(k);
  DRYSTONE_DEMAND(it != tx_layout_.end(), "protect() called for a message this side does not send");
  const Layout& layout = it->second;
  if (layout.counter == nullptr) return;
  std::uint8_t& counter = tx_counter_[k];
  layout.counter->encode_raw(counter, frame.bytes());
  counter = static_cast<std::uint8_t>((counter + 1) & 0x0F);
  frame.data[layout.crc_byte] = e2e_frame_crc(frame, layout.crc_byte);
}

FrameVerdict E2eEndpoint::reject(RxState& state, FrameVerdict verdict) {
  switch (verdict) {
    case FrameVerdict::kRemoteFrame:
      ++statistics_.remote_frame;
      break;
    case FrameVerdict::kWrongLength:
      ++statistics_.wrong_length;
      break;
    case FrameVerdict::kBadCrc:
      ++statistics_.bad_crc;
      break;
    case FrameVerdict::kRepeated:
      ++statistics_.repeated;
      break;
    case FrameVerdict::kWrongSequence:
      ++statistics_.wrong_sequence;
      break;
    case FrameVerdict::kOutOfRange:
      ++statistics_.out_of_range;
      break;
    default:
      break;
  }
  state.leaky_faults = std::min(state.leaky_faults + 1, config_.fault_threshold);
  if (state.leaky_faults >= config_.fault_threshold) integrity_fault_ = true;
  return verdict;
}

FrameVerdict E2eEndpoint::check(const CanFrame& frame, Time now) {
  const auto k = key(frame.id, frame.extended);
  auto it = rx_.find(k);
  if (it == rx_.end()) {
    if (tx_layout_.contains(k)) {
      // Someone else on the bus uses an id only we may send: masquerade or addressing error.
      ++statistics_.impersonation;
      return FrameVerdict::kImpersonation;
    }
    ++statistics_.unknown_id;
    return FrameVerdict::kUnknownId;
  }
  RxState& state = it->second;
  const Layout& layout = state.layout;
  const MessageDef& message = *layout.message;
  if (frame.remote) return reject(state, FrameVerdict::kRemoteFrame);
  if (frame.length != message.dlc) return reject(state, FrameVerdict::kWrongLength);
  // CRC before the counter: a corrupted counter must count as corruption, not as a sequence error.
  if (layout.crc != nullptr &&
      frame.data[layout.crc_byte] != e2e_frame_crc(frame, layout.crc_byte)) {
    return reject(state, FrameVerdict::kBadCrc);
  }
  std::optional<std::uint8_t> counter;
  if (layout.counter != nullptr) {
    counter = static_cast<std::uint8_t>(layout.counter->decode_raw(frame.bytes()));
    const bool resync =
        !state.last_counter || !state.last_accepted || now - *state.last_accepted > config_.deadman;
    if (!resync) {
      const unsigned delta = static_cast<unsigned>((*counter - *state.last_counter) & 0x0F);
      if (delta == 0) return reject(state, FrameVerdict::kRepeated);
      if (delta > config_.max_counter_delta) return reject(state, FrameVerdict::kWrongSequence);
      statistics_.lost_frames += delta - 1;
    }
  }
  for (const auto& s : message.signals) {
    if (!s.in_range(s.decode(frame.bytes()))) return reject(state, FrameVerdict::kOutOfRange);
  }
  if (counter) state.last_counter = counter;
  state.last_accepted = now;
  if (state.leaky_faults > 0) --state.leaky_faults;
  ++statistics_.accepted;
  return FrameVerdict::kAccepted;
}

void E2eEndpoint::start(Time now) {
  start_ = now;
  for (auto& [k, state] : rx_) {
    state.last_accepted.reset();
    state.last_counter.reset();
    state.was_fresh = false;
  }
}

void E2eEndpoint::update(Time now) {
  for (auto& [k, state] : rx_) {
    if (state.layout.message->cycle_time_ms == 0) continue;
    const bool is_fresh = fresh(*state.layout.message, now);
    if (state.was_fresh && !is_fresh) ++statistics_.stale_events;
    state.was_fresh = is_fresh;
  }
}

std::optional<Time> E2eEndpoint::last_accepted(const MessageDef& message) const {
  auto it = rx_.find(key(message.id, message.extended));
  DRYSTONE_DEMAND(it != rx_.end(),
                  "last_accepted() asked for a message this side does not receive");
  return it->second.last_accepted;
}

Duration E2eEndpoint::age(const MessageDef& message, Time now) const {
  const auto last = last_accepted(message);
  return now - (last ? *last : start_);
}

Duration E2eEndpoint::stale_after(const MessageDef& message) const {
  if (message.cycle_time_ms == 0) return config_.deadman;
  return std::chrono::duration_cast<Duration>(std::chrono::duration<double, std::milli>(
      config_.stale_after_cycles * message.cycle_time_ms));
}

bool E2eEndpoint::fresh(const MessageDef& message, Time now) const {
  return last_accepted(message).has_value() && age(message, now) <= stale_after(message);
}

void E2eEndpoint::reset_integrity_fault() {
  integrity_fault_ = false;
  for (auto& [k, state] : rx_) state.leaky_faults = 0;
}

}  // namespace drystone::hal

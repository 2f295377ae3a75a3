#pragma once
/// @file e2e.hpp
/// End-to-end protection of the HEAP CAN messages (IEC 61784-3 error classes).
///
/// Every message that has the signals `Counter` (4 bit) and `Crc8` (8 bit, Intel, byte aligned)
/// is protected:
///  - Counter: +1 mod 16 per transmission of that id. Receiver: delta 0 = repetition; delta
///    1..max_counter_delta = accepted (delta-1 frames counted as lost); anything else = wrong
///    order / insertion. A receiver that accepted nothing for the deadman time resynchronises on
///    the next frame whose CRC is good.
///  - Crc8: CRC-8 SAE J1850 (see crc8.hpp) over the CAN id (2 bytes little-endian for 11-bit ids,
///    4 bytes for 29-bit ids) followed by every data byte except the CRC byte. Covering the id
///    detects masquerade and addressing errors; covering the data detects corruption.
///  - DLC must equal the DBC's; every decoded signal must lie in its DBC [min, max].
///  - Freshness: a periodic message older than stale_after_cycles x GenMsgCycleTime is stale
///    (delay / loss); older than the deadman means communication loss.
/// A leaky counter per message id (+1 per rejected frame, -1 per accepted one) latches
/// integrity_fault when it reaches fault_threshold (openpilot's panda: 5 wrong counters).
///
/// Thread-safety: not thread-safe. No clock reads: every call takes `now`.

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "drystone/hal/can_frame.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/time.hpp"

namespace drystone::hal {

struct ProtocolConfig {
  Duration deadman{std::chrono::milliseconds(
      100)};  ///< communication-loss time; from_dbc() reads DrystoneDeadmanTimeMs
  double stale_after_cycles{2.5};  ///< a periodic message older than this many cycles is stale
  unsigned max_counter_delta{3};   ///< accepted counter jump (up to 2 lost frames in a row)
  unsigned fault_threshold{5};     ///< leaky per-id rejection count that latches integrity_fault

  /// Defaults with the deadman taken from the DBC's network attribute DrystoneDeadmanTimeMs.
  /// Throws DbcError if the attribute is missing or not a positive integer.
  static ProtocolConfig from_dbc(const Dbc& dbc);
};

/// Outcome of checking one received frame.
enum class FrameVerdict {
  kAccepted,
  kUnknownId,      ///< not a message this side receives (ignored, not a fault)
  kImpersonation,  ///< an id this side sends itself arrived from the bus (masquerade/addressing)
  kRemoteFrame,    ///< RTR frame for a data message
  kWrongLength,    ///< DLC differs from the DBC
  kBadCrc,         ///< corruption, insertion or masquerade
  kRepeated,       ///< same counter as the last accepted frame
  kWrongSequence,  ///< counter out of order or jumped too far
  kOutOfRange,     ///< a signal outside its DBC range
};

std::string_view to_string(FrameVerdict verdict);

struct RxStatistics {
  std::uint64_t accepted{0};
  std::uint64_t unknown_id{0};
  std::uint64_t impersonation{0};
  std::uint64_t remote_frame{0};
  std::uint64_t wrong_length{0};
  std::uint64_t bad_crc{0};
  std::uint64_t repeated{0};
  std::uint64_t wrong_sequence{0};
  std::uint64_t out_of_range{0};
  std::uint64_t lost_frames{0};   ///< counter gaps within max_counter_delta (frames never seen)
  std::uint64_t stale_events{0};  ///< a periodic message turned stale (fresh -> stale)

  /// Frames dropped for an integrity reason (everything but accepted and unknown_id).
  std::uint64_t rejected() const {
    return impersonation + remote_frame + wrong_length + bad_crc + repeated + wrong_sequence +
           out_of_range;
  }
};

/// CRC-8 of a protected frame as defined above (crc_byte: index of the Crc8 byte).
std::uint8_t e2e_frame_crc(const CanFrame& frame, std::size_t crc_byte);

/// The protection (tx) and checking (rx) state of one side of the link.
/// The referenced Dbc must outlive the endpoint.
class E2eEndpoint {
 public:
  /// own_node: the BU_ node this side is (messages it sends); every other message is received.
  /// Throws DbcError if a protected message's Counter/Crc8 layout is not as required.
  E2eEndpoint(const Dbc& dbc, std::string_view own_node, ProtocolConfig config);

  const ProtocolConfig& config() const { return config_; }
  const Dbc& dbc() const { return dbc_; }

  /// A frame for `message` with id, DLC and zero data.
  static CanFrame blank_frame(const MessageDef& message);
  /// Writes the next counter value and the CRC. Call after all other signals are encoded.
  void protect(const MessageDef& message, CanFrame& frame);

  /// Checks a received frame, updates statistics and the per-id state. Only kAccepted frames
  /// may be acted on.
  FrameVerdict check(const CanFrame& frame, Time now);
  /// Counts fresh -> stale transitions of periodic messages.
  void update(Time now);
  /// Restarts freshness timing at now (nothing received yet counts from here).
  void start(Time now);

  /// Time of the last accepted frame of message, or nullopt.
  std::optional<Time> last_accepted(const MessageDef& message) const;
  /// Age of the message's last accepted frame (or time since start() if none).
  Duration age(const MessageDef& message, Time now) const;
  /// True if accepted within stale_after_cycles x cycle (event messages: within the deadman).
  bool fresh(const MessageDef& message, Time now) const;
  Duration stale_after(const MessageDef& message) const;

  bool integrity_fault() const { return integrity_fault_; }
  /// Operator reset: clears the latch and the leaky counters.
  void reset_integrity_fault();
  const RxStatistics& statistics() const { return statistics_; }

 private:
  struct Layout {
    const MessageDef* message{nullptr};
    const SignalDef* counter{nullptr};
    const SignalDef* crc{nullptr};
    std::size_t crc_byte{0};
  };
  struct RxState {
    Layout layout;
    std::optional<std::uint8_t> last_counter;
    std::optional<Time> last_accepted;
    unsigned leaky_faults{0};
    bool was_fresh{false};
  };
  Layout resolve(const MessageDef& message) const;
  FrameVerdict reject(RxState& state, FrameVerdict verdict);
  static std::uint64_t key(std::uint32_t id, bool extended) {
    return (std::uint64_t{extended} << 32) | id;
  }

  const Dbc& dbc_;
  ProtocolConfig config_;
  Time start_{0};
  std::unordered_map<std::uint64_t, RxState> rx_;
  std::unordered_map<std::uint64_t, std::uint8_t> tx_counter_;
  std::unordered_map<std::uint64_t, Layout> tx_layout_;
  RxStatistics statistics_;
  bool integrity_fault_{false};
};

}  // namespace drystone::hal

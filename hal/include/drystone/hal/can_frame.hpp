#pragma once
/// @file can_frame.hpp
/// A classic CAN frame (up to 8 data bytes) as every transport and codec sees it.

#include <array>
#include <cstdint>
#include <span>
#include <string>

#include "drystone/hal/time.hpp"

namespace drystone::hal {

inline constexpr std::uint32_t kCanStandardIdMask = 0x7FF;
inline constexpr std::uint32_t kCanExtendedIdMask = 0x1FFFFFFF;
inline constexpr std::size_t kCanMaxDataLength = 8;

struct CanFrame {
  std::uint32_t id{0};     ///< 11-bit (standard) or 29-bit (extended) identifier, no flag bits
  bool extended{false};    ///< 29-bit identifier
  bool remote{false};      ///< remote transmission request (no data)
  std::uint8_t length{0};  ///< data length code, 0..8
  std::array<std::uint8_t, kCanMaxDataLength> data{};
  /// Receive time stamped by the transport (its own clock, see the transport's contract), or the
  /// time recorded in a log; zero if unknown. Protocol logic uses the caller's `now` instead.
  Time timestamp{0};

  std::span<const std::uint8_t, 8> bytes() const { return data; }
  std::span<std::uint8_t, 8> bytes() { return data; }
  /// True if id fits its format and length <= 8.
  bool well_formed() const {
    return length <= kCanMaxDataLength &&
           id <= (extended ? kCanExtendedIdMask : kCanStandardIdMask);
  }
  /// Identity of the wire content (timestamp excluded).
  bool same_content(const CanFrame& other) const {
    return id == other.id && extended == other.extended && remote == other.remote &&
           length == other.length && data == other.data;
  }
};

/// "123#DEADBEEF" (candump's compact notation), for logs and test messages.
std::string to_string(const CanFrame& frame);

}  // namespace drystone::hal

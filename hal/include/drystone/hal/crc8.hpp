#pragma once
/// @file crc8.hpp
/// CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF, not reflected), the
/// CRC the AUTOSAR E2E profile 1 uses. Check value of ASCII "123456789": 0x4B.

#include <cstdint>
#include <span>

namespace drystone::hal {

inline constexpr std::uint8_t kCrc8J1850Polynomial = 0x1D;

/// Continues a CRC-8 J1850 register (before the final XOR) over bytes. Start with 0xFF.
std::uint8_t crc8_j1850_update(std::uint8_t crc_register, std::span<const std::uint8_t> bytes);

/// Complete CRC-8 SAE J1850 of bytes (initial 0xFF, final XOR 0xFF).
std::uint8_t crc8_j1850(std::span<const std::uint8_t> bytes);

}  // namespace drystone::hal

#include "drystone/hal/crc8.hpp"

#include <array>

namespace drystone::hal {
namespace {

// Table-driven: the CRC runs once per frame on both sides, so 256 bytes buy a 8x speed-up.
constexpr std::array<std::uint8_t, 256> make_table() {
  std::array<std::uint8_t, 256> table{};
  for (unsigned i = 0; i < 256; ++i) {
    auto crc = static_cast<std::uint8_t>(i);
    for (int bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x80U) != 0 ? static_cast<std::uint8_t>((crc << 1) ^ kCrc8J1850Polynomial)
                               : static_cast<std::uint8_t>(crc << 1);
    }
    table[i] = crc;
  }
  return table;
}
constexpr auto kTable = make_table();

}  // namespace

std::uint8_t crc8_j1850_update(std::uint8_t crc_register, std::span<const std::uint8_t> bytes) {
  for (const std::uint8_t b : bytes) crc_register = kTable[crc_register ^ b];
  return crc_register;
}

std::uint8_t crc8_j1850(std::span<const std::uint8_t> bytes) {
  return static_cast<std::uint8_t>(crc8_j1850_update(0xFF, bytes) ^ 0xFF);
}

}  // namespace drystone::hal

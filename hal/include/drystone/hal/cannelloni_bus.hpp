#pragma once
/// @file cannelloni_bus.hpp
/// CAN over UDP in the cannelloni v2 wire format, so a real cannelloni gateway can bridge us to a
/// SocketCAN bus.
///
/// Datagram (all integers big-endian): version u8 (=2), op_code u8 (0 = DATA), seq_no u8,
/// count u16; then `count` frames of: can_id u32 (SocketCAN flags: 0x80000000 extended,
/// 0x40000000 RTR, 0x20000000 error), len u8 (CAN FD: len | 0x80 followed by a flags byte),
/// then len data bytes (none for RTR frames).
/// Decoding never reads past the buffer. Classic frames only: a CAN FD or error frame, a wrong
/// version/op_code, a truncated frame, a count mismatch or trailing bytes rejects the whole
/// datagram.

#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "drystone/hal/can_bus.hpp"

namespace drystone::hal {

inline constexpr std::uint8_t kCannelloniVersion = 2;
inline constexpr std::uint8_t kCannelloniOpData = 0;
inline constexpr std::size_t kCannelloniHeaderSize = 5;
/// Frames we pack into one datagram at most (cannelloni's own buffers stay below 1500-byte MTU).
inline constexpr std::size_t kCannelloniMaxFramesPerDatagram = 100;

/// Appends one DATA datagram carrying frames (at most kCannelloniMaxFramesPerDatagram).
void encode_cannelloni_datagram(std::uint8_t seq_no, std::span<const CanFrame> frames,
                                std::vector<std::uint8_t>& datagram);

struct CannelloniDecodeResult {
  bool ok{false};
  std::string error;  ///< why the datagram was rejected (byte offset included)
  std::uint8_t seq_no{0};
};

/// Decodes a datagram; on failure `frames` is left unchanged.
CannelloniDecodeResult decode_cannelloni_datagram(std::span<const std::uint8_t> datagram,
                                                  std::vector<CanFrame>& frames);

/// UDP endpoint: sends every frame as one datagram to remote_host:remote_port and receives on
/// local_port (0 = an ephemeral port, see local_port()). Binds to 127.0.0.1 when the remote is a
/// loopback address, else to all interfaces. Non-blocking. Received frames are stamped with
/// CLOCK_MONOTONIC (steady_clock) time. Malformed datagrams are dropped and counted, never
/// returned; last_error() tells the last reason.
class CannelloniBus final : public CanBus {
 public:
  /// Throws CanBusError naming host/ports and errno if the socket cannot be set up.
  CannelloniBus(const std::string& remote_host, std::uint16_t remote_port,
                std::uint16_t local_port);
  ~CannelloniBus() override;
  CannelloniBus(const CannelloniBus&) = delete;
  CannelloniBus& operator=(const CannelloniBus&) = delete;

  [[nodiscard]] IoStatus send(const CanFrame& frame) override;
  [[nodiscard]] IoStatus receive(CanFrame& frame) override;
  std::string last_error() const override { return last_error_; }
  std::string name() const override;
  int native_handle() const override { return fd_; }

  std::uint16_t local_port() const { return local_port_; }
  std::uint64_t malformed_datagrams() const { return malformed_datagrams_; }

 private:
  int fd_{-1};
  std::string remote_host_;
  std::uint16_t remote_port_{0};
  std::uint16_t local_port_{0};
  std::vector<std::uint8_t> remote_address_;  // sockaddr_in bytes
  std::uint8_t seq_no_{0};
  std::deque<CanFrame> pending_;
  std::vector<std::uint8_t> tx_buffer_;
  std::vector<std::uint8_t> rx_buffer_;
  std::uint64_t malformed_datagrams_{0};
  std::string last_error_;
};

}  // namespace drystone::hal

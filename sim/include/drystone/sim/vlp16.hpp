#pragma once
/// @file vlp16.hpp
/// The Velodyne VLP-16 data packet (1206-byte UDP payload), both ends: the simulator encodes it,
/// the controller side decodes it and assembles scans (hal::LidarScan).
///
/// Layout (all integers little-endian, as the sensor sends them):
///   12 blocks of 100 bytes: flag 0xFFEE (bytes FF EE), azimuth u16 (0.01 deg, 0..35999),
///     32 channels of (distance u16 in 2 mm units, 0 = no return; reflectivity u8): channels
///     0..15 are the first firing sequence of the block, 16..31 the second;
///   timestamp u32 (microseconds past the hour), return mode u8 (0x37 strongest, 0x38 last,
///   0x39 dual), product id u8 (0x22 = VLP-16).
/// Laser (channel) order is the sensor's interleaved one: elevations -15, 1, -13, 3, ... 15 deg.
/// A firing sequence lasts 55.296 us; the second sequence's azimuth is interpolated.
///
/// Sensor frame (as the ROS velodyne driver): x at azimuth 0, z the spin axis, azimuth grows
/// clockwise seen from above; a return at range r, azimuth a, elevation w is
/// (r cos w cos a, -r cos w sin a, r sin w).
///
/// Decoding is strict: wrong length, a bad block flag, an azimuth >= 36000, an unknown return
/// mode or product id rejects the whole packet, and nothing is read past the buffer.
/// Thread-safety: free functions are reentrant; Vlp16ScanAssembler is not thread-safe.

#include "drystone/hal/lidar.hpp"
#include "drystone/hal/time.hpp"
#include "drystone/model/geometry.hpp"

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace drystone::sim {

inline constexpr std::size_t kVlp16PacketSize = 1206;
inline constexpr std::size_t kVlp16Blocks = 12;
inline constexpr std::size_t kVlp16BlockSize = 100;
inline constexpr std::size_t kVlp16Lasers = 16;
inline constexpr std::size_t kVlp16ChannelsPerBlock = 32;
inline constexpr std::size_t kVlp16FiringsPerPacket = 24;
inline constexpr double kVlp16DistanceUnit_m = 0.002;
inline constexpr double kVlp16FiringPeriod_s = 55.296e-6;
inline constexpr std::uint8_t kVlp16ReturnStrongest = 0x37;
inline constexpr std::uint8_t kVlp16ProductId = 0x22;
inline constexpr std::uint16_t kVlp16DefaultPort = 2368;

/// Elevation of each laser channel, rad, in firing (channel) order.
extern const std::array<double, kVlp16Lasers> kVlp16ElevationRad;
/// Ring index (0 = lowest elevation) of each channel.
extern const std::array<std::uint16_t, kVlp16Lasers> kVlp16Ring;

/// One packet's content in physical units.
struct Vlp16Packet {
  struct Block {
    double azimuth_rad{0.0};  ///< of the first firing sequence, [0, 2 pi)
    std::array<double, kVlp16ChannelsPerBlock> distance_m{};  ///< 0 = no return
    std::array<std::uint8_t, kVlp16ChannelsPerBlock> reflectivity{};
  };
  std::array<Block, kVlp16Blocks> blocks{};
  std::uint32_t timestamp_us{0};  ///< microseconds past the hour of the first firing
  std::uint8_t return_mode{kVlp16ReturnStrongest};
  std::uint8_t product_id{kVlp16ProductId};
};

using Vlp16Bytes = std::array<std::uint8_t, kVlp16PacketSize>;

/// Encodes a packet. Distances are rounded to 2 mm and clamped to the u16 range (beyond
/// 131 m: no return); azimuths wrapped to [0, 36000) hundredths of a degree.
void encode_vlp16_packet(const Vlp16Packet& packet, Vlp16Bytes& out);

enum class Vlp16DecodeStatus {
  kOk,
  kWrongLength,
  kBadBlockFlag,
  kBadAzimuth,
  kBadFactoryBytes,
};
const char* to_string(Vlp16DecodeStatus status);

struct Vlp16DecodeResult {
  Vlp16DecodeStatus status{Vlp16DecodeStatus::kWrongLength};
  std::size_t offset{0};  ///< byte offset of the problem
  bool ok() const { return status == Vlp16DecodeStatus::kOk; }
};

/// Decodes `bytes` into `packet` (left unchanged on failure).
Vlp16DecodeResult decode_vlp16_packet(std::span<const std::uint8_t> bytes, Vlp16Packet& packet);

/// Azimuth (rad) of firing `f` (0..23) of a packet: blocks carry firings 2b and 2b+1, the second
/// interpolated half-way to the next block's azimuth (the last block extrapolates).
double vlp16_firing_azimuth(const Vlp16Packet& packet, std::size_t firing);

/// Appends the returns of a packet as points in the sensor frame (no-return channels skipped).
void vlp16_points(const Vlp16Packet& packet, std::vector<hal::LidarPoint>& points);

/// Unit direction (sensor frame) of a laser channel at an azimuth.
model::Vector3 vlp16_direction(double azimuth_rad, std::size_t channel);

/// Collects decoded packets into revolutions (a new scan starts when the azimuth wraps past 0).
class Vlp16ScanAssembler {
 public:
  explicit Vlp16ScanAssembler(std::string sensor_id) : sensor_id_(std::move(sensor_id)) {}
  /// Adds a packet received at `stamp` with the sensor pose at that time (one pose per packet;
  /// the firings within a packet span 1.3 ms). Returns true when a revolution completed; fetch it
  /// with take_scan().
  bool add(const Vlp16Packet& packet, hal::Time stamp, const model::Transform& site_T_sensor);
  /// Moves out the last completed scan; false if none is waiting.
  bool take_scan(hal::LidarScan& scan);

 private:
  std::string sensor_id_;
  hal::LidarScan current_;
  std::optional<hal::LidarScan> completed_;
  double last_azimuth_{-1.0};
};

}  // namespace drystone::sim

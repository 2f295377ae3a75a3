#include "drystone/sim/vlp16.hpp"

#include <cmath>

namespace drystone::sim {

namespace {
constexpr double kDeg = M_PI / 180.0;

void put_u16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v & 0xFF);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
std::uint16_t get_u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
double wrap_2pi(double a) {
  a = std::fmod(a, 2.0 * M_PI);
  return a < 0.0 ? a + 2.0 * M_PI : a;
}
}  // namespace

const std::array<double, kVlp16Lasers> kVlp16ElevationRad = {
    -15 * kDeg, 1 * kDeg, -13 * kDeg, 3 * kDeg,  -11 * kDeg, 5 * kDeg,  -9 * kDeg, 7 * kDeg,
    -7 * kDeg,  9 * kDeg, -5 * kDeg,  11 * kDeg, -3 * kDeg,  13 * kDeg, -1 * kDeg, 15 * kDeg};
const std::array<std::uint16_t, kVlp16Lasers> kVlp16Ring = {0, 8,  1, 9,  2, 10, 3, 11,
                                                            4, 12, 5, 13, 6, 14, 7, 15};

void encode_vlp16_packet(const Vlp16Packet& packet, Vlp16Bytes& out) {
  out.fill(0);
  for (std::size_t b = 0; b < kVlp16Blocks; ++b) {
    std::uint8_t* p = out.data() + b * kVlp16BlockSize;
    p[0] = 0xFF;
    p[1] = 0xEE;
    const auto az =
        static_cast<long>(std::lround(wrap_2pi(packet.blocks[b].azimuth_rad) / kDeg * 100.0));
    put_u16(p + 2, static_cast<std::uint16_t>(az % 36000));
    for (std::size_t c = 0; c < kVlp16ChannelsPerBlock; ++c) {
      const double d = packet.blocks[b].distance_m[c];
      const double units = std::round(d / kVlp16DistanceUnit_m);
      // Out of the encodable range (or not finite) is reported as "no return", like the sensor.
      const std::uint16_t raw = (std::isfinite(units) && units > 0.0 && units <= 65535.0)
                                    ? static_cast<std::uint16_t>(units)
                                    : 0;
      put_u16(p + 4 + 3 * c, raw);
      p[4 + 3 * c + 2] = packet.blocks[b].reflectivity[c];
    }
  }
  std::uint8_t* t = out.data() + kVlp16Blocks * kVlp16BlockSize;
  for (int i = 0; i < 4; ++i) t[i] = static_cast<std::uint8_t>(packet.timestamp_us >> (8 * i));
  t[4] = packet.return_mode;
  t[5] = packet.product_id;
}

const char* to_string(Vlp16DecodeStatus status) {
  switch (status) {
    case Vlp16DecodeStatus::kOk:
      return "ok";
    case Vlp16DecodeStatus::kWrongLength:
      return "wrong length";
    case Vlp16DecodeStatus::kBadBlockFlag:
      return "bad block flag";
    case Vlp16DecodeStatus::kBadAzimuth:
      return "bad azimuth";
    case Vlp16DecodeStatus::kBadFactoryBytes:
      return "bad factory bytes";
  }
  return "unknown";
}

Vlp16DecodeResult decode_vlp16_packet(std::span<const std::uint8_t> bytes, Vlp16Packet& packet) {
  // Validate everything before writing anything, so a rejected packet leaves `packet` untouched.
  if (bytes.size() != kVlp16PacketSize) return {Vlp16DecodeStatus::kWrongLength, bytes.size()};
  for (std::size_t b = 0; b < kVlp16Blocks; ++b) {
    const std::size_t o = b * kVlp16BlockSize;
    if (bytes[o] != 0xFF || bytes[o + 1] != 0xEE) return {Vlp16DecodeStatus::kBadBlockFlag, o};
    if (get_u16(&bytes[o + 2]) >= 36000) return {Vlp16DecodeStatus::kBadAzimuth, o + 2};
  }
  const std::size_t f = kVlp16Blocks * kVlp16BlockSize + 4;
  const std::uint8_t mode = bytes[f];
  if ((mode != 0x37 && mode != 0x38 && mode != 0x39) || bytes[f + 1] != kVlp16ProductId) {
    return {Vlp16DecodeStatus::kBadFactoryBytes, f};
  }
  Vlp16Packet out;
  for (std::size_t b = 0; b < kVlp16Blocks; ++b) {
    const std::uint8_t* p = bytes.data() + b * kVlp16BlockSize;
    out.blocks[b].azimuth_rad = get_u16(p + 2) / 100.0 * kDeg;
    for (std::size_t c = 0; c < kVlp16ChannelsPerBlock; ++c) {
      out.blocks[b].distance_m[c] = get_u16(p + 4 + 3 * c) * kVlp16DistanceUnit_m;
      out.blocks[b].reflectivity[c] = p[4 + 3 * c + 2];
    }
  }
  const std::uint8_t* t = bytes.data() + kVlp16Blocks * kVlp16BlockSize;
  out.timestamp_us = std::uint32_t{t[0]} | (std::uint32_t{t[1]} << 8) |
                     (std::uint32_t{t[2]} << 16) | (std::uint32_t{t[3]} << 24);
  out.return_mode = mode;
  out.product_id = bytes[f + 1];
  packet = out;
  return {Vlp16DecodeStatus::kOk, 0};
}

double vlp16_firing_azimuth(const Vlp16Packet& packet, std::size_t firing) {
  const std::size_t b = firing / 2;
  const double a0 = packet.blocks[b].azimuth_rad;
  if (firing % 2 == 0) return a0;
  double step = 0.0;
  if (b + 1 < kVlp16Blocks) {
    step = wrap_2pi(packet.blocks[b + 1].azimuth_rad - a0);
  } else if (b > 0) {
    step = wrap_2pi(a0 - packet.blocks[b - 1].azimuth_rad);
  }
  if (step > M_PI) step = 0.0;  // not a forward rotation: do not interpolate across a jump
  return wrap_2pi(a0 + 0.5 * step);
}

model::Vector3 vlp16_direction(double azimuth_rad, std::size_t channel) {
  const double w = kVlp16ElevationRad[channel];
  return {std::cos(w) * std::cos(azimuth_rad), -std::cos(w) * std::sin(azimuth_rad), std::sin(w)};
}

void vlp16_points(const Vlp16Packet& packet, std::vector<hal::LidarPoint>& points) {
  for (std::size_t f = 0; f < kVlp16FiringsPerPacket; ++f) {
    const double az = vlp16_firing_azimuth(packet, f);
    const auto& block = packet.blocks[f / 2];
    for (std::size_t c = 0; c < kVlp16Lasers; ++c) {
      const std::size_t ch = (f % 2) * kVlp16Lasers + c;
      const double r = block.distance_m[ch];
      if (r <= 0.0) continue;
      const model::Vector3 p = r * vlp16_direction(az, c);
      points.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z()), static_cast<float>(block.reflectivity[ch]),
                        kVlp16Ring[c]});
    }
  }
}

bool Vlp16ScanAssembler::add(const Vlp16Packet& packet, hal::Time stamp,
                             const model::Transform& site_T_sensor) {
  const double az = packet.blocks[0].azimuth_rad;
  bool completed = false;
  if (last_azimuth_ >= 0.0 && az < last_azimuth_ && !current_.firings.empty()) {
    current_.sensor_id = sensor_id_;
    completed_ = std::move(current_);
    current_ = {};
    completed = true;
  }
  last_azimuth_ = az;
  if (current_.firings.empty()) current_.start = stamp;
  current_.end = stamp;
  hal::LidarFiring firing;
  firing.stamp = stamp;
  firing.sensor_in_site = site_T_sensor;
  firing.first_point = static_cast<std::uint32_t>(current_.points.size());
  vlp16_points(packet, current_.points);
  firing.point_count = static_cast<std::uint32_t>(current_.points.size()) - firing.first_point;
  current_.firings.push_back(firing);
  return completed;
}

bool Vlp16ScanAssembler::take_scan(hal::LidarScan& scan) {
  if (!completed_) return false;
  scan = std::move(*completed_);
  completed_.reset();
  return true;
}

}  // namespace drystone::sim

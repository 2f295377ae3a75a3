// VLP-16 packets: byte layout, strict decoding, and a simulated scan of a known scene (plane + box)
// decoding to points on the true surfaces within the range noise.
#include "drystone/sim/simulated_vlp16.hpp"
#include "drystone/sim/vlp16.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace ds = drystone::sim;
namespace dm = drystone::model;
using dm::Vector3;

namespace {

ds::Vlp16Packet sample_packet() {
  ds::Vlp16Packet p;
  for (std::size_t b = 0; b < ds::kVlp16Blocks; ++b) {
    p.blocks[b].azimuth_rad = (359.0 + 0.4 * b) * M_PI / 180.0;  // wraps past 0 mid-packet
    for (std::size_t c = 0; c < ds::kVlp16ChannelsPerBlock; ++c) {
      p.blocks[b].distance_m[c] = 0.002 * (1 + b * 32 + c);
      p.blocks[b].reflectivity[c] = static_cast<std::uint8_t>(c * 7);
    }
  }
  p.timestamp_us = 3599999999u;
  return p;
}

dm::TriangleMesh box_mesh(const Vector3& h) {
  dm::TriangleMesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.emplace_back((i & 1) ? h.x() : -h.x(), (i & 2) ? h.y() : -h.y(),
                            (i & 4) ? h.z() : -h.z());
  m.faces = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
             {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

}  // namespace

TEST(Vlp16Packet, LayoutIsTheSensors) {
  ds::Vlp16Bytes bytes;
  ds::encode_vlp16_packet(sample_packet(), bytes);
  EXPECT_EQ(bytes.size(), 1206u);
  for (std::size_t b = 0; b < 12; ++b) {
    EXPECT_EQ(bytes[b * 100], 0xFF);
    EXPECT_EQ(bytes[b * 100 + 1], 0xEE);
  }
  // Block 0 azimuth 359.00 deg = 35900 = 0x8C3C little-endian; channel 0 distance 1 unit.
  EXPECT_EQ(bytes[2], 0x3C);
  EXPECT_EQ(bytes[3], 0x8C);
  EXPECT_EQ(bytes[4], 1);
  EXPECT_EQ(bytes[5], 0);
  EXPECT_EQ(bytes[1204], 0x37);
  EXPECT_EQ(bytes[1205], 0x22);
  EXPECT_EQ(bytes[1200] | bytes[1201] << 8 | bytes[1202] << 16 | std::uint32_t(bytes[1203]) << 24,
            3599999999u);
}

TEST(Vlp16Packet, RoundTrips) {
  const ds::Vlp16Packet in = sample_packet();
  ds::Vlp16Bytes bytes;
  ds::encode_vlp16_packet(in, bytes);
  ds::Vlp16Packet out;
  ASSERT_TRUE(ds::decode_vlp16_packet(bytes, out).ok());
  EXPECT_EQ(out.timestamp_us, in.timestamp_us);
  for (std::size_t b = 0; b < 12; ++b) {
    EXPECT_NEAR(out.blocks[b].azimuth_rad, std::fmod(in.blocks[b].azimuth_rad, 2 * M_PI), 1e-4);
    for (std::size_t c = 0; c < 32; ++c) {
      EXPECT_NEAR(out.blocks[b].distance_m[c], in.blocks[b].distance_m[c], 1e-9);
      EXPECT_EQ(out.blocks[b].reflectivity[c], in.blocks[b].reflectivity[c]);
    }
  }
  // Interpolated second firing across the 0-degree wrap: half-way between 359.0 and 359.4.
  EXPECT_NEAR(ds::vlp16_firing_azimuth(out, 1), 359.2 * M_PI / 180.0, 1e-4);
  EXPECT_NEAR(ds::vlp16_firing_azimuth(out, 5), std::fmod(360.0, 360.0) * M_PI / 180.0 + 0.0, 1e-4);
}

TEST(Vlp16Packet, RejectsMalformedPacketsWithoutTouchingTheOutput) {
  ds::Vlp16Bytes bytes;
  ds::encode_vlp16_packet(sample_packet(), bytes);
  ds::Vlp16Packet out;
  out.timestamp_us = 42;
  // Every length but 1206, including empty and one byte short/long (read from a larger buffer).
  std::vector<std::uint8_t> longer(bytes.begin(), bytes.end());
  longer.push_back(0);
  EXPECT_EQ(ds::decode_vlp16_packet(std::span(longer.data(), 1205), out).status,
            ds::Vlp16DecodeStatus::kWrongLength);
  EXPECT_EQ(ds::decode_vlp16_packet(longer, out).status, ds::Vlp16DecodeStatus::kWrongLength);
  EXPECT_EQ(ds::decode_vlp16_packet({}, out).status, ds::Vlp16DecodeStatus::kWrongLength);
  auto bad = bytes;
  bad[700] = 0xFE;  // block 7 flag
  const auto r = ds::decode_vlp16_packet(bad, out);
  EXPECT_EQ(r.status, ds::Vlp16DecodeStatus::kBadBlockFlag);
  EXPECT_EQ(r.offset, 700u);
  bad = bytes;
  bad[302] = 0xA0;  // azimuth 0x8CA0 = 36000
  bad[303] = 0x8C;
  EXPECT_EQ(ds::decode_vlp16_packet(bad, out).status, ds::Vlp16DecodeStatus::kBadAzimuth);
  bad = bytes;
  bad[1205] = 0x21;  // HDL-32E product id
  EXPECT_EQ(ds::decode_vlp16_packet(bad, out).status, ds::Vlp16DecodeStatus::kBadFactoryBytes);
  bad = bytes;
  bad[1204] = 0x00;
  EXPECT_EQ(ds::decode_vlp16_packet(bad, out).status, ds::Vlp16DecodeStatus::kBadFactoryBytes);
  EXPECT_EQ(out.timestamp_us, 42u);
}

TEST(Vlp16Packet, LaserTableIsMinus15ToPlus15InTwoDegreeSteps) {
  std::array<double, 16> sorted{};
  for (std::size_t c = 0; c < 16; ++c) sorted[ds::kVlp16Ring[c]] = ds::kVlp16ElevationRad[c];
  for (std::size_t r = 0; r < 16; ++r)
    EXPECT_NEAR(sorted[r], (-15.0 + 2.0 * r) * M_PI / 180.0, 1e-12);
  // Azimuth 90 deg is clockwise: towards -y.
  const Vector3 d = ds::vlp16_direction(M_PI / 2, 1);  // channel 1: +1 deg
  EXPECT_NEAR(d.y(), -std::cos(M_PI / 180.0), 1e-12);
}

TEST(SimulatedVlp16, KnownSceneDecodesToTrueSurfacesWithinNoise) {
  // Ground plane z = 0 (a large box top) and a 1 m cube centred at (4, 0, 0.5). Sensor at 2 m.
  dm::RayCaster scene;
  dm::Transform plane_pose = dm::Transform::Identity();
  plane_pose.translation() = Vector3(0, 0, -0.5);
  scene.add_mesh(box_mesh({40, 40, 0.5}), plane_pose);
  dm::Transform box_pose = dm::Transform::Identity();
  box_pose.translation() = Vector3(4, 0, 0.5);
  const auto box_id = scene.add_mesh(box_mesh({0.5, 0.5, 0.5}), box_pose);
  scene.commit();
  const double sigma = 0.01;
  ds::Vlp16Config cfg;
  cfg.range_noise_m = sigma;
  cfg.seed = 3;
  ds::SimulatedVlp16 lidar("test", cfg, drystone::hal::Time{0});
  dm::Transform sensor = dm::Transform::Identity();
  sensor.translation() = Vector3(0, 0, 2.0);
  std::vector<ds::Vlp16Bytes> packets;
  lidar.advance(drystone::hal::from_seconds(0.1), sensor, sensor, scene,
                packets);          // one revolution
  ASSERT_GE(packets.size(), 70u);  // 1808 firings / 24
  ds::Vlp16ScanAssembler assembler("test");
  std::vector<drystone::hal::LidarPoint> points;
  for (const auto& bytes : packets) {
    ds::Vlp16Packet p;
    ASSERT_TRUE(ds::decode_vlp16_packet(bytes, p).ok());
    ds::vlp16_points(p, points);
  }
  std::size_t on_plane = 0, on_box = 0, off = 0;
  double sum_sq = 0.0;
  for (const auto& lp : points) {
    const Vector3 p = sensor * Vector3(lp.x, lp.y, lp.z);
    const Vector3 local = p - Vector3(4, 0, 0.5);
    const double box_dist = (local.cwiseAbs() - Vector3(0.5, 0.5, 0.5)).maxCoeff();
    const double plane_dist = std::abs(p.z());
    const double d = std::min(std::abs(box_dist), plane_dist);
    // 2 mm quantisation + noise along the ray: |d| <= range error.
    if (d > 5 * sigma) ++off;
    sum_sq += d * d;
    (std::abs(box_dist) < plane_dist ? on_box : on_plane)++;
  }
  EXPECT_GT(on_plane, 10000u);  // 16 lasers x 1800 firings, the lower 8 hit the ground
  EXPECT_GT(on_box, 50u);
  EXPECT_LE(off, points.size() / 1000);
  EXPECT_LT(std::sqrt(sum_sq / points.size()), 1.5 * sigma);
  (void)box_id;
}

TEST(SimulatedVlp16, SameSeedSameBytes) {
  dm::RayCaster scene;
  scene.add_mesh(box_mesh({20, 20, 0.5}), dm::Transform(Eigen::Translation3d(0, 0, -0.5)));
  scene.commit();
  auto run = [&](std::uint64_t seed) {
    ds::Vlp16Config cfg;
    cfg.seed = seed;
    ds::SimulatedVlp16 lidar("a", cfg, drystone::hal::Time{0});
    std::vector<ds::Vlp16Bytes> packets;
    const dm::Transform s(Eigen::Translation3d(0, 0, 2));
    lidar.advance(drystone::hal::from_seconds(0.02), s, s, scene, packets);
    return packets;
  };
  EXPECT_EQ(run(1), run(1));
  EXPECT_NE(run(1), run(2));
}

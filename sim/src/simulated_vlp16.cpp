#include "drystone/sim/simulated_vlp16.hpp"

#include "drystone/model/assert.hpp"

#include <Eigen/Geometry>

#include <cmath>

namespace drystone::sim {

SimulatedVlp16::SimulatedVlp16(std::string sensor_id, Vlp16Config config, hal::Time start)
    : sensor_id_(std::move(sensor_id)), config_(config), time_(start), rng_(config.seed) {
  DRYSTONE_DEMAND(config_.rotation_hz > 0.0, "VLP-16 rotation rate must be > 0");
  period_ = hal::from_seconds(kVlp16FiringPeriod_s);
  azimuth_ = config_.start_azimuth_rad;
  reflectivity_ = [](model::GeometryId) { return std::uint8_t{50}; };
}

void SimulatedVlp16::advance(hal::Time until, const model::Transform& site_T_start,
                             const model::Transform& site_T_end, const model::RayCaster& scene,
                             std::vector<Vlp16Bytes>& packets) {
  const hal::Time t0 = time_;
  const double span = hal::to_seconds(until - t0);
  if (span <= 0.0) return;
  const Eigen::Quaterniond q0(site_T_start.linear()), q1(site_T_end.linear());
  const double dazimuth = 2.0 * M_PI * config_.rotation_hz * kVlp16FiringPeriod_s;

  // Collect all firings of the interval, cast them as one batch, then fill packets in order.
  std::vector<double> azimuths;
  std::vector<hal::Time> stamps;
  while (time_ + period_ <= until) {
    time_ += period_;
    azimuth_ = std::fmod(azimuth_ + dazimuth, 2.0 * M_PI);
    azimuths.push_back(azimuth_);
    stamps.push_back(time_);
  }
  rays_.resize(azimuths.size() * kVlp16Lasers);
  hits_.resize(rays_.size());
  for (std::size_t f = 0; f < azimuths.size(); ++f) {
    const double s = hal::to_seconds(stamps[f] - t0) / span;
    model::Transform pose = model::Transform::Identity();
    pose.linear() = q0.slerp(s, q1).toRotationMatrix();
    pose.translation() = (1.0 - s) * site_T_start.translation() + s * site_T_end.translation();
    for (std::size_t c = 0; c < kVlp16Lasers; ++c) {
      model::Ray& ray = rays_[f * kVlp16Lasers + c];
      ray.origin = pose.translation();
      ray.direction = pose.linear() * vlp16_direction(azimuths[f], c);
      ray.min_distance = config_.min_range_m;
      ray.max_distance = config_.max_range_m;
    }
  }
  if (!rays_.empty()) scene.cast(rays_, hits_);

  for (std::size_t f = 0; f < azimuths.size(); ++f) {
    if (firing_in_packet_ == 0) {
      packet_ = {};
      // Microseconds past the hour of the packet's first firing, from the sim clock.
      const auto us = std::chrono::duration_cast<std::chrono::microseconds>(stamps[f]).count();
      packet_.timestamp_us = static_cast<std::uint32_t>(us % 3600000000LL);
    }
    auto& block = packet_.blocks[firing_in_packet_ / 2];
    if (firing_in_packet_ % 2 == 0) block.azimuth_rad = azimuths[f];
    for (std::size_t c = 0; c < kVlp16Lasers; ++c) {
      const model::RayHit& hit = hits_[f * kVlp16Lasers + c];
      const std::size_t ch = (firing_in_packet_ % 2) * kVlp16Lasers + c;
      if (!hit.hit()) continue;
      const double r = hit.distance + config_.range_noise_m * noise_(rng_);
      if (r < config_.min_range_m || r > config_.max_range_m) continue;
      block.distance_m[ch] = r;
      block.reflectivity[ch] = reflectivity_(hit.geometry);
    }
    if (++firing_in_packet_ == kVlp16FiringsPerPacket) {
      packets.emplace_back();
      encode_vlp16_packet(packet_, packets.back());
      ++packets_sent_;
      firing_in_packet_ = 0;
    }
  }
}

void SimulatedVlp16::skip(hal::Time until) {
  if (until <= time_) return;
  const double dazimuth = 2.0 * M_PI * config_.rotation_hz * kVlp16FiringPeriod_s;
  const auto firings = (until - time_) / period_;
  time_ += firings * period_;
  azimuth_ = std::fmod(azimuth_ + static_cast<double>(firings) * dazimuth, 2.0 * M_PI);
  firing_in_packet_ = 0;
}

}  // namespace drystone::sim

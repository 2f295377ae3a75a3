#pragma once
/// @file simulated_vlp16.hpp
/// A simulated VLP-16: 16 lasers at -15..+15 deg (2 deg steps), spinning at `rotation_hz`
/// (10 Hz: ~0.2 deg between firings), casting rays into a model::RayCaster scene with seeded
/// Gaussian range noise, and emitting real 1206-byte data packets (vlp16.hpp).
///
/// Time: the sensor keeps its own firing clock (sim time, ns). advance() fires every firing
/// sequence in (last, until], with the sensor pose interpolated between the poses given for the
/// start and the end of the interval (so a slewing cabin de-skews correctly).
/// Determinism: the same seed and the same calls give the same bytes.
/// Thread-safety: not thread-safe; the scene must be committed and not modified during advance().

#include "drystone/hal/time.hpp"
#include "drystone/model/geometry.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/sim/vlp16.hpp"

#include <cstdint>
#include <functional>
#include <random>
#include <string>
#include <vector>

namespace drystone::sim {

struct Vlp16Config {
  double rotation_hz{10.0};    ///< spin rate (5..20 Hz on the real sensor)
  double range_noise_m{0.01};  ///< 1-sigma Gaussian range noise
  double min_range_m{0.4};     ///< closer returns are dropped (the sensor's blind zone)
  double max_range_m{100.0};
  double start_azimuth_rad{0.0};
  std::uint64_t seed{1};
};

/// Reflectivity of a hit geometry (0..255); the default returns 50 for everything.
using ReflectivityFn = std::function<std::uint8_t(model::GeometryId)>;

class SimulatedVlp16 {
 public:
  SimulatedVlp16(std::string sensor_id, Vlp16Config config, hal::Time start);

  const std::string& sensor_id() const { return sensor_id_; }
  const Vlp16Config& config() const { return config_; }
  void set_reflectivity(ReflectivityFn fn) { reflectivity_ = std::move(fn); }

  /// Fires every sequence up to `until`; site_T_sensor_start/end are the sensor poses at the
  /// previous call's `until` and at this one's. Every completed packet is appended to `packets`.
  void advance(hal::Time until, const model::Transform& site_T_sensor_start,
               const model::Transform& site_T_sensor_end, const model::RayCaster& scene,
               std::vector<Vlp16Bytes>& packets);

  /// Spins on to `until` without casting or emitting anything (nobody listens): the firing clock
  /// and azimuth advance as in advance(), a partly filled packet is dropped. Cheap.
  void skip(hal::Time until);

  hal::Time time() const { return time_; }
  std::uint64_t packets_sent() const { return packets_sent_; }

 private:
  std::string sensor_id_;
  Vlp16Config config_;
  ReflectivityFn reflectivity_;
  hal::Time time_{0};    // time of the last fired sequence
  hal::Time period_{0};  // firing period
  double azimuth_{0.0};
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_{0.0, 1.0};
  Vlp16Packet packet_;
  std::size_t firing_in_packet_{0};
  std::uint64_t packets_sent_{0};
  std::vector<model::Ray> rays_;
  std::vector<model::RayHit> hits_;
};

}  // namespace drystone::sim

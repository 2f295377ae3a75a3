#pragma once
/// @file lidar_scanner.hpp
/// TEST SUPPORT ONLY: a small VLP-16-like scanner over model::RayCaster (16 lasers at -15..+15 deg
/// in 2 deg steps, 0.2 deg azimuth, seeded Gaussian range noise) and a two-sensor cabin-roof rig.
/// Stands in for sim/'s simulated VLP-16s until they land; keep it small so it can be swapped.

#include "drystone/model/raycast.hpp"
#include "drystone/model/point_cloud.hpp"

#include <random>
#include <vector>

namespace drystone::perception::testing {

struct LidarPattern {
  int lasers{16};
  double min_elevation_rad{-15.0 * M_PI / 180.0};
  double max_elevation_rad{15.0 * M_PI / 180.0};
  double azimuth_step_rad{0.2 * M_PI / 180.0};
  double azimuth_min_rad{-M_PI};  ///< window in the sensor frame (tests narrow it to save rays)
  double azimuth_max_rad{M_PI};
  double min_range_m{0.5};
  double max_range_m{100.0};
  double range_noise_m{0.01};  ///< 1-sigma, along the beam
};

/// One revolution from `site_T_sensor`; returns the hit points in the site frame (true geometry
/// plus range noise). `hit_geometry`, if given, receives the geometry id of each point.
model::PointCloud scan(const model::RayCaster& caster, const model::Transform& site_T_sensor,
                       const LidarPattern& pattern, std::mt19937_64& rng,
                       std::vector<model::GeometryId>* hit_geometry = nullptr);

/// Two VLP-16s on the cabin roof, about 3 m above the ground at the slew axis: one tilted 25 deg
/// down looking forward-left (ground from ~3.6 m), one level looking forward-right.
struct CabinRig {
  std::vector<model::Transform> cabin_T_sensor;
  static CabinRig heap_like();
  /// site_T_cabin = site_T_base * Rz(slew).
  std::vector<model::Transform> site_T_sensors(const model::Transform& site_T_base, double slew_rad) const;
};

}  // namespace drystone::perception::testing

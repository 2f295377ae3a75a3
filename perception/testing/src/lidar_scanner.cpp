#include "drystone/perception/testing/lidar_scanner.hpp"

#include <cmath>

namespace drystone::perception::testing {

model::PointCloud scan(const model::RayCaster& caster, const model::Transform& site_T_sensor, const LidarPattern& pattern,
                       std::mt19937_64& rng, std::vector<model::GeometryId>* hit_geometry) {
  std::vector<model::Ray> rays;
  const int columns = static_cast<int>(std::floor((pattern.azimuth_max_rad - pattern.azimuth_min_rad) / pattern.azimuth_step_rad));
  rays.reserve(std::size_t(columns) * pattern.lasers);
  for (int c = 0; c < columns; ++c) {
    const double az = pattern.azimuth_min_rad + c * pattern.azimuth_step_rad;
    for (int l = 0; l < pattern.lasers; ++l) {
      const double el = pattern.min_elevation_rad +
                        (pattern.max_elevation_rad - pattern.min_elevation_rad) * l / std::max(1, pattern.lasers - 1);
      const model::Vector3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      model::Ray ray;
      ray.origin = site_T_sensor.translation();
      ray.direction = site_T_sensor.linear() * d;
      ray.min_distance = pattern.min_range_m;
      ray.max_distance = pattern.max_range_m;
      rays.push_back(ray);
    }
  }
  std::vector<model::RayHit> hits(rays.size());
  caster.cast(rays, hits);
  std::normal_distribution<double> noise(0.0, pattern.range_noise_m);
  model::PointCloud out;
  out.reserve(hits.size());
  if (hit_geometry) hit_geometry->clear();
  for (std::size_t i = 0; i < hits.size(); ++i) {
    if (!hits[i].hit()) continue;
    const double range = hits[i].distance + noise(rng);
    out.push_back(model::Vector3(rays[i].origin + range * rays[i].direction.normalized()));
    if (hit_geometry) hit_geometry->push_back(hits[i].geometry);
  }
  return out;
}

CabinRig CabinRig::heap_like() {
  CabinRig rig;
  rig.cabin_T_sensor.push_back(model::make_transform({0.6, 0.5, 3.0}, 0.0, 25.0 * M_PI / 180.0, 30.0 * M_PI / 180.0));
  rig.cabin_T_sensor.push_back(model::make_transform({0.6, -0.5, 3.0}, 0.0, 0.0, -30.0 * M_PI / 180.0));
  return rig;
}

std::vector<model::Transform> CabinRig::site_T_sensors(const model::Transform& site_T_base, double slew_rad) const {
  std::vector<model::Transform> out;
  const model::Transform site_T_cabin = site_T_base * model::make_transform(model::Vector3::Zero(), 0.0, 0.0, slew_rad);
  for (const auto& t : cabin_T_sensor) out.push_back(site_T_cabin * t);
  return out;
}

}  // namespace drystone::perception::testing

#pragma once
// Fixtures for the wall-metrics and build-output tests: box stones with exact mass properties,
// flat terrain and a straight vertical target wall, built from the model types only.

#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/settle.hpp"

#include <deque>
#include <string>
#include <vector>

namespace drystone::planner::test {

inline model::TriangleMesh box_mesh(const model::Vector3& half) {
  return model::box_mesh(half);
}

/// A box stone centred on its frame, with exact box mass properties.
inline model::Stone box_stone(std::string id, const model::Vector3& size) {
  model::Stone stone;
  stone.id = std::move(id);
  stone.mesh = box_mesh(0.5 * size);
  auto& mp = stone.mass_properties;
  mp.volume = size.prod();
  mp.mass = stone.density_kg_m3 * mp.volume;
  const double a2 = size.x() * size.x(), b2 = size.y() * size.y(), c2 = size.z() * size.z();
  mp.inertia = model::Matrix3::Zero();
  mp.inertia(0, 0) = mp.mass * (b2 + c2) / 12.0;
  mp.inertia(1, 1) = mp.mass * (a2 + c2) / 12.0;
  mp.inertia(2, 2) = mp.mass * (a2 + b2) / 12.0;
  return stone;
}

/// Flat terrain at z = 0 over [-half, half]^2.
inline model::Heightfield flat_terrain(double half = 6.0, double cell = 0.25) {
  const auto n = static_cast<std::size_t>(2.0 * half / cell) + 1;
  return model::Heightfield(Eigen::Vector2d(-half, -half), cell, n, n,
                            std::vector<double>(n * n, 0.0));
}

inline model::Transform at(double x, double y, double z, double yaw = 0.0, double roll = 0.0) {
  model::Transform t = model::Transform::Identity();
  t.linear() = (Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()) *
                Eigen::AngleAxisd(roll, model::Vector3::UnitX()))
                   .toRotationMatrix();
  t.translation() = model::Vector3(x, y, z);
  return t;
}

/// Straight vertical wall along x from -length/2 to length/2 (rotated by `yaw` about the origin),
/// `width` thick, `height` high above the flat terrain.
inline model::WallSpec straight_wall(double length = 5.0, double width = 1.0, double height = 1.5,
                                     double yaw = 0.0) {
  model::WallSpec spec;
  spec.kind = model::WallSpec::Kind::kParametric;
  const Eigen::Vector2d d(std::cos(yaw), std::sin(yaw));
  spec.centreline_m = {-0.5 * length * d, 0.5 * length * d};
  spec.height_m = height;
  spec.base_width_m = width;
  spec.top_width_m = width;
  return spec;
}

/// Owns stones and their placements (PlacedStone points into `stones`, hence the deque).
struct Wall {
  std::deque<model::Stone> stones;
  std::vector<physics::PlacedStone> placed;

  void add(const model::Vector3& size, const model::Transform& pose) {
    stones.push_back(box_stone("s" + std::to_string(stones.size()), size));
    placed.push_back({&stones.back(), pose});
  }
  /// Boxes `size` side by side along the wall's x from -length/2, bottom at z, centred on y
  /// (all in the wall frame `site_T_wall`).
  void course(double length, const model::Vector3& size, double z, double y = 0.0,
              const model::Transform& site_T_wall = model::Transform::Identity()) {
    for (double x = -0.5 * length + 0.5 * size.x(); x < 0.5 * length; x += size.x())
      add(size, site_T_wall * at(x, y, z + 0.5 * size.z()));
  }
};

}  // namespace drystone::planner::test

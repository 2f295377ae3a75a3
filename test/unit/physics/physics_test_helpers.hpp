#pragma once
// Shared fixtures for the physics tests and benchmark: box stones with exact mass properties
// and flat terrain, built from the model types only.

#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/world.hpp"

#include <string>
#include <vector>

namespace drystone::physics::test {

inline model::TriangleMesh box_mesh(const model::Vector3& half) {
  return model::box_mesh(half);
}

/// A box stone in its own frame (centre at the origin), with exact box mass properties.
inline model::Stone box_stone(std::string id, const model::Vector3& size,
                              double density = model::kGneissDensity_kg_m3) {
  model::Stone stone;
  stone.id = std::move(id);
  stone.mesh = box_mesh(0.5 * size);
  stone.density_kg_m3 = density;
  auto& mp = stone.mass_properties;
  mp.volume = size.prod();
  mp.mass = density * mp.volume;
  mp.center_of_mass = model::Vector3::Zero();
  const double a2 = size.x() * size.x();
  const double b2 = size.y() * size.y();
  const double c2 = size.z() * size.z();
  mp.inertia = model::Matrix3::Zero();
  mp.inertia(0, 0) = mp.mass * (b2 + c2) / 12.0;
  mp.inertia(1, 1) = mp.mass * (a2 + c2) / 12.0;
  mp.inertia(2, 2) = mp.mass * (a2 + b2) / 12.0;
  return stone;
}

/// Flat terrain at z = height over [-half, half]^2.
inline model::Heightfield flat_terrain(double half = 5.0, double cell = 0.5, double height = 0.0) {
  const auto n = static_cast<std::size_t>(2.0 * half / cell) + 1;
  return model::Heightfield(Eigen::Vector2d(-half, -half), cell, n, n,
                            std::vector<double>(n * n, height));
}

inline model::Transform at(double x, double y, double z, double roll = 0.0, double pitch = 0.0,
                           double yaw = 0.0) {
  model::Transform t = model::Transform::Identity();
  t.linear() = (Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()) *
                Eigen::AngleAxisd(pitch, model::Vector3::UnitY()) *
                Eigen::AngleAxisd(roll, model::Vector3::UnitX()))
                   .toRotationMatrix();
  t.translation() = model::Vector3(x, y, z);
  return t;
}

/// Lowest z of a mesh under a pose.
inline double lowest_z(const model::TriangleMesh& mesh, const model::Transform& pose) {
  double z = 1e9;
  for (const auto& v : mesh.vertices) z = std::min(z, (pose * v).z());
  return z;
}

}  // namespace drystone::physics::test

#pragma once
/// @file terrain.hpp
/// The terrain as a regular heightfield in the site frame (ENU, z up, metres).

#include "drystone/model/mesh.hpp"

#include <cstdint>
#include <vector>

namespace drystone::model {

/// Heights z(x, y) on a regular grid. Sample (i, j) sits at origin + (i * cell, j * cell);
/// heights are row-major with i (x) fastest: heights[j * columns + i].
class Heightfield {
 public:
  Heightfield() = default;
  /// Precondition (DEMAND): columns, rows >= 2, cell_size > 0, heights.size() == columns * rows.
  Heightfield(Eigen::Vector2d origin, double cell_size, std::size_t columns, std::size_t rows,
              std::vector<double> heights);

  /// Flat terrain at z = 0 with seeded fractal roughness of the given standard deviation (m) and
  /// dominant wavelength (m), covering [center - size/2, center + size/2].
  static Heightfield rough_plane(Eigen::Vector2d center, Eigen::Vector2d size, double cell_size,
                                 double roughness_m, double wavelength_m, std::uint64_t seed);

  /// Bilinear height at (x, y); outside the grid the nearest edge value.
  double height_at(double x, double y) const;
  /// Upward unit normal at (x, y) from the bilinear gradient.
  Vector3 normal_at(double x, double y) const;

  Eigen::Vector2d origin() const { return origin_; }
  double cell_size() const { return cell_size_; }
  std::size_t columns() const { return columns_; }
  std::size_t rows() const { return rows_; }
  const std::vector<double>& heights() const { return heights_; }
  double height(std::size_t i, std::size_t j) const { return heights_[j * columns_ + i]; }
  Aabb bounds() const;

  /// Triangulated surface (two triangles per cell, normals up). Open mesh.
  TriangleMesh to_mesh() const;

 private:
  Eigen::Vector2d origin_{Eigen::Vector2d::Zero()};
  double cell_size_{1.0};
  std::size_t columns_{0};
  std::size_t rows_{0};
  std::vector<double> heights_;
};

}  // namespace drystone::model

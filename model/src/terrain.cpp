#include "drystone/model/terrain.hpp"

#include "drystone/model/assert.hpp"

#include <algorithm>
#include <cmath>
#include <random>

namespace drystone::model {

Heightfield::Heightfield(Eigen::Vector2d origin, double cell_size, std::size_t columns,
                         std::size_t rows, std::vector<double> heights)
    : origin_(origin), cell_size_(cell_size), columns_(columns), rows_(rows),
      heights_(std::move(heights)) {
  DRYSTONE_DEMAND(columns_ >= 2 && rows_ >= 2, "heightfield needs at least 2x2 samples");
  DRYSTONE_DEMAND(cell_size_ > 0.0, "heightfield cell size must be positive");
  DRYSTONE_DEMAND(heights_.size() == columns_ * rows_, "heightfield sample count mismatch");
}

Heightfield Heightfield::rough_plane(Eigen::Vector2d center, Eigen::Vector2d size, double cell_size,
                                     double roughness_m, double wavelength_m, std::uint64_t seed) {
  const auto columns = static_cast<std::size_t>(std::ceil(size.x() / cell_size)) + 1;
  const auto rows = static_cast<std::size_t>(std::ceil(size.y() / cell_size)) + 1;
  const Eigen::Vector2d origin = center - 0.5 * size;
  std::vector<double> heights(columns * rows, 0.0);
  if (roughness_m > 0.0) {
    // Sum of random-phase plane waves over three octaves (an fBm-like surface); cheap, smooth,
    // seeded, and its standard deviation is normalised to roughness_m below.
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    struct Wave {
      Eigen::Vector2d k;
      double phase, amplitude;
    };
    std::vector<Wave> waves;
    for (int octave = 0; octave < 3; ++octave) {
      const double wavelength = wavelength_m / std::pow(2.0, octave);
      for (int n = 0; n < 6; ++n) {
        const double angle = 2.0 * M_PI * unit(rng);
        const double k = 2.0 * M_PI / (wavelength * (0.75 + 0.5 * unit(rng)));
        waves.push_back({k * Eigen::Vector2d(std::cos(angle), std::sin(angle)),
                         2.0 * M_PI * unit(rng), std::pow(0.5, octave)});
      }
    }
    double sum = 0.0, sum_sq = 0.0;
    for (std::size_t j = 0; j < rows; ++j) {
      for (std::size_t i = 0; i < columns; ++i) {
        const Eigen::Vector2d p = origin + cell_size * Eigen::Vector2d(double(i), double(j));
        double h = 0.0;
        for (const auto& w : waves) h += w.amplitude * std::sin(w.k.dot(p) + w.phase);
        heights[j * columns + i] = h;
        sum += h;
        sum_sq += h * h;
      }
    }
    const double n = static_cast<double>(heights.size());
    const double mean = sum / n;
    const double stddev = std::sqrt(std::max(sum_sq / n - mean * mean, 1e-30));
    for (auto& h : heights) h = (h - mean) * roughness_m / stddev;
  }
  return Heightfield(origin, cell_size, columns, rows, std::move(heights));
}

double Heightfield::height_at(double x, double y) const {
  const double u = std::clamp((x - origin_.x()) / cell_size_, 0.0, double(columns_ - 1));
  const double v = std::clamp((y - origin_.y()) / cell_size_, 0.0, double(rows_ - 1));
  const auto i = std::min(static_cast<std::size_t>(u), columns_ - 2);
  const auto j = std::min(static_cast<std::size_t>(v), rows_ - 2);
  const double fu = u - double(i), fv = v - double(j);
  return (1 - fu) * (1 - fv) * height(i, j) + fu * (1 - fv) * height(i + 1, j) +
         (1 - fu) * fv * height(i, j + 1) + fu * fv * height(i + 1, j + 1);
}

Vector3 Heightfield::normal_at(double x, double y) const {
  const double e = 0.5 * cell_size_;
  const double dx = (height_at(x + e, y) - height_at(x - e, y)) / (2 * e);
  const double dy = (height_at(x, y + e) - height_at(x, y - e)) / (2 * e);
  return Vector3(-dx, -dy, 1.0).normalized();
}

Aabb Heightfield::bounds() const {
  Aabb box;
  const auto [lo, hi] = std::minmax_element(heights_.begin(), heights_.end());
  box.extend(Vector3(origin_.x(), origin_.y(), *lo));
  box.extend(Vector3(origin_.x() + cell_size_ * double(columns_ - 1),
                     origin_.y() + cell_size_ * double(rows_ - 1), *hi));
  return box;
}

TriangleMesh Heightfield::to_mesh() const {
  TriangleMesh mesh;
  mesh.vertices.reserve(columns_ * rows_);
  for (std::size_t j = 0; j < rows_; ++j)
    for (std::size_t i = 0; i < columns_; ++i)
      mesh.vertices.emplace_back(origin_.x() + cell_size_ * double(i),
                                 origin_.y() + cell_size_ * double(j), height(i, j));
  for (std::size_t j = 0; j + 1 < rows_; ++j) {
    for (std::size_t i = 0; i + 1 < columns_; ++i) {
      const auto a = static_cast<std::int32_t>(j * columns_ + i);
      const auto b = a + 1;
      const auto c = a + static_cast<std::int32_t>(columns_);
      const auto d = c + 1;
      mesh.faces.push_back({a, b, d});
      mesh.faces.push_back({a, d, c});
    }
  }
  return mesh;
}

}  // namespace drystone::model

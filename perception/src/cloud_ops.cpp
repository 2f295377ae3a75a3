#include "cloud_ops.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace drystone::perception::detail {

std::uint64_t voxel_key(const Eigen::Vector3d& p, double voxel_m) {
  constexpr std::int64_t kOffset = 1 << 20;
  constexpr std::uint64_t kMask = (1u << 21) - 1;
  auto cell = [&](double v) {
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::floor(v / voxel_m)) + kOffset) & kMask;
  };
  return cell(p.x()) | (cell(p.y()) << 21) | (cell(p.z()) << 42);
}

model::PointCloud voxel_downsample(const model::PointCloud& cloud, double voxel_m) {
  struct Cell {
    Eigen::Vector3d sum{Eigen::Vector3d::Zero()};
    std::uint32_t count{0};
    std::size_t order{0};
  };
  std::unordered_map<std::uint64_t, Cell> cells;
  cells.reserve(cloud.size());
  for (const auto& p : cloud) {
    const Eigen::Vector3d v = p.as_vector();
    auto [it, inserted] = cells.try_emplace(voxel_key(v, voxel_m));
    if (inserted) it->second.order = cells.size() - 1;
    it->second.sum += v;
    ++it->second.count;
  }
  // First-seen order keeps the output independent of the hash table's iteration order.
  std::vector<const Cell*> ordered(cells.size());
  for (const auto& [key, cell] : cells) ordered[cell.order] = &cell;
  model::PointCloud out;
  out.reserve(ordered.size());
  for (const Cell* c : ordered) out.push_back(model::Vector3(c->sum / double(c->count)));
  return out;
}

SurfaceSamples sample_surface(const model::TriangleMesh& mesh, std::size_t count, std::uint64_t seed) {
  SurfaceSamples out;
  std::vector<double> cumulative(mesh.faces.size());
  double total = 0.0;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    total += mesh.face_area(f);
    cumulative[f] = total;
  }
  if (total <= 0.0) return out;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  out.points.reserve(count);
  out.normals.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    const double r = unit(rng) * total;
    const auto f = std::min<std::size_t>(std::lower_bound(cumulative.begin(), cumulative.end(), r) - cumulative.begin(),
                                         mesh.faces.size() - 1);
    double a = unit(rng), b = unit(rng);
    if (a + b > 1.0) {
      a = 1.0 - a;
      b = 1.0 - b;
    }
    const auto& face = mesh.faces[f];
    const model::Vector3& v0 = mesh.vertices[face[0]];
    out.points.push_back(v0 + a * (mesh.vertices[face[1]] - v0) + b * (mesh.vertices[face[2]] - v0));
    out.normals.push_back(mesh.face_normal(f));
  }
  return out;
}

double mesh_radius(const model::TriangleMesh& mesh) {
  double r = 0.0;
  for (const auto& v : mesh.vertices) r = std::max(r, v.norm());
  return r;
}

}  // namespace drystone::perception::detail

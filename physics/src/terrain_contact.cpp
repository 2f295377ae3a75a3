#include "terrain_contact.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace drystone::physics::detail {
namespace {
// A sample this close to a face is on it: touching, with nothing to push apart.
constexpr double kOnTheSurface_m = 1e-9;
}  // namespace

void terrain_contacts(const ConvexHull& hull, const model::Transform& site_T_hull,
                      const model::Heightfield& terrain, double floor_z,
                      TerrainContactScratch& scratch, std::vector<TerrainContact>& out) {
  out.clear();
  if (hull.empty()) return;
  const Eigen::Vector2d origin = terrain.origin();
  const double cell = terrain.cell_size();
  const double x_max = origin.x() + cell * double(terrain.columns() - 1);
  const double y_max = origin.y() + cell * double(terrain.rows() - 1);
  auto on_grid = [&](double x, double y) {
    return x >= origin.x() && x <= x_max && y >= origin.y() && y <= y_max;
  };

  // Hull vertices under the surface.
  Vector3 low = Vector3::Constant(std::numeric_limits<double>::infinity());
  Vector3 high = -low;
  for (const Vector3& v : hull.vertices) {
    const Vector3 p = site_T_hull * v;
    low = low.cwiseMin(p);
    high = high.cwiseMax(p);
    if (!on_grid(p.x(), p.y()) || p.z() < floor_z) continue;
    const double h = terrain.height_at(p.x(), p.y());
    if (p.z() >= h) continue;
    const Vector3 n = terrain.normal_at(p.x(), p.y());
    out.push_back({p, n, (h - p.z()) * n.z()});
  }

  // Terrain samples inside the hull: only those within its footprint and above its lowest point.
  const auto first_column = std::ptrdiff_t(std::ceil((low.x() - origin.x()) / cell));
  const auto last_column = std::ptrdiff_t(std::floor((high.x() - origin.x()) / cell));
  const auto first_row = std::ptrdiff_t(std::ceil((low.y() - origin.y()) / cell));
  const auto last_row = std::ptrdiff_t(std::floor((high.y() - origin.y()) / cell));
  const auto columns = std::ptrdiff_t(terrain.columns());
  const auto rows = std::ptrdiff_t(terrain.rows());
  const std::ptrdiff_t i0 = std::max<std::ptrdiff_t>(first_column, 0);
  const std::ptrdiff_t i1 = std::min<std::ptrdiff_t>(last_column, columns - 1);
  const std::ptrdiff_t j0 = std::max<std::ptrdiff_t>(first_row, 0);
  const std::ptrdiff_t j1 = std::min<std::ptrdiff_t>(last_row, rows - 1);
  if (i0 > i1 || j0 > j1) return;
  // A sample below the hull is cut off by one of its downward faces: test those first, so that
  // most samples leave after a few planes. The order is made only when a sample needs it (a
  // stone resting on others has none above its lowest point).
  const model::Transform hull_T_site = site_T_hull.inverse();
  auto& order = scratch.face_order;
  order.clear();
  for (std::ptrdiff_t j = j0; j <= j1; ++j) {
    for (std::ptrdiff_t i = i0; i <= i1; ++i) {
      const double z = terrain.height(std::size_t(i), std::size_t(j));
      if (z <= low.z() || z < floor_z) continue;
      if (order.empty()) {
        const Vector3 up_in_hull = hull_T_site.linear() * Vector3::UnitZ();
        for (std::uint32_t f = 0; f < hull.faces.size(); ++f)
          order.emplace_back(hull.faces[f].normal.dot(up_in_hull), f);
        std::sort(order.begin(), order.end());
      }
      const Vector3 sample(origin.x() + cell * double(i), origin.y() + cell * double(j), z);
      const Vector3 q = hull_T_site * sample;
      double nearest = -std::numeric_limits<double>::infinity();
      std::uint32_t nearest_face = 0;
      bool inside = true;
      for (const auto& [alignment, f] : order) {
        const double d = hull.faces[f].normal.dot(q) - hull.faces[f].offset;
        if (d >= -kOnTheSurface_m) {
          inside = false;
          break;
        }
        if (d > nearest) {
          nearest = d;
          nearest_face = f;
        }
      }
      if (!inside) continue;
      const Vector3 normal = -(site_T_hull.linear() * hull.faces[nearest_face].normal);
      out.push_back({sample, normal, -nearest});
    }
  }
}

}  // namespace drystone::physics::detail

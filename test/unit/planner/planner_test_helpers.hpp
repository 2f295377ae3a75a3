#pragma once
// Hand-built meshes and walls for the geometric planner's tests.
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"

#include <map>

namespace drystone::planner::testing {

/// Closed box [-a/2,a/2] x [-b/2,b/2] x [-c/2,c/2], outward faces.
inline model::TriangleMesh centred_box(double a, double b, double c) {
  return model::box_mesh(model::Vector3(a, b, c) / 2);
}

/// Splits every triangle into 4, `levels` times (VSA needs more than one triangle per face).
inline model::TriangleMesh subdivide(model::TriangleMesh mesh, int levels) {
  for (int l = 0; l < levels; ++l) {
    model::TriangleMesh out;
    out.vertices = mesh.vertices;
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      out.vertices.push_back(0.5 * (mesh.vertices[a] + mesh.vertices[b]));
      return mid[key] = int(out.vertices.size()) - 1;
    };
    for (const auto& f : mesh.faces) {
      const int ab = midpoint(f[0], f[1]), bc = midpoint(f[1], f[2]), ca = midpoint(f[2], f[0]);
      out.faces.push_back({f[0], ab, ca});
      out.faces.push_back({f[1], bc, ab});
      out.faces.push_back({f[2], ca, bc});
      out.faces.push_back({ab, bc, ca});
    }
    mesh = std::move(out);
  }
  return mesh;
}

/// A straight 4 m wall along +x from (0,-0) with vertical faces 1 m apart, 2 m high.
inline model::WallSpec straight_wall() {
  model::WallSpec spec;
  spec.kind = model::WallSpec::Kind::kParametric;
  spec.centreline_m = {{0.0, 0.0}, {4.0, 0.0}};
  spec.height_m = 2.0;
  spec.base_width_m = 1.0;
  spec.top_width_m = 1.0;
  return spec;
}

inline model::Heightfield flat_terrain() {
  return model::Heightfield::rough_plane({2.0, 0.0}, {10.0, 6.0}, 0.1, 0.0, 1.0, 1);
}

}  // namespace drystone::planner::testing

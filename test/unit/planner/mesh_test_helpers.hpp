#pragma once
// Mesh helpers shared by the planner tests (geometric and grasp/motion).
#include "drystone/model/mesh.hpp"

#include <algorithm>
#include <map>
#include <utility>

namespace drystone::planner::testing {

/// Splits every triangle into 4 (edge midpoints), `levels` times: VSA needs more than one
/// triangle per face, and grasp slabs need vertices inside the faces.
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

}  // namespace drystone::planner::testing

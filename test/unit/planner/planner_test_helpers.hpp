#pragma once
// Hand-built meshes and walls for the geometric planner's tests.
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "mesh_test_helpers.hpp"

namespace drystone::planner::testing {

/// Closed box [-a/2,a/2] x [-b/2,b/2] x [-c/2,c/2], outward faces.
inline model::TriangleMesh centred_box(double a, double b, double c) {
  return model::box_mesh(model::Vector3(a, b, c) / 2);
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

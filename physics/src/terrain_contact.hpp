#pragma once
// Internal: contacts between a posed convex hull and the terrain heightfield (no ODE types here,
// so it is unit-testable on its own).
//
// Why our own and not ODE's heightfield collider: ODE casts one ray per terrain sample under the
// geom against every face of the convex (dCollideRayConvex), then collides every terrain
// triangle's plane with the convex. With 10 cm cells under a 1 m boulder and a 300-face hull that
// was 60 % of `drystone plan`'s time (perf, session 28). The terrain here is a height function,
// so the hull's vertices are tested against it directly, and only the terrain samples that can
// be inside the hull are tested against its faces.

#include "drystone/model/terrain.hpp"
#include "drystone/physics/convex_hull.hpp"

#include <cstdint>
#include <utility>
#include <vector>

namespace drystone::physics::detail {

struct TerrainContact {
  Vector3 position{Vector3::Zero()};  // site frame, m
  Vector3 normal{Vector3::UnitZ()};   // unit, from the terrain into the hull (pushes the hull out)
  double depth{0.0};                  // penetration along `normal`, m (> 0)
};

// Scratch buffers reused between calls (one per world: worlds run on several threads).
struct TerrainContactScratch {
  std::vector<std::pair<double, std::uint32_t>> face_order;
};

// Contacts of `hull` (its own frame, posed by site_T_hull) with the bilinear surface of
// `terrain`, which is solid from the surface down to `floor_z` and absent outside its grid:
// - every hull vertex below the surface: at the vertex, along the surface normal there, depth the
//   vertical penetration projected on that normal;
// - every terrain sample inside the hull: at the sample, along the inward normal of the hull face
//   it is nearest to, depth that distance.
// `out` is cleared first; points come in a deterministic order (vertices, then samples by row).
void terrain_contacts(const ConvexHull& hull, const model::Transform& site_T_hull,
                      const model::Heightfield& terrain, double floor_z,
                      TerrainContactScratch& scratch, std::vector<TerrainContact>& out);

}  // namespace drystone::physics::detail

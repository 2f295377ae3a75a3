#include "drystone/perception/visibility.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/raycast.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::perception {

const char* to_string(ViewVerdict verdict) {
  switch (verdict) {
    case ViewVerdict::kUnseen:
      return "unseen";
    case ViewVerdict::kSeen:
      return "seen";
    case ViewVerdict::kContradicted:
      return "contradicted";
  }
  return "?";
}

double ViewEvidence::through_share() const {
  const std::size_t reached = rays_through + rays_on_surface;
  return reached == 0 ? 0.0 : double(rays_through) / double(reached);
}

ViewEvidence view_evidence(const model::Stone& stone, const model::Transform& frame_T_stone,
                           const model::PointCloud& returns, std::span<const RayOrigin> origins,
                           const ViewEvidenceParams& params) {
  DRYSTONE_DEMAND(!stone.mesh.empty(), "view_evidence: the stone has no mesh");
  DRYSTONE_DEMAND(params.surface_margin_m > 0.0, "view_evidence: surface_margin_m must be > 0");
  ViewEvidence evidence;
  if (origins.empty() || returns.empty()) return evidence;

  // The bounding sphere about the canonical origin (the centre of mass) rejects almost every ray
  // of a 2.7 M-return sweep with a point-segment distance before any ray is cast.
  double radius = 0.0;
  for (const auto& v : stone.mesh.vertices) radius = std::max(radius, v.norm());
  const model::Vector3 centre = frame_T_stone.translation();
  const double reach2 = (radius + params.surface_margin_m) * (radius + params.surface_margin_m);

  model::RayCaster caster;
  caster.add_mesh(stone.mesh, frame_T_stone);
  caster.commit();

  for (std::size_t r = 0; r < origins.size(); ++r) {
    const std::size_t first = origins[r].first_point;
    const std::size_t last = r + 1 < origins.size() ? origins[r + 1].first_point : returns.size();
    DRYSTONE_DEMAND(first <= last && last <= returns.size(),
                    "view_evidence: ray origins out of order or past the cloud's end");
    const model::Vector3& o = origins[r].origin;
    if (!o.allFinite()) continue;  // returns whose origin is unknown
    for (std::size_t k = first; k < last; ++k) {
      const model::Vector3 p = returns[k].as_vector();
      const model::Vector3 d = p - o;
      const double length = d.norm();
      if (length < 1e-6) continue;
      const double t = std::clamp((centre - o).dot(d) / (length * length), 0.0, 1.0);
      if ((o + t * d - centre).squaredNorm() > reach2) continue;
      ++evidence.rays_near;
      model::Ray ray;
      ray.origin = o;
      ray.direction = d / length;
      ray.max_distance = length + params.surface_margin_m;
      const model::RayHit hit = caster.cast(ray);
      // The cast stops at the return plus the margin: no hit means it ended short of the stone.
      if (!hit.hit()) {
        ++evidence.rays_short;
      } else if (length - hit.distance > params.surface_margin_m) {
        ++evidence.rays_through;
      } else {
        ++evidence.rays_on_surface;
      }
    }
  }
  const std::size_t reached = evidence.rays_through + evidence.rays_on_surface;
  if (reached < params.min_rays)
    evidence.verdict = ViewVerdict::kUnseen;
  else if (evidence.through_share() >= params.contradicted_share)
    evidence.verdict = ViewVerdict::kContradicted;
  else
    evidence.verdict = ViewVerdict::kSeen;
  return evidence;
}

}  // namespace drystone::perception

#include "drystone/physics/settle.hpp"

#include "rest_monitor.hpp"

#include "drystone/model/assert.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace drystone::physics {

const char* to_string(SettleStatus status) {
  switch (status) {
    case SettleStatus::kStable:
      return "stable";
    case SettleStatus::kDidNotSettle:
      return "did_not_settle";
    case SettleStatus::kMovedTooFar:
      return "moved_too_far";
    case SettleStatus::kDisturbedPlaced:
      return "disturbed_placed";
    case SettleStatus::kFellOffTerrain:
      return "fell_off_terrain";
  }
  return "unknown";
}

SettleScene::SettleScene(model::Heightfield terrain, std::span<const PlacedStone> placed,
                         int hull_level)
    : terrain_(std::move(terrain)) {
  placed_.reserve(placed.size());
  for (const PlacedStone& p : placed) {
    DRYSTONE_DEMAND(p.stone != nullptr, "PlacedStone::stone must not be null");
    Placed out;
    out.id = p.stone->id;
    try {
      out.hull = compute_simplified_hull(p.stone->mesh.vertices, hull_level);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument("SettleScene: placed stone '" + out.id + "': " + e.what());
    }
    out.mass = p.stone->mass_properties;
    out.site_T_stone = p.site_T_stone;
    out.hold_fixed = p.hold_fixed;
    out.center = p.site_T_stone * out.mass.center_of_mass;
    out.radius = out.hull.radius_about(out.mass.center_of_mass);
    placed_.push_back(std::move(out));
  }
}

SettleResult SettleScene::validate(const model::Stone& candidate, const Transform& site_T_candidate,
                                   const SettleParameters& parameters) const {
  ConvexHull hull;
  try {
    hull = compute_simplified_hull(candidate.mesh.vertices, parameters.world.stone_hull_level);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("SettleScene::validate: candidate '" + candidate.id +
                                "': " + e.what());
  }
  return validate(candidate, hull, site_T_candidate, parameters);
}

SettleResult SettleScene::validate(const model::Stone& candidate, const ConvexHull& hull,
                                   const Transform& site_T_candidate,
                                   const SettleParameters& parameters) const {
  SettleResult result;
  PhysicsWorld world(parameters.world);
  world.set_terrain(terrain_);

  // Neighbourhood by bounding spheres around the candidate's planned pose.
  const Vector3 center = site_T_candidate * candidate.mass_properties.center_of_mass;
  const double radius = hull.radius_about(candidate.mass_properties.center_of_mass);
  struct Tracked {
    BodyId body;
    const Placed* placed;
  };
  std::vector<Tracked> dynamic;
  for (const Placed& p : placed_) {
    const double gap = (p.center - center).norm() - p.radius - radius;
    if (gap > parameters.dynamic_radius_m + parameters.static_margin_m) continue;
    // A held-fixed stone is static wherever it lies in the neighbourhood.
    if (gap <= parameters.dynamic_radius_m && !p.hold_fixed) {
      dynamic.push_back({world.add_convex(p.id, p.hull, p.mass, p.site_T_stone), &p});
    } else {
      world.add_convex(p.id, p.hull, p.mass, p.site_T_stone, Motion::kStatic);
      ++result.static_neighbours;
    }
  }
  result.dynamic_neighbours = dynamic.size();

  Transform release = site_T_candidate;
  release.translation().z() += parameters.drop_height_m;
  const BodyId body =
      world.add_convex(candidate.id, hull, candidate.mass_properties, release, Motion::kDynamic);
  const double start = world.time_s();

  const model::Aabb terrain_bounds = terrain_.bounds();
  const double terrain_floor = terrain_bounds.min.z() - parameters.world.terrain_thickness_m;
  // Watch the candidate and the dynamic neighbours (a toppling neighbour is motion too).
  std::vector<BodyId> watched{body};
  for (const Tracked& t : dynamic) watched.push_back(t.body);
  detail::RestMonitor monitor(parameters.rest_linear_speed_m_s, parameters.rest_angular_speed_rad_s,
                              parameters.rest_window_s, world.settings().time_step_s);
  monitor.reset(world, watched);

  const double h = world.settings().time_step_s;
  const auto max_steps = static_cast<long long>(std::ceil(parameters.max_time_s / h - 1e-9));
  constexpr long long kCheckEvery = 25;  // steps between early-stop checks (50 ms)
  bool fell = false;
  bool hopeless = false;
  for (long long i = 0; i < max_steps; ++i) {
    world.step();
    if (monitor.update(world, watched)) {
      result.came_to_rest = true;
      result.time_to_rest_s = monitor.quiet_since_s() - start;
      break;
    }
    if ((i + 1) % kCheckEvery != 0) continue;
    const Transform now = world.pose(body);
    const Vector3 c = now * candidate.mass_properties.center_of_mass;
    const bool off_grid = !terrain_bounds.contains(Vector3(c.x(), c.y(), terrain_bounds.min.z()));
    // Off the grid there is no ground: dropping there means falling off.
    if (c.z() < terrain_floor || (off_grid && c.z() < center.z() - 0.05)) {
      fell = true;
      break;
    }
    if (parameters.stop_early &&
        ((now.translation() - site_T_candidate.translation()).norm() >
             3.0 * parameters.max_candidate_translation_m + parameters.drop_height_m ||
         model::rotation_angle_between(now, site_T_candidate) >
             3.0 * parameters.max_candidate_rotation_rad)) {
      hopeless = true;
      break;
    }
  }
  result.simulated_s = world.time_s() - start;

  result.settled_site_T_candidate = world.pose(body);
  result.candidate_translation_m =
      (result.settled_site_T_candidate.translation() - site_T_candidate.translation()).norm();
  result.candidate_rotation_rad =
      model::rotation_angle_between(result.settled_site_T_candidate, site_T_candidate);
  for (const Tracked& t : dynamic) {
    const double moved =
        (world.pose(t.body).translation() - t.placed->site_T_stone.translation()).norm();
    if (moved > result.max_placed_translation_m) {
      result.max_placed_translation_m = moved;
      result.most_disturbed_id = t.placed->id;
    }
  }

  if (fell) {
    result.status = SettleStatus::kFellOffTerrain;
  } else if (result.max_placed_translation_m > parameters.max_placed_translation_m) {
    result.status = SettleStatus::kDisturbedPlaced;
  } else if (hopeless || result.candidate_translation_m > parameters.max_candidate_translation_m ||
             result.candidate_rotation_rad > parameters.max_candidate_rotation_rad) {
    result.status = SettleStatus::kMovedTooFar;
  } else if (!result.came_to_rest) {
    result.status = SettleStatus::kDidNotSettle;
  } else {
    result.status = SettleStatus::kStable;
  }
  return result;
}

SettleResult validate_placement(const model::Heightfield& terrain,
                                std::span<const PlacedStone> placed, const model::Stone& candidate,
                                const Transform& site_T_candidate,
                                const SettleParameters& parameters) {
  return SettleScene(terrain, placed).validate(candidate, site_T_candidate, parameters);
}

}  // namespace drystone::physics

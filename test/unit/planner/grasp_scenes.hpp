#pragma once
// Scenes for the grasp and motion planner tests and benchmarks (no gtest here): terrain, stones on
// the ground, stones in a wall, seeded random pick-and-place scenes and the paper-wall job.
#include "drystone/model/machine_model.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/motion_planner.hpp"
#include "drystone/planner/planning_scene.hpp"
#include "mesh_test_helpers.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <string>

namespace drystone::planner::testing {

inline const model::MachineModel& machine() {
  static const model::MachineModel m =
      model::MachineModel::load(model::default_machine_urdf_path());
  return m;
}

/// A closed a x b x c box centred at the origin, subdivided `levels` times.
inline model::TriangleMesh subdivided_box(double a, double b, double c, int levels = 4) {
  return subdivide(model::box_mesh(model::Vector3(a, b, c) / 2), levels);
}

inline model::Heightfield flat_terrain(double roughness = 0.0, std::uint64_t seed = 7) {
  return model::Heightfield::rough_plane({0.0, 0.0}, {26.0, 26.0}, 0.1, roughness, 2.0, seed);
}

/// The pose that sets `mesh` (rotation `rotation`, footprint centre at xy) down on the terrain
/// and the given posed obstacle meshes, `gap` above the highest support under any vertex.
inline model::Transform set_down(const model::TriangleMesh& mesh, const model::Matrix3& rotation,
                                 double x, double y, const model::Heightfield& terrain,
                                 const std::vector<SceneStone>& supports, double gap = 0.01) {
  model::RayCaster caster;
  for (const auto& s : supports) caster.add_mesh(s.mesh, s.site_T_stone);
  caster.commit();
  model::Transform pose = model::Transform::Identity();
  pose.linear() = rotation;
  pose.translation() = model::Vector3(x, y, 0.0);
  double lift = -1e9;
  for (const auto& v : mesh.vertices) {
    const model::Vector3 p = pose * v;
    double support = terrain.height_at(p.x(), p.y());
    model::Ray ray;
    ray.origin = model::Vector3(p.x(), p.y(), 50.0);
    ray.direction = -model::Vector3::UnitZ();
    if (caster.size() > 0) {
      const auto hit = caster.cast(ray);
      if (hit.hit()) support = std::max(support, hit.point.z());
    }
    lift = std::max(lift, support - p.z());
  }
  pose.translation().z() = lift + gap;
  return pose;
}

inline model::Matrix3 yaw_rotation(double yaw) {
  return Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()).toRotationMatrix();
}

/// A random pick-and-place scene: a target stone on the ground within reach, a few other ground
/// stones, a short wall course in front of the machine and a place pose on it or beside it.
struct RandomScene {
  SiteState state;
  std::string target;
  model::Transform site_T_place{model::Transform::Identity()};
};

inline RandomScene random_scene(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  RandomScene scene;
  scene.state.terrain = flat_terrain(0.01, seed);
  std::uint64_t index = 0;
  const auto stone = [&](const std::string& id, double mass) {
    auto s = model::generate_stone(id, mass, seed * 131 + (index++), 2700.0, 3);
    SceneStone out;
    out.id = id;
    out.mesh = s.mesh;
    return out;
  };
  // Wall course: 2-3 stones along x = 5 m.
  const int wall_count = 2 + int(unit(rng) * 2.0);
  for (int i = 0; i < wall_count; ++i) {
    auto s = stone("wall" + std::to_string(i), 300.0 + 700.0 * unit(rng));
    s.site_T_stone = set_down(s.mesh, yaw_rotation(M_PI / 2 + 0.2 * (unit(rng) - 0.5)), 5.0,
                              -1.6 + 1.3 * double(i), scene.state.terrain, scene.state.stones);
    s.in_wall = true;
    scene.state.stones.push_back(s);
  }
  // Ground stones: the target and 3 others on an arc behind/beside the machine.
  const double base_angle = M_PI * (0.45 + 1.1 * unit(rng));
  const double radius = 4.5 + 3.0 * unit(rng);
  for (int i = 0; i < 4; ++i) {
    auto s = stone(i == 0 ? "target" : "ground" + std::to_string(i), 250.0 + 1000.0 * unit(rng));
    const double angle = base_angle + 0.35 * double(i);
    const double r = radius + (i == 0 ? 0.0 : 1.2 * (unit(rng) - 0.5));
    s.site_T_stone = set_down(s.mesh, yaw_rotation(2.0 * M_PI * unit(rng)), r * std::cos(angle),
                              r * std::sin(angle), scene.state.terrain, {});
    scene.state.stones.push_back(s);
  }
  scene.target = "target";
  // Place: on top of a wall stone or between two, long axis along the wall.
  const auto& target_mesh = scene.state.stones[std::size_t(wall_count)].mesh;
  std::vector<SceneStone> walls(scene.state.stones.begin(),
                                scene.state.stones.begin() + wall_count);
  const double y = -1.6 + 1.3 * (wall_count - 1) * unit(rng);
  scene.site_T_place = set_down(target_mesh, yaw_rotation(M_PI / 2 + 0.3 * (unit(rng) - 0.5)), 5.0,
                                y, scene.state.terrain, walls);
  return scene;
}

/// The paper-wall site with hand-made placements (the geometric planner places only a first
/// course today): the 40 generated stones, largest first, each laid as it lies in the staging
/// area (same face down, a mason's bed face), with its long axis across or along the wall, at the
/// spot on or beside (0.25 m) the centreline where its top ends lowest (it fills the lowest gap), 1
/// cm above what is below any of its vertices.
struct PaperWallJob {
  model::SiteSpec site;
  model::Heightfield terrain;
  std::vector<model::Stone> stones;
  std::vector<model::Transform> staging;
  std::vector<std::size_t> order;       // placement order (stone indices)
  std::vector<model::Transform> place;  // per stone index
  double wall_top_m{0.0};

  /// Where the arm waits between placements: raised, slewed to the left of the wall (the default
  /// start hangs the grapple over the front, where this wall grows).
  static model::JointVector start() {
    auto q = default_start_configuration(machine());
    q[model::index(model::JointId::kCabinSlew)] += M_PI / 2;
    return q;
  }

  /// The site state before placement k: stones order[0..k) in the wall, the rest where they lie.
  SiteState state_before(std::size_t k) const {
    SiteState state;
    state.site_T_base = site.machine.site_T_base();
    state.terrain = terrain;
    std::vector<bool> placed(stones.size(), false);
    for (std::size_t j = 0; j < k; ++j) placed[order[j]] = true;
    for (std::size_t i = 0; i < stones.size(); ++i)
      state.stones.push_back({stones[i].id, stones[i].mesh, placed[i] ? place[i] : staging[i],
                              stones[i].density_kg_m3, placed[i]});
    return state;
  }
};

inline PaperWallJob paper_wall_job(const std::filesystem::path& site_file) {
  PaperWallJob job;
  job.site = model::load_site(site_file);
  job.terrain = model::build_terrain(job.site.terrain);
  job.stones = model::build_inventory(job.site.inventory);
  job.staging = model::staging_poses(job.site, job.stones, job.terrain);
  job.place.assign(job.stones.size(), model::Transform::Identity());
  job.order.resize(job.stones.size());
  std::iota(job.order.begin(), job.order.end(), std::size_t{0});
  std::stable_sort(job.order.begin(), job.order.end(), [&](std::size_t a, std::size_t b) {
    return job.stones[a].mass() > job.stones[b].mass();
  });
  const auto& line = job.site.wall.centreline_m;
  const Eigen::Vector2d p0 = line.front(), p1 = line.back();
  const Eigen::Vector2d along = (p1 - p0).normalized();
  const double length = (p1 - p0).norm();
  const double wall_yaw = std::atan2(along.y(), along.x());
  model::RayCaster caster;
  caster.commit();
  for (std::size_t k = 0; k < job.order.size(); ++k) {
    const std::size_t i = job.order[k];
    const auto& stone = job.stones[i];
    // Keep the face it lies on down (staging lies it on +z or -z): remove the staging yaw only.
    const model::Matrix3 lying = job.staging[i].linear();
    const double staging_yaw = std::atan2(lying(1, 0), lying(0, 0));
    const model::Matrix3 bed = yaw_rotation(-staging_yaw) * lying;
    double best_top = std::numeric_limits<double>::infinity();
    model::Transform best = model::Transform::Identity();
    for (double turn : {M_PI / 2, 0.0}) {
      const model::Matrix3 rotation = yaw_rotation(wall_yaw + turn) * bed;
      model::Aabb box;
      for (const auto& v : stone.mesh.vertices) box.extend(rotation * v);
      const double extent = (box.max - box.min).head<2>().dot(along.cwiseAbs());
      const model::Vector3 offset = -0.5 * (box.min + box.max);
      for (double c = 0.5 * extent; c <= length - 0.5 * extent + 1e-9; c += 0.2)
        for (double side : {0.0, -0.25, 0.25}) {
          const Eigen::Vector2d centre =
              p0 + c * along + side * Eigen::Vector2d(-along.y(), along.x());
          model::Transform pose = model::Transform::Identity();
          pose.linear() = rotation;
          pose.translation() =
              model::Vector3(centre.x() + offset.x(), centre.y() + offset.y(), 0.0);
          double lift = -1e9, top = -1e9;
          for (const auto& v : stone.mesh.vertices) {
            const model::Vector3 p = pose * v;
            double support = job.terrain.height_at(p.x(), p.y());
            if (caster.size() > 0) {
              model::Ray ray;
              ray.origin = model::Vector3(p.x(), p.y(), 50.0);
              ray.direction = -model::Vector3::UnitZ();
              const auto hit = caster.cast(ray);
              if (hit.hit()) support = std::max(support, hit.point.z());
            }
            lift = std::max(lift, support - p.z());
            top = std::max(top, p.z());
          }
          if (top + lift < best_top - 1e-6) {
            best_top = top + lift;
            best = pose;
            best.translation().z() = lift + 0.01;
          }
        }
    }
    job.place[i] = best;
    caster.add_mesh(stone.mesh, best);
    caster.commit();
    job.wall_top_m = std::max(job.wall_top_m, best_top + 0.01);
  }
  return job;
}

}  // namespace drystone::planner::testing

#pragma once
// Scenes for the grasp and motion planner tests: terrain, stones on the ground, stones in a wall,
// and the dense trajectory check every test uses.
#include "drystone/model/machine_model.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/motion_planner.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <string>

namespace drystone::planner::testing {

inline const model::MachineModel& machine() {
  static const model::MachineModel m =
      model::MachineModel::load(model::default_machine_urdf_path());
  return m;
}

/// Splits every triangle into 4, `levels` times (grasp slabs need vertices inside the faces).
inline model::TriangleMesh subdivided_box(double a, double b, double c, int levels = 4) {
  model::TriangleMesh mesh = model::box_mesh(model::Vector3(a, b, c) / 2);
  for (int l = 0; l < levels; ++l) {
    model::TriangleMesh out;
    out.vertices = mesh.vertices;
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int p, int q) {
      auto key = std::minmax(p, q);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      out.vertices.push_back(0.5 * (mesh.vertices[p] + mesh.vertices[q]));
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

/// Dense check of a whole trajectory as the issue asks: samples so close in time that the
/// grapple frame moves at most `step_m` between them (bisection on the FK distance), every
/// sample checked with margin 0 in its segment's context and against the joint limits,
/// velocities and accelerations (with `slack` relative tolerance). Adds gtest failures.
inline std::size_t expect_trajectory_valid(const PlanningScene& scene, const Trajectory& trajectory,
                                           double step_m = 0.01, double slack = 1e-6) {
  const auto& m = scene.machine();
  const auto& limits = m.joint_limits();
  std::size_t checks = 0, failures = 0;
  for (std::size_t k = 0; k < trajectory.segments.size() && failures < 3; ++k) {
    const auto& seg = trajectory.segments[k];
    ArmQuery context = seg.context;
    context.margin = 0.0;
    const auto check_at = [&](double t) {
      const auto s = trajectory.sample(t);
      ArmQuery q = context;
      q.q = s.q;
      q.opening = (seg.duration > 0.0 && seg.spline.points.size() >= 2)
                      ? seg.opening0
                      : std::max(seg.opening0, seg.opening1);
      const auto r = scene.check(q);
      ++checks;
      if (r.collision) {
        ADD_FAILURE() << "segment " << k << " (" << seg.name << ") at t=" << t << ": " << r.what;
        ++failures;
      }
      for (std::size_t i = 0; i < model::kJointCount; ++i) {
        if (std::abs(s.qd[i]) > limits[i].max_velocity * (1.0 + slack) + 1e-9) {
          ADD_FAILURE() << seg.name << " t=" << t << " joint " << i << " velocity " << s.qd[i];
          ++failures;
        }
        if (std::abs(s.qdd[i]) > limits[i].max_acceleration * (1.0 + slack) + 1e-9) {
          ADD_FAILURE() << seg.name << " t=" << t << " joint " << i << " acceleration " << s.qdd[i];
          ++failures;
        }
      }
      return s;
    };
    const double t0 = seg.t0, t1 = seg.t0 + seg.duration;
    auto prev = check_at(t0);
    double t = t0;
    double dt = 0.01;
    while (t < t1 && failures < 3) {
      double next = std::min(t1, t + dt);
      // shrink until the grapple moves at most step_m
      for (int it = 0; it < 40; ++it) {
        const auto s = trajectory.sample(next);
        const double move =
            (m.base_T_grapple(s.q).translation() - m.base_T_grapple(prev.q).translation()).norm();
        if (move <= step_m) break;
        next = t + 0.5 * (next - t);
      }
      prev = check_at(next);
      dt = std::max(1e-4, 1.5 * (next - t));
      t = next;
    }
    if (k + 1 < trajectory.segments.size()) {
      // continuity between segments
      const auto end = trajectory.sample(t1 - 1e-12);
      const auto& nxt = trajectory.segments[k + 1];
      model::JointVector q0{}, d{}, dd{};
      nxt.spline.eval(0.0, q0, d, dd);
      for (std::size_t i = 0; i < model::kJointCount; ++i)
        EXPECT_NEAR(end.q[i], q0[i], 1e-6) << "jump between " << seg.name << " and " << nxt.name;
    }
  }
  return checks;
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

}  // namespace drystone::planner::testing

#include "drystone/perception/testing/scenes.hpp"

#include <cmath>
#include <random>

namespace drystone::perception::testing {

model::TriangleMesh box_mesh(const model::OrientedBox& box) {
  model::TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    const model::Vector3 local((i & 1 ? 1 : -1) * box.half_extents.x(), (i & 2 ? 1 : -1) * box.half_extents.y(),
                               (i & 4 ? 1 : -1) * box.half_extents.z());
    m.vertices.push_back(box.pose * local);
  }
  // Outward, counter-clockwise seen from outside.
  m.faces = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
             {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

model::TriangleMesh Scene::ground_truth_mesh() const {
  model::TriangleMesh all = terrain.to_mesh();
  for (std::size_t i = 0; i < stones.size(); ++i) all.append(stones[i].mesh.transformed(poses[i]));
  return all;
}

namespace {

void load(Scene& s, const std::filesystem::path& site_file, std::uint64_t seed, std::size_t count) {
  s.site = model::load_site(site_file);
  s.site.inventory.count = count;
  s.site.inventory.seed = seed;
  s.site.staging.seed = seed + 100;
  s.terrain = model::build_terrain(s.site.terrain);
  s.stones = model::build_inventory(s.site.inventory);
  s.terrain_id = s.caster.add_mesh(s.terrain.to_mesh());
}

}  // namespace

Scene staging_scene(const std::filesystem::path& site_file, std::uint64_t seed, std::size_t count) {
  Scene s;
  load(s, site_file, seed, count);
  s.poses = model::staging_poses(s.site, s.stones, s.terrain);
  for (std::size_t i = 0; i < s.stones.size(); ++i) s.stone_ids.push_back(s.caster.add_mesh(s.stones[i].mesh, s.poses[i]));
  s.caster.commit();
  return s;
}

WallScene wall_scene(const std::filesystem::path& site_file, std::uint64_t seed, double gap_m) {
  WallScene s;
  load(s, site_file, seed, 40);
  s.caster.commit();
  const auto& line = s.site.wall.centreline_m;
  const Eigen::Vector2d a = line.front(), b = line.back();
  const Eigen::Vector2d dir = (b - a).normalized();
  const double length = (b - a).norm();
  const double yaw = std::atan2(dir.y(), dir.x());
  s.poses.assign(s.stones.size(), model::Transform::Identity());
  std::vector<bool> used(s.stones.size(), false);
  std::size_t next = 0;
  // Drops a stone at (centreline position t) onto whatever lies below (terrain, lower course).
  auto drop = [&](std::size_t i, double t) {
    model::Transform pose = model::Transform::Identity();
    pose.linear() = Eigen::AngleAxisd(yaw, model::Vector3::UnitZ()).toRotationMatrix();
    const Eigen::Vector2d xy = a + t * dir;
    pose.translation() = model::Vector3(xy.x(), xy.y(), 0.0);
    double z = -1e9;
    const auto& verts = s.stones[i].mesh.vertices;
    for (std::size_t v = 0; v < verts.size(); v += 2) {
      const model::Vector3 p = pose * verts[v];
      model::Ray down;
      down.origin = model::Vector3(p.x(), p.y(), 50.0);
      down.direction = -model::Vector3::UnitZ();
      const auto hit = s.caster.cast(down);
      const double support = hit.hit() ? hit.point.z() : s.terrain.height_at(p.x(), p.y());
      z = std::max(z, support - verts[v].z());
    }
    pose.translation().z() = z + 0.002;
    s.poses[i] = pose;
    used[i] = true;
    s.stone_ids.push_back(s.caster.add_mesh(s.stones[i].mesh, pose));
    s.caster.commit();
  };
  // Course 1 then course 2 (offset by half a stone), long axes along the wall.
  for (int course = 0; course < 2; ++course) {
    double cursor = course == 0 ? 0.0 : 0.35;
    while (next < s.stones.size()) {
      const double len = s.stones[next].extents().x();
      if (cursor + len > length) break;
      drop(next, cursor + 0.5 * len);
      (course == 0 ? s.first_course : s.second_course).push_back(next);
      cursor += len + gap_m;
      ++next;
    }
  }
  // Only the wall's stones are in the scene.
  std::vector<model::Stone> stones;
  std::vector<model::Transform> poses;
  std::vector<std::size_t> remap(s.stones.size(), SIZE_MAX);
  for (std::size_t i = 0; i < s.stones.size(); ++i)
    if (used[i]) {
      remap[i] = stones.size();
      stones.push_back(s.stones[i]);
      poses.push_back(s.poses[i]);
    }
  for (auto& i : s.first_course) i = remap[i];
  for (auto& i : s.second_course) i = remap[i];
  s.stones = std::move(stones);
  s.poses = std::move(poses);
  return s;
}

std::vector<SlewScan> slew_scans(const Scene& scene, const CabinRig& rig, const LidarPattern& pattern, double slew_from,
                                 double slew_to, int steps, const PoseNoise& noise, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const model::Transform truth = scene.site.machine.site_T_base();
  model::Vector3 bias_p = model::Vector3::Zero();
  double bias_yaw = 0.0;
  std::vector<SlewScan> out;
  for (int i = 0; i < steps; ++i) {
    const double slew = steps > 1 ? slew_from + (slew_to - slew_from) * i / (steps - 1) : slew_from;
    bias_p += noise.drift_position_m_per_scan * model::Vector3(unit(rng), unit(rng), 0.0);
    bias_yaw += noise.drift_yaw_rad_per_scan * unit(rng);
    const model::Vector3 e_p = bias_p + noise.position_sigma_m * model::Vector3(unit(rng), unit(rng), unit(rng));
    const double e_yaw = bias_yaw + noise.yaw_sigma_rad * unit(rng);
    SlewScan s;
    s.true_site_T_base = truth;
    s.prior_site_T_base = model::Transform(Eigen::Translation3d(e_p)) * truth *
                          model::make_transform(model::Vector3::Zero(), 0.0, 0.0, e_yaw);
    const auto true_sensors = rig.site_T_sensors(truth, slew);
    const auto prior_sensors = rig.site_T_sensors(s.prior_site_T_base, slew);
    for (std::size_t k = 0; k < true_sensors.size(); ++k) {
      auto pts = scan(scene.caster, true_sensors[k], pattern, rng);
      pts.transform(prior_sensors[k] * true_sensors[k].inverse());
      s.points_site.append(pts);
      s.origin_site += prior_sensors[k].translation() / double(true_sensors.size());
    }
    out.push_back(std::move(s));
  }
  return out;
}

std::vector<ConvexPolytope> HeldStone::grapple_geometry() const {
  std::vector<ConvexPolytope> out;
  for (const auto& b : grapple_boxes) out.push_back(ConvexPolytope::from_box(b));
  return out;
}

HeldStone hold_stone(model::Stone stone) {
  HeldStone h;
  h.stone = std::move(stone);
  const model::Aabb bounds = h.stone.mesh.bounds();
  // The jaws close on the widest point within their reach (|x| < 0.2 m, |z| < 0.25 m).
  double w = 0.0;
  for (const auto& v : h.stone.mesh.vertices)
    if (std::abs(v.x()) < 0.2 && std::abs(v.z()) < 0.25) w = std::max(w, std::abs(v.y()));
  const double t = 0.04;  // plate half thickness
  auto box = [](model::Vector3 c, model::Vector3 half) {
    model::OrientedBox b;
    b.pose = model::Transform(Eigen::Translation3d(c));
    b.half_extents = half;
    return b;
  };
  const double body_z = bounds.max.z() + 0.25;
  for (double side : {-1.0, 1.0}) {
    h.grapple_boxes.push_back(box({0.0, side * (w + t), 0.0}, {0.2, t, 0.25}));  // jaw plate
    const double arm_lo = 0.25, arm_hi = body_z - 0.1;
    h.grapple_boxes.push_back(box({0.0, side * (w + t), 0.5 * (arm_lo + arm_hi)}, {0.06, t, 0.5 * (arm_hi - arm_lo)}));
  }
  h.grapple_boxes.push_back(box({0.0, 0.0, body_z}, {0.25, w + 2 * t, 0.1}));        // body
  h.grapple_boxes.push_back(box({0.0, 0.0, body_z + 0.6}, {0.12, 0.12, 0.5}));       // rotator + dipper
  return h;
}

std::vector<GrappleScan> spin_scans(const HeldStone& held, const CabinRig& rig, const LidarPattern& pattern,
                                    const SpinPlan& plan, std::uint64_t seed) {
  model::RayCaster caster;
  model::OrientedBox ground;
  ground.pose = model::Transform(Eigen::Translation3d(0.0, 0.0, -0.05));
  ground.half_extents = {30.0, 30.0, 0.05};
  caster.add_mesh(box_mesh(ground));
  const auto stone_id = caster.add_mesh(held.stone.mesh);
  std::vector<model::GeometryId> parts;
  for (const auto& b : held.grapple_boxes) parts.push_back(caster.add_mesh(box_mesh(b)));
  std::mt19937_64 rng(seed);
  const auto sensors = rig.site_T_sensors(model::Transform::Identity(), 0.0);
  std::vector<GrappleScan> out;
  int index = 0;
  for (std::size_t r = 0; r < plan.tilts_rad.size(); ++r) {
    for (int i = 0; i < plan.steps_per_revolution; ++i, ++index) {
      const double spin = 2.0 * M_PI * (i + 0.37 * r) / plan.steps_per_revolution;
      const double dz = plan.dither_m * (std::fmod(index * 0.6180339887, 1.0) - 0.5);
      GrappleScan g;
      g.site_T_grapple = model::Transform(Eigen::Translation3d(plan.position_base + model::Vector3(0, 0, dz))) *
                         Eigen::AngleAxisd(plan.tilts_rad[r], model::Vector3::UnitY()) *
                         Eigen::AngleAxisd(spin, model::Vector3::UnitZ());
      caster.set_pose(stone_id, g.site_T_grapple * held.grapple_T_stone);
      for (auto id : parts) caster.set_pose(id, g.site_T_grapple);
      caster.commit();
      for (const auto& s : sensors) {
        LidarPattern window = pattern;
        const model::Vector3 local = s.inverse() * g.site_T_grapple.translation();
        const double az = std::atan2(local.y(), local.x());
        window.azimuth_min_rad = az - 0.4;
        window.azimuth_max_rad = az + 0.4;
        g.points_site.append(scan(caster, s, window, rng));
      }
      out.push_back(std::move(g));
    }
  }
  return out;
}

}  // namespace drystone::perception::testing

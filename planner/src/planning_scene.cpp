#include "drystone/planner/planning_scene.hpp"

#include "sphere_directions.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/errors.hpp"

#include <ccd/ccd.h>
#include <ccd/vec3.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <unordered_map>

namespace drystone::planner {
namespace {

using model::MachineLink;
using model::Transform;
using model::Vector3;

// ---- libccd glue: a posed convex shape, optionally grown by a sphere --------------------------

struct PosedShape {
  const ConvexShape* shape;
  Transform pose;
  Eigen::Matrix3d rotation_t;  // pose.linear()^T, for rotating directions into the shape frame
  double margin;
};

PosedShape posed(const ConvexShape& s, const Transform& pose, double margin) {
  return {&s, pose, pose.linear().transpose(), margin};
}

void support(const void* obj, const ccd_vec3_t* dir, ccd_vec3_t* out) {
  const auto* p = static_cast<const PosedShape*>(obj);
  const Vector3 d(ccdVec3X(dir), ccdVec3Y(dir), ccdVec3Z(dir));
  const Vector3 local = p->rotation_t * d;
  const auto& v = p->shape->vertices;
  std::size_t best = 0;
  double best_dot = -std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < v.size(); ++i) {
    const double dot = v[i].dot(local);
    if (dot > best_dot) {
      best_dot = dot;
      best = i;
    }
  }
  Vector3 s = p->pose * v[best];
  const double n = d.norm();
  if (p->margin > 0.0 && n > 0.0) s += p->margin * d / n;
  ccdVec3Set(out, s.x(), s.y(), s.z());
}

void center(const void* obj, ccd_vec3_t* out) {
  const auto* p = static_cast<const PosedShape*>(obj);
  const Vector3 c = p->pose * p->shape->center;
  ccdVec3Set(out, c.x(), c.y(), c.z());
}

ccd_t make_ccd() {
  ccd_t ccd;
  CCD_INIT(&ccd);
  ccd.support1 = support;
  ccd.support2 = support;
  ccd.center1 = center;
  ccd.center2 = center;
  ccd.max_iterations = 200;
  ccd.epa_tolerance = 1e-5;
  ccd.mpr_tolerance = 1e-6;
  ccd.dist_tolerance = 1e-6;
  return ccd;
}

/// Face planes of the convex hull of a small point set, by brute force over triples.
std::vector<Eigen::Vector4d> hull_planes(const std::vector<Vector3>& v) {
  std::vector<Eigen::Vector4d> planes;
  const std::size_t n = v.size();
  double scale = 0.0;
  for (const auto& p : v) scale = std::max(scale, p.norm());
  const double eps = 1e-9 * std::max(1.0, scale);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j)
      for (std::size_t k = j + 1; k < n; ++k) {
        Vector3 normal = (v[j] - v[i]).cross(v[k] - v[i]);
        const double len = normal.norm();
        if (len < 1e-12) continue;
        normal /= len;
        int above = 0, below = 0;
        for (std::size_t m = 0; m < n; ++m) {
          const double s = normal.dot(v[m] - v[i]);
          if (s > eps) ++above;
          if (s < -eps) ++below;
        }
        if (above > 0 && below > 0) continue;
        if (above > 0) normal = -normal;
        const Eigen::Vector4d plane(normal.x(), normal.y(), normal.z(), normal.dot(v[i]));
        bool duplicate = false;
        for (const auto& q : planes)
          if ((q - plane).norm() < 1e-9) duplicate = true;
        if (!duplicate) planes.push_back(plane);
      }
  return planes;
}

/// Deterministic area-weighted surface samples (plus every vertex subsampled at the spacing).
std::vector<Vector3> sample_surface(const model::TriangleMesh& mesh, double spacing,
                                    std::uint64_t seed) {
  std::vector<Vector3> out;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double cell_area = spacing * spacing;
  double carry = 0.0;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& face = mesh.faces[f];
    const Vector3 &a = mesh.vertices[face[0]], &b = mesh.vertices[face[1]],
                  &c = mesh.vertices[face[2]];
    carry += mesh.face_area(f) / cell_area;
    while (carry >= 1.0) {
      carry -= 1.0;
      double u = unit(rng), w = unit(rng);
      if (u + w > 1.0) {
        u = 1.0 - u;
        w = 1.0 - w;
      }
      out.push_back(a + u * (b - a) + w * (c - a));
    }
  }
  // Vertices too, so that sharp corners are always represented.
  for (std::size_t i = 0; i < mesh.vertices.size(); i += 4) out.push_back(mesh.vertices[i]);
  return out;
}

bool is_grapple_part(MachineLink l) {
  return l == MachineLink::kGrappleRoll || l == MachineLink::kGrappleYaw ||
         l == MachineLink::kGrapple || l == MachineLink::kJawLeft || l == MachineLink::kJawRight ||
         l == MachineLink::kGrapplePitch;
}

}  // namespace

// ---- ConvexShape --------------------------------------------------------------------------------

ConvexShape ConvexShape::from_points(std::span<const Vector3> points, bool with_planes,
                                     std::size_t support_directions) {
  ConvexShape s;
  if (points.empty()) return s;
  if (points.size() <= support_directions) {
    s.vertices.assign(points.begin(), points.end());
  } else {
    std::set<std::size_t> chosen;
    for (const auto& d : detail::fibonacci_sphere(support_directions)) {
      std::size_t best = 0;
      double best_dot = -std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i < points.size(); ++i) {
        const double dot = points[i].dot(d);
        if (dot > best_dot) {
          best_dot = dot;
          best = i;
        }
      }
      chosen.insert(best);
    }
    for (std::size_t i : chosen) s.vertices.push_back(points[i]);
  }
  Vector3 c = Vector3::Zero();
  for (const auto& v : s.vertices) c += v;
  s.center = c / double(s.vertices.size());
  for (const auto& v : s.vertices) s.radius = std::max(s.radius, (v - s.center).norm());
  if (with_planes) s.planes = hull_planes(s.vertices);
  return s;
}

bool convex_intersect(const ConvexShape& a, const Transform& pose_a, const ConvexShape& b,
                      const Transform& pose_b, double margin) {
  if (a.vertices.empty() || b.vertices.empty()) return false;
  const double reach = a.radius + b.radius + margin;
  if ((pose_a * a.center - pose_b * b.center).squaredNorm() > reach * reach) return false;
  const PosedShape pa = posed(a, pose_a, margin), pb = posed(b, pose_b, 0.0);
  const ccd_t ccd = make_ccd();
  return ccdGJKIntersect(&pa, &pb, &ccd) != 0;
}

double convex_penetration(const ConvexShape& a, const Transform& pose_a, const ConvexShape& b,
                          const Transform& pose_b) {
  if (a.vertices.empty() || b.vertices.empty()) return 0.0;
  const double reach = a.radius + b.radius;
  if ((pose_a * a.center - pose_b * b.center).squaredNorm() > reach * reach) return 0.0;
  const PosedShape pa = posed(a, pose_a, 0.0), pb = posed(b, pose_b, 0.0);
  const ccd_t ccd = make_ccd();
  ccd_real_t depth = 0;
  ccd_vec3_t dir, pos;
  if (ccdMPRPenetration(&pa, &pb, &ccd, &depth, &dir, &pos) != 0) return 0.0;
  return double(depth);
}

bool convex_contains(const ConvexShape& shape, const Transform& pose, const Vector3& point,
                     double margin) {
  DRYSTONE_DEMAND(!shape.planes.empty(), "convex_contains needs a shape built with planes");
  const Vector3 local = pose.inverse(Eigen::Isometry) * point;
  if ((local - shape.center).squaredNorm() > (shape.radius + margin) * (shape.radius + margin))
    return false;
  for (const auto& p : shape.planes)
    if (p.head<3>().dot(local) > p.w() + margin) return false;
  return true;
}

// ---- cloud grid
// -----------------------------------------------------------------------------------

struct PlanningScene::CloudGrid {
  static constexpr double kCell = 0.2;
  std::vector<Vector3> points;
  std::vector<std::int32_t> labels;  // stone index, or -1 for map points
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> cells;

  static std::int64_t cell_of(double x) { return static_cast<std::int64_t>(std::floor(x / kCell)); }
  static std::uint64_t key(std::int64_t i, std::int64_t j, std::int64_t k) {
    const auto u = [](std::int64_t v) {
      return static_cast<std::uint64_t>(v + (1 << 20)) & 0x1fffff;
    };
    return (u(i) << 42) | (u(j) << 21) | u(k);
  }
  void add(const Vector3& p, std::int32_t label) {
    if (!p.allFinite()) return;
    cells[key(cell_of(p.x()), cell_of(p.y()), cell_of(p.z()))].push_back(
        std::uint32_t(points.size()));
    points.push_back(p);
    labels.push_back(label);
  }
};

// ---- PlanningScene
// --------------------------------------------------------------------------------

PlanningScene::PlanningScene(const model::MachineModel& machine, SiteState state,
                             SceneSettings settings)
    : machine_(&machine), state_(std::move(state)), settings_(settings) {
  if (!state_.site_T_base.matrix().allFinite())
    throw InputError("site state: site_T_base is not finite");
  std::set<std::string> ids;
  for (const auto& s : state_.stones) {
    if (s.id.empty()) throw InputError("site state: a stone has an empty id");
    if (!ids.insert(s.id).second) throw InputError("site state: duplicate stone id '" + s.id + "'");
    if (s.mesh.faces.empty() || s.mesh.vertices.empty())
      throw InputError("site state: stone '" + s.id + "' has an empty mesh");
    for (const auto& v : s.mesh.vertices)
      if (!v.allFinite())
        throw InputError("site state: stone '" + s.id + "' has a non-finite vertex");
    if (!s.site_T_stone.matrix().allFinite())
      throw InputError("site state: stone '" + s.id + "' has a non-finite pose");
  }
  if (state_.terrain.heights().empty())
    throw InputError("site state: the terrain heightfield is empty");

  grid_ = std::make_unique<CloudGrid>();
  for (const auto& p : state_.map_cloud) grid_->add(p.as_vector(), -1);
  rays_ = std::make_unique<model::RayCaster>();
  rays_->add_mesh(state_.terrain.to_mesh());
  for (std::size_t i = 0; i < state_.stones.size(); ++i) {
    const auto& s = state_.stones[i];
    hulls_.push_back(ConvexShape::from_points(s.mesh.vertices, false));
    stone_T_site_.push_back(s.site_T_stone.inverse(Eigen::Isometry));
    samples_.push_back(
        sample_surface(s.mesh, settings_.cloud_sample_spacing_m, settings_.seed * 1000003u + i));
    hull_centers_site_.push_back(s.site_T_stone * hulls_.back().center);
    stone_radius_max_ =
        std::max(stone_radius_max_, hulls_.back().radius + hulls_.back().center.norm());
    for (const auto& p : samples_.back()) grid_->add(s.site_T_stone * p, std::int32_t(i));
    ray_ids_.push_back(rays_->add_mesh(s.mesh, s.site_T_stone));
  }
  rays_->commit();

  for (const auto& lc : machine.link_collisions()) {
    link_shapes_.push_back(ConvexShape::from_points(lc.polytope.vertices, true));
    link_of_shape_.push_back(lc.link);
  }

  // Lever arms for dense checking: the distance from each joint to the farthest point it moves,
  // bounded by summing the chain's offsets at full telescope extension (grapple parts at the
  // widest opening, measured from the pitch joint in any roll/yaw).
  using model::JointId;
  const auto offset = [&](MachineLink l) {
    return machine.joint_transform(l, 0.0).translation().norm();
  };
  const double telescope_max = machine.joint_limit(JointId::kTelescope).upper;
  model::JointVector zero{};
  const auto rest = machine.forward_kinematics(zero, machine.grapple().max_opening);
  const Transform pitch_T_base =
      rest[model::index(MachineLink::kGrapplePitch)].inverse(Eigen::Isometry);
  double grapple_reach = 0.0;
  for (std::size_t k = 0; k < link_shapes_.size(); ++k) {
    if (!is_grapple_part(link_of_shape_[k])) continue;
    const Transform pitch_T_shape = pitch_T_base * rest[model::index(link_of_shape_[k])];
    for (const auto& v : link_shapes_[k].vertices)
      grapple_reach = std::max(grapple_reach, (pitch_T_shape * v).norm());
  }
  grapple_reach +=
      offset(MachineLink::kGrappleRoll) + 0.05;  // roll/yaw move parts about offset axes
  const double l_tele =
      offset(MachineLink::kTelescope) + telescope_max + offset(MachineLink::kGrapplePitch);
  const double l_boom = offset(MachineLink::kDipper);
  const Vector3 foot = machine.joint_transform(MachineLink::kBoom, 0.0).translation();
  levers_[model::index(JointId::kCabinSlew)] =
      foot.head<2>().norm() + l_boom + l_tele + grapple_reach;
  levers_[model::index(JointId::kBoom)] = l_boom + l_tele + grapple_reach;
  levers_[model::index(JointId::kDipper)] = l_tele + grapple_reach;
  levers_[model::index(JointId::kTelescope)] = 1.0;
  levers_[model::index(JointId::kGrapplePitch)] = grapple_reach;
  levers_[model::index(JointId::kGrappleRoll)] = grapple_reach;
  levers_[model::index(JointId::kGrappleYaw)] = grapple_reach;
}

PlanningScene::~PlanningScene() = default;

std::optional<std::size_t> PlanningScene::stone_index(const std::string& id) const {
  for (std::size_t i = 0; i < state_.stones.size(); ++i)
    if (state_.stones[i].id == id) return i;
  return std::nullopt;
}

CollisionReport PlanningScene::check(const ArmQuery& query) const {
  const auto& limits = machine_->joint_limits();
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    if (!std::isfinite(query.q[i]) || !limits[i].within(query.q[i]))
      return {true, "limits: " + std::string(model::kJointNames[i]), Obstacle::kJointLimits, {}};
  }
  const auto poses = machine_->forward_kinematics(query.q, query.opening);
  const auto& terrain = state_.terrain;
  const double margin = query.margin;
  const double tol = settings_.carried_contact_tolerance_m;
  const std::size_t n_stones = state_.stones.size();

  std::vector<Transform> site_T_shape(link_shapes_.size());
  for (std::size_t k = 0; k < link_shapes_.size(); ++k)
    site_T_shape[k] = state_.site_T_base * poses[model::index(link_of_shape_[k])];

  for (std::size_t k = 0; k < link_shapes_.size(); ++k) {
    const auto& shape = link_shapes_[k];
    const auto link = link_of_shape_[k];
    const Transform& pose = site_T_shape[k];
    const std::string link_name(model::name(link));
    // terrain
    if (link != MachineLink::kBase && link != MachineLink::kCabin) {
      for (const auto& v : shape.vertices) {
        const Vector3 p = pose * v;
        if (p.z() < terrain.height_at(p.x(), p.y()) + margin)
          return {true, link_name + " vs terrain", Obstacle::kTerrain, {}};
      }
    }
    // stones
    for (std::size_t j = 0; j < n_stones; ++j) {
      if (query.carried && *query.carried == j) continue;
      if (query.as_points && *query.as_points == j) {
        const Transform stone_T_shape =
            (query.site_T_as_points ? query.site_T_as_points->inverse(Eigen::Isometry)
                                    : stone_T_site_[j]) *
            pose;
        const Vector3 c = stone_T_shape * shape.center;
        const double r = shape.radius + margin;
        for (const auto& p : samples_[j]) {
          if ((p - c).squaredNorm() > r * r) continue;
          if (convex_contains(shape, stone_T_shape, p, margin))
            return {true, link_name + " vs stone " + state_.stones[j].id + " (points)",
                    Obstacle::kStone, state_.stones[j].id};
        }
        continue;
      }
      if (convex_intersect(shape, pose, hulls_[j], state_.stones[j].site_T_stone, margin))
        return {true, link_name + " vs stone " + state_.stones[j].id, Obstacle::kStone,
                state_.stones[j].id};
    }
  }
  // self-collision: grapple parts and the distal arm vs the cabin and undercarriage
  for (std::size_t a = 0; a < link_shapes_.size(); ++a) {
    const auto la = link_of_shape_[a];
    if (!is_grapple_part(la) && la != MachineLink::kTelescope) continue;
    for (std::size_t b = 0; b < link_shapes_.size(); ++b) {
      const auto lb = link_of_shape_[b];
      if (lb != MachineLink::kBase && lb != MachineLink::kCabin) continue;
      if (convex_intersect(link_shapes_[a], site_T_shape[a], link_shapes_[b], site_T_shape[b],
                           margin))
        return {true,
                std::string(model::name(la)) + " vs " + std::string(model::name(lb)),
                Obstacle::kMachine,
                {}};
    }
  }
  // carried stone
  if (query.carried) {
    const std::size_t c = *query.carried;
    if (c >= n_stones) return {true, "carried stone index out of range", Obstacle::kInvalid, {}};
    const Transform site_T_carried =
        state_.site_T_base * poses[model::index(MachineLink::kGrapple)] * query.grapple_T_carried;
    const auto& hull = hulls_[c];
    for (const auto& v : hull.vertices) {
      const Vector3 p = site_T_carried * v;
      if (p.z() < terrain.height_at(p.x(), p.y()) - std::max(tol, 0.0))
        return {
            true, "carried stone " + state_.stones[c].id + " vs terrain", Obstacle::kTerrain, {}};
    }
    for (std::size_t j = 0; j < n_stones; ++j) {
      if (j == c) continue;
      const auto& other_pose = state_.stones[j].site_T_stone;
      // A negative tolerance is a clearance the carried stone keeps from the other stones.
      if (tol < 0.0) {
        if (convex_intersect(hull, site_T_carried, hulls_[j], other_pose, -tol))
          return {true,
                  "carried stone " + state_.stones[c].id + " within " +
                      std::to_string(static_cast<int>(std::lround(-tol * 100.0))) +
                      " cm of stone " + state_.stones[j].id,
                  Obstacle::kStone, state_.stones[j].id};
        continue;
      }
      if (!convex_intersect(hull, site_T_carried, hulls_[j], other_pose, 0.0)) continue;
      if (convex_penetration(hull, site_T_carried, hulls_[j], other_pose) > tol)
        return {true, "carried stone " + state_.stones[c].id + " vs stone " + state_.stones[j].id,
                Obstacle::kStone, state_.stones[j].id};
    }
    for (std::size_t b = 0; b < link_shapes_.size(); ++b) {
      const auto lb = link_of_shape_[b];
      if (lb != MachineLink::kBase && lb != MachineLink::kCabin && lb != MachineLink::kBoom &&
          lb != MachineLink::kDipper)
        continue;
      if (convex_intersect(link_shapes_[b], site_T_shape[b], hull, site_T_carried, margin))
        return {true,
                "carried stone " + state_.stones[c].id + " vs " + std::string(model::name(lb)),
                Obstacle::kMachine,
                {}};
    }
  }
  return {};
}

bool PlanningScene::cloud_hits(std::span<const ConvexShape> shapes,
                               std::span<const Transform> site_T_shapes, double margin,
                               std::optional<std::size_t> skip_stone,
                               const std::optional<model::OrientedBox>& skip_box) const {
  DRYSTONE_DEMAND(shapes.size() == site_T_shapes.size(), "one pose per shape");
  for (std::size_t k = 0; k < shapes.size(); ++k) {
    model::Aabb box;
    for (const auto& v : shapes[k].vertices) box.extend(site_T_shapes[k] * v);
    if (box.empty()) continue;
    const Vector3 lo = box.min.array() - margin, hi = box.max.array() + margin;
    const Transform inv = site_T_shapes[k].inverse(Eigen::Isometry);
    for (auto i = CloudGrid::cell_of(lo.x()); i <= CloudGrid::cell_of(hi.x()); ++i)
      for (auto j = CloudGrid::cell_of(lo.y()); j <= CloudGrid::cell_of(hi.y()); ++j)
        for (auto l = CloudGrid::cell_of(lo.z()); l <= CloudGrid::cell_of(hi.z()); ++l) {
          const auto it = grid_->cells.find(CloudGrid::key(i, j, l));
          if (it == grid_->cells.end()) continue;
          for (std::uint32_t idx : it->second) {
            const std::int32_t label = grid_->labels[idx];
            if (skip_stone && label == std::int32_t(*skip_stone)) continue;
            const Vector3& p = grid_->points[idx];
            if (label < 0 && skip_box && skip_box->contains(p)) continue;
            const Vector3 local = inv * p;
            bool inside = true;
            for (const auto& pl : shapes[k].planes)
              if (pl.head<3>().dot(local) > pl.w() + margin) {
                inside = false;
                break;
              }
            if (inside) return true;
          }
        }
  }
  return false;
}

double PlanningScene::free_distance(const Vector3& origin, const Vector3& direction,
                                    double max_distance,
                                    std::optional<std::size_t> ignore_stone) const {
  model::Ray ray;
  ray.origin = origin;
  ray.direction = direction.normalized();
  ray.max_distance = max_distance;
  double travelled = 0.0;
  for (int hop = 0; hop < 16; ++hop) {
    const auto hit = rays_->cast(ray);
    if (!hit.hit()) return max_distance;
    if (ignore_stone && hit.geometry == ray_ids_[*ignore_stone]) {
      travelled = hit.distance + 1e-4;
      ray.min_distance = travelled;
      continue;
    }
    return std::min(max_distance, hit.distance);
  }
  return travelled;
}

std::array<double, model::kJointCount> PlanningScene::lever_arms(bool carrying) const {
  auto r = levers_;
  const double stone = carrying ? 2.0 * stone_radius_max_ : 0.0;
  for (std::size_t i = 0; i < model::kJointCount; ++i)
    if (!model::is_prismatic(static_cast<model::JointId>(i))) r[i] += stone;
  return r;
}

double PlanningScene::travel_bound(const model::JointVector& a, const model::JointVector& b,
                                   bool carrying) const {
  const auto r = lever_arms(carrying);
  double sum = 0.0;
  for (std::size_t i = 0; i < model::kJointCount; ++i) sum += r[i] * std::abs(a[i] - b[i]);
  return sum;
}

}  // namespace drystone::planner

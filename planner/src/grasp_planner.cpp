#include "drystone/planner/grasp_planner.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/stone.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace drystone::planner {
namespace {

using model::Transform;
using model::Vector3;

std::vector<Vector3> hemisphere(std::size_t n) {
  // Fibonacci points on the upper hemisphere (z >= 0): a jaw axis and its negation are one axis.
  std::vector<Vector3> out;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (std::size_t i = 0; i < n; ++i) {
    const double z = 1.0 - (double(i) + 0.5) / double(n);
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    out.emplace_back(r * std::cos(golden * double(i)), r * std::sin(golden * double(i)), z);
  }
  return out;
}

/// A geometric hypothesis before the scene checks.
struct Hypothesis {
  Grasp grasp;
  double base_score{0.0};  // encompass + com terms (pose independent)
};

struct Evaluator {
  const PlanningScene& scene;
  const ArmKinematics& kin;
  const GraspSettings& settings;
  std::size_t target;
  model::OrientedBox map_skip_box;  // where the map saw the target
  model::JointVector seed;
  std::map<std::string, std::size_t>& rejections;

  void reject(const char* why) { ++rejections[why]; }

  double tilt_cos(const Transform& site_T_grapple) const {
    return -site_T_grapple.linear().col(2).z();
  }

  double align_term(const Transform& site_T_grapple) const {
    const double down = std::max(0.0, -site_T_grapple.linear().col(2).z());
    const double level = 1.0 - std::abs(site_T_grapple.linear().col(1).z());
    return 0.5 * (down + level);
  }

  /// Grapple vs cloud, terrain and the target's own points at `site_T_stone`. True when free.
  bool grapple_free(const Grasp& g, const Transform& site_T_stone) const {
    const Transform site_T_grapple = site_T_stone * g.stone_T_grapple;
    const auto shapes = grapple_shapes(scene.machine(), g.open_width);
    std::vector<Transform> poses(shapes.size(), site_T_grapple);
    const auto& terrain = scene.state().terrain;
    for (std::size_t k = 0; k < shapes.size(); ++k)
      for (const auto& v : shapes[k].vertices) {
        const Vector3 p = site_T_grapple * v;
        if (p.z() < terrain.height_at(p.x(), p.y()) + 0.01) return false;
      }
    if (scene.cloud_hits(shapes, poses, 0.0, target, map_skip_box)) return false;
    const Transform stone_T_site = site_T_stone.inverse(Eigen::Isometry);
    for (std::size_t k = 0; k < shapes.size(); ++k) {
      const Transform stone_T_shape = stone_T_site * poses[k];
      for (const auto& p : scene.stone_samples(target))
        if (convex_contains(shapes[k], stone_T_shape, p, 0.0)) return false;
    }
    return true;
  }

  /// An IK solution whose arm is valid at the pose; pick: jaws open around the stone's points;
  /// place: the stone carried (it rests on the wall, within the contact tolerance).
  std::optional<model::JointVector> reachable(const Grasp& g, const Transform& site_T_stone,
                                              bool pick) const {
    const Transform site_T_grapple = site_T_stone * g.stone_T_grapple;
    const Transform base_T_grapple =
        scene.state().site_T_base.inverse(Eigen::Isometry) * site_T_grapple;
    const auto solutions = kin.solve_all(base_T_grapple, seed);
    std::size_t tried = 0;
    for (const auto& s : solutions) {
      if (++tried > 6) break;
      ArmQuery q;
      q.q = s.q;
      q.margin = scene.settings().margin_m;
      if (pick) {
        q.opening = g.open_width;
        q.as_points = target;
      } else {
        q.opening = g.contact_width;
        q.carried = target;
        q.grapple_T_carried = g.stone_T_grapple.inverse(Eigen::Isometry);
      }
      if (pick && !site_T_stone.isApprox(scene.state().stones[target].site_T_stone, 1e-9))
        q.site_T_as_points = site_T_stone;  // laid on another face (flip)
      if (!scene.valid(q)) continue;
      if (!pick) {
        // After release the jaws open around the stone where it now lies.
        ArmQuery released;
        released.q = s.q;
        released.margin = q.margin;
        released.opening = g.open_width;
        released.as_points = target;
        released.site_T_as_points = site_T_stone;
        if (!scene.valid(released)) continue;
      }
      return s.q;
    }
    return std::nullopt;
  }
};

}  // namespace

const char* to_string(GraspStatus status) {
  switch (status) {
    case GraspStatus::kOk:
      return "ok";
    case GraspStatus::kFlipRequired:
      return "flip_required";
    case GraspStatus::kUnreachable:
      return "unreachable";
    case GraspStatus::kTooWide:
      return "too_wide";
    case GraspStatus::kNoForceClosure:
      return "no_force_closure";
    case GraspStatus::kInvalidInput:
      return "invalid_input";
  }
  return "unknown";
}

std::vector<ConvexShape> grapple_shapes(const model::MachineModel& machine, double opening) {
  std::vector<ConvexShape> out;
  for (const auto& p : machine.grapple_collision(opening))
    out.push_back(ConvexShape::from_points(p.vertices, true));
  return out;
}

Transform resting_pose(const model::TriangleMesh& mesh, const Transform& site_T_stone,
                       const Vector3& face_down, const model::Heightfield& terrain, double gap) {
  // Rotation taking face_down (stone frame) to -z, then the current yaw about the vertical.
  const Vector3 down = face_down.normalized();
  const Eigen::Quaterniond tilt = Eigen::Quaterniond::FromTwoVectors(down, -Vector3::UnitZ());
  const Vector3 x_site = site_T_stone.linear().col(0);
  const double yaw = std::atan2(x_site.y(), x_site.x());
  Transform out = Transform::Identity();
  out.linear() =
      Eigen::AngleAxisd(yaw, Vector3::UnitZ()).toRotationMatrix() * tilt.toRotationMatrix();
  out.translation() = site_T_stone.translation();
  double lift = -std::numeric_limits<double>::infinity();
  for (const auto& v : mesh.vertices) {
    const Vector3 p = out * v;
    lift = std::max(lift, terrain.height_at(p.x(), p.y()) - p.z());
  }
  out.translation().z() += lift + gap;
  return out;
}

RestingFacet settle_on_flat_ground(const physics::ConvexHull& hull, const Vector3& com,
                                   const Vector3& down) {
  DRYSTONE_DEMAND(!hull.empty(), "settle_on_flat_ground: empty hull");
  DRYSTONE_DEMAND(down.allFinite() && down.norm() > 1e-12,
                  "settle_on_flat_ground: down must be finite and non-zero");
  const Vector3 d = down.normalized();
  std::size_t face = 0;
  for (std::size_t f = 1; f < hull.faces.size(); ++f)
    if (hull.faces[f].normal.dot(d) > hull.faces[face].normal.dot(d)) face = f;
  RestingFacet out;
  std::vector<bool> visited(hull.faces.size(), false);
  // Each tip lowers the centre of mass, so the walk ends; `visited` guards against round-off.
  for (;;) {
    visited[face] = true;
    const physics::HullFace& f = hull.faces[face];
    const Vector3 p = com - (f.normal.dot(com) - f.offset) * f.normal;
    // Signed distance of p inside each edge (the polygon runs counter-clockwise about the
    // outward normal): the most negative edge is the one the stone tips over.
    double worst = std::numeric_limits<double>::infinity();
    std::size_t worst_edge = 0;
    const std::size_t n = f.vertices.size();
    for (std::size_t e = 0; e < n; ++e) {
      const Vector3& a = hull.vertices[f.vertices[e]];
      const Vector3& b = hull.vertices[f.vertices[(e + 1) % n]];
      const Vector3 edge = b - a;
      const double length = edge.norm();
      if (length < 1e-12) continue;
      const double inside = edge.cross(p - a).dot(f.normal) / length;
      if (inside < worst) {
        worst = inside;
        worst_edge = e;
      }
    }
    out.normal = f.normal;
    out.com_height_m = f.offset - f.normal.dot(com);
    out.stability_margin_m = worst;
    if (worst >= 0.0) break;
    // The facet across the edge (a, b): it holds b -> a in its own order.
    const std::uint32_t a = f.vertices[worst_edge], b = f.vertices[(worst_edge + 1) % n];
    std::optional<std::size_t> next;
    for (std::size_t g = 0; g < hull.faces.size() && !next; ++g) {
      if (g == face) continue;
      const auto& v = hull.faces[g].vertices;
      for (std::size_t k = 0; k < v.size(); ++k)
        if (v[k] == b && v[(k + 1) % v.size()] == a) {
          next = g;
          break;
        }
    }
    if (!next || visited[*next]) break;
    face = *next;
    ++out.tips;
  }
  return out;
}

GraspResult plan_grasps(const PlanningScene& scene, const ArmKinematics& kinematics,
                        const GraspRequest& request, const GraspSettings& settings) {
  GraspResult result;
  const auto target_index = scene.stone_index(request.stone_id);
  if (!target_index) {
    result.message = "unknown stone id '" + request.stone_id + "'";
    return result;
  }
  if (!request.site_T_place.matrix().allFinite()) {
    result.message = "place pose is not finite";
    return result;
  }
  for (double v : request.seed)
    if (!std::isfinite(v)) {
      result.message = "IK seed is not finite";
      return result;
    }
  const std::size_t target = *target_index;
  const auto& stone = scene.state().stones[target];
  const auto& machine = scene.machine();
  const auto mass = model::compute_mass_properties(stone.mesh, stone.density_kg_m3);
  const Vector3 com = mass.center_of_mass;
  const auto jaws = machine.jaws(0.5 * machine.grapple().max_opening);
  const double jaw_half_depth = 0.5 * jaws.depth;
  const double jaw_half_width = 0.5 * jaws.width;
  const double max_opening = machine.grapple().max_opening;
  const double grip_force =
      machine.grapple().cylinder_area_m2 * machine.grapple().max_closing_pressure;
  const double weight = mass.mass * settings.gravity;
  double stone_radius = 0.0;
  for (const auto& v : stone.mesh.vertices) stone_radius = std::max(stone_radius, (v - com).norm());

  const auto& pick_pose = stone.site_T_stone;
  const auto& place_pose = request.site_T_place;
  const model::Aabb bounds = stone.mesh.bounds();
  model::OrientedBox skip_box;
  skip_box.pose = pick_pose * Eigen::Translation3d(bounds.center());
  skip_box.half_extents = 0.5 * bounds.size() + Vector3::Constant(0.03);

  // ---- 1. geometric hypotheses --------------------------------------------------------------
  // Vertex normals (area weighted): a contact counts only where the stone's surface faces the jaw
  // within the friction cone (Nguyen's condition on the contact normals).
  std::vector<Vector3> normals(stone.mesh.vertices.size(), Vector3::Zero());
  for (std::size_t f = 0; f < stone.mesh.faces.size(); ++f) {
    const Vector3 n = stone.mesh.face_normal(f) * stone.mesh.face_area(f);
    for (auto vi : stone.mesh.faces[f]) normals[std::size_t(vi)] += n;
  }
  for (auto& n : normals) n.normalize();
  std::vector<Hypothesis> hypotheses;
  const double cos_fc = std::cos(std::atan(settings.friction));
  std::size_t too_wide = 0, too_heavy = 0;
  std::vector<Vector3> axes = {Vector3::UnitX(), Vector3::UnitY(),
                               Vector3::UnitZ()};  // principal axes
  for (const auto& a : hemisphere(settings.axis_samples)) axes.push_back(a);
  const std::size_t n_vertices = stone.mesh.vertices.size();
  for (const Vector3& y : axes) {
    const Vector3 ref = std::abs(y.z()) < 0.9 ? Vector3::UnitZ() : Vector3::UnitX();
    const Vector3 e1 = y.cross(ref).normalized(), e2 = y.cross(e1);
    for (std::size_t ai = 0; ai < settings.approach_samples; ++ai) {
      const double angle = 2.0 * M_PI * double(ai) / double(settings.approach_samples);
      const Vector3 z = std::cos(angle) * e1 + std::sin(angle) * e2;
      const Vector3 x = y.cross(z);
      double h_min = std::numeric_limits<double>::infinity(), h_max = -h_min;
      for (const auto& v : stone.mesh.vertices) {
        const double h = (v - com).dot(z);
        h_min = std::min(h_min, h);
        h_max = std::max(h_max, h);
      }
      const double a0 = h_min + jaw_half_depth - settings.housing_clearance_m;
      for (std::size_t k = 0; k < settings.depth_variants; ++k) {
        const double a = a0 - double(k) * settings.depth_step_m;
        ++result.hypotheses;
        double w_min = std::numeric_limits<double>::infinity(), w_max = -w_min;
        std::vector<std::size_t> slab;
        for (std::size_t vi = 0; vi < n_vertices; ++vi) {
          const Vector3 r = stone.mesh.vertices[vi] - com;
          const double h = r.dot(z);
          if (h < a - jaw_half_depth || h > a + jaw_half_depth ||
              std::abs(r.dot(x)) > jaw_half_width)
            continue;
          slab.push_back(vi);
          const double w = r.dot(y);
          w_min = std::min(w_min, w);
          w_max = std::max(w_max, w);
        }
        if (!(w_max > w_min)) {
          ++result.rejections["empty_jaw_slab"];
          continue;
        }
        const double width = w_max - w_min;
        std::vector<Vector3> left, right;
        for (std::size_t vi : slab) {
          const Vector3 r = stone.mesh.vertices[vi] - com;
          const double w = r.dot(y);
          if (w >= w_max - settings.patch_tolerance_m && normals[vi].dot(y) >= cos_fc)
            left.push_back(r);
          if (w <= w_min + settings.patch_tolerance_m && normals[vi].dot(-y) >= cos_fc)
            right.push_back(r);
        }
        // Force closure: the best segment between the patches against both friction cones.
        double best_cos = -1.0;
        Vector3 best_l = Vector3::Zero(), best_r = Vector3::Zero();
        const std::size_t stride_l = std::max<std::size_t>(1, left.size() / 48);
        const std::size_t stride_r = std::max<std::size_t>(1, right.size() / 48);
        for (std::size_t i = 0; i < left.size(); i += stride_l)
          for (std::size_t j = 0; j < right.size(); j += stride_r) {
            const Vector3 seg = left[i] - right[j];
            const double c = seg.dot(y) / std::max(1e-12, seg.norm());
            if (c > best_cos) {
              best_cos = c;
              best_l = left[i];
              best_r = right[j];
            }
          }
        if (best_cos < cos_fc) {
          ++result.rejections["no_force_closure"];
          continue;
        }
        if (width + 2.0 * settings.clearance_m > max_opening) {
          ++too_wide;
          ++result.rejections["too_wide"];
          continue;
        }
        if (2.0 * settings.friction * grip_force < settings.grip_safety * weight) {
          ++too_heavy;
          ++result.rejections["grip_too_weak"];
          continue;
        }
        Hypothesis hyp;
        auto& g = hyp.grasp;
        g.stone_T_grapple.linear().col(0) = x;
        g.stone_T_grapple.linear().col(1) = y;
        g.stone_T_grapple.linear().col(2) = z;
        g.stone_T_grapple.translation() = com + a * z + 0.5 * (w_max + w_min) * y;
        g.contact_width = width;
        g.open_width = width + 2.0 * settings.clearance_m;
        g.friction_angle_used_rad = std::acos(std::clamp(best_cos, -1.0, 1.0));
        const double held =
            std::min(h_max, a + jaw_half_depth) - std::max(h_min, a - jaw_half_depth);
        g.encompass = std::clamp(held / std::max(1e-9, h_max - h_min), 0.0, 1.0);
        const Vector3 axis = (best_l - best_r).normalized();
        const double com_dist = (-best_r).cross(axis).norm();  // com is the origin of r
        g.com = std::clamp(1.0 - com_dist / std::max(1e-9, stone_radius), 0.0, 1.0);
        hyp.base_score = settings.w_encompass * g.encompass + settings.w_com * g.com;
        hypotheses.push_back(std::move(hyp));
      }
    }
  }
  if (hypotheses.empty()) {
    if (too_wide > 0) {
      result.status = GraspStatus::kTooWide;
      result.message = "stone '" + stone.id + "' is wider than the grapple opens (" +
                       std::to_string(max_opening) +
                       " m less 2 x clearance) in every jaw direction that holds it";
    } else {
      result.status = GraspStatus::kNoForceClosure;
      result.message = too_heavy > 0 ? "stone '" + stone.id + "' is too heavy for the grip (" +
                                           std::to_string(mass.mass) + " kg)"
                                     : "no jaw direction on stone '" + stone.id +
                                           "' gives a force-closure grasp";
    }
    return result;
  }

  Evaluator eval{scene, kinematics, settings, target, skip_box, request.seed, result.rejections};
  const double cos_tilt = std::cos(settings.max_approach_tilt_rad);
  const auto score_at = [&](Grasp& g, const Transform& pick) {
    g.align = 0.5 * (eval.align_term(pick * g.stone_T_grapple) +
                     eval.align_term(place_pose * g.stone_T_grapple));
    g.score =
        settings.w_align * g.align + settings.w_encompass * g.encompass + settings.w_com * g.com;
  };
  for (auto& h : hypotheses) score_at(h.grasp, pick_pose);
  std::stable_sort(
      hypotheses.begin(), hypotheses.end(),
      [](const Hypothesis& a, const Hypothesis& b) { return a.grasp.score > b.grasp.score; });

  // ---- 2. scene checks, best first; remember the ones that work at the place pose -------------
  std::vector<Grasp> place_ok;
  for (auto& h : hypotheses) {
    Grasp g = h.grasp;
    if (eval.tilt_cos(place_pose * g.stone_T_grapple) < cos_tilt) {
      eval.reject("approach_tilt_place");
      continue;
    }
    if (!eval.grapple_free(g, place_pose)) {
      eval.reject("collision_place");
      continue;
    }
    const auto q_place = eval.reachable(g, place_pose, false);
    if (!q_place) {
      eval.reject("unreachable_place");
      continue;
    }
    g.q_place = *q_place;
    place_ok.push_back(g);
    if (result.grasps.size() >= settings.max_grasps) continue;
    if (eval.tilt_cos(pick_pose * g.stone_T_grapple) < cos_tilt) {
      eval.reject("approach_tilt_pick");
      continue;
    }
    if (!eval.grapple_free(g, pick_pose)) {
      eval.reject("collision_pick");
      continue;
    }
    const auto q_pick = eval.reachable(g, pick_pose, true);
    if (!q_pick) {
      eval.reject("unreachable_pick");
      continue;
    }
    g.q_pick = *q_pick;
    result.grasps.push_back(g);
    if (result.grasps.size() >= settings.max_grasps) break;
  }
  if (!result.grasps.empty()) {
    result.status = GraspStatus::kOk;
    result.message = std::to_string(result.grasps.size()) + " grasps";
    return result;
  }
  if (place_ok.empty() || !request.try_flip) {
    result.status = GraspStatus::kUnreachable;
    result.place_blocked = place_ok.empty();
    result.message = place_ok.empty() ? "no grasp of stone '" + stone.id +
                                            "' is collision-free and reachable at the place pose"
                                      : "grasps work at the place pose but none at the pick pose";
    return result;
  }

  // ---- 3. flip: lay the stone on another face and retry the place-feasible grasps ----
  // A side asked for must be one the stone stays on: laid on an arbitrary canonical face it
  // often tips onto a neighbour (session 23: 4 of 16 turns in a 40-stone run ended 49-122 deg
  // from the side asked for, and the stone was asked to turn again or lost). So each canonical
  // direction is settled on the hull (settle_on_flat_ground) and the facet it comes to rest on
  // is what is asked for; the facet names the nearest canonical side for the operator.
  struct Face {
    Vector3 dir;
    const char* name;
    double com_height;
    bool stable;  ///< the walk ended on a facet the centre of mass is over (else cut short)
  };
  std::vector<Face> faces;
  const Vector3 down_now = pick_pose.linear().transpose() * -Vector3::UnitZ();
  const char* names[6] = {"+x", "-x", "+y", "-y", "+z", "-z"};
  const physics::ConvexHull hull = physics::compute_convex_hull(stone.mesh);
  const Vector3 lying_on = settle_on_flat_ground(hull, com, down_now).normal;
  for (int i = 0; i < 6; ++i) {
    Vector3 d = Vector3::Zero();
    d[i / 2] = (i % 2 == 0) ? 1.0 : -1.0;
    if (d.dot(down_now) > 0.7) continue;  // the face it already lies on
    const RestingFacet rest = settle_on_flat_ground(hull, com, d);
    if (rest.normal.dot(lying_on) > 0.999 || rest.normal.dot(down_now) > 0.95) continue;
    const bool seen = std::any_of(faces.begin(), faces.end(),
                                  [&](const Face& f) { return f.dir.dot(rest.normal) > 0.999; });
    if (seen) continue;
    Eigen::Index axis = 0;
    rest.normal.cwiseAbs().maxCoeff(&axis);
    const int nearest = 2 * int(axis) + (rest.normal[axis] < 0.0 ? 1 : 0);
    faces.push_back(
        {rest.normal, names[nearest], rest.com_height_m, rest.stability_margin_m >= 0.0});
  }
  // Stable facets first, then the lowest centre of mass.
  std::stable_sort(faces.begin(), faces.end(), [](const Face& a, const Face& b) {
    if (a.stable != b.stable) return a.stable;
    return a.com_height < b.com_height;
  });
  for (const auto& face : faces) {
    const Transform resting = resting_pose(stone.mesh, pick_pose, face.dir, scene.state().terrain);
    for (auto g : place_ok) {
      if (eval.tilt_cos(resting * g.stone_T_grapple) < cos_tilt) continue;
      if (!eval.grapple_free(g, resting)) continue;
      const auto q_pick = eval.reachable(g, resting, true);
      if (!q_pick) continue;
      g.q_pick = *q_pick;
      score_at(g, resting);
      result.status = GraspStatus::kFlipRequired;
      result.flip = FlipAdvice{face.dir, face.name, resting, g};
      result.message = "no grasp works where stone '" + stone.id + "' lies; lay it with its " +
                       face.name + " face down";
      return result;
    }
  }
  result.status = GraspStatus::kUnreachable;
  result.message = "grasps work at the place pose, none at the pick pose, and no flip helps";
  return result;
}

}  // namespace drystone::planner

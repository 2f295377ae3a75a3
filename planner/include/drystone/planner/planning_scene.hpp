#pragma once
/// @file planning_scene.hpp
/// The site state the grasp and motion planners work on (plain data), and the collision scene
/// built from it: convex polytopes of the machine's links, convex hulls of the localised stones,
/// the terrain heightfield, the map point cloud augmented with points sampled from the stone
/// meshes (paper 3.4: covers occlusion holes), and an Embree ray caster for clearance rays.
///
/// Collision rules (what "collision-free" means everywhere in the planner and its tests):
/// - machine links (arm, grapple, jaws) vs stones: GJK (libccd) between the link polytope grown
///   by `margin` and the stone's convex hull must report no intersection;
/// - machine links vs terrain: every polytope vertex at least `margin` above the heightfield
///   (the cabin and undercarriage stand on it and are not checked);
/// - the stone being picked, while not yet held, is represented by points sampled on its mesh
///   (the open jaws reach around it; its hull would fill the gap between them): no point inside a
///   grown link polytope;
/// - a carried stone (its convex hull, attached to the grapple) vs other stones: intersecting
///   hulls are accepted up to a penetration depth (libccd MPR) of `carried_contact_tolerance`,
///   and its vertices may lie that far below the terrain: a stone is set down on, and lifted off,
///   what supports it;
/// - self-collision: the grapple links, jaws and carried stone vs the cabin and undercarriage, and
///   the carried stone vs the boom and dipper.
///
/// Frames: stone meshes in their canonical frame, poses `site_T_stone`; the machine in its base
/// frame, placed by `site_T_base`; clouds in the site frame. Units SI (m, rad).
/// Thread-safety: a PlanningScene is immutable after construction; every const method may run
/// concurrently (OMPL validity checking, parallel grasp checks).
/// Errors: bad plain data (an empty or non-finite stone mesh, duplicate stone ids, a non-finite
/// pose) throws InputError naming the stone; queries never throw.

#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/mesh.hpp"
#include "drystone/model/point_cloud.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/model/terrain.hpp"

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace drystone::planner {

/// One localised stone of the site state.
struct SceneStone {
  std::string id;
  model::TriangleMesh mesh;  ///< canonical frame, closed
  model::Transform site_T_stone{model::Transform::Identity()};
  double density_kg_m3{2700.0};
  bool in_wall{false};  ///< already placed (informational: every stone is an obstacle)
};

/// What the planners are given: the machine's base pose, the terrain, the map and every localised
/// stone (on the ground and in the wall).
struct SiteState {
  model::Transform site_T_base{model::Transform::Identity()};
  model::Heightfield terrain;
  model::PointCloud map_cloud;  ///< site frame; may be empty (stones and terrain still count)
  std::vector<SceneStone> stones;
};

/// A convex polytope with precomputed support data: vertices (the support set), a bounding
/// sphere and, when requested, the face planes (n . x <= d, n unit) for point tests.
struct ConvexShape {
  std::vector<model::Vector3> vertices;
  model::Vector3 center{model::Vector3::Zero()};
  double radius{0.0};
  std::vector<Eigen::Vector4d> planes;  ///< (n, d); empty when built without planes

  /// From points: the support set is the points extreme along `support_directions` directions
  /// (all points when fewer than that are given), which keeps GJK fast on 2562-vertex stones.
  static ConvexShape from_points(std::span<const model::Vector3> points, bool with_planes,
                                 std::size_t support_directions = 256);
};

/// GJK intersection of two posed convex shapes, `a` grown by `margin` (m, Minkowski sum with a
/// sphere).
bool convex_intersect(const ConvexShape& a, const model::Transform& pose_a, const ConvexShape& b,
                      const model::Transform& pose_b, double margin = 0.0);
/// MPR penetration depth (m) of two posed convex shapes; 0 when they do not intersect.
double convex_penetration(const ConvexShape& a, const model::Transform& pose_a,
                          const ConvexShape& b, const model::Transform& pose_b);
/// Whether `point` (same frame as the pose) lies inside the posed shape grown by `margin` (its
/// planes pushed out by margin). Precondition (DEMAND): the shape has planes.
bool convex_contains(const ConvexShape& shape, const model::Transform& pose,
                     const model::Vector3& point, double margin = 0.0);

struct SceneSettings {
  double cloud_sample_spacing_m{0.04};  ///< spacing of points sampled on stone meshes
  double margin_m{0.02};                ///< growth of machine polytopes in planning checks
  /// How deep the carried stone may sink into the terrain or another stone (m); negative: a
  /// clearance it must keep from the other stones (the terrain then allows no contact).
  double carried_contact_tolerance_m{0.03};
  std::uint64_t seed{1};  ///< surface sampling
};

/// The configuration a validity query is about.
struct ArmQuery {
  model::JointVector q{};
  double opening{0.0};                 ///< m, jaw gap
  std::optional<std::size_t> carried;  ///< stone index held by the grapple
  model::Transform grapple_T_carried{model::Transform::Identity()};
  /// Stone index represented by its surface points instead of its hull (the stone about to be
  /// picked, or just released); never the carried one.
  std::optional<std::size_t> as_points;
  /// Pose of the `as_points` stone when it is not where the state has it (just placed, or laid
  /// on another face); nullopt: its state pose.
  std::optional<model::Transform> site_T_as_points;
  double margin{0.02};  ///< m, growth of the machine polytopes
};

/// Why a configuration is invalid (first failure found), for statuses and messages.
/// What a colliding query met (CollisionReport::obstacle).
enum class Obstacle {
  kNone,         ///< no collision
  kJointLimits,  ///< a joint outside its limits (or not finite)
  kTerrain,      ///< a link or the carried stone below the terrain (plus the margin)
  kStone,        ///< a stone of the scene (CollisionReport::stone_id), as hull or as points
  kMachine,      ///< the machine itself (grapple or arm vs cabin/undercarriage, carried vs arm)
  kInvalid,      ///< a malformed query (carried stone index out of range)
};

struct CollisionReport {
  bool collision{false};
  std::string what;  ///< e.g. "jaw_left vs stone s07", "limits: boom", "telescope vs terrain"
  Obstacle obstacle{Obstacle::kNone};
  std::string stone_id;  ///< the stone met (kStone), else empty
};

class PlanningScene {
 public:
  /// Builds hulls, surface samples, the cloud grid and the ray caster. Throws InputError on bad
  /// stones (see the file comment).
  PlanningScene(const model::MachineModel& machine, SiteState state, SceneSettings settings = {});
  ~PlanningScene();
  PlanningScene(const PlanningScene&) = delete;
  PlanningScene& operator=(const PlanningScene&) = delete;

  const model::MachineModel& machine() const { return *machine_; }
  const SiteState& state() const { return state_; }
  const SceneSettings& settings() const { return settings_; }
  std::optional<std::size_t> stone_index(const std::string& id) const;
  /// The hull of stone i in its canonical frame.
  const ConvexShape& stone_hull(std::size_t i) const { return hulls_[i]; }
  /// Surface samples of stone i in its canonical frame.
  const std::vector<model::Vector3>& stone_samples(std::size_t i) const { return samples_[i]; }

  /// Full validity check: joint limits and every collision rule above. Stone poses are those of
  /// the state, except that the carried stone is at the grapple.
  CollisionReport check(const ArmQuery& query) const;
  bool valid(const ArmQuery& query) const { return !check(query).collision; }

  /// Whether any point of the augmented cloud lies inside one of `shapes` (each posed by its
  /// transform, site frame, grown by margin). Points of stone `skip_stone` are ignored, as are map
  /// points inside `skip_box` (the stone being grasped, where the map saw it).
  bool cloud_hits(std::span<const ConvexShape> shapes,
                  std::span<const model::Transform> site_T_shapes, double margin,
                  std::optional<std::size_t> skip_stone,
                  const std::optional<model::OrientedBox>& skip_box) const;

  /// Free distance along `direction` from `origin` (site frame) against the terrain and every
  /// stone except `ignore_stone`, capped at `max_distance`.
  double free_distance(const model::Vector3& origin, const model::Vector3& direction,
                       double max_distance, std::optional<std::size_t> ignore_stone) const;

  /// Bound on how far any point of the machine (and a carried stone) can move when the joints move
  /// by |dq| (m), for dense checking: sum_i r_i |dq_i|.
  double travel_bound(const model::JointVector& a, const model::JointVector& b,
                      bool carrying) const;
  /// The lever arms r_i of travel_bound (m per rad, or m per m for the telescope), derived from
  /// the machine's chain at full extension plus the largest stone's radius when carrying.
  std::array<double, model::kJointCount> lever_arms(bool carrying) const;

 private:
  struct CloudGrid;
  const model::MachineModel* machine_;
  SiteState state_;
  SceneSettings settings_;
  std::vector<ConvexShape> hulls_;                    // per stone, canonical frame
  std::vector<model::Transform> stone_T_site_;        // inverse poses
  std::vector<std::vector<model::Vector3>> samples_;  // per stone, canonical frame
  std::vector<model::Vector3> hull_centers_site_;     // bounding sphere centres, site frame
  std::vector<ConvexShape> link_shapes_;  // per link collision, link frame (with planes)
  std::vector<model::MachineLink> link_of_shape_;
  std::unique_ptr<CloudGrid> grid_;
  std::unique_ptr<model::RayCaster> rays_;
  std::vector<model::GeometryId> ray_ids_;  // per stone
  double stone_radius_max_{0.0};
  std::array<double, model::kJointCount> levers_{};  // without a stone
};

}  // namespace drystone::planner

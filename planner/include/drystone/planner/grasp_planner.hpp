#pragma once
/// @file grasp_planner.hpp
/// Grasp planning (paper 3.4): where the grapple takes a stone so that it can both pick it where
/// it lies and put it down at its planned pose in the wall.
///
/// Hypotheses: in the stone's canonical frame, jaw-closing axes y over a Fibonacci hemisphere and,
/// for each, approach axes z around it; the jaw centre on the line through the centre of mass
/// along y, as deep as the grapple housing allows (and shallower variants). For each hypothesis
/// the stone's vertices inside the jaw slab give the two contact patches (within 2 cm of the
/// extreme planes along +-y), the contact width and so the opening.
///
/// Checks, in order (each rejection is counted in GraspResult::rejections):
///  1. force closure with Coulomb friction (Nguyen): contact points are patch vertices whose
///     surface normal lies in the jaw's friction cone, and some segment between a left and a right
///     contact lies inside both cones (angle to y <= atan(mu)) ("no_force_closure");
///  2. width + 2 clearance <= the grapple's maximum opening ("too_wide");
///  3. the closing force holds the weight: 2 mu F >= grip_safety m g ("grip_too_weak");
///  4. approach tilt from the vertical <= max_approach_tilt at pick and place ("approach_tilt");
///  5. at the place pose, then at the pick pose: the grapple polytopes (housing, open jaws at
///     width + 2 clearance) vs the augmented map cloud and the terrain ("collision_place",
///     "collision_pick"); an IK solution within joint limits whose arm is collision-free
///     ("unreachable_place", "unreachable_pick").
/// Score (higher is better, each term in [0, 1]): w_align * mean over pick/place of the approach's
/// alignment with the downward vertical (and the jaw axis' with the horizontal) + w_encompass *
/// fraction of the stone's extent along the approach held between the jaws + w_com * (1 - distance
/// of the centre of mass to the contact axis / stone radius).
///
/// Statuses: kOk (ranked grasps, best first); kFlipRequired when grasps work at the place pose but
/// none at the pick pose and laying the stone on another face (one of its canonical +-x, +-y,
/// +-z faces down) makes one work: `flip` names that face and the resting pose; kUnreachable when
/// geometric grasps exist but none is collision-free and reachable at both poses (and no flip
/// helps); kTooWide when no hypothesis fits the jaws; kNoForceClosure when none that fits holds;
/// kInvalidInput for an unknown stone id or a non-finite pose.
///
/// Frames: `stone_T_grapple` maps the grapple frame (machine_model.hpp) into the stone's
/// canonical frame; site and base frames as in planning_scene.hpp. Units SI.
/// Determinism: no randomness beyond the scene's seeded surface samples.
/// Thread-safety: plan_grasps only reads the scene; concurrent calls are safe.

#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"
#include "drystone/physics/convex_hull.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <map>
#include <optional>
#include <string>
#include <vector>

namespace drystone::planner {

struct GraspSettings {
  std::size_t axis_samples{40};      ///< jaw-axis directions over the hemisphere
  std::size_t approach_samples{12};  ///< approach directions around each jaw axis
  std::size_t depth_variants{7};     ///< deepest, then depth_step_m steps shallower
  double depth_step_m{0.1};
  double clearance_m{0.05};          ///< per side between open jaws and stone
  double housing_clearance_m{0.03};  ///< between the stone's top and the grapple housing
  double patch_tolerance_m{0.02};
  double friction{0.5};  ///< Coulomb coefficient, rock on steel
  double grip_safety{2.0};
  double max_approach_tilt_rad{1.05};  ///< from the downward vertical, at pick and place
  double w_align{1.0};
  double w_encompass{1.0};
  double w_com{1.0};
  std::size_t max_grasps{8};  ///< ranked grasps to return
  double gravity{9.81};
};

struct Grasp {
  model::Transform stone_T_grapple{model::Transform::Identity()};
  double contact_width{0.0};  ///< m, jaw gap when closed on the stone
  double open_width{0.0};     ///< m, contact width + 2 clearance
  double score{0.0};
  double align{0.0}, encompass{0.0}, com{0.0};  ///< score terms, each in [0, 1]
  double friction_angle_used_rad{0.0};          ///< best contact segment's angle to the jaw normal
  model::JointVector q_pick{};                  ///< IK at the pick pose (jaws open)
  model::JointVector q_place{};                 ///< IK at the place pose
};

enum class GraspStatus {
  kOk,
  kFlipRequired,
  kUnreachable,
  kTooWide,
  kNoForceClosure,
  kInvalidInput
};
const char* to_string(GraspStatus status);

struct FlipAdvice {
  model::Vector3 face_down_stone{model::Vector3::Zero()};  ///< unit, stone frame: this side down
  std::string face;                                        ///< "+x", "-y", ...
  model::Transform site_T_resting{model::Transform::Identity()};  ///< the stone flipped in place
  Grasp grasp;  ///< a grasp that works after the flip
};

struct GraspRequest {
  std::string stone_id;
  model::Transform site_T_place{model::Transform::Identity()};  ///< planned pose in the wall
  model::JointVector seed{};  ///< IK seed (the arm's current configuration)
  bool try_flip{true};
};

struct GraspResult {
  GraspStatus status{GraspStatus::kInvalidInput};
  std::string message;
  std::vector<Grasp> grasps;  ///< ranked, best first (kOk)
  std::optional<FlipAdvice> flip;
  /// kUnreachable: no hypothesis works at the place pose (tilt, collision or reach there), so
  /// the placement, not the way the stone lies, is what fails.
  bool place_blocked{false};
  std::size_t hypotheses{0};
  std::map<std::string, std::size_t> rejections;
};

/// Plans grasps for one stone of the scene. Never throws for bad requests (kInvalidInput).
GraspResult plan_grasps(const PlanningScene& scene, const ArmKinematics& kinematics,
                        const GraspRequest& request, const GraspSettings& settings = {});

/// The grapple polytopes (housing and both jaws at `opening`) in the grapple frame, with planes.
std::vector<ConvexShape> grapple_shapes(const model::MachineModel& machine, double opening);

/// The resting pose of a stone laid with the canonical unit direction `face_down` pointing down,
/// its footprint centred at `site_T_stone`'s position and its yaw kept, the lowest vertex on the
/// terrain plus `gap` (m).
model::Transform resting_pose(const model::TriangleMesh& mesh, const model::Transform& site_T_stone,
                              const model::Vector3& face_down, const model::Heightfield& terrain,
                              double gap = 0.005);

/// Where a stone laid on flat ground with `down` (stone frame) pointing down comes to rest: the
/// facet of its convex hull it settles on, by quasi-static toppling. The support facet is the
/// one whose outward normal is closest to `down`; while the centre of mass, projected onto that
/// facet, lies outside it, the stone tips over the edge it lies farthest beyond onto the facet
/// across that edge. Dynamics (a roll carried on by momentum) and uneven ground are not
/// modelled. Frames: stone frame throughout; metres.
struct RestingFacet {
  model::Vector3 normal{model::Vector3::Zero()};  ///< the facet's outward normal: lay this down
  double com_height_m{0.0};  ///< height of the centre of mass above the facet's plane
  /// Distance of the projected centre of mass inside the facet (< 0: the walk was cut short and
  /// the facet is not stable).
  double stability_margin_m{0.0};
  std::size_t tips{0};  ///< edges tipped over from the first support facet
};
/// DEMAND: the hull is not empty and `down` is finite and non-zero.
RestingFacet settle_on_flat_ground(const physics::ConvexHull& hull,
                                   const model::Vector3& center_of_mass,
                                   const model::Vector3& down);

}  // namespace drystone::planner

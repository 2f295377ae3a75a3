#pragma once
/// @file motion_planner.hpp
/// Arm motion planning (paper 3.4): OMPL RRTConnect in joint space, shortcutting, a cubic spline
/// with a time scaling inside every joint's velocity and acceleration limits, and the
/// pick-and-place sequence around a grasp.
///
/// Joint-space planning: OMPL plans in time-scaled joint coordinates (q_i / v_max,i), so its
/// Euclidean metric is time-like. The validity checker is PlanningScene::check (thread-safe, const)
/// and the motion validator checks a straight joint-space segment so densely that no point of the
/// machine or the carried stone moves more than `check_step_m` between checks (lever-arm bound,
/// PlanningScene::travel_bound). The path is shortcut (seeded random pairs, then a greedy pass),
/// fitted with a natural cubic spline q(s) over the time-like chord length s, verified densely
/// (`verify_step_m`, links grown by the scene margin) and, where the spline strays into a
/// collision or over a limit, refitted with more waypoints; a path that still fails is executed as
/// straight segments with stops at the waypoints (the validated polyline itself). The time scaling
/// s(t) is a trapezoid whose speed and acceleration are bounded so that |q_i'| s' <= v_max,i and
/// |q_i''| s'^2 + |q_i'| |s''| <= a_max,i.
///
/// Pick and place (plan_pick_and_place): transit (OMPL, jaws open) to a pre-grasp pose
/// `pregrasp_distance_m` back along the grasp's approach axis; straight descent onto the grasp;
/// close the jaws; straight vertical lift; carry (OMPL, stone held) to a pre-place pose; final
/// approach along the direction of largest clearance (ray casting from the stone's and the jaws'
/// vertices at the place pose over a cone of directions about the vertical) down to `hover_m` above
/// the place pose; straight vertical set-down; open the jaws; straight retreat back along the
/// approach axis. Straight segments are IK at every `cartesian_step_m` with the telescope kept.
///
/// Budgets: PlanningBudget, per OMPL query: an iteration count (tests, deterministic) or seconds
/// (production: the only clock the planner uses, inside OMPL's termination condition).
/// Determinism: OMPL's seed generator is global, so the OMPL section of each query runs under a
/// process-wide mutex after ompl::RNG::setSeed(seed); shortcutting uses its own seeded generator.
/// Same inputs and seed with an iteration budget -> the same trajectory.
/// Thread-safety: all functions may be called concurrently (OMPL sections are serialised).
/// Errors: never throw for bad requests: statuses (kInvalidInput with a message).

#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace drystone::planner {

struct PlanningBudget {
  enum class Kind { kIterations, kTime };
  Kind kind{Kind::kIterations};
  unsigned iterations{20000};
  double seconds{5.0};
  static PlanningBudget of_iterations(unsigned n) { return {Kind::kIterations, n, 0.0}; }
  static PlanningBudget of_seconds(double s) { return {Kind::kTime, 0, s}; }
};

enum class MotionStatus {
  kExact,         ///< a trajectory to the goal
  kApproximate,   ///< OMPL reached only near the goal: no trajectory
  kTimeout,       ///< budget used up without a solution
  kInfeasible,    ///< no IK for a required pose, a blocked straight segment, or no grasp
  kInvalidStart,  ///< the start configuration violates limits or collides
  kInvalidGoal,   ///< the goal configuration violates limits or collides
  kInvalidInput,  ///< bad request (unknown stone, non-finite values)
};
const char* to_string(MotionStatus status);

struct MotionSettings {
  double check_step_m{0.02};   ///< planning: max travel between validity checks
  double verify_step_m{0.01};  ///< final trajectory verification
  unsigned shortcut_attempts{60};
  unsigned spline_refits{4};
  double velocity_scale{0.95};  ///< fraction of the joint limits used
  double acceleration_scale{0.95};
  double cartesian_step_m{0.01};
  double max_step_cost_s{0.5};  ///< IK continuity on straight segments (ArmKinematics::cost)
  double pregrasp_distance_m{0.6};
  double lift_height_m{0.5};
  double approach_distance_m{0.6};
  double hover_m{0.1};
  double retreat_m{0.5};
  /// After the release the jaws open up to this much wider than at the pick, as far as the place
  /// pose and the retreat leave room (checked down in 2 cm steps): jaws left at the pick opening
  /// touched a stone that had settled a centimetre after its release and dragged it 0.64 m off
  /// its seat during the retreat (`drystone simulate`). 0: open to the pick opening only.
  double release_extra_opening_m{0.3};
  double approach_cone_rad{0.7};  ///< largest tilt of a candidate approach direction
  std::size_t approach_rings{3};
  std::size_t approach_azimuths{8};
  std::uint32_t seed{1};
  std::size_t max_grasp_attempts{3};  ///< ranked grasps tried by plan_pick_and_place
  /// plan_pick_and_place's transit (the empty grapple to the pre-grasp pose) is planned first
  /// with the machine grown by this much, m, and with the scene's margin only where that finds
  /// no path (its start or goal within it of a stone, or no way through): the stones it passes
  /// are where perception put them, a few centimetres and degrees off, and the arm overshoots
  /// a stop. 0: the scene's margin only (default).
  double transit_margin_m{0.0};
};

/// A natural cubic spline through joint waypoints over the time-like chord length s (s).
struct JointSpline {
  std::vector<double> s;                    ///< knots, s[0] = 0
  std::vector<model::JointVector> points;   ///< waypoints
  std::vector<model::JointVector> b, c, d;  ///< per interval: q = p + b t + c t^2 + d t^3
  double length() const { return s.empty() ? 0.0 : s.back(); }
  /// q, dq/ds, d2q/ds2 at s (clamped to [0, length]).
  void eval(double at, model::JointVector& q, model::JointVector& dq,
            model::JointVector& ddq) const;
  /// Fits through the waypoints (>= 1; consecutive duplicates removed); the knots are the
  /// cumulative Euclidean distance in time-like units (q_i / v_max,i). Two points: a straight line.
  static JointSpline fit(std::vector<model::JointVector> points, const model::JointLimits& limits);
};

/// One piece of a trajectory, executed from rest to rest.
struct TrajectorySegment {
  std::string
      name;  ///< transit, descend, close_jaws, lift, carry, approach, set_down, open_jaws, retreat
  double t0{0.0};        ///< s, start time in the whole trajectory
  double duration{0.0};  ///< s
  JointSpline spline;
  double v_s{0.0}, a_s{0.0};  ///< trapezoid speed (1) and acceleration (1/s) in s
  double opening0{0.0},
      opening1{0.0};  ///< jaw gap at the start and end, m (changes only in jaw segments)
  /// The collision context this segment is valid in (q is ignored): what is carried, which stone
  /// is checked as points and where, the margin used in planning.
  /// Jaw segments (close_jaws, open_jaws: the arm still) are valid at their open end.
  ArmQuery context;
  bool fallback_polyline{false};  ///< the spline failed verification; straight pieces with stops
};

struct TrajectorySample {
  double t{0.0};
  model::JointVector q{}, qd{}, qdd{};
  double opening{0.0};
  std::size_t segment{0};
};

struct Trajectory {
  std::vector<TrajectorySegment> segments;
  double duration() const {
    return segments.empty() ? 0.0 : segments.back().t0 + segments.back().duration;
  }
  TrajectorySample sample(double t) const;
  /// Samples every dt (s), the last one at the end.
  std::vector<TrajectorySample> samples(double dt) const;
};

/// Joint-space motion between two configurations in one collision context.
struct MotionRequest {
  model::JointVector start{}, goal{};
  ArmQuery context;  ///< q ignored; opening, carried stone, as-points stone, margin
  PlanningBudget budget;
  std::string name{"move"};
};
struct MotionResult {
  MotionStatus status{MotionStatus::kInvalidInput};
  std::string message;
  std::vector<TrajectorySegment>
      segments;                  ///< kExact only (several when the polyline fallback ran)
  std::size_t raw_waypoints{0};  ///< OMPL path before shortcutting
  std::size_t waypoints{0};      ///< after shortcutting
};
MotionResult plan_joint_motion(const PlanningScene& scene, const MotionRequest& request,
                               const MotionSettings& settings = {});

/// Time-parametrises a validated waypoint list into segments named `name` (spline, verified, or
/// the polyline fallback: one segment per straight piece), appended to `out`. Returns false when
/// even the polyline fails the dense check (`message` says where).
bool make_segments(const PlanningScene& scene, const std::vector<model::JointVector>& waypoints,
                   const ArmQuery& context, const std::string& name, const MotionSettings& settings,
                   std::vector<TrajectorySegment>& out, std::string& message);

/// Dense check of one segment: every `step_m` of machine travel (lever-arm bound) and at the end,
/// with `margin` (m) growth of the machine polytopes. Returns the first failing time or nullopt.
std::optional<double> first_invalid_time(const PlanningScene& scene,
                                         const TrajectorySegment& segment, double step_m,
                                         double margin, std::string* what = nullptr);

struct PickAndPlaceRequest {
  std::string stone_id;
  model::Transform site_T_place{model::Transform::Identity()};
  model::JointVector start{};  ///< the arm's current configuration
  PlanningBudget budget;       ///< per OMPL query (transit, carry)
  /// The jaws' opening at `start` as measured, m. The start is checked with it, and so is every
  /// opening between it and the grasp's approach opening (the jaws open or close to that before
  /// the arm moves). nullopt: unknown, the start is checked with the jaws closed.
  std::optional<double> start_opening_m;
};

struct PickAndPlaceResult {
  MotionStatus status{MotionStatus::kInvalidInput};
  std::string message;
  GraspResult grasps;                ///< what plan_grasps returned (flip advice included)
  std::optional<std::size_t> grasp;  ///< index into grasps.grasps of the one used
  Trajectory trajectory;             ///< kExact only
  model::Vector3 approach_direction{model::Vector3::UnitZ()};  ///< site frame, unit, up
  double approach_clearance_m{0.0};
};

/// Plans grasps, then the whole pick-and-place motion for the first ranked grasp that works.
/// status kInfeasible with grasps.status != kOk when no grasp works (see grasps.flip).
PickAndPlaceResult plan_pick_and_place(const PlanningScene& scene, const ArmKinematics& kinematics,
                                       const PickAndPlaceRequest& request,
                                       const GraspSettings& grasp_settings = {},
                                       const MotionSettings& settings = {});

/// A start configuration: arm raised and folded over the front, grapple hanging down.
model::JointVector default_start_configuration(const model::MachineModel& machine);

}  // namespace drystone::planner

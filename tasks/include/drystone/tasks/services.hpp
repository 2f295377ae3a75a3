#pragma once
/// @file services.hpp
/// The seams between the controller's work and the planners/perception: small abstract roles
/// with plain-data requests and results and a rich status, in the style of OMPL's planner
/// interfaces. The runtime builds a task graph per state-machine work item whose tasks call
/// these; the end-to-end integration implements them over planner::PlacementPlanner, the
/// perception functions and the grasp/motion planners; tests use fakes.
///
/// Contract for every function: may be called from any worker thread (implementations must be
/// safe for concurrent const use or lock internally); must check `cancel` between granules of
/// work and return kCancelled soon after it is set; never throws for runtime faults (a thrown
/// exception is caught at the task boundary and reported as a failed task).
/// Frames: site (ENU); units SI; joint vectors in model::JointId order.

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "drystone/model/geometry.hpp"
#include "drystone/model/joints.hpp"
#include "drystone/tasks/cancellation.hpp"

namespace drystone::tasks {

/// Joint-space trajectory: positions at times from its start (s), strictly increasing times.
struct TrajectoryPoint {
  double t_s{0.0};
  model::JointVector position{};
};
struct Trajectory {
  std::vector<TrajectoryPoint> points;
  /// A place's set-down is a guarded move ("descend until contact"): from guarded_from_s to the
  /// end the grapple descends guarded_length_m (straight-line distance of the grapple, m), and a
  /// contact on the wrist force sensor ends the motion where it is met (the runtime stops the
  /// arm and releases there). A grasp approach's descent around the stone is guarded the same
  /// way: a contact stops the empty jaws where they meet the stone (or the ground) and they close
  /// there (the stone's unseen side is not where its model has it). Unset: no guarded part, the
  /// motion runs to its end.
  std::optional<double> guarded_from_s;
  double guarded_length_m{0.0};
  /// The empty grapple's transit (the grasp approach before its descent, a scan sweep): from
  /// the start to this time the grapple holds nothing and should touch nothing; a contact on
  /// the wrist force sensor stops the arm and fails the work. Unset: not guarded.
  std::optional<double> contact_free_until_s;
  /// Empty, or one value per point: for the points of the guarded part, the grapple's
  /// straight-line distance from that point's pose to the release pose (the guarded part's
  /// end), m; 0 elsewhere. The runtime reads it at the measured joints where a contact stops
  /// the descent (without it, it estimates the height from the time into the guarded part).
  /// A grasp approach: the distance to the grasp pose (the descent's end).
  std::vector<double> guarded_remaining_m;
  /// The height above the release pose at measured joints `q`: guarded_remaining_m
  /// interpolated at the point of the guarded part's joint path nearest to q (joint-space
  /// distance, slew and rotator wrapped). nullopt without guarded_remaining_m.
  std::optional<double> guarded_remaining_at(const model::JointVector& q) const;
  /// Empty, or one per point: the grapple's orientation in the site frame there (forward
  /// kinematics). The runtime turns the wrist force reading (grapple frame) into the site frame
  /// with it, so that the held stone's weight does not seem to change as the grapple tilts and
  /// turns on the carry.
  std::vector<Eigen::Quaterniond> site_R_grapple;
  /// site_R_grapple interpolated (slerp) at the point of the path nearest to `q` among the
  /// points between times `from_s` and `to_s`. nullopt without site_R_grapple.
  std::optional<Eigen::Quaterniond> site_R_grapple_at(const model::JointVector& q, double from_s,
                                                      double to_s) const;
  /// The point of the path between times from_s and to_s nearest to q (joint-space distance,
  /// slew and rotator wrapped): segment `index` (from point index to index + 1) at `fraction`.
  struct PathPosition {
    std::size_t index{0};
    double fraction{0.0};
  };
  std::optional<PathPosition> nearest(const model::JointVector& q, double from_s,
                                      double to_s) const;
  /// The way the arm came to `q` along this path: q, then the path's points before the point
  /// nearest to q (searched between from_s and to_s), most recent first, back to the start;
  /// unwrapped on the slew and the rotator point to point from q. Empty when the path is empty.
  std::vector<model::JointVector> path_back_from(const model::JointVector& q, double from_s,
                                                 double to_s) const;
  double duration_s() const { return points.empty() ? 0.0 : points.back().t_s; }
  /// Linear interpolation at t (clamped to the ends). Empty trajectory: precondition violation.
  model::JointVector sample(double t_s) const;
};

enum class ServiceStatus : std::uint8_t {
  kOk,
  kNeedsFlip,    ///< grasp: the stone cannot be grasped for this solution as it lies
  kNoSolution,   ///< placement: nothing fits (detail says why)
  kEmpty,        ///< placement: no stone left
  kUnreachable,  ///< grasp/motion: no collision-free motion found
  kNotFound,     ///< perception: the stone was not found again
  kCancelled,
  kFailed,
};
std::string_view to_string(ServiceStatus status);

struct CandidatePlacement {
  std::string stone_id;
  model::Transform site_T_stone{model::Transform::Identity()};
  double score{0.0};  ///< lower is better
  std::string summary;
};

struct PlacementResult {
  ServiceStatus status{ServiceStatus::kFailed};
  /// Best first (top-k), in the planner's order: the first passed its acceptance checks (e.g.
  /// robust to the set-down's error) and need not have the lowest score. Never re-sort it.
  std::vector<CandidatePlacement> ranked;
  std::string detail;
};

/// The next stone Digitize works on. `scan_needed`: the runtime picks `stone_id` up
/// (plan_grasp with put_back), brings it to the scan station (MotionGoal::kLift), spins it in
/// front of the LiDARs (MotionGoal::kSpinScan, recorded), calls reconstruct_held, sets it back
/// down where it lay (MotionGoal::kPlace, then kRetreat) and calls locate_digitized. Without
/// (a model known already, or nothing left): done at once. `remaining`: the stones still to
/// digitize after this one (0 with an empty `stone_id`: none left).
struct DigitizeTarget {
  ServiceStatus status{ServiceStatus::kFailed};
  std::string stone_id;
  bool scan_needed{false};
  std::size_t remaining{0};
  std::string detail;
};

struct SurveyResult {
  ServiceStatus status{ServiceStatus::kFailed};
  std::vector<std::string> stones;  ///< detected stone ids
  std::string detail;
};

/// Per stone id, placements that failed for it (site frame, m).
using AvoidByStone = std::map<std::string, std::vector<model::Vector3>>;

/// World-model work: perception and the placement planner.
class WorldService {
 public:
  virtual ~WorldService() = default;
  /// Detects the stones on the site, on the returns of the survey sweep the runtime streamed
  /// just before (MotionGoal::kSurveySweep), or of a scan from where the machine stands.
  virtual SurveyResult survey(const CancellationToken& cancel) = 0;
  /// Chooses the next stone to digitize (see DigitizeTarget) and prepares its pick-up (the
  /// grasp is planned on what the survey saw of it).
  virtual DigitizeTarget digitize_next(const CancellationToken& cancel) = 0;
  /// Reconstructs the held stone from the spin scan just recorded (the returns streamed while
  /// the MotionGoal::kSpinScan trajectory ran): its mesh becomes the stone's model, its pose in
  /// the jaws the measured grasp, and where it lay the goal of the put-back. kOk when
  /// reconstructed; kNotFound when the scan shows no closed stone.
  virtual ServiceStatus reconstruct_held(const std::string& stone_id,
                                         const CancellationToken& cancel) = 0;
  /// After the put-back: finds the digitized stone where it was set down (ICP of its new model
  /// on the returns of the retreat, else a scan from here). kNotFound: left out of the build.
  virtual ServiceStatus locate_digitized(const std::string& stone_id,
                                         const CancellationToken& cancel) = 0;
  /// Plans the next placement (top_k best solutions), leaving out excluded stones. No stone is
  /// proposed within the planner's avoid radius of the targets `avoid_for_stone` lists for it
  /// (site frame, m; placements where no grasp of it worked).
  virtual PlacementResult plan_placement(std::size_t top_k, const AvoidByStone& avoid_for_stone,
                                         const CancellationToken& cancel) = 0;
  /// Plans a new placement for one stone only, the one in the grapple, after its place failed
  /// on the machine: no solution within the planner's avoid radius of any of `avoid_m` (site
  /// frame, m; the targets that failed) is proposed. Same statuses as plan_placement.
  virtual PlacementResult plan_placement_for(const std::string& stone_id,
                                             const std::vector<model::Vector3>& avoid_m,
                                             std::size_t top_k,
                                             const CancellationToken& cancel) = 0;
  /// Leaves a stone out of further planning (skipped by the operator).
  virtual void exclude_stone(const std::string& stone_id) = 0;
  /// Rescans the wall, refines the pose of `placed_stone` (may be empty) and updates the
  /// as-built model.
  virtual ServiceStatus relocalize(const std::string& placed_stone,
                                   const CancellationToken& cancel) = 0;
  /// Finds a stone again after it was turned over where it lay (multi-start ICP).
  virtual ServiceStatus relocalize_stone(const std::string& stone_id,
                                         const CancellationToken& cancel) = 0;
  /// Re-localises the held stone in the grapple (ICP); kOk when its in-grapple pose is known.
  virtual ServiceStatus localize_in_grapple(const std::string& stone_id,
                                            const CancellationToken& cancel) = 0;
};

struct GraspRequest {
  std::string stone_id;
  model::Transform site_T_stone_now{model::Transform::Identity()};   ///< where it lies
  model::Transform site_T_stone_goal{model::Transform::Identity()};  ///< the chosen placement
  model::JointVector start{};                                        ///< current joints
  /// The jaws' measured opening at `start`, m; nullopt: unknown (planned as if closed).
  std::optional<double> start_opening_m;
  /// Digitize: the stone is picked up to be scanned and set back down where it lies; the goal is
  /// that (site_T_stone_goal is ignored).
  bool put_back{false};
};

struct GraspPlan {
  ServiceStatus status{ServiceStatus::kFailed};
  std::string detail;   ///< kNeedsFlip: which face must go down
  Trajectory approach;  ///< from start to the grasp pose (jaws open)
  double open_m{1.0};   ///< jaw opening for the approach, m
  /// Jaw opening to release the stone at its placement and retreat with, m (checked free there;
  /// at least open_m); 0: open_m.
  double release_open_m{0.0};
  double close_pressure_pa{25e6};
  /// kUnreachable: no grasp of the stone works at the placement (collision, tilt or reach
  /// there), however the stone lies. The runtime plans again without that placement for this
  /// stone rather than stop.
  bool goal_blocked{false};
};

/// kScanSweep: before the turned stone is found again (RelocalizeFlipped), or a digitized one
/// where it was set back down (locate_digitized), a motion that sweeps the LiDARs across where
/// the stone lies (no stone held); an empty or failed plan: it is scanned from where the machine
/// stands.
/// kSurveySweep: before Survey detects the stones, a motion that sweeps the LiDARs across the
/// site (no stone held, `stone_id` empty); an empty or failed plan: the site is scanned from
/// where the machine stands.
/// kSetAside: the held stone carried back to where it was picked up (its pose when plan_grasp
/// planned the pick) and set down there as a put-back (guarded descent, release, kRetreat
/// after): it fits nowhere on the wall. `site_T_stone_goal` is not used.
/// kSpinScan: from the scan station Lift ended at, the held stone spun on the rotator in front
/// of the LiDARs (full turns at a few tilts of the grapple), the returns recorded for
/// WorldService::reconstruct_held.
enum class MotionGoal : std::uint8_t {
  kLift,
  kPlace,
  kRetreat,
  kScanSweep,
  kSurveySweep,
  kSpinScan,
  kSetAside,
};

struct MotionRequest {
  MotionGoal goal{MotionGoal::kLift};
  std::string stone_id;
  /// kPlace: the placement (a new one after a re-plan of the held stone's placement: the
  /// set-down is planned to it, not to the one the grasp was planned for).
  model::Transform site_T_stone_goal{model::Transform::Identity()};
  model::JointVector start{};
  /// The jaws' measured opening at `start`, m (the empty grapple's sweeps are checked with it);
  /// nullopt: unknown (GraspMotionSettings::stone_sweep_opening_m).
  std::optional<double> start_opening_m;
  /// The way the arm came to `start`, most recent first (Trajectory::path_back_from), when a
  /// contact stopped it there: with the stone held, the held stone may still touch what it met;
  /// on a pick-up descent (kSurveySweep after the reset), the open jaws may still stand on the
  /// stone. The motion first goes back along this path until what touched is clear by 5 cm.
  /// Empty: none.
  std::vector<model::JointVector> back_out;
  /// kLift: a contact stopped the grasp's guarded descent and the jaws closed with the arm at
  /// these joints, short of the planned pick pose. The stone sits that much deeper in the jaws
  /// than planned (the grasp, and so the in-grapple prior, moves with the grapple), and the lift
  /// rises from `start`, not along the planned lift from the pick pose. nullopt: the jaws closed
  /// at the pick pose.
  std::optional<model::JointVector> grasp_closed_at;
};

struct MotionPlan {
  ServiceStatus status{ServiceStatus::kFailed};
  std::string detail;
  Trajectory trajectory;
  /// kPlace, kUnreachable: the held stone, as measured in the jaws, cannot go down at its
  /// placement (its approach or set-down there is blocked), wherever the arm starts from. The
  /// runtime then plans another placement rather than retry this one.
  bool goal_blocked{false};
};

/// Grasp and motion planning (implemented by the grasp/motion planners in planner/).
class GraspMotionService {
 public:
  virtual ~GraspMotionService() = default;
  virtual GraspPlan plan_grasp(const GraspRequest& request, const CancellationToken& cancel) = 0;
  virtual MotionPlan plan_motion(const MotionRequest& request, const CancellationToken& cancel) = 0;
};

}  // namespace drystone::tasks

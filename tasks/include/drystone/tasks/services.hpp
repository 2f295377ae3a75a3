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
  std::vector<CandidatePlacement> ranked;  ///< best first (top-k)
  std::string detail;
};

struct SurveyResult {
  ServiceStatus status{ServiceStatus::kFailed};
  std::vector<std::string> stones;  ///< detected stone ids
  std::string detail;
};

/// World-model work: perception and the placement planner.
class WorldService {
 public:
  virtual ~WorldService() = default;
  /// Detects the stones on the site, on the returns of the survey sweep the runtime streamed
  /// just before (MotionGoal::kSurveySweep), or of a scan from where the machine stands.
  virtual SurveyResult survey(const CancellationToken& cancel) = 0;
  /// Digitizes one stone not yet scanned (reconstruct its mesh); returns kOk and sets
  /// `remaining` to the number still to digitize after this one.
  virtual ServiceStatus digitize_next(std::size_t& remaining, const CancellationToken& cancel) = 0;
  /// Plans the next placement (top_k best solutions), leaving out excluded stones.
  virtual PlacementResult plan_placement(std::size_t top_k, const CancellationToken& cancel) = 0;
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
};

/// kScanSweep: before the turned stone is found again (RelocalizeFlipped), a motion that sweeps
/// the LiDARs across where the stone lay (no stone held); an empty or failed plan: it is scanned
/// from where the machine stands.
/// kSurveySweep: before Survey detects the stones, a motion that sweeps the LiDARs across the
/// site (no stone held, `stone_id` empty); an empty or failed plan: the site is scanned from
/// where the machine stands.
enum class MotionGoal : std::uint8_t { kLift, kPlace, kRetreat, kScanSweep, kSurveySweep };

struct MotionRequest {
  MotionGoal goal{MotionGoal::kLift};
  std::string stone_id;
  model::Transform site_T_stone_goal{model::Transform::Identity()};
  model::JointVector start{};
};

struct MotionPlan {
  ServiceStatus status{ServiceStatus::kFailed};
  std::string detail;
  Trajectory trajectory;
};

/// Grasp and motion planning (implemented by the grasp/motion planners in planner/).
class GraspMotionService {
 public:
  virtual ~GraspMotionService() = default;
  virtual GraspPlan plan_grasp(const GraspRequest& request, const CancellationToken& cancel) = 0;
  virtual MotionPlan plan_motion(const MotionRequest& request, const CancellationToken& cancel) = 0;
};

}  // namespace drystone::tasks

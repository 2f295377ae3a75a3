#pragma once
/// @file sim_services.hpp
/// The real tasks::WorldService and tasks::GraspMotionService of the end-to-end run
/// (`drystone simulate`): the placement planner, the grasp planner and the OMPL pick-and-place
/// planner, fed with the state of the simulated site.
///
/// What stands in for perception (ground truth, for now): the services read the stones' meshes
/// and poses from the simulator (SimGroundTruth, published by the simulation loop after every
/// step), not from the LiDAR data:
///  - survey: the stone list is the simulator's inventory (no scene map / detect_stones yet);
///  - digitize_next: the stone's mesh is the simulator's mesh (no spin scan / reconstruction);
///    its planner attributes (VSA, FPFH, ...) are computed from it here;
///  - relocalize, relocalize_stone, localize_in_grapple: the poses (and the held stone) are the
///    simulator's (no refine_in_map / multi-start ICP yet); localize_in_grapple checks that the
///    simulator's grapple really holds the stone.
/// Planning is real: plan_placement runs planner::PlacementPlanner::plan on the as-built wall
/// (the placed stones at their current poses); plan_grasp / plan_motion run
/// planner::plan_pick_and_place on a PlanningScene of every stone at its current pose.
///
/// Thread-safety: every member may be called from any worker thread; SimGroundTruth::publish
/// from the simulation loop's thread while no planning task runs (the loop waits for the
/// executor between cycles) or concurrently (the snapshot is copied under a mutex).

#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/motion_planner.hpp"
#include "drystone/planner/placement_planner.hpp"
#include "drystone/planner/stone_attributes.hpp"
#include "drystone/planner/wall_geometry.hpp"
#include "drystone/tasks/services.hpp"

namespace drystone::firmware_like {

/// The simulated site's state as the services see it, plus the build's bookkeeping (which stones
/// are in the wall, which were left out).
class SimGroundTruth {
 public:
  /// `stones` in the simulator's index order.
  explicit SimGroundTruth(std::vector<model::Stone> stones);

  struct Snapshot {
    std::vector<model::Transform> site_T_stone;  ///< simulator index order
    std::optional<std::size_t> held;
  };
  /// Called by the simulation loop after each step.
  void publish(Snapshot snapshot);
  Snapshot snapshot() const;

  const std::vector<model::Stone>& stones() const { return stones_; }
  std::optional<std::size_t> index_of(const std::string& id) const;

  void mark_placed(std::size_t index);
  void exclude(std::size_t index);
  std::vector<std::size_t> placed() const;  ///< in placement order
  bool is_placed(std::size_t index) const;
  bool is_excluded(std::size_t index) const;

 private:
  std::vector<model::Stone> stones_;
  std::map<std::string, std::size_t> index_;
  mutable std::mutex mutex_;
  Snapshot snapshot_;
  std::vector<std::size_t> placed_;
  std::set<std::size_t> excluded_;
};

/// What the last placement plan of a stone looked like (for report.json).
struct PlanRecord {
  planner::Placement placement;
  std::vector<std::pair<std::string, std::size_t>> stage_counts;
  double planning_s{0.0};  ///< wall clock of PlacementPlanner::plan (measured here, not in it)
};

/// tasks::WorldService over the placement planner and the simulator's ground truth (see the file
/// comment for which steps are ground truth).
class SimWorldService final : public tasks::WorldService {
 public:
  /// All references must outlive the service.
  SimWorldService(SimGroundTruth& truth, const model::SiteSpec& site,
                  const model::Heightfield& terrain, planner::PlannerSettings settings = {});

  tasks::SurveyResult survey(const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus digitize_next(std::size_t& remaining,
                                     const tasks::CancellationToken& cancel) override;
  tasks::PlacementResult plan_placement(std::size_t top_k,
                                        const tasks::CancellationToken& cancel) override;
  void exclude_stone(const std::string& stone_id) override;
  tasks::ServiceStatus relocalize(const std::string& placed_stone,
                                  const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus relocalize_stone(const std::string& stone_id,
                                        const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus localize_in_grapple(const std::string& stone_id,
                                           const tasks::CancellationToken& cancel) override;

  /// The last plan that ranked `stone_id` first, if any.
  std::optional<PlanRecord> last_plan(const std::string& stone_id) const;
  const planner::WallGeometry& wall() const { return wall_; }

 private:
  SimGroundTruth& truth_;
  const model::Heightfield& terrain_;
  planner::WallGeometry wall_;
  planner::PlacementPlanner planner_;
  planner::AttributeSettings attribute_settings_;
  mutable std::mutex mutex_;
  std::vector<std::optional<planner::StoneAttributes>> attributes_;  ///< set by digitize_next
  std::size_t digitized_{0};
  std::map<std::string, PlanRecord> plans_;
};

struct GraspMotionSettings {
  planner::PlanningBudget budget{planner::PlanningBudget::of_iterations(20000)};
  planner::MotionSettings motion{};
  planner::GraspSettings grasp{};
  double sample_dt_s{0.05};      ///< setpoint spacing of the streamed trajectories
  double start_tolerance{0.15};  ///< rad|m: a cached segment must start this near the arm
  /// Streamed trajectories run this many times slower than planned: the planner's timing uses
  /// the joints' nominal limits, the hydraulic arm lags under a heavy stone (tracking error
  /// 0.25 rad for 10 cycles stops the machine).
  double time_scale{3.0};
};

/// tasks::GraspMotionService over planner::plan_pick_and_place. plan_grasp plans the whole
/// pick-and-place motion once (from the arm's current configuration to the chosen placement)
/// and returns its transit + descend segments; plan_motion(kLift) returns the lift segment and
/// plan_motion(kPlace) the carry, approach and set-down segments of that same plan. The
/// previous placement's retreat (away from the released stone) is prepended to the next
/// approach when the arm is still where the release left it.
class PlannerGraspMotionService final : public tasks::GraspMotionService {
 public:
  PlannerGraspMotionService(SimGroundTruth& truth, const model::MachineModel& machine,
                            const model::SiteSpec& site, const model::Heightfield& terrain,
                            GraspMotionSettings settings = {});

  tasks::GraspPlan plan_grasp(const tasks::GraspRequest& request,
                              const tasks::CancellationToken& cancel) override;
  tasks::MotionPlan plan_motion(const tasks::MotionRequest& request,
                                const tasks::CancellationToken& cancel) override;

  /// Wall-clock seconds spent in plan_pick_and_place for a stone (summed over attempts).
  double planning_s(const std::string& stone_id) const;
  /// The stone of the last kNeedsFlip answer (the simulated operator turns it over).
  std::optional<std::string> last_flip_stone() const;

 private:
  struct Cached {
    planner::Trajectory trajectory;
  };
  std::unique_ptr<planner::PlanningScene> make_scene() const;
  tasks::Trajectory extract(const planner::Trajectory& t, const std::set<std::string>& names) const;

  SimGroundTruth& truth_;
  const model::MachineModel& machine_;
  planner::ArmKinematics kinematics_;
  model::Transform site_T_base_;
  const model::Heightfield& terrain_;
  GraspMotionSettings settings_;
  mutable std::mutex mutex_;
  std::map<std::string, Cached> plans_;
  std::optional<tasks::Trajectory> retreat_;  ///< of the last placement
  std::map<std::string, double> planning_s_;
  std::optional<std::string> last_flip_;
};

}  // namespace drystone::firmware_like

#pragma once
/// @file sim_services.hpp
/// The real tasks::WorldService and tasks::GraspMotionService of the end-to-end run
/// (`drystone simulate`): the placement planner, the grasp planner and the OMPL pick-and-place
/// planner, fed with the state of the simulated site.
///
/// Perception on the simulated VLP-16 packets (with use_lidar(); sim_lidar.hpp):
///  - localize_in_grapple: Lift ends at a scan station in front of the horizontal lidar_left;
///    a 0.3 s scan, returns in the grapple frame (forward kinematics of the reported joints),
///    ground removed, is registered to the stone's mesh by perception::refine_in_cloud from the
///    planned grasp; the set-down is re-planned for the measured in-grapple pose when they
///    differ by 1 cm / 1 deg or more (the stone turns in the jaws by up to ~10 deg while they
///    close). A fit is accepted only inside InGrappleGate (near the planned grasp, fitness);
///    rejected: ICP again from 7 starts, then a 0.9 s rescan, then the planned grasp is kept
///    (counted, logged). Not in view: the planned grasp is kept (counted).
///  - relocalize: the returns recorded while the arm retreated from the release and the cabin
///    swept lidar_right's vertical fan across the wall (2 cm voxel means) refine every placed
///    stone by perception::refine_in_map (orientation known; prior: the last estimate, else the
///    placement aimed at; the other placed stones' points left out); the estimates are the
///    as-built model the planners see. A fit that fails or lands more than 6 cm / 8 deg from the
///    estimate means the stone rolled or turned: it is searched again by multi-start ICP with
///    the orientation unknown, and the better converged fit is kept. A placed stone no rescan
///    showed stays at the simulator's pose (GROUND TRUTH, counted and listed in report.json).
///  - relocalize_stone (after the operator turned a stone over, paper 3.2): RelocalizeFlipped
///    first streams a cabin turn (plan_motion(kScanSweep)) through the slew at which
///    lidar_right's vertical fan passes the stone's last known centre, recorded like the rescan
///    sweep; its returns (the machine's own removed by the feed; the ground, terrain model
///    + 4 cm, removed here; 2 cm voxel means; the other stones at their believed poses left out)
///    go to perception::refine_in_map with an unknown orientation: starts = the pose before the
///    flip turned so that the side asked for is down and set on the terrain, x the 24 cube
///    rotations x 3 yaws (72). Accepted only when converged (fitness >= min_fitness, not
///    ambiguous) and within FlippedGate of where the stone lay; else kNotFound (the runtime
///    stops: the stone is not planned on a wrong pose). No sweep planned: a 0.9 s scan from
///    where the machine stands. The accepted pose is the stone's loose estimate
///    (SimGroundTruth::set_loose_estimate), which the grasp and motion planning of that stone
///    use until it is picked up.
///  - survey (paper 3.2): Survey first streams a full cabin turn (plan_motion(kSurveySweep)),
///    recorded like the rescan sweep; its returns (2 cm voxel means) go to
///    perception::detect_stones (per-tile RANSAC ground, Euclidean clusters). The stones are the
///    detections; a stone no detection found is left out of the build (counted).
///  - digitize (paper 3.2, set_spin_scan_digitize(true), the default): digitize_next makes the
///    stone's model the hull of its survey cluster and of the cluster's shadow on the ground (a
///    proxy, its loose estimate where the survey saw it), on which plan_grasp (put_back) plans
///    the pick-up; the runtime lifts it to the scan station and streams plan_motion(kSpinScan)
///    (a full rotator turn at each of GraspMotionSettings::spin_rolls_rad), whose returns
///    within kSpinKeepRadiusM of the grapple the feed records step by step with the grapple's
///    pose; reconstruct_held runs perception::reconstruct_held_stone on them (Poisson, holes
///    under the jaw pads filled, other depths retried): the closed mesh becomes the stone's
///    model, its pose in the jaws the measured grasp, and the put-back aims the stone back
///    where it lay (the grapple's pick pose x that grasp). After the release and retreat the
///    runtime streams a scan sweep towards it and locate_digitized registers the new model on
///    those returns (ICP, orientation known; multi-start if that fails; FlippedGate). A stone
///    not reconstructed is put back and left out; one not found again is left out (counted).
///    Its planner attributes (VSA, FPFH, ...) are computed from the reconstruction.
///    Every pose the services keep is in the frame of the stone's model
///    (SimGroundTruth::model).
/// What still stands in for perception (GROUND TRUTH, read from SimGroundTruth, which the
/// simulation loop publishes after every step):
///  - which simulator stone a detection is: the stone whose true centre is nearest the
///    detection's box centre in xy (within SurveyGate::max_identity_m). With the spin scan
///    this is only a label (the report's stone ids, the error figures): no planning input
///    comes from it.
///  - set_spin_scan_digitize(false) (`--digitize simulator-mesh`): the stone's mesh is the
///    simulator's, and it is localised where it lies by multi-start ICP of that mesh on its
///    detection's cluster and the ground around it (perception::refine_in_map, orientation
///    unknown: 24 cube rotations x 3 yaws from the cluster's box centre, gated like
///    FlippedGate); a stone not localised is left out (counted).
///  - a stone's pose where the services hold no estimate of it (believed_pose: the held stone,
///    a placed stone no rescan showed) is the simulator's, in the model's frame.
/// Without use_lidar() survey, relocalize, localize_in_grapple and relocalize_stone are ground
/// truth too (the stone list and the loose stones' poses are the simulator's).
/// Planning is real: plan_placement runs planner::PlacementPlanner::plan on the as-built wall;
/// plan_grasp / plan_motion run planner::plan_pick_and_place on a PlanningScene of every stone
/// where the services believe it is.
///
/// Thread-safety: every member may be called from any worker thread; SimGroundTruth::publish
/// from the simulation loop's thread while no planning task runs (the loop waits for the
/// executor between cycles) or concurrently (the snapshot is copied under a mutex).

#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <vector>

#include "drystone/firmware_like/sim_lidar.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/perception/refinement.hpp"
#include "drystone/perception/visibility.hpp"
#include "drystone/planner/arm_kinematics.hpp"
#include "drystone/planner/motion_planner.hpp"
#include "drystone/planner/placement_planner.hpp"
#include "drystone/planner/planning_scene.hpp"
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
    model::Transform site_T_grapple{model::Transform::Identity()};  ///< for error figures only
  };
  /// Called by the simulation loop after each step.
  void publish(Snapshot snapshot);
  Snapshot snapshot() const;

  /// The simulator's stones (GROUND TRUTH: the report, the error figures and the no-LiDAR
  /// stand-ins read them; the planners and perception use model()).
  const std::vector<model::Stone>& stones() const { return stones_; }
  std::optional<std::size_t> index_of(const std::string& id) const;

  /// Stone `index` as the controller knows it, which the planners and perception use: its
  /// reconstruction once digitized by an in-grapple spin scan; before that the survey's proxy
  /// (the hull of its cluster down to the ground); without either (no LiDAR: the GROUND TRUTH
  /// stand-in) the simulator's mesh. Every pose the services keep for the stone (estimates,
  /// targets, grasps) maps this model's canonical frame. Never null.
  std::shared_ptr<const model::Stone> model(std::size_t index) const;
  /// Sets the model of stone `index` (same id as the simulator's stone). `true_T_model`: where
  /// the model's frame lies in the simulator stone's frame, measured against the truth when the
  /// model was made (GROUND TRUTH: used only to express the simulator's pose in the model's
  /// frame, for the stand-ins below and the error figures). `digitized`: a reconstruction (else
  /// a proxy). The stone's estimates (in the old model's frame) are dropped.
  void set_model(std::size_t index, model::Stone stone, const model::Transform& true_T_model,
                 bool digitized);
  /// The model has been digitized (reconstructed from a spin scan), not a proxy or the truth.
  bool is_digitized(std::size_t index) const;
  /// The model is a proxy (set_model with digitized false: the survey's hull of the stone).
  bool is_proxy(std::size_t index) const;
  /// The simulator's pose of stone `index` in its model's frame: snapshot pose * true_T_model
  /// (GROUND TRUTH, for the error figures and the stand-ins).
  model::Transform true_model_pose(std::size_t index, const Snapshot& snapshot) const;
  /// The model's frame in the simulator stone's (see set_model; identity for the truth's mesh).
  model::Transform true_T_model(std::size_t index) const;

  void mark_placed(std::size_t index);
  void exclude(std::size_t index);
  std::vector<std::size_t> placed() const;  ///< in placement order
  bool is_placed(std::size_t index) const;
  bool is_excluded(std::size_t index) const;
  /// A placed stone the wall rescan found gone from its estimate (the rays went through it) and
  /// found nowhere credible: it stays counted as placed, but the as-built model, the planning
  /// scenes and the other stones' fits no longer count on it, and later rescans skip it.
  void mark_lost(std::size_t index);
  bool is_lost(std::size_t index) const;
  /// What the last wall rescan saw near the lost stones that no known stone explains (convex
  /// hulls, closed meshes in the site frame, each down to the ground under it): obstacles of the
  /// grasp and motion planning scenes (a lost stone is somewhere; the 12-stone run's carry met
  /// one), never planned on. Replaced at every rescan; empty while no stone is lost.
  void set_unexplained_objects(std::vector<model::TriangleMesh> site_hulls);
  std::vector<model::TriangleMesh> unexplained_objects() const;
  /// A placed stone found off the wall (it rolled off after its release): no longer placed, its
  /// wall estimate and lost mark dropped; it is a loose stone again (set its loose estimate).
  void unplace(std::size_t index);

  // ---- what the controller knows (plans and perception), apart from the truth ----
  /// The grasp the pick-and-place plan uses (grapple_T_stone) and the placement it aims at.
  void set_plan(const std::string& id, const model::Transform& grapple_T_stone,
                const model::Transform& site_T_target);
  std::optional<model::Transform> planned_grasp(const std::string& id) const;
  /// The held stone's pose in the grapple as in-grapple ICP measured it.
  void set_measured_grasp(const std::string& id, const model::Transform& grapple_T_stone);
  std::optional<model::Transform> measured_grasp(const std::string& id) const;
  std::optional<model::Transform> target(const std::string& id) const;
  /// A new placement for the stone the plan was made for (a re-plan of the held stone, or its
  /// set-aside); the grasps are kept.
  void set_target(const std::string& id, const model::Transform& site_T_target);
  /// A placed stone's pose as the last wall rescan refined it (ICP).
  void set_estimate(std::size_t index, const model::Transform& site_T_stone);
  std::optional<model::Transform> estimate(std::size_t index) const;
  /// A loose (not placed) stone's pose as perception found it (relocalize_stone after a flip).
  /// Valid until the machine picks the stone up: publish() drops it once the snapshot says the
  /// stone is held.
  void set_loose_estimate(std::size_t index, const model::Transform& site_T_stone);
  std::optional<model::Transform> loose_estimate(std::size_t index) const;
  /// A flip was asked for: where the controller believed the stone to be at that moment and the
  /// side (stone frame, unit) it asked to put down; the prior of relocalize_stone.
  struct FlipRequest {
    model::Transform site_T_stone{model::Transform::Identity()};
    model::Vector3 face_down{model::Vector3::Zero()};
  };
  void set_flip_request(std::size_t index, const FlipRequest& request);
  std::optional<FlipRequest> flip_request(std::size_t index) const;
  /// Where the services take a stone to be (model frame): the refined estimate of a placed stone
  /// if there is one, else the loose estimate of a stone not held, else the snapshot's (truth)
  /// pose in the model's frame (true_model_pose).
  model::Transform believed_pose(std::size_t index, const Snapshot& snapshot) const;

 private:
  std::vector<model::Stone> stones_;
  std::map<std::string, std::size_t> index_;
  mutable std::mutex mutex_;
  std::vector<std::shared_ptr<const model::Stone>> models_;
  std::vector<model::Transform> true_T_model_;
  std::set<std::size_t> digitized_;
  std::set<std::size_t> proxies_;  ///< models set as proxies (survey hulls), not yet digitized
  Snapshot snapshot_;
  std::vector<std::size_t> placed_;
  std::set<std::size_t> excluded_;
  std::set<std::size_t> lost_;
  std::vector<model::TriangleMesh> unexplained_;
  std::map<std::string, model::Transform> planned_grasp_, target_, measured_grasp_;
  std::map<std::size_t, model::Transform> estimate_;
  std::map<std::size_t, model::Transform> loose_estimate_;
  std::map<std::size_t, FlipRequest> flip_request_;
};

/// Figures of the perception steps that run on the LiDAR data (report.json); errors are against
/// the simulator's truth, which only these figures read.
struct PerceptionFigures {
  std::size_t in_grapple_attempts{0};
  std::size_t in_grapple_found{0};  ///< ICP converged (or ambiguous); counts in_grapple_no_better
  std::size_t in_grapple_not_seen{0};    ///< too few points or no fit: the planned grasp is kept
  std::size_t in_grapple_rejected{0};    ///< fits outside InGrappleGate only: planned grasp kept
  std::size_t in_grapple_no_better{0};   ///< fits no better than the planned grasp: it is kept
  std::size_t in_grapple_retried{0};     ///< first fit rejected: ICP from several starts
  std::size_t in_grapple_rescanned{0};   ///< those rejected too: a longer second scan
  std::size_t in_grapple_points_min{0};  ///< scene points of the smallest successful fit
  double in_grapple_error_max_m{0.0};    ///< |measured - true| centroid offset, largest
  double in_grapple_error_max_deg{0.0};
  double grasp_offset_max_m{0.0};  ///< |planned - true| in-grapple offset (what ICP corrects)
  double grasp_offset_max_deg{0.0};
  std::size_t wall_rescans{0};
  std::size_t wall_refined{0};     ///< placed-stone poses ICP refined in a rescan
  std::size_t wall_not_seen{0};    ///< placed stones a rescan could not refine (kept as they were)
  std::size_t placed_not_seen{0};  ///< placed stones never refined: their pose is the truth's
  std::size_t wall_multistart{0};  ///< rescan fits far from the estimate: searched by multi-start
  std::size_t wall_multistart_taken{0};  ///< ... whose multi-start fit was better and kept
  /// Fits that failed where the rays did not contradict the estimate (covered by the stones laid
  /// since, or out of the sweep): the estimate was kept without a search.
  std::size_t wall_kept_unseen{0};
  /// Moved poses (a far first fit or a multi-start fit) refused because the rays did not confirm
  /// them (kSeen with at most 20 % of the rays that reached them going through them).
  std::size_t wall_moved_refused{0};
  /// Placed stones the rays showed gone from their estimate and found nowhere the rays confirm:
  /// lost.
  std::vector<std::string> wall_lost_ids;
  /// Placed stones gone from their estimate and found off the wall among the sweep's objects:
  /// loose stones again, planned with once more.
  std::vector<std::string> wall_fallen_found_ids;
  double wall_error_max_m{0.0};  ///< |refined - true| of a placed stone, largest
  double wall_error_max_deg{0.0};
  std::size_t flipped_attempts{0};    ///< relocalize_stone calls on the LiDAR data
  std::size_t flipped_found{0};       ///< fits accepted (the estimate the planners then use)
  std::size_t flipped_not_found{0};   ///< no accepted fit: kNotFound, the stone is not planned on
  std::size_t flipped_from_sweep{0};  ///< attempts on a scan sweep's returns (else a fixed scan)
  std::size_t flipped_wide_searched{0};  ///< not found where it lay: searched among the detections
  std::size_t flipped_wide_found{0};     ///< ... and found there (counted in flipped_found too)
  std::size_t flipped_ambiguity_settled{0};  ///< ambiguous fits settled by the rays and the side
  std::size_t flipped_starts{0};         ///< ICP starts of the last attempt
  std::size_t flip_neighbours_refined{0};  ///< loose stones refined after a turn near them
  std::size_t flip_neighbours_moved{0};    ///< ... found moved (>= 1 cm or 1 deg), rays agreeing
  double flip_neighbour_move_max_m{0.0};
  double flipped_fitness_min{0.0};  ///< of the accepted fits
  double flipped_error_max_m{0.0};  ///< |found - true| of an accepted fit, largest
  double flipped_error_max_deg{0.0};
  double flipped_icp_s_max{0.0};  ///< wall clock of one multi-start refinement, largest
  bool survey_from_sweep{false};  ///< the survey ran on a sweep's returns (else a fixed scan)
  std::size_t survey_returns{0};  ///< self-filtered returns of the survey scan
  std::size_t survey_points{0};   ///< after the 2 cm voxel means
  std::size_t survey_detections{0};
  std::size_t survey_ghosts{0};         ///< detections no stone lies at (ignored)
  std::size_t survey_missed{0};         ///< stones no detection found (left out of the build)
  std::size_t survey_localized{0};      ///< stones localised by multi-start ICP (digitize_next)
  std::size_t survey_not_localized{0};  ///< no accepted fit: left out of the build
  double survey_fitness_min{0.0};       ///< of the accepted fits
  double survey_error_max_m{0.0};       ///< |found - true| of an accepted fit, largest
  double survey_error_max_deg{0.0};
  double survey_icp_s_max{0.0};  ///< wall clock of one multi-start refinement, largest
  // Digitize by spin scan (reconstruct_held, locate_digitized); errors against the truth.
  std::size_t digitize_scanned{0};            ///< spin scans reconstructed from
  std::size_t digitize_reconstructed{0};      ///< closed meshes: the stone's model from then on
  std::size_t digitize_not_reconstructed{0};  ///< no closed mesh: put back, left out
  std::size_t digitize_scan_points_min{0};    ///< returns of the held stone, smallest spin scan
  double digitize_volume_error_max{0.0};      ///< |model - true| / true volume, largest
  double digitize_reconstruct_s_max{0.0};     ///< wall clock of one reconstruction, largest
  std::size_t digitize_located{0};            ///< found again where it was set down
  std::size_t digitize_not_located{0};        ///< not found: left out
  double digitize_locate_error_max_m{0.0};    ///< |found - true| (model frame), largest
  double digitize_locate_error_max_deg{0.0};
};

/// Returns within this distance of the grapple origin are kept in a spin scan (the largest
/// stones reach ~0.9 m from it).
inline constexpr double kSpinKeepRadiusM = 1.3;

/// When a survey detection and its stone's fit are believed: the stone stand-in's identity
/// gate (a detection whose box centre lies within max_identity_m, xy, of a loose stone's true
/// centre is that stone), and the multi-start ICP fit within max_offset_m, xy, of the
/// detection's box centre (the box of a partial view is off the stone's centre by up to half
/// its depth).
struct SurveyGate {
  double max_identity_m{0.6};
  double max_offset_m{0.6};
};

/// When a turned stone's multi-start ICP fit (relocalize_stone) is believed: converged (not
/// ambiguous) with the perception fitness gate (RefinementParams::min_fitness), and its centre
/// within max_offset_m of where the stone lay before the flip (the flip keeps the centre; the
/// stone drops a few cm and may roll). A stone not found there (it rolled farther: 0.84 m in
/// a 12-stone run) is searched for among the objects the sweep saw within wide_search_m, xy, of
/// where it lay that no other stone explains (within other_stone_m of another stone's believed
/// centre), nearest first, at most wide_search_starts of them, each a multi-start ICP fit held
/// to max_offset_m of its detection.
struct FlippedGate {
  double max_offset_m{0.8};
  double wide_search_m{2.0};
  double other_stone_m{0.35};
  std::size_t wide_search_starts{3};
  /// Loose stones within this (xy) of a turned stone are refined on the same sweep afterwards:
  /// a 1.5 m stone turned end over end reaches a neighbour whose centre is ~2.3 m away.
  double neighbour_m{2.5};
};

/// When an in-grapple ICP fit is believed: near the planned grasp (the stone moves in the jaws
/// while they close by up to 0.12 m / 9.3 deg, measured on 6-stone runs; a one-sided view also
/// fits poses 45 deg off well) and with most scene points on the model.
struct InGrappleGate {
  double max_offset_m{0.15};
  double max_offset_deg{15.0};
  double min_fitness{0.90};
  /// A fit must put this much more of the points on the model than the planned grasp does, else
  /// the planned grasp is kept: ICP minimises distances, not the inlier share, and on a one-sided
  /// view it slid a stone held within 0.8 deg to 11.4 deg off (fitness 0.900), whose set-down
  /// then met its support 2 cm early and fell off the wall (a 40-stone run).
  double min_fitness_gain{0.02};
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
  tasks::DigitizeTarget digitize_next(const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus reconstruct_held(const std::string& stone_id,
                                        const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus locate_digitized(const std::string& stone_id,
                                        const tasks::CancellationToken& cancel) override;
  tasks::PlacementResult plan_placement(std::size_t top_k,
                                        const tasks::AvoidByStone& avoid_for_stone,
                                        const tasks::CancellationToken& cancel) override;
  tasks::PlacementResult plan_placement_for(const std::string& stone_id,
                                            const std::vector<model::Vector3>& avoid_m,
                                            std::size_t top_k,
                                            const tasks::CancellationToken& cancel) override;
  void exclude_stone(const std::string& stone_id) override;
  tasks::ServiceStatus relocalize(const std::string& placed_stone,
                                  const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus relocalize_stone(const std::string& stone_id,
                                        const tasks::CancellationToken& cancel) override;
  tasks::ServiceStatus localize_in_grapple(const std::string& stone_id,
                                           const tasks::CancellationToken& cancel) override;

  /// Perception on the simulated LiDARs from now on: localize_in_grapple scans (scan_s of
  /// simulated time) and refines the held stone's pose in the grapple by ICP
  /// (perception::refine_in_cloud, orientation known: the planned grasp is the prior).
  /// `feed` and `machine` must outlive the service.
  void use_lidar(SimLidarFeed& feed, const model::MachineModel& machine,
                 model::Transform site_T_base, double scan_s = 0.3);
  /// The site's `perception.reconstruction` keys over the reconstruction settings use_lidar set
  /// (call after it); throws InputError for any other perception section (simulate tunes map,
  /// detection and refinement per task itself).
  void apply_site_perception(const model::SiteSpec& site);
  /// With the LiDARs: Digitize picks each surveyed stone up, spin-scans it and reconstructs its
  /// mesh (true, the default), or takes the simulator's mesh (false: GROUND TRUTH stand-in,
  /// `drystone simulate --digitize simulator-mesh`, for quick runs).
  void set_spin_scan_digitize(bool on);
  /// The steps that still read the simulator's ground truth instead of the LiDAR data.
  std::vector<std::string> ground_truth_steps() const;
  PerceptionFigures figures() const;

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
  SimLidarFeed* lidar_{nullptr};
  const model::MachineModel* machine_{nullptr};
  model::Transform site_T_base_{model::Transform::Identity()};
  double scan_s_{0.3};
  perception::RefinementParams in_grapple_params_;
  InGrappleGate in_grapple_gate_;
  perception::RefinementParams wall_params_;
  perception::RefinementParams flipped_params_;
  FlippedGate flipped_gate_;
  /// Free-space evidence of the wall rescan (perception/visibility.hpp): a moved pose is taken
  /// only if the rays confirm it, and a failed fit searches only where they contradict the
  /// estimate.
  perception::ViewEvidenceParams view_params_;
  double view_accept_through_share_{0.2};
  std::size_t sweep_used_{0};  ///< the last SimLidarFeed sweep a perception step consumed
  /// The survey's cluster of each stone it detected (simulator index), site frame, with the
  /// points around it that lie on no detection (the ground), for the ICP's own ground fit.
  /// plan_placement and plan_placement_for: `only` empty plans among every stone not placed or
  /// excluded, else that stone alone; `avoid_for_stone`: targets avoided for one stone each.
  tasks::PlacementResult plan_among(const std::string& only,
                                    const std::vector<model::Vector3>& avoid_m, std::size_t top_k,
                                    const tasks::CancellationToken& cancel,
                                    const tasks::AvoidByStone& avoid_for_stone = {});
  struct SurveyedStone {
    model::PointCloud cluster;  ///< the detection's own points
    model::PointCloud points;
    model::Vector3 box_centre{model::Vector3::Zero()};
    model::Vector3 box_extents_m{model::Vector3::Zero()};
    double ground_z_m{0.0};
  };
  std::map<std::size_t, SurveyedStone> surveyed_;
  perception::DetectionParams survey_detection_params_;
  perception::RefinementParams survey_params_;
  SurveyGate survey_gate_;
  PerceptionFigures figures_;
  /// digitize_next, on the LiDAR data: the multi-start ICP of stone `index` on its cluster.
  void localize_surveyed(std::size_t index, const tasks::CancellationToken& cancel);
  /// The returns near a stone at `centre` that its refinement can use (within its radius plus
  /// the refinement's margins, above the terrain model), as voxel means.
  model::PointCloud stone_scene(const model::PointCloud& site_points, const model::Stone& stone,
                                const model::Vector3& centre,
                                const perception::RefinementParams& params, double voxel_m) const;
  /// The stones within 4 m (xy) of `centre` but `index`, where the services believe them; their
  /// models are pinned in `pinned` for as long as the result is used.
  std::vector<perception::KnownStonePose> stones_near(
      std::size_t index, const model::Vector3& centre, const SimGroundTruth::Snapshot& snapshot,
      std::vector<std::shared_ptr<const model::Stone>>& pinned) const;
  /// After a turned stone was found on `scan` (a sweep with ray origins): the loose stones near
  /// it refined on the same returns, their estimates moved where the fit and the rays agree.
  void refine_neighbours_after_turn(std::size_t turned, const model::Transform& turned_pose,
                                    const LidarScan& scan, const tasks::CancellationToken& cancel);
  /// Whether the rays confirm a stone at a pose: seen, with at most view_accept_through_share_
  /// of the rays that reached it going through it.
  bool rays_confirm(const perception::ViewEvidence& e) const {
    return e.verdict == perception::ViewVerdict::kSeen &&
           e.through_share() <= view_accept_through_share_;
  }
  /// A stone searched for among the objects a scan saw (relocalize_stone's wide search, and the
  /// wall rescan's for a stone gone from the wall): the detections in `site_points` within
  /// `radius_m` (xy) of `prior` that no stone of `others` explains (within
  /// FlippedGate::other_stone_m of its believed centre), nearest first, at most
  /// FlippedGate::wide_search_starts of them, each a multi-start ICP fit from the detection's
  /// box centre (orientation of `prior`, resting on the terrain model) held to
  /// FlippedGate::max_offset_m of its detection. Only detections whose box centre `admit` takes
  /// are considered. The best converged fit that `accept` takes.
  struct DetectionSearch {
    std::optional<perception::RefinementResult> found;
    std::size_t detections{0};  ///< objects detected within the radius
    std::size_t candidates{0};  ///< ... that no other stone explains, nearest kept
    std::size_t fits{0};        ///< multi-start fits run
  };
  DetectionSearch search_detections(
      const model::Stone& stone, const model::Transform& prior,
      const model::PointCloud& site_points, std::span<const perception::KnownStonePose> others,
      double radius_m, const std::function<bool(const model::Vector3&)>& admit,
      const std::function<bool(const perception::RefinementResult&)>& accept,
      const tasks::CancellationToken& cancel) const;
  bool spin_scan_digitize_{true};
  std::vector<std::shared_ptr<const model::Stone>>
      attribute_models_;  ///< what attributes_ point at
  perception::ReconstructionParams reconstruction_params_;
  perception::RefinementParams put_back_params_;
};

/// The motion settings of the end-to-end run: the planner's, with a retreat after the release of
/// 1.0 m along the grapple axis (the planner's 0.5 m leaves the 0.9 m deep jaws beside the stone's
/// top, where the next plan's start check, made with the jaws closed, fails), and a grasp's
/// transit 6 cm clear of the stones where it can be (the planner's 2 cm margin: a 12-stone run's
/// open jaws passed 2-5 cm from a turned stone found again to 1 cm / 3 deg, met it and pushed it
/// 2.8 cm; session 33).
inline planner::MotionSettings simulate_motion_settings() {
  planner::MotionSettings m;
  m.retreat_m = 1.0;
  m.transit_margin_m = 0.06;
  return m;
}

struct GraspMotionSettings {
  /// Digitize's spin scan (MotionGoal::kSpinScan) at the scan station: a full turn of the
  /// rotator at each grapple roll, in order (alternating directions), at spin_rate_rad_s; the
  /// roll changes at tilt_rate_rad_s; then back to roll 0.
  std::vector<double> spin_rolls_rad{0.0, 0.5, -0.5};
  double spin_rate_rad_s{0.45};
  double tilt_rate_rad_s{0.25};
  planner::PlanningBudget budget{planner::PlanningBudget::of_iterations(20000)};
  planner::MotionSettings motion{simulate_motion_settings()};
  planner::GraspSettings grasp{};
  /// A Digitize pick-up (planned on the survey's hull of the stone, one side seen) is planned
  /// with this much clearance per side between the open jaws and the hull, m, where a grasp
  /// that wide works (else with grasp.clearance_m); a value not above grasp.clearance_m leaves
  /// such pick-ups at grasp.clearance_m.
  double survey_hull_grasp_clearance_m{0.12};
  /// Each further pick-up of the same stone planned on its survey hull (the one before met the
  /// stone high) opens this much wider per side than the one before, m.
  double survey_hull_grasp_clearance_step_m{0.08};
  /// Straight lift of the empty grapple out of a start the planner refuses (see
  /// plan_after_escape), and of the open jaws after a retreat whose rescan sweep is blocked
  /// (before the sweep is tried again), m; 0: off.
  double escape_lift_m{0.5};
  /// After a contact stopped the open jaws (a pick-up descent that met the stone high), the
  /// survey backs out the way the arm came until the jaws clear the planners' model and the
  /// grapple is at least this far from where it stopped (or the way is used up), m: the contact
  /// shows the model wrong there. Clear in the model after one sample, a 40-stone run's survey
  /// rose from a jaw still on the stone and was stopped 40 times. 0: until clear in the model.
  double contact_back_out_min_m{0.3};
  double sample_dt_s{0.05};      ///< setpoint spacing of the streamed trajectories
  double start_tolerance{0.15};  ///< rad|m: a cached segment must start this near the arm
  /// Streamed trajectories run this many times slower than planned: the planner's timing uses
  /// the joints' nominal limits, the hydraulic arm lags under a heavy stone (tracking error
  /// 0.25 rad for 10 cycles stops the machine).
  double time_scale{3.0};
  /// ... and no sample interval moves a joint faster than this fraction of its velocity limit
  /// (intervals are stretched where the time-scaled plan would).
  double max_velocity_fraction{0.5};
  /// Lift ends at a scan station: the grapple scan_reach_m ahead of the slew axis, scan_height_m
  /// above the base, rotator vertical, where the held stone is in the horizontal VLP-16's view
  /// for the in-grapple ICP (the stone is out of both LiDARs' fans where the lift ends).
  bool scan_station{true};
  double scan_reach_m{4.0};
  double scan_height_m{3.05};
  /// Where the scan station goes (reach, height) when its motion is blocked, tried in order.
  std::vector<std::pair<double, double>> scan_alternatives_m{{4.0, 2.8}, {3.6, 3.05}, {4.4, 3.05}};
  /// The set-down is always re-planned here for the stone where in-grapple ICP measured it (else
  /// the planned grasp), ending release_height_m above the placement (the stone then drops that
  /// far and settles by itself; 0: forced into the planner's settled pose, which may shove a
  /// stone the planner let shift; not measured with > 0 yet). A measured grasp at least
  /// regrasp_m / regrasp_deg from the planned one counts as a correction, and when no set-down
  /// of ours exists the planner's route is re-checked with it.
  double regrasp_m{0.01};
  double regrasp_deg{1.0};
  double release_height_m{0.0};
  /// The corrected set-down is a vertical line from this high above the release pose (the carry
  /// ends there, clear of the neighbours; the planner's approach ends 0.1 m above).
  double set_down_from_m{0.3};
  /// Descend until contact: the guarded set-down goes on this far (m; 0: never) below the release
  /// pose, at most set_down_overtravel_speed_m_s, and the first contact ends it there. A stone
  /// whose support lies lower than its models have it was let go in the air otherwise (a 40-stone
  /// run's releases were held 1.4-3.0 cm above their targets and dropped 3-4 cm as the jaws
  /// opened). Checked against the terrain and joint limits only: touching is what it is for.
  double set_down_overtravel_m{0.05};
  double set_down_overtravel_speed_m_s{0.05};
  /// A digitize put-back's release pose where the held stone's hull (or the opened jaws) cuts the
  /// ground or a stone beyond the planner's contact allowance is raised in 1 cm steps up to this
  /// far (m; 0: never) until it is clear; the guarded set-down ends at the first contact and the
  /// stone drops the rest. Wall placements are never raised (their targets are validated).
  double set_down_raise_max_m{0.3};
  /// How deep a held stone may touch another stone or the ground during a transfer (scan
  /// station, carry, rejoin), m; negative: the clearance it keeps from every other stone
  /// (SceneSettings::carried_contact_tolerance_m). The held stone sits in the jaws within about
  /// 2 cm / 2 deg of where in-grapple ICP puts it, and the wall stones are known to about 1 cm:
  /// a carry planned to graze a wall stone hit it (12-stone run: 60 kN on the wrist, the wall
  /// stone pushed 7 cm while the arm stopped). The planner's 3 cm contact allowance stays for the
  /// lift and the set-down lines.
  double transfer_contact_tolerance_m{-0.03};
  /// After the retreat the cabin turns to +-rescan_sweep_rad (rad, the side it is on; 0: no
  /// sweep) so that lidar_right's vertical fan sweeps the wall in front of the machine; the
  /// returns recorded meanwhile are the rescan of Relocalize.
  double rescan_sweep_rad{2.1};
  /// RelocalizeFlipped's scan sweep (MotionGoal::kScanSweep): the cabin alone turns through the
  /// slew at which lidar_right's vertical fan passes through the turned stone's last known
  /// centre, on to stone_sweep_rad past it (rad; 0: no sweep, a fixed scan from where it stands).
  double stone_sweep_rad{0.35};
  /// Jaw opening assumed for the sweeps' collision checks when the request carries no measured
  /// one (MotionRequest::start_opening_m; the jaws stay as the last release left them), m.
  double stone_sweep_opening_m{1.0};
  /// Survey's sweep (MotionGoal::kSurveySweep): the cabin alone turns this far from where it
  /// stands (rad; 2 pi: one full turn, so that lidar_right's vertical fan passes over the whole
  /// site around the machine; 0: no sweep, the site is scanned from where the machine stands).
  double survey_sweep_rad{2.0 * 3.14159265358979323846};
  /// Where the grapple is during that turn: this far ahead of the slew axis and this high above
  /// the base (m), rotator vertical, clear of any stone lying around the machine (the scan
  /// station's pose).
  double survey_reach_m{4.0};
  double survey_height_m{3.05};
};

/// Applies `KEY=VALUE` overrides of GraspMotionSettings' numeric fields (their names as keys, the
/// fields' units; also `transit_margin_m` of its planner motion settings), in order, all or
/// nothing (`drystone simulate --motion-set`). Throws InputError
/// naming `source`, the assignment and the key for a malformed assignment, an unknown key, a value
/// that is not a number or one out of the key's range.
void apply_motion_overrides(const std::vector<std::string>& assignments, const std::string& source,
                            GraspMotionSettings& settings);
/// Every key apply_motion_overrides accepts, sorted.
std::vector<std::string> motion_setting_keys();

/// tasks::GraspMotionService over planner::plan_pick_and_place. plan_grasp plans the whole
/// pick-and-place motion once (from the arm's current configuration to the chosen placement)
/// and returns its transit + descend segments; plan_motion(kLift) returns the lift segment and a
/// joint motion to the scan station (from where the arm is, after a reset with the stone held);
/// plan_motion(kPlace) a carry to set_down_from_m above the release pose and a vertical set-down
/// for the measured grasp (fallback: the plan's carry, approach and set-down, re-checked);
/// plan_motion(kRetreat) the retreat (the jaws backed off the released stone along the grapple's
/// axis, retreat_m) and the rescan sweep, which the runtime runs right after the release;
/// plan_motion(kScanSweep) a cabin turn that sweeps lidar_right's fan across a turned stone's
/// last known centre (stone_sweep_rad; kUnreachable when none is collision-free);
/// plan_motion(kSurveySweep) a cabin turn of survey_sweep_rad over the whole site.
/// Transfers (scan station, carry, rejoin) are planned with no contact allowed for the held stone
/// (transfer_contact_tolerance_m); the streamed samples keep every joint under
/// max_velocity_fraction of its limit.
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
  /// The side (stone frame, unit) that answer asked to put down.
  model::Vector3 last_flip_face() const;
  /// Set-downs re-planned for a measured in-grapple pose.
  std::size_t corrected_places() const;
  /// Place motions refused: no set-down collision-free with the stone where it was measured.
  std::size_t rejected_places() const;
  /// Transfers (scan station, carry, rejoin) that found no contact-free path and were planned
  /// with the planner's contact allowance.
  std::size_t contact_transfers() const;
  /// Motions that first backed the held stone out along the way the arm came
  /// (MotionRequest::back_out).
  std::size_t back_outs() const;
  /// Set-downs whose release pose was raised clear of what the held stone cut there
  /// (set_down_raise_max_m), and the largest raise, m.
  std::size_t raised_releases() const;
  double raised_release_max_m() const;
  /// Sample intervals of streamed trajectories slowed down to the joint velocity limits.
  std::size_t retimed_intervals() const;
  /// Grasps planned after a straight lift out of a start within the margin of a stone's hull.
  std::size_t start_escapes() const;
  /// Retreats whose rescan sweep was blocked and that lifted the open jaws straight up first.
  std::size_t retreat_lifts() const;
  /// The rescan sweep after a retreat that ended at `from` with the jaws open (`released`: the
  /// retreat's collision context): the cabin alone turns to +-rescan_sweep_rad, straight if
  /// that is clear, else by OMPL; when both are blocked, the jaws first rise straight up (segment
  /// "retreat_lift", up to escape_lift_m, at least 30 % of it) and the sweep is tried from
  /// there. Returns the segments to append (the lift alone when the sweep stays blocked; none
  /// when the lift is blocked too). Logs what it did.
  std::vector<planner::TrajectorySegment> rescan_sweep(const planner::PlanningScene& scene,
                                                       const model::JointVector& from,
                                                       const planner::ArmQuery& released,
                                                       const std::string& stone_id);

  /// What the planners' model of the site says of the machine at joints `q` with the jaws
  /// `opening_m` apart and nothing held (the stones where the services believe them): what it
  /// touches there (no margin), else "clear" and whether it is within 5 cm of something. For the
  /// log of a stop on contact: a model that is clear where the machine met something is wrong
  /// about the site, one that touches it planned or tracked a motion it should not have.
  std::string model_verdict(const model::JointVector& q, double opening_m) const;

 private:
  tasks::MotionPlan spin_scan(const tasks::MotionRequest& request) const;
  struct Cached {
    planner::Trajectory trajectory;
    std::optional<planner::Trajectory> retreat;  ///< after a corrected set-down
    /// Where the stone lay when its pick was planned (model frame): a set-aside's goal.
    model::Transform site_T_stone_picked{model::Transform::Identity()};
    /// The placement `trajectory` sets the stone down at (model frame).
    model::Transform site_T_stone_goal{model::Transform::Identity()};
    /// The held stone's pose in the grapple as planned, before a grasp that closed short of the
    /// pick pose moved it (MotionRequest::grasp_closed_at).
    std::optional<model::Transform> grasp_as_planned;
  };
  tasks::MotionPlan scan_sweep(const tasks::MotionRequest& request) const;
  tasks::MotionPlan survey_sweep(const tasks::MotionRequest& request) const;
  std::optional<std::vector<planner::TrajectorySegment>> to_scan_station(
      const planner::PlanningScene& scene, const model::JointVector& from,
      const planner::ArmQuery& carry, std::string& why) const;
  /// nullopt: the planner's default contact allowance of a carried stone. `with_stones` false:
  /// the terrain alone (before the survey the controller knows of no stone).
  std::unique_ptr<planner::PlanningScene> make_scene(
      std::optional<double> carried_contact_tolerance_m = std::nullopt,
      bool with_stones = true) const;
  tasks::Trajectory extract(const planner::Trajectory& t, const std::set<std::string>& names) const;
  /// plan_motion's back-out (MotionRequest::back_out): when the held stone touches something
  /// at request.start, the segments back along the way the arm came to where it clears
  /// everything by 5 cm in `transfer`, and request.start moved there; else none. Called with
  /// mutex_ held.
  std::vector<planner::TrajectorySegment> back_out(const planner::PlanningScene& transfer,
                                                   const planner::Trajectory& cached,
                                                   tasks::MotionRequest& request);
  /// The pick-and-place planned after a straight lift of the grapple (segment "escape", up to
  /// escape_lift_m) out of a start the planner refused (kInvalidStart): the lift is checked
  /// against the offending stone's surface points instead of its hull. nullopt when no stone
  /// explains the refusal or the lift is blocked.
  /// A straight lift of the grapple by escape_lift_m in `context` (segments named `name`; a
  /// shorter prefix of at least min_fraction counts), from the arm at `from`; nullopt with `why`
  /// when blocked. Shared by plan_after_escape and rescan_sweep.
  struct StraightLift {
    std::vector<planner::TrajectorySegment> segments;
    model::JointVector top{};
    double lifted_m{0.0};
  };
  std::optional<StraightLift> lift_straight_up(const planner::PlanningScene& scene,
                                               const model::JointVector& from,
                                               const planner::ArmQuery& context,
                                               const std::string& name, double min_fraction,
                                               std::string& why) const;
  /// Appends the set-down's overtravel (set_down_overtravel_m straight down from `release`, the
  /// arm at `at_release`) to `segments`, if the arm alone clears the terrain there (a shorter
  /// prefix of at least a fifth counts); nothing when it does not.
  void add_set_down_overtravel(const model::Transform& base_T_site, const planner::ArmQuery& carry,
                               const model::JointVector& at_release,
                               const model::Transform& release,
                               std::vector<planner::TrajectorySegment>& segments) const;
  /// The boom raised in joint space (the other joints held) by up to max_rad, in the direction
  /// that lifts the grapple, within its limits and collision-free in `context`: where the
  /// straight lift has no continuous IK (a wrist at its limit). nullopt with `why` when blocked.
  std::optional<StraightLift> raise_boom(const planner::PlanningScene& scene,
                                         const model::JointVector& from,
                                         const planner::ArmQuery& context, const std::string& name,
                                         double max_rad, std::string& why) const;
  std::optional<planner::PickAndPlaceResult> plan_after_escape(
      const planner::PlanningScene& scene, const std::string& stone_id,
      const model::Transform& goal, const model::JointVector& start,
      std::optional<double> start_opening_m, const planner::GraspSettings& grasp);

  SimGroundTruth& truth_;
  const model::MachineModel& machine_;
  planner::ArmKinematics kinematics_;
  model::Transform site_T_base_;
  const model::Heightfield& terrain_;
  GraspMotionSettings settings_;
  mutable std::mutex mutex_;
  std::map<std::string, Cached> plans_;
  std::map<std::string, double> planning_s_;
  std::set<std::string> put_back_;  ///< stones picked up to be digitized and set back down
  std::map<std::string, int> hull_pickups_;  ///< pick-ups planned on a stone's survey hull
  std::optional<std::string> last_flip_;
  model::Vector3 last_flip_face_{model::Vector3::Zero()};
  std::size_t corrected_places_{0};
  std::size_t rejected_places_{0};
  std::size_t contact_transfers_{0};
  std::size_t back_outs_{0};
  std::size_t raised_releases_{0};
  double raised_release_max_m_{0.0};
  std::size_t start_escapes_{0};
  std::atomic<std::size_t> retreat_lifts_{0};
  mutable std::atomic<std::size_t> retimed_intervals_{0};
};

}  // namespace drystone::firmware_like

// The world and grasp/motion services of `drystone simulate` (sim_services.hpp says which steps
// use the simulator's ground truth instead of perception). Planning wall-clock times are measured
// here, in the runtime layer; the planners read no clock.
#include "drystone/firmware_like/sim_services.hpp"

#include "drystone/planner/grasp_planner.hpp"
#include "drystone/planner/planning_scene.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

namespace drystone::firmware_like {

namespace {

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double max_joint_difference(const model::JointVector& a, const model::JointVector& b) {
  double d = 0.0;
  for (std::size_t k = 0; k < model::kJointCount; ++k) {
    double e = std::abs(a[k] - b[k]);
    if (k == 0 || k == 6) e = std::abs(std::remainder(a[k] - b[k], 2.0 * M_PI));  // continuous
    d = std::max(d, e);
  }
  return d;
}

}  // namespace

// ---------------------------------------------------------------- SimGroundTruth

SimGroundTruth::SimGroundTruth(std::vector<model::Stone> stones) : stones_(std::move(stones)) {
  for (std::size_t i = 0; i < stones_.size(); ++i) index_[stones_[i].id] = i;
  snapshot_.site_T_stone.assign(stones_.size(), model::Transform::Identity());
}

void SimGroundTruth::publish(Snapshot snapshot) {
  std::lock_guard lock(mutex_);
  snapshot_ = std::move(snapshot);
}

SimGroundTruth::Snapshot SimGroundTruth::snapshot() const {
  std::lock_guard lock(mutex_);
  return snapshot_;
}

std::optional<std::size_t> SimGroundTruth::index_of(const std::string& id) const {
  const auto it = index_.find(id);
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

void SimGroundTruth::mark_placed(std::size_t index) {
  std::lock_guard lock(mutex_);
  if (std::find(placed_.begin(), placed_.end(), index) == placed_.end()) placed_.push_back(index);
}

void SimGroundTruth::exclude(std::size_t index) {
  std::lock_guard lock(mutex_);
  excluded_.insert(index);
}

std::vector<std::size_t> SimGroundTruth::placed() const {
  std::lock_guard lock(mutex_);
  return placed_;
}

bool SimGroundTruth::is_placed(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return std::find(placed_.begin(), placed_.end(), index) != placed_.end();
}

bool SimGroundTruth::is_excluded(std::size_t index) const {
  std::lock_guard lock(mutex_);
  return excluded_.count(index) > 0;
}

// ---------------------------------------------------------------- SimWorldService

SimWorldService::SimWorldService(SimGroundTruth& truth, const model::SiteSpec& site,
                                 const model::Heightfield& terrain,
                                 planner::PlannerSettings settings)
    : truth_(truth),
      terrain_(terrain),
      wall_(site.wall, terrain),
      planner_(wall_, terrain_, settings),
      attributes_(truth.stones().size()) {
  attribute_settings_.fpfh_radius_m = settings.fpfh_radius_m;
}

tasks::SurveyResult SimWorldService::survey(const tasks::CancellationToken& cancel) {
  // GROUND TRUTH: the simulator's inventory stands in for scene map + detect_stones.
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};
  tasks::SurveyResult r;
  r.status = tasks::ServiceStatus::kOk;
  for (const auto& s : truth_.stones()) r.stones.push_back(s.id);
  r.detail = "ground truth: simulator inventory";
  std::lock_guard lock(mutex_);
  digitized_ = 0;
  return r;
}

tasks::ServiceStatus SimWorldService::digitize_next(std::size_t& remaining,
                                                    const tasks::CancellationToken& cancel) {
  // GROUND TRUTH: the simulator's mesh stands in for the spin scan + reconstruct_held_stone; the
  // planner's attributes are computed from it (real work).
  std::size_t i = 0;
  {
    std::lock_guard lock(mutex_);
    while (digitized_ < attributes_.size() && attributes_[digitized_]) ++digitized_;
    i = digitized_;
  }
  if (i < attributes_.size()) {
    if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
    auto a = planner::compute_stone_attributes(truth_.stones()[i], attribute_settings_);
    std::lock_guard lock(mutex_);
    attributes_[i] = std::move(a);
    digitized_ = i + 1;
  }
  std::lock_guard lock(mutex_);
  remaining = attributes_.size() - std::min(digitized_, attributes_.size());
  return tasks::ServiceStatus::kOk;
}

tasks::PlacementResult SimWorldService::plan_placement(std::size_t top_k,
                                                       const tasks::CancellationToken& cancel) {
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};
  const auto& stones = truth_.stones();
  // plan() takes one attributes list; stones not digitized yet are simply not available.
  std::vector<planner::StoneAttributes> attributes(stones.size());
  std::vector<std::size_t> available;
  {
    std::lock_guard lock(mutex_);
    for (std::size_t i = 0; i < stones.size(); ++i) {
      if (!attributes_[i]) continue;
      attributes[i] = *attributes_[i];
      if (!truth_.is_placed(i) && !truth_.is_excluded(i)) available.push_back(i);
    }
  }
  if (available.empty())
    return {tasks::ServiceStatus::kEmpty, {}, "no stone left (placed or excluded)"};
  // The as-built wall: the placed stones where the simulator has them now (GROUND TRUTH poses).
  const auto snap = truth_.snapshot();
  std::vector<physics::PlacedStone> placed;
  for (std::size_t i : truth_.placed()) placed.push_back({&stones[i], snap.site_T_stone[i]});

  const auto started = std::chrono::steady_clock::now();
  const planner::PlanResult result = planner_.plan(attributes, available, placed);
  const double planning_s = seconds_since(started);
  if (cancel.cancelled()) return {tasks::ServiceStatus::kCancelled, {}, {}};

  tasks::PlacementResult r;
  switch (result.status) {
    case planner::PlanStatus::kPlaced:
      r.status = tasks::ServiceStatus::kOk;
      break;
    case planner::PlanStatus::kInventoryEmpty:
      r.status = tasks::ServiceStatus::kEmpty;
      break;
    case planner::PlanStatus::kNoCandidate:
    case planner::PlanStatus::kAllRejected:
    case planner::PlanStatus::kAllUnstable:
      r.status = tasks::ServiceStatus::kNoSolution;
      break;
  }
  r.detail = std::string(planner::to_string(result.status)) +
             (result.reason.empty() ? "" : ": " + result.reason);
  if (r.status != tasks::ServiceStatus::kOk) return r;
  for (const auto& p : result.ranked) {
    if (r.ranked.size() >= top_k) break;
    r.ranked.push_back(
        {p.stone_id, p.site_T_stone, p.metrics.score,
         fmt::format("under_gap {:.3f} m, face_gap {:.3f} m, height {:.2f} m",
                     p.metrics.under_gap_m, p.metrics.face_gap_m, p.metrics.height_m)});
  }
  std::lock_guard lock(mutex_);
  std::set<std::string> seen;
  for (const auto& p : result.ranked) {
    // Remembered per stone (its best candidate of this plan) for the report.
    if (!seen.insert(p.stone_id).second) continue;
    auto& rec = plans_[p.stone_id];
    rec.placement = p;
    rec.stage_counts = result.stage_counts;
    rec.planning_s = planning_s;
  }
  return r;
}

void SimWorldService::exclude_stone(const std::string& stone_id) {
  if (auto i = truth_.index_of(stone_id)) truth_.exclude(*i);
}

tasks::ServiceStatus SimWorldService::relocalize(const std::string& placed_stone,
                                                 const tasks::CancellationToken& cancel) {
  // GROUND TRUTH: the as-built model is the simulator's stone poses (no rescan + refine_in_map).
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  if (placed_stone.empty()) return tasks::ServiceStatus::kOk;
  const auto i = truth_.index_of(placed_stone);
  if (!i) return tasks::ServiceStatus::kNotFound;
  const auto snap = truth_.snapshot();
  if (snap.held == *i) return tasks::ServiceStatus::kFailed;  // still in the grapple
  truth_.mark_placed(*i);
  return tasks::ServiceStatus::kOk;
}

tasks::ServiceStatus SimWorldService::relocalize_stone(const std::string& stone_id,
                                                       const tasks::CancellationToken& cancel) {
  // GROUND TRUTH: the turned stone's pose is the simulator's (no multi-start ICP yet).
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  return truth_.index_of(stone_id) ? tasks::ServiceStatus::kOk : tasks::ServiceStatus::kNotFound;
}

tasks::ServiceStatus SimWorldService::localize_in_grapple(const std::string& stone_id,
                                                          const tasks::CancellationToken& cancel) {
  // GROUND TRUTH: the simulator says which stone the grapple holds (no in-grapple ICP yet).
  if (cancel.cancelled()) return tasks::ServiceStatus::kCancelled;
  const auto i = truth_.index_of(stone_id);
  const auto snap = truth_.snapshot();
  return i && snap.held == *i ? tasks::ServiceStatus::kOk : tasks::ServiceStatus::kNotFound;
}

std::optional<PlanRecord> SimWorldService::last_plan(const std::string& stone_id) const {
  std::lock_guard lock(mutex_);
  const auto it = plans_.find(stone_id);
  if (it == plans_.end()) return std::nullopt;
  return it->second;
}

// ---------------------------------------------------------------- PlannerGraspMotionService

PlannerGraspMotionService::PlannerGraspMotionService(SimGroundTruth& truth,
                                                     const model::MachineModel& machine,
                                                     const model::SiteSpec& site,
                                                     const model::Heightfield& terrain,
                                                     GraspMotionSettings settings)
    : truth_(truth),
      machine_(machine),
      kinematics_(machine),
      site_T_base_(site.machine.site_T_base()),
      terrain_(terrain),
      settings_(std::move(settings)) {}

tasks::Trajectory PlannerGraspMotionService::extract(const planner::Trajectory& t,
                                                     const std::set<std::string>& names) const {
  // The named segments, in order, sampled every sample_dt_s (each segment's end included),
  // re-timed to start at 0; jaw segments are left out (the runtime works the grapple itself).
  tasks::Trajectory out;
  double elapsed = 0.0;
  for (const auto& seg : t.segments) {
    if (!names.count(seg.name) || seg.duration <= 0.0) continue;
    const int n = std::max(1, static_cast<int>(std::ceil(seg.duration / settings_.sample_dt_s)));
    // A left-out segment in between (jaws) does not move the arm: the next one starts where
    // the last kept sample is, so its first sample is dropped.
    for (int k = out.points.empty() ? 0 : 1; k <= n; ++k) {
      const double local = seg.duration * k / n;
      out.points.push_back({settings_.time_scale * (elapsed + local), t.sample(seg.t0 + local).q});
    }
    elapsed += seg.duration;
  }
  return out;
}

std::unique_ptr<planner::PlanningScene> PlannerGraspMotionService::make_scene() const {
  // Every stone where the simulator has it now (GROUND TRUTH poses, no map cloud).
  const auto& stones = truth_.stones();
  const auto snap = truth_.snapshot();
  planner::SiteState state;
  state.site_T_base = site_T_base_;
  state.terrain = terrain_;
  for (std::size_t i = 0; i < stones.size(); ++i)
    state.stones.push_back({stones[i].id, stones[i].mesh, snap.site_T_stone[i],
                            stones[i].density_kg_m3, truth_.is_placed(i)});
  return std::make_unique<planner::PlanningScene>(machine_, std::move(state));
}

tasks::GraspPlan PlannerGraspMotionService::plan_grasp(const tasks::GraspRequest& request,
                                                       const tasks::CancellationToken& cancel) {
  tasks::GraspPlan out;
  const auto index = truth_.index_of(request.stone_id);
  if (!index) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "unknown stone " + request.stone_id;
    return out;
  }
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  // Leave the last release by its retreat first when the arm is still there.
  std::optional<tasks::Trajectory> retreat;
  {
    std::lock_guard lock(mutex_);
    if (retreat_ && max_joint_difference(retreat_->points.front().position, request.start) <=
                        settings_.start_tolerance)
      retreat = retreat_;
  }
  const model::JointVector start = retreat ? retreat->points.back().position : request.start;

  const auto started = std::chrono::steady_clock::now();
  const auto scene = make_scene();
  const auto result = planner::plan_pick_and_place(
      *scene, kinematics_, {request.stone_id, request.site_T_stone_goal, start, settings_.budget},
      settings_.grasp, settings_.motion);
  const double seconds = seconds_since(started);
  {
    std::lock_guard lock(mutex_);
    planning_s_[request.stone_id] += seconds;
  }
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  if (result.grasps.status == planner::GraspStatus::kFlipRequired && result.grasps.flip) {
    out.status = tasks::ServiceStatus::kNeedsFlip;
    out.detail = "put face " + result.grasps.flip->face + " down";
    std::lock_guard lock(mutex_);
    last_flip_ = request.stone_id;
    return out;
  }
  if (result.status != planner::MotionStatus::kExact) {
    out.status = tasks::ServiceStatus::kUnreachable;
    out.detail = std::string(planner::to_string(result.status)) + " (grasp " +
                 planner::to_string(result.grasps.status) + "): " + result.message;
    return out;
  }
  tasks::Trajectory approach = extract(result.trajectory, {"transit", "descend"});
  if (retreat) {
    tasks::Trajectory joined = *retreat;
    const double t0 = joined.duration_s();
    for (std::size_t k = 1; k < approach.points.size(); ++k)
      joined.points.push_back({t0 + approach.points[k].t_s, approach.points[k].position});
    approach = std::move(joined);
  }
  if (approach.points.size() < 2) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "pick-and-place plan without an approach";
    return out;
  }
  // The jaw opening of the approach: the gap at the start of the close_jaws segment.
  out.open_m = 1.0;
  for (const auto& seg : result.trajectory.segments)
    if (seg.name == "close_jaws") out.open_m = seg.opening0;
  out.status = tasks::ServiceStatus::kOk;
  out.approach = std::move(approach);
  out.detail = fmt::format("grasp planned in {:.2f} s, motion {:.1f} s", seconds,
                           result.trajectory.duration());
  std::lock_guard lock(mutex_);
  plans_[request.stone_id] = {result.trajectory};
  retreat_.reset();
  return out;
}

tasks::MotionPlan PlannerGraspMotionService::plan_motion(const tasks::MotionRequest& request,
                                                         const tasks::CancellationToken& cancel) {
  tasks::MotionPlan out;
  if (cancel.cancelled()) {
    out.status = tasks::ServiceStatus::kCancelled;
    return out;
  }
  std::lock_guard lock(mutex_);
  const auto it = plans_.find(request.stone_id);
  if (it == plans_.end()) {
    out.status = tasks::ServiceStatus::kUnreachable;
    out.detail = "no pick-and-place plan for " + request.stone_id;
    return out;
  }
  const auto& t = it->second.trajectory;
  if (request.goal == tasks::MotionGoal::kLift) {
    out.trajectory = extract(t, {"lift"});
  } else if (request.goal == tasks::MotionGoal::kPlace) {
    out.trajectory = extract(t, {"carry", "approach", "set_down"});
    retreat_ = extract(t, {"retreat"});
    if (retreat_->points.size() < 2) retreat_.reset();
  } else {
    out.trajectory = extract(t, {"retreat"});
  }
  if (out.trajectory.points.size() < 2) {
    out.status = tasks::ServiceStatus::kFailed;
    out.detail = "the plan has no segment for this motion";
    return out;
  }
  // The runtime starts a trajectory at the setpoint it is holding; when the cached plan starts
  // elsewhere (a safe stop halted the arm part-way), a joint motion in the same collision
  // context (the carried stone) leads back to the cached plan's start first.
  if (max_joint_difference(out.trajectory.points.front().position, request.start) >
      settings_.start_tolerance) {
    const planner::TrajectorySegment* first = nullptr;
    const std::string first_name = request.goal == tasks::MotionGoal::kLift    ? "lift"
                                   : request.goal == tasks::MotionGoal::kPlace ? "carry"
                                                                               : "retreat";
    for (const auto& seg : t.segments)
      if (seg.name == first_name && !first) first = &seg;
    if (!first) {
      out.status = tasks::ServiceStatus::kUnreachable;
      out.detail = "the cached plan starts away from the arm and has no " + first_name;
      out.trajectory = {};
      return out;
    }
    const auto scene = make_scene();
    const auto rejoin =
        planner::plan_joint_motion(*scene,
                                   {request.start, out.trajectory.points.front().position,
                                    first->context, settings_.budget, "rejoin"},
                                   settings_.motion);
    if (rejoin.status != planner::MotionStatus::kExact) {
      out.status = tasks::ServiceStatus::kUnreachable;
      out.detail = std::string("rejoining the cached plan: ") + planner::to_string(rejoin.status) +
                   ": " + rejoin.message;
      out.trajectory = {};
      return out;
    }
    planner::Trajectory back;
    back.segments = rejoin.segments;
    tasks::Trajectory joined = extract(back, {"rejoin"});
    const double t0 = joined.duration_s();
    for (std::size_t k = 1; k < out.trajectory.points.size(); ++k)
      joined.points.push_back(
          {t0 + out.trajectory.points[k].t_s, out.trajectory.points[k].position});
    out.trajectory = std::move(joined);
  }
  const auto& e = out.trajectory.points.back().position;
  spdlog::debug("motion for {} ends at {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} {:.3f}",
                request.stone_id, e[0], e[1], e[2], e[3], e[4], e[5], e[6]);
  out.status = tasks::ServiceStatus::kOk;
  return out;
}

double PlannerGraspMotionService::planning_s(const std::string& stone_id) const {
  std::lock_guard lock(mutex_);
  const auto it = planning_s_.find(stone_id);
  return it == planning_s_.end() ? 0.0 : it->second;
}

std::optional<std::string> PlannerGraspMotionService::last_flip_stone() const {
  std::lock_guard lock(mutex_);
  return last_flip_;
}

}  // namespace drystone::firmware_like

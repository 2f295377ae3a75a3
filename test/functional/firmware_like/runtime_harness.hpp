#pragma once
// The runtime on the HAL mock with fake world and grasp/motion services, stepped on a fake clock.
// After each cycle the harness waits until the executor has no run in flight, so a completion is
// always picked up by the next cycle (deterministic; tasks here never block).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <functional>
#include <iostream>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include "drystone/firmware_like/runtime.hpp"
#include "drystone/hal/mock/mock_machine.hpp"

namespace drystone::firmware_like::testing {

using namespace std::chrono_literals;
namespace dh = drystone::hal;
namespace dt = drystone::tasks;

/// A world with `stones` stones; plans the remaining ones by a fixed score (s1 best).
class FakeWorld final : public dt::WorldService {
 public:
  explicit FakeWorld(int stones) {
    for (int i = 1; i <= stones; ++i) inventory.push_back("s" + std::to_string(i));
  }
  std::vector<std::string> inventory;  // not yet placed
  std::set<std::string> excluded;
  std::string placed_last;
  int retreats{0};       // retreat motions planned (one after each release)
  int survey_sweeps{0};  // survey sweeps planned (one before each survey)
  int scan_sweeps{0};    // scan sweeps planned (one before each relocalize_stone)
  int spin_scans{0};     // spin scans planned (one per digitized stone)
  int set_asides{0};     // set-aside motions planned (back to where the held stone was picked up)
  bool no_solution{false};
  std::atomic<bool> block_planning{false};  // plan_placement spins in granules until cancelled
  std::atomic<int> granules_after_cancel{-1};
  std::atomic<int> plans{0};
  std::size_t to_digitize{0};
  std::vector<std::string> calls;
  std::mutex m;

  dt::SurveyResult survey(const dt::CancellationToken&) override {
    log("survey");
    to_digitize = inventory.size();
    return {dt::ServiceStatus::kOk, inventory, {}};
  }
  dt::DigitizeTarget digitize_next(const dt::CancellationToken&) override {
    log("digitize");
    dt::DigitizeTarget t;
    t.status = dt::ServiceStatus::kOk;
    std::lock_guard l(m);
    if (to_digitize > 0 && spin_scan) {
      t.stone_id = inventory[inventory.size() - to_digitize];
      t.scan_needed = true;
    }
    if (to_digitize > 0) --to_digitize;
    t.remaining = to_digitize;
    return t;
  }
  dt::ServiceStatus reconstruct_held(const std::string& id, const dt::CancellationToken&) override {
    log("reconstruct_held " + id);
    return reconstruct_status;
  }
  dt::ServiceStatus locate_digitized(const std::string& id, const dt::CancellationToken&) override {
    log("locate_digitized " + id);
    return dt::ServiceStatus::kOk;
  }
  bool spin_scan{false};  // Digitize picks each stone up, spin-scans and puts it back
  bool first_scores_worst{false};
  dt::ServiceStatus reconstruct_status{dt::ServiceStatus::kOk};
  dt::PlacementResult plan_placement(std::size_t top_k, const dt::AvoidByStone& avoid,
                                     const dt::CancellationToken& c) override {
    log("plan");
    {
      std::lock_guard l(m);
      last_plan_avoid = avoid;
    }
    ++plans;
    if (block_planning) {
      // A long planner stage: checks the token once per granule.
      while (!c.cancelled()) std::this_thread::yield();
      granules_after_cancel = 0;  // returned at the first check after the cancellation
      return {dt::ServiceStatus::kCancelled, {}, {}};
    }
    if (no_solution)
      return {dt::ServiceStatus::kNoSolution, {}, "all_unstable: 12 candidates slid"};
    dt::PlacementResult r;
    std::lock_guard l(m);
    for (const std::string& s : inventory)
      if (!excluded.count(s))
        r.ranked.push_back(
            {s, model::Transform::Identity(), 0.1 * static_cast<double>(s.back() - '0'), ""});
    // The planner's first choice need not score best (it passed the robustness check, a
    // better-scoring one did not): here the first scores worst.
    if (first_scores_worst)
      for (std::size_t k = 0; k < r.ranked.size(); ++k)
        r.ranked[k].score = 0.1 * static_cast<double>(r.ranked.size() - k);
    if (r.ranked.empty()) return {dt::ServiceStatus::kEmpty, {}, {}};
    r.status = dt::ServiceStatus::kOk;
    if (r.ranked.size() > top_k) r.ranked.resize(top_k);
    return r;
  }
  dt::AvoidByStone last_plan_avoid;  ///< what the last plan_placement was asked to avoid
  bool no_replacement{false};  ///< plan_placement_for finds no other placement
  dt::PlacementResult plan_placement_for(const std::string& id,
                                         const std::vector<model::Vector3>& avoid, std::size_t,
                                         const dt::CancellationToken&) override {
    log("plan_for " + id + " avoid " + std::to_string(avoid.size()));
    if (no_replacement)
      return {dt::ServiceStatus::kNoSolution, {}, "all_rejected: every pose avoided"};
    // Half a metre further along x for every target that failed.
    model::Transform target = model::Transform::Identity();
    target.translation() = model::Vector3(0.5 * static_cast<double>(avoid.size()), 0.0, 0.0);
    dt::PlacementResult r;
    r.status = dt::ServiceStatus::kOk;
    r.ranked.push_back({id, target, 0.2, "replanned"});
    return r;
  }
  void exclude_stone(const std::string& id) override {
    std::lock_guard l(m);
    excluded.insert(id);
  }
  dt::ServiceStatus relocalize(const std::string& placed, const dt::CancellationToken&) override {
    log("relocalize " + placed);
    std::lock_guard l(m);
    if (!placed.empty() && placed == placed_last)
      inventory.erase(std::remove(inventory.begin(), inventory.end(), placed), inventory.end());
    return dt::ServiceStatus::kOk;
  }
  dt::ServiceStatus relocalize_stone(const std::string& id, const dt::CancellationToken&) override {
    log("relocalize_stone " + id);
    std::lock_guard l(m);
    flip_needed.erase(id);
    return dt::ServiceStatus::kOk;
  }
  dt::ServiceStatus localize_in_grapple(const std::string& id,
                                        const dt::CancellationToken&) override {
    log("localize_in_grapple " + id);
    return dt::ServiceStatus::kOk;
  }
  std::set<std::string> flip_needed;

 private:
  void log(const std::string& s) {
    std::lock_guard l(m);
    calls.push_back(s);
  }
};

/// Slow straight-line motions (well inside the mock's limits).
class FakeGraspMotion final : public dt::GraspMotionService {
 public:
  explicit FakeGraspMotion(FakeWorld& w) : world_(w) {}
  dt::GraspPlan plan_grasp(const dt::GraspRequest& req, const dt::CancellationToken&) override {
    dt::GraspPlan p;
    {
      std::lock_guard l(world_.m);
      if (world_.flip_needed.count(req.stone_id)) {
        p.status = dt::ServiceStatus::kNeedsFlip;
        p.detail = "face 2 down";
        return p;
      }
    }
    if (grasp_goal_blocked > 0) {
      --grasp_goal_blocked;
      p.status = dt::ServiceStatus::kUnreachable;
      p.detail = "no grasp of stone '" + req.stone_id + "' is collision-free at the place pose";
      p.goal_blocked = true;
      return p;
    }
    p.status = dt::ServiceStatus::kOk;
    p.open_m = 1.0;
    p.release_open_m = release_open_m;
    p.approach = line(req.start, 1, -0.05, 1.0);
    p.approach.contact_free_until_s = approach_contact_free_until_s;
    if (approach_guarded_from_s) {
      p.approach.guarded_from_s = approach_guarded_from_s;
      p.approach.guarded_length_m = approach_guarded_length_m;
    }
    return p;
  }
  dt::MotionPlan plan_motion(const dt::MotionRequest& req, const dt::CancellationToken&) override {
    {
      std::lock_guard l(world_.m);
      motion_requests.push_back(req);
    }
    dt::MotionPlan p;
    p.status = dt::ServiceStatus::kOk;
    if (req.goal == dt::MotionGoal::kLift) {
      p.trajectory = line(req.start, 1, 0.1, 2.0);
    } else if (req.goal == dt::MotionGoal::kRetreat) {
      p.trajectory = line(req.start, 1, 0.05, 1.0);  // boom up, off the released stone
      std::lock_guard l(world_.m);
      ++world_.retreats;
    } else if (req.goal == dt::MotionGoal::kSurveySweep) {
      if (no_survey_sweep) {
        p.status = dt::ServiceStatus::kUnreachable;
        p.detail = "no collision-free sweep";
        return p;
      }
      p.trajectory = line(req.start, 0, 0.1, 0.5);  // the cabin turns the LiDARs over the site
      std::lock_guard l(world_.m);
      ++world_.survey_sweeps;
    } else if (req.goal == dt::MotionGoal::kSpinScan) {
      if (no_spin_scan) {
        p.status = dt::ServiceStatus::kUnreachable;
        p.detail = "spin scan: piece 2 of 4 is blocked";
        return p;
      }
      p.trajectory = line(req.start, 6, 6.2832, 20.0);  // a full turn of the rotator
      std::lock_guard l(world_.m);
      ++world_.spin_scans;
    } else if (req.goal == dt::MotionGoal::kScanSweep) {
      p.trajectory = line(req.start, 0, 0.1, 0.5);  // the cabin turns the LiDARs past the stone
      std::lock_guard l(world_.m);
      ++world_.scan_sweeps;
    } else if (req.goal == dt::MotionGoal::kSetAside) {
      p.trajectory = line(req.start, 0, -slew_step, 3.0);  // the cabin turns back to the pick
      if (place_guarded_from_s) {
        p.trajectory.guarded_from_s = place_guarded_from_s;
        p.trajectory.guarded_length_m = place_guarded_length_m;
      }
      std::lock_guard l(world_.m);
      ++world_.set_asides;
    } else if (place_unreachable > 0) {
      --place_unreachable;
      p.status = dt::ServiceStatus::kUnreachable;
      p.detail = "no collision-free set-down for the measured grasp";
      p.goal_blocked = place_goal_blocked;
      return p;
    } else {
      p.trajectory = line(req.start, 0, slew_step, 3.0);
      // The same angles written a turn away (a planner's wrapped output).
      for (auto& pt : p.trajectory.points) pt.position[0] += place_slew_offset;
      if (place_guarded_from_s) {
        p.trajectory.guarded_from_s = place_guarded_from_s;
        p.trajectory.guarded_length_m = place_guarded_length_m;
        if (place_tilt_per_rad > 0.0) {
          // The grapple tilts about the site x axis as the cabin slews.
          const double slew0 = p.trajectory.points.front().position[0];
          for (const auto& pt : p.trajectory.points)
            p.trajectory.site_R_grapple.emplace_back(Eigen::AngleAxisd(
                place_tilt_per_rad * (pt.position[0] - slew0), Eigen::Vector3d::UnitX()));
        }
        if (place_guarded_m_per_rad > 0.0) {
          // The motion service's distances to the release pose, from the slew still to go.
          const double end = p.trajectory.points.back().position[0];
          for (const auto& pt : p.trajectory.points)
            p.trajectory.guarded_remaining_m.push_back(pt.t_s >= *place_guarded_from_s - 1e-9
                                                           ? place_guarded_m_per_rad *
                                                                 (end - pt.position[0])
                                                           : 0.0);
        }
      }
      std::lock_guard l(world_.m);
      world_.placed_last = req.stone_id;
    }
    return p;
  }
  double slew_step{0.3};
  double release_open_m{0.0};     ///< GraspPlan::release_open_m (0: as open_m)
  bool no_survey_sweep{false};    ///< plan_motion(kSurveySweep) fails
  bool no_spin_scan{false};       ///< plan_motion(kSpinScan) finds no collision-free spin
  double place_slew_offset{0.0};  ///< added to the slew of every Place point (e.g. -2 pi)
  /// The Place motion's guarded set-down (tasks::Trajectory::guarded_from_s; unset: none).
  std::optional<double> place_guarded_from_s;
  double place_guarded_length_m{0.3};
  /// > 0: the place's guarded points carry guarded_remaining_m, this many m per rad of slew
  /// still to go (else the runtime estimates the height from the time).
  double place_guarded_m_per_rad{0.0};
  /// > 0: the place's points carry site_R_grapple, the grapple tilted this many rad about the
  /// site x axis per rad of slew from the start.
  double place_tilt_per_rad{0.0};
  int place_unreachable{0};  ///< the next this many plan_motion(kPlace) find no motion
  /// The next this many plan_grasp find no grasp at the placement (GraspPlan::goal_blocked).
  int grasp_goal_blocked{0};
  bool place_goal_blocked{false};  ///< ... because the set-down at the placement is blocked
  /// The grasp approach's transit (tasks::Trajectory::contact_free_until_s; unset: none).
  std::optional<double> approach_contact_free_until_s;
  /// The grasp approach's guarded descent (tasks::Trajectory::guarded_from_s; unset: none), and
  /// its length (the runtime estimates the height above the grasp pose from the time).
  std::optional<double> approach_guarded_from_s;
  double approach_guarded_length_m{0.3};
  /// Every plan_motion request, in order (guarded by the world's mutex).
  std::vector<dt::MotionRequest> motion_requests;

 private:
  static dt::Trajectory line(const model::JointVector& start, std::size_t joint, double delta,
                             double duration) {
    dt::Trajectory t;
    for (int i = 0; i <= 10; ++i) {
      dt::TrajectoryPoint pt{duration * i / 10.0, start};
      pt.position[joint] += delta * i / 10.0;
      t.points.push_back(pt);
    }
    return t;
  }
  FakeWorld& world_;
};

inline dh::mock::MockConfig mock_config() {
  dh::mock::MockConfig c;
  for (auto& l : c.joint_limits) l = {-3.0, 3.0, 1.0, 2.0, false};
  c.joint_limits[0].continuous = true;
  c.joint_limits[6].continuous = true;
  c.initial_position = {0.0, -0.5, 1.2, 0.5, 0.8, 0.0, 0.0};
  c.initial_opening = 1.0;
  return c;
}

struct Rig {
  explicit Rig(int stones = 2, fsm::Mode mode = fsm::Mode::kAutonomous)
      : machine(mock_config()),
        link(make_mock_link(machine)),
        world(stones),
        gm(world),
        executor(time, 2),
        log(nullptr) {
    log.keep_lines = true;
    RuntimeConfig cfg;
    cfg.mode = mode;
    runtime = std::make_unique<Runtime>(*link, executor, world, gm, log, cfg);
    runtime->on_console = [this](const std::string& s) { console.push_back(s); };
    machine.set_object_between_jaws(0.6);  // a stone between the jaws whenever they close
    EXPECT_TRUE(runtime->start(t));
  }
  ~Rig() {
    if (::testing::Test::HasFailure()) {  // the narrative of a failed scenario
      for (const std::string& l : log.kept) std::cerr << l << '\n';
      for (const std::string& l : console) std::cerr << "console: " << l << '\n';
    }
  }
  dh::mock::MockMachine machine;
  std::unique_ptr<MachineLink> link;
  FakeWorld world;
  FakeGraspMotion gm;
  dt::ManualTime time;
  dt::Executor executor;
  EventLog log;
  std::unique_ptr<Runtime> runtime;
  std::vector<std::string> console;
  dh::Time t{0};

  fsm::State state() const { return runtime->machine().state(); }
  /// One 20 ms control cycle; then the planning threads catch up.
  void cycle() {
    t += 20ms;
    time.set(t);
    runtime->cycle(t);
    while (executor.active_runs() > 0 && !world.block_planning) std::this_thread::yield();
  }
  void command(const std::string& line) { runtime->post_command(line); }
  /// Cycles until pred() holds, at most `limit` of simulated time. false if it never did.
  bool run_until(const std::function<bool()>& pred, dh::Duration limit = 120s) {
    const dh::Time end = t + limit;
    while (t < end) {
      cycle();
      if (pred()) return true;
    }
    return false;
  }
  bool run_until_state(fsm::State s, dh::Duration limit = 120s) {
    return run_until([&] { return state() == s; }, limit);
  }
  std::size_t count_log(const std::string& needle) const {
    return static_cast<std::size_t>(
        std::count_if(log.kept.begin(), log.kept.end(),
                      [&](const std::string& l) { return l.find(needle) != std::string::npos; }));
  }
  void ack_all() {
    for (std::uint16_t id : runtime->machine().open_alerts()) command("ack " + std::to_string(id));
    cycle();
  }
};

}  // namespace drystone::firmware_like::testing

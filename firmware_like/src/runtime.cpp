// The control cycle. Order inside one cycle matters: faults are evaluated before events so that a
// completion arriving in the same cycle as a communication loss is already stale (its work was
// cancelled by the SafeStop), and commands are computed last from the cycle's final state.
#include "drystone/firmware_like/runtime.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <utility>

#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_protocol.hpp"

namespace drystone::firmware_like {
namespace {

// The change of a reading from the reference; with `free_air`, from the nearest reading on the
// way from the reference to `*free_air` (a grapple coming off what it pressed on passes through
// them: a reset's survey sweep that began at 40 kN on a stone was stopped at 10 kN on its way off).
double load_change(const Eigen::Vector3d& load, const Eigen::Vector3d& tare,
                   const std::optional<Eigen::Vector3d>& free_air) {
  if (!free_air) return (load - tare).norm();
  const Eigen::Vector3d way = *free_air - tare;
  const double squared = way.squaredNorm();
  const double along = squared > 0.0 ? std::clamp((load - tare).dot(way) / squared, 0.0, 1.0) : 0.0;
  return (load - (tare + along * way)).norm();
}

std::atomic<bool> g_internal_error{false};

double secs(hal::Time t) {
  return hal::to_seconds(t);
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

/// Fixed decimals, for the console.
std::string fixed(double v, int decimals) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

bool continuous_joint(std::size_t j) {
  return model::is_continuous(static_cast<model::JointId>(j));
}

double joint_error(std::size_t j, double a, double b) {
  return std::abs(continuous_joint(j) ? hal::wrap_angle(a - b) : a - b);
}

/// Place runs kPlanning -> kFollowing -> kReleasing -> kPlanning (the retreat) -> kFollowing:
/// the jaws leave the released stone before the next work is planned or the wall rescanned.
/// RelocalizeFlipped runs kPlanning (the scan sweep) -> kFollowing -> kLocalizing (the ICP);
/// without a sweep straight to kLocalizing. Survey likewise: kPlanning (the survey sweep) ->
/// kFollowing -> kLocalizing (detection).
enum class Phase { kPlanning, kOpening, kFollowing, kClosing, kLocalizing, kReleasing };

/// Digitize (paper 3.2) with a stone to scan: kChoose (digitize_next) -> kGrasp (plan_grasp with
/// put_back, open, approach, close) -> kLift (to the scan station) -> kSpin (the spin, its
/// returns recorded) -> kReconstruct (reconstruct_held) -> kPutBack (set-down where the stone
/// lay, release, retreat) -> kLocate (locate_digitized) -> DigitizeDone. kGrasp, kLift and
/// kPutBack run the phases of Grasp, Lift and Place.
enum class DigitizeStage { kChoose, kGrasp, kLift, kSpin, kReconstruct, kPutBack, kLocate };

/// Adds the task that plans `request` (its result in results->motion) to a work item's graph.
template <class Results>
void add_motion_task(tasks::TaskGraph& g, const char* name, std::shared_ptr<Results> results,
                     tasks::GraspMotionService& gm, const tasks::MotionRequest& request,
                     hal::Duration budget) {
  g.add(
      name,
      [results, &gm, request](tasks::TaskContext& ctx) {
        results->motion = gm.plan_motion(request, ctx.token());
        return tasks::TaskResult::ok();
      },
      {}, budget);
}

/// The same for a grasp (results->grasp).
template <class Results>
void add_grasp_task(tasks::TaskGraph& g, std::shared_ptr<Results> results,
                    tasks::GraspMotionService& gm, const tasks::GraspRequest& request,
                    hal::Duration budget) {
  g.add(
      "plan_grasp",
      [results, &gm, request](tasks::TaskContext& ctx) {
        results->grasp = gm.plan_grasp(request, ctx.token());
        return tasks::TaskResult::ok();
      },
      {}, budget);
}

}  // namespace

void report_internal_error(std::string_view) {
  g_internal_error = true;
}

std::string json_string(std::string_view s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

void EventLog::write(hal::Time now, std::string_view type, const std::string& fields) {
  std::string line = "{\"t\":" + num(secs(now)) + ",\"type\":" + json_string(type);
  if (!fields.empty()) line += "," + fields;
  line += "}";
  if (out_) *out_ << line << '\n' << std::flush;
  if (keep_lines) kept.push_back(line);
  ++lines_;
}

RuntimeConfig RuntimeConfig::from_dbc(const hal::Dbc& dbc) {
  RuntimeConfig c;
  c.deadman = std::chrono::milliseconds(dbc.integer_attribute("DrystoneDeadmanTimeMs"));
  const hal::MessageDef& cmd = dbc.message(hal::heap_dbc::kArmCommand[0]);
  if (cmd.cycle_time_ms <= 0)
    throw hal::DbcError(dbc.source_name(), cmd.source_line, "ARM_CMD_1 has no GenMsgCycleTime");
  c.cycle = std::chrono::milliseconds(cmd.cycle_time_ms);
  return c;
}

// ---- jobs: the runtime side of one StartWork --------------------------------------------------

struct Runtime::Job {
  std::uint64_t work_id{0};
  fsm::WorkKind kind{fsm::WorkKind::kSurvey};
  std::string stone;
  std::size_t index{0};
  Phase phase{Phase::kPlanning};
  bool retreating{false};  ///< Place: released, now moving the jaws off the stone
  bool replanning{false};  ///< Place: its graph re-plans the held stone's placement first
  /// Survey after a contact: the jaws open to this (m) before its motion is streamed.
  std::optional<double> open_first_m;
  DigitizeStage stage{DigitizeStage::kChoose};
  std::uint64_t run{0};
  hal::Time phase_start{0};
  struct Results {
    tasks::SurveyResult survey;
    tasks::DigitizeTarget digitize;
    tasks::ServiceStatus status{tasks::ServiceStatus::kFailed};
    tasks::PlacementResult placement;
    tasks::GraspPlan grasp;
    tasks::MotionPlan motion;
  };
  // Shared with the tasks: a cancelled run may still be writing after the job is gone.
  std::shared_ptr<Results> r = std::make_shared<Results>();

  /// The work whose phases this job runs now: a Digitize job runs those of Grasp, Lift and
  /// Place while it picks the stone up, takes it to the scan station and sets it back down.
  fsm::WorkKind acts_as() const {
    if (kind == fsm::WorkKind::kSetAside) return fsm::WorkKind::kPlace;  // a place elsewhere
    if (kind != fsm::WorkKind::kDigitize) return kind;
    switch (stage) {
      case DigitizeStage::kGrasp:
        return fsm::WorkKind::kGrasp;
      case DigitizeStage::kLift:
      case DigitizeStage::kSpin:
        return fsm::WorkKind::kLift;
      case DigitizeStage::kPutBack:
        return fsm::WorkKind::kPlace;
      default:
        return fsm::WorkKind::kDigitize;
    }
  }
};

Runtime::Runtime(MachineLink& link, tasks::Executor& executor, tasks::WorldService& world,
                 tasks::GraspMotionService& grasp_motion, EventLog& log, RuntimeConfig config)
    : link_(link),
      executor_(executor),
      world_(world),
      grasp_motion_(grasp_motion),
      log_(log),
      config_(config),
      fsm_(config.mode) {}

Runtime::~Runtime() {
  if (job_ && job_->run != 0) executor_.cancel(job_->run, "runtime destroyed");
}

bool Runtime::start(hal::Time now) {
  now_ = now;
  const bool ok = link_.start(now);
  log_.write(now, "runtime",
             "\"event\":\"start\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"mode\":" +
                 json_string(config_.mode == fsm::Mode::kSupervised ? "supervised" : "autonomous") +
                 ",\"cycle_ms\":" + num(secs(config_.cycle) * 1e3) +
                 ",\"deadman_ms\":" + num(secs(config_.deadman) * 1e3) +
                 (ok ? "" : ",\"why\":" + json_string(link_.why())));
  return ok;
}

void Runtime::post_command(std::string line) {
  std::lock_guard lock(input_mutex_);
  input_.push_back(std::move(line));
}

void Runtime::console(const std::string& line) {
  if (on_console) on_console(line);
}

std::string Runtime::status_line() const {
  std::string s = "[" + num(secs(now_)) + " s] state " + std::string(to_string(fsm_.state()));
  if (fsm_.selected() && *fsm_.selected() < fsm_.solutions().size())
    s += ", stone " + fsm_.solutions()[*fsm_.selected()].stone_id;
  s += ", placed " + std::to_string(fsm_.stones_placed());
  if (job_) {
    static constexpr const char* kPhase[] = {"planning", "opening",    "moving",
                                             "closing",  "localizing", "releasing"};
    static constexpr const char* kStage[] = {"choosing",  "pick-up",        "to the scan station",
                                             "spin scan", "reconstruction", "put-back",
                                             "locating"};
    s += ", " + std::string(to_string(job_->kind));
    if (job_->kind == fsm::WorkKind::kDigitize && !job_->stone.empty())
      s += " " + job_->stone + " (" + kStage[static_cast<int>(job_->stage)] + ")";
    s += ": " + std::string(kPhase[static_cast<int>(job_->phase)]);
  }
  if (fsm_.pending()) s += ", waiting for step";
  if (!fsm_.open_alerts().empty())
    s += ", " + std::to_string(fsm_.open_alerts().size()) + " alert(s)";
  if (fsm_.state() == fsm::State::kDone) s += " (" + fsm_.done_reason() + ")";
  if (fsm_.state() == fsm::State::kSafeStop || fsm_.state() == fsm::State::kEStop)
    s += " (" + fsm_.stop_reason() + ")";
  return s;
}

void Runtime::cycle(hal::Time now) {
  now_ = now;
  ++stats_.cycles;
  link_.update(now);
  joints_ = link_.arm().joint_state();
  grapple_ = link_.grapple().grapple_state();
  detect_faults(now);
  fsm_.update(now, fsm::Inputs{flags_, grapple_.valid && grapple_.holding});
  take_operator_input(now);
  poll_work(now);
  advance_job(now);
  for (;;) {
    const std::vector<fsm::Action> actions = fsm_.take_actions();
    if (actions.empty()) break;
    for (const fsm::Action& a : actions) carry_out(now, a);
  }
  log_fsm(now);
  command_arm(now);
  command_grapple(now);
  const std::string status = status_line();
  const std::string key = status.substr(status.find(']'));
  if (key != last_status_) {
    last_status_ = key;
    console(status);
  }
}

void Runtime::detect_faults(hal::Time now) {
  const LinkStatus ls = link_.status(now);
  flags_.communication_lost = ls.communication_lost;
  flags_.estop_active = ls.estop_active;
  flags_.integrity_fault = ls.integrity_fault;
  flags_.machine_fault = ls.machine_fault;
  flags_.localisation_invalid = !ls.pose_valid;
  flags_.internal_error = g_internal_error.load();
  flags_.task_over_budget = std::exchange(over_budget_seen_, false);

  // Tracking: the measured joints must follow the streamed setpoint.
  flags_.tracking_error = false;
  if (follow_ && joints_.valid && !ls.communication_lost) {
    const model::JointVector sp = follow_->trajectory.sample(secs(now - follow_->start));
    double worst = 0.0;
    for (std::size_t j = 0; j < model::kJointCount; ++j)
      worst = std::max(worst, joint_error(j, sp[j], joints_.position[j]));
    tracking_over_ = worst > config_.tracking_tolerance ? tracking_over_ + 1 : 0;
    flags_.tracking_error = tracking_over_ >= config_.tracking_cycles;
  } else {
    tracking_over_ = 0;
  }
  // Slip: carrying a stone, the grapple reports it no longer holds (only on fresh data).
  flags_.stone_slipped = false;
  if (expect_holding_ && grapple_.valid && !ls.communication_lost && !grapple_.holding) {
    flags_.stone_slipped = true;  // latched by the arbiter; the stone is gone
    expect_holding_ = false;
  }
}

void Runtime::take_operator_input(hal::Time now) {
  std::deque<std::string> lines;
  {
    std::lock_guard lock(input_mutex_);
    lines.swap(input_);
  }
  for (const std::string& line : lines) execute_command(now, line);
  while (auto ack = link_.operator_channel().take_acknowledgement()) {
    fsm::Event e;
    e.alert_id = ack->alert_id;
    std::string what;
    switch (ack->kind) {
      case hal::AckKind::kAcknowledge:
        e.kind = fsm::EventKind::kAcknowledge;
        what = "ack";
        break;
      case hal::AckKind::kOperatorReset:
        e.kind = fsm::EventKind::kReset;
        what = "reset";
        break;
      case hal::AckKind::kReject:
        log_.write(
            now, "operator",
            "\"source\":\"can\",\"command\":\"reject\",\"alert\":" + std::to_string(ack->alert_id));
        continue;
    }
    if (e.kind == fsm::EventKind::kReset) (void)link_.operator_reset(now);
    const bool ok = fsm_.handle(now, e);
    log_.write(now, "operator",
               "\"source\":\"can\",\"command\":" + json_string(what) + ",\"alert\":" +
                   std::to_string(ack->alert_id) + ",\"accepted\":" + (ok ? "true" : "false"));
  }
}

void Runtime::execute_command(hal::Time now, const std::string& line) {
  std::istringstream in(line);
  std::string word;
  in >> word;
  if (word.empty()) return;
  fsm::Event e;
  bool is_event = true;
  if (word == "start")
    e.kind = fsm::EventKind::kStart;
  else if (word == "step")
    e.kind = fsm::EventKind::kStep;
  else if (word == "pause")
    e.kind = fsm::EventKind::kPause;
  else if (word == "resume")
    e.kind = fsm::EventKind::kResume;
  else if (word == "abort")
    e.kind = fsm::EventKind::kAbort;
  else if (word == "skip")
    e.kind = fsm::EventKind::kSkip;
  else if (word == "reset")
    e.kind = fsm::EventKind::kReset;
  else if (word == "flipped")
    e.kind = fsm::EventKind::kFlipped;
  else if (word == "pick" || word == "ack") {
    long long n = -1;
    if (!(in >> n) || n < 0) {
      console("usage: " + word + " N");
      return;
    }
    e.kind = word == "pick" ? fsm::EventKind::kPick : fsm::EventKind::kAcknowledge;
    e.index = static_cast<std::size_t>(n);
    e.alert_id = static_cast<std::uint16_t>(n);
  } else {
    is_event = false;
  }
  if (!is_event) {
    std::string arg;
    in >> arg;
    if (word == "status") {
      console(status_line());
    } else if (word == "mode" && (arg == "supervised" || arg == "autonomous")) {
      fsm_.set_mode(arg == "supervised" ? fsm::Mode::kSupervised : fsm::Mode::kAutonomous);
      console("mode " + arg);
    } else if (word == "help") {
      console(
          "commands: start step pause resume abort skip pick N reset flipped ack N status "
          "mode autonomous|supervised");
    } else {
      console("unknown command '" + line + "' (help lists them)");
    }
    log_.write(now, "operator", "\"source\":\"console\",\"command\":" + json_string(line));
    return;
  }
  if (e.kind == fsm::EventKind::kReset) (void)link_.operator_reset(now);
  const bool ok = fsm_.handle(now, e);
  log_.write(now, "operator",
             "\"source\":\"console\",\"command\":" + json_string(line) +
                 ",\"accepted\":" + (ok ? "true" : "false"));
  if (!ok) {
    const auto records = fsm_.take_log();
    for (const auto& r : records)
      if (r.kind == fsm::RecordKind::kRefused) console("refused: " + r.reason);
    // put them back in the event log
    for (const auto& r : records)
      log_.write(now, to_string(r.kind),
                 "\"state\":" + json_string(to_string(r.from)) + ",\"event\":" +
                     json_string(to_string(r.event)) + ",\"reason\":" + json_string(r.reason));
  }
}

std::uint64_t Runtime::submit(tasks::TaskGraph graph) {
  return executor_.submit(std::move(graph));
}

void Runtime::start_job(hal::Time now, const fsm::Action& a) {
  if (job_) cancel_job(job_->work_id, "superseded");
  job_ = std::make_unique<Job>();
  Job& j = *job_;
  j.work_id = a.work_id;
  j.kind = a.work;
  j.stone = a.stone_id;
  j.index = a.index;
  j.phase = Phase::kPlanning;
  j.phase_start = now;
  auto r = j.r;
  tasks::WorldService& world = world_;
  tasks::GraspMotionService& gm = grasp_motion_;
  const std::string stone = a.stone_id;
  const model::JointVector start = joints_.position;
  const std::size_t top_k = config_.top_k;
  tasks::TaskGraph g(std::string(to_string(a.work)));
  bool resumed = false;  // the job's first graph is already submitted
  switch (a.work) {
    case fsm::WorkKind::kSurvey: {
      // First a sweep of the LiDARs across the site (streamed, recorded), then the detection
      // (start_localizing_after_sweep, once the sweep has arrived).
      tasks::MotionRequest req;
      req.goal = tasks::MotionGoal::kSurveySweep;
      req.start = start;
      req.start_opening_m = measured_opening();
      // After a safe stop with the open jaws on a stone (a pick-up descent that met it high):
      // first back up the way the descent came, with the jaws opened wider first. Their tips
      // may stand wedged on the stone's shoulders: backed out as they stood, a 40-stone run's
      // survey lifted on the stone, was stopped at 4-25 kN within 0.1-6.5 s 38 times in a row
      // and the run ended there. The sweep is planned with the jaws as wide as they will be.
      if (way_back_) {
        req.back_out = way_back_->path;
        const double wide = config_.contact_back_out_opening_m;
        const bool empty = !expect_holding_ && !(grapple_.valid && grapple_.holding);
        if (wide > 0.0 && empty && req.start_opening_m.value_or(0.0) < wide - 0.02) {
          j.open_first_m = wide;
          req.start_opening_m = wide;
          grapple_command_ = {hal::GrappleMode::kOpen, wide, 0.0};
          log_.write(now, "work",
                     "\"event\":\"back_out_open\",\"work_id\":" + std::to_string(a.work_id) +
                         ",\"from_m\":" + num(measured_opening().value_or(-1.0)) +
                         ",\"to_m\":" + num(wide));
          console("survey: opening the jaws to " + fixed(wide, 2) +
                  " m before backing off the stone they stand on");
        }
      }
      add_motion_task(g, "plan_survey_sweep", r, gm, req, config_.plan_budget);
      break;
    }
    case fsm::WorkKind::kDigitize:
      if (digitize_held_ && grapple_.valid && grapple_.holding) {
        // Back from a safe stop with the stone still in the jaws: carry on where it stopped.
        j.stone = digitize_held_->stone;
        expect_holding_ = true;
        grapple_command_ = hal::GrappleCommand{};  // hold the grip
        const bool put_back = digitize_held_->reconstructed;
        log_.write(now, "work",
                   "\"event\":\"digitize_resume\",\"work_id\":" + std::to_string(a.work_id) +
                       ",\"stone\":" + json_string(j.stone) +
                       ",\"next\":" + json_string(put_back ? "put_back" : "spin_scan"));
        console("digitize " + j.stone + ": carrying on with the stone in the jaws (" +
                (put_back ? "put it back" : "to the scan station, spin scan") + ")");
        j.stage = put_back ? DigitizeStage::kPutBack : DigitizeStage::kLift;
        plan_job_motion(now, put_back ? tasks::MotionGoal::kPlace : tasks::MotionGoal::kLift,
                        put_back ? "digitize_put_back" : "digitize_lift");
        resumed = true;
        break;
      }
      digitize_held_.reset();  // not in the jaws (any more): nothing to carry on with
      g.add("digitize_next", [r, &world](tasks::TaskContext& ctx) {
        r->digitize = world.digitize_next(ctx.token());
        return tasks::TaskResult::ok();
      });
      break;
    case fsm::WorkKind::kPlan:
      g.add(
          "plan_placement",
          [r, &world, top_k, avoid = failed_targets_](tasks::TaskContext& ctx) {
            r->placement = world.plan_placement(top_k, avoid, ctx.token());
            return tasks::TaskResult::ok();
          },
          {}, config_.plan_budget);
      // The planner's order is kept, not re-sorted by score: its first solution is the one that
      // passed the acceptance checks (robust to the set-down's error), and a fragile one can
      // score better. Sorted by score, the 6-stone run placed a fragile stone_000 before the
      // robust stone_003 the planner chose, and it rolled 0.35 m off after its release.
      g.add("rank",
            [r, top_k](tasks::TaskContext&) {
              auto& ranked = r->placement.ranked;
              if (ranked.size() > top_k) ranked.resize(top_k);
              return tasks::TaskResult::ok();
            },
            {"plan_placement"});
      break;
    case fsm::WorkKind::kGrasp: {
      grasp_open_m_.reset();
      release_open_m_.reset();
      grasp_closed_short_.reset();
      tasks::GraspRequest req;
      req.stone_id = stone;
      req.start = start;
      req.start_opening_m = measured_opening();
      if (a.index < placement_.size()) req.site_T_stone_goal = placement_[a.index].site_T_stone;
      add_grasp_task(g, r, gm, req, config_.plan_budget);
      break;
    }
    case fsm::WorkKind::kLift:
    case fsm::WorkKind::kPlace: {
      tasks::MotionRequest req;
      req.goal =
          a.work == fsm::WorkKind::kLift ? tasks::MotionGoal::kLift : tasks::MotionGoal::kPlace;
      req.stone_id = stone;
      req.start = start;
      if (a.index < placement_.size()) req.site_T_stone_goal = placement_[a.index].site_T_stone;
      // Back from a contact stop with this stone held: out along the way the arm came first.
      if (way_back_ && way_back_->stone == stone) req.back_out = way_back_->path;
      if (a.work == fsm::WorkKind::kLift && grasp_closed_short_ &&
          grasp_closed_short_->stone == stone)
        req.grasp_closed_at = grasp_closed_short_->joints;
      if (a.work == fsm::WorkKind::kPlace && replan_held_ == stone) {
        // The held stone's last place met an obstacle at its target: plan it a new placement
        // (not within the planner's avoid radius of the targets that failed), then the motion
        // there.
        j.replanning = true;
        replan_held_.reset();
        const std::vector<model::Vector3> avoid = failed_targets_[stone];
        log_.write(now, "work",
                   "\"event\":\"replan_held\",\"stone\":" + json_string(stone) +
                       ",\"avoid\":" + std::to_string(avoid.size()));
        console("place " + stone + ": planning a new placement for the held stone (" +
                std::to_string(avoid.size()) + " failed target(s) avoided)");
        g.add(
            "replan_placement",
            [r, &world, stone, avoid, top_k](tasks::TaskContext& ctx) {
              r->placement = world.plan_placement_for(stone, avoid, top_k, ctx.token());
              return tasks::TaskResult::ok();
            },
            {}, config_.plan_budget);
        g.add(
            "plan_motion",
            [r, &gm, req](tasks::TaskContext& ctx) mutable {
              if (r->placement.status != tasks::ServiceStatus::kOk || r->placement.ranked.empty())
                return tasks::TaskResult::ok();  // reported from r->placement
              req.site_T_stone_goal = r->placement.ranked.front().site_T_stone;
              r->motion = gm.plan_motion(req, ctx.token());
              return tasks::TaskResult::ok();
            },
            {"replan_placement"}, config_.plan_budget);
        break;
      }
      add_motion_task(g, "plan_motion", r, gm, req, config_.plan_budget);
      break;
    }
    case fsm::WorkKind::kSetAside: {
      // Set back down where it was picked up (the motion service keeps that pose from the
      // grasp), with the guards of a place: that spot was free, unlike the wall that had no room.
      replan_held_.reset();
      tasks::MotionRequest req;
      req.goal = tasks::MotionGoal::kSetAside;
      req.stone_id = stone;
      req.start = start;
      if (way_back_ && way_back_->stone == stone) req.back_out = way_back_->path;
      console("set-aside " + stone + ": back to where it was picked up, then left out");
      add_motion_task(g, "plan_set_aside", r, gm, req, config_.plan_budget);
      break;
    }
    case fsm::WorkKind::kRelocalize:
      g.add("rescan_and_refine", [r, &world, stone](tasks::TaskContext& ctx) {
        r->status = world.relocalize(stone, ctx.token());
        return tasks::TaskResult::ok();
      });
      break;
    case fsm::WorkKind::kRelocalizeFlipped: {
      // First a sweep of the LiDARs across where the stone lay (streamed, recorded), then the
      // multi-start ICP (start_localizing_after_sweep, once the sweep has arrived).
      tasks::MotionRequest req;
      req.goal = tasks::MotionGoal::kScanSweep;
      req.stone_id = stone;
      req.start = start;
      req.start_opening_m = measured_opening();
      add_motion_task(g, "plan_scan_sweep", r, gm, req, config_.plan_budget);
      break;
    }
  }
  if (!resumed) j.run = submit(std::move(g));
  log_.write(now, "work",
             "\"event\":\"start\",\"work\":" + json_string(to_string(a.work)) +
                 ",\"work_id\":" + std::to_string(a.work_id) + ",\"stone\":" + json_string(stone));
}

void Runtime::cancel_job(std::uint64_t work_id, const std::string& why) {
  if (!job_ || job_->work_id != work_id) return;
  if (job_->run != 0) executor_.cancel(job_->run, why);
  log_.write(now_, "work",
             "\"event\":\"cancel\",\"work\":" + json_string(to_string(job_->kind)) +
                 ",\"work_id\":" + std::to_string(work_id) + ",\"why\":" + json_string(why));
  job_.reset();
  follow_.reset();
  stopping_ = true;
  grapple_command_ = hal::GrappleCommand{};  // hold: keep the grip
}

void Runtime::complete_job(hal::Time now, fsm::Event e) {
  e.work_id = job_->work_id;
  log_.write(now, "work",
             "\"event\":\"done\",\"work\":" + json_string(to_string(job_->kind)) + ",\"work_id\":" +
                 std::to_string(job_->work_id) + ",\"result\":" + json_string(to_string(e.kind)) +
                 (e.detail.empty() ? "" : ",\"detail\":" + json_string(e.detail)));
  if (e.kind == fsm::EventKind::kPlaceDone) {
    log_.write(now, "placement",
               "\"stone\":" + json_string(job_->stone) +
                   ",\"rank\":" + std::to_string(job_->index) +
                   ",\"placed\":" + std::to_string(fsm_.stones_placed() + 1));
  }
  job_.reset();
  fsm_.handle(now, e);
}

void Runtime::poll_work(hal::Time now) {
  while (auto rep = executor_.poll_completion()) {
    if (!rep->over_budget.empty()) {
      over_budget_seen_ = true;
      std::string names;
      for (const auto& n : rep->over_budget) names += (names.empty() ? "" : ",") + n;
      log_.write(now, "work",
                 "\"event\":\"over_budget\",\"graph\":" + json_string(rep->name) +
                     ",\"tasks\":" + json_string(names));
    }
    if (!job_ || rep->id != job_->run) continue;  // a cancelled or superseded run
    job_->run = 0;
    fsm::Event e;
    if (rep->status != tasks::GraphStatus::kSucceeded) {
      e.kind = fsm::EventKind::kWorkFailed;
      e.detail = rep->message;
      complete_job(now, std::move(e));
      continue;
    }
    const Job::Results& r = *job_->r;
    const auto failed = [&](tasks::ServiceStatus s, const std::string& detail) {
      fsm::Event f;
      f.kind = fsm::EventKind::kWorkFailed;
      f.detail = std::string(to_string(job_->kind)) + ": " + std::string(to_string(s)) +
                 (detail.empty() ? "" : " (" + detail + ")");
      complete_job(now, std::move(f));
    };
    const auto start_follow = [&](const tasks::Trajectory& t) {
      follow_.emplace();
      follow_->trajectory = t;
      follow_->start = now;
      begin_at_current_setpoint();
      stopping_ = false;
      job_->phase = Phase::kFollowing;
      job_->phase_start = now;
    };
    // Survey and RelocalizeFlipped: their sweep is planned; stream it, or without one (none
    // wanted, or none collision-free) localise from where the machine stands.
    const auto follow_sweep_or_localize = [&](std::string_view no_sweep_event) {
      if (r.motion.status == tasks::ServiceStatus::kOk && r.motion.trajectory.points.size() >= 2) {
        if (job_->open_first_m) {  // the jaws open first (Phase::kOpening starts the motion)
          job_->phase = Phase::kOpening;
          job_->phase_start = now;
          return;
        }
        start_follow(r.motion.trajectory);
        return;
      }
      log_.write(now, "work",
                 "\"event\":" + json_string(no_sweep_event) +
                     ",\"work_id\":" + std::to_string(job_->work_id) +
                     ",\"status\":" + json_string(to_string(r.motion.status)) +
                     ",\"detail\":" + json_string(r.motion.detail));
      start_localizing_after_sweep(now);
    };
    switch (job_->acts_as()) {
      case fsm::WorkKind::kSurvey:
        if (job_->phase != Phase::kLocalizing) {
          follow_sweep_or_localize("no_survey_sweep");
        } else if (r.survey.status != tasks::ServiceStatus::kOk) {
          failed(r.survey.status, r.survey.detail);
        } else {
          e.kind = fsm::EventKind::kSurveyDone;
          e.index = r.survey.stones.size();
          e.detail = r.survey.detail;
          complete_job(now, std::move(e));
        }
        break;
      case fsm::WorkKind::kDigitize:
        if (job_->stage == DigitizeStage::kChoose) {
          if (r.digitize.status != tasks::ServiceStatus::kOk) {
            failed(r.digitize.status, r.digitize.detail);
            break;
          }
          if (r.digitize.scan_needed && !r.digitize.stone_id.empty()) {
            // Pick it up on what the survey saw of it, to be set back down where it lies.
            job_->stone = r.digitize.stone_id;
            job_->stage = DigitizeStage::kGrasp;
            digitize_held_ = DigitizeHeld{job_->stone, false};
            log_.write(now, "work",
                       "\"event\":\"digitize\",\"stone\":" + json_string(job_->stone) +
                           ",\"remaining\":" + std::to_string(r.digitize.remaining));
            console("digitize " + job_->stone + ": pick up, spin scan, put back (" +
                    std::to_string(r.digitize.remaining) + " more to go)");
            grasp_open_m_.reset();
            release_open_m_.reset();
            grasp_closed_short_.reset();
            tasks::GraspRequest req;
            req.stone_id = job_->stone;
            req.start = joints_.position;
            req.start_opening_m = measured_opening();
            req.put_back = true;
            tasks::TaskGraph g("digitize_grasp");
            add_grasp_task(g, job_->r, grasp_motion_, req, config_.plan_budget);
            job_->run = submit(std::move(g));
            break;
          }
          e.kind = fsm::EventKind::kDigitizeDone;
          e.index = r.digitize.remaining;
          e.detail = r.digitize.detail;
          complete_job(now, std::move(e));
        } else if (job_->stage == DigitizeStage::kReconstruct) {
          // No closed mesh (kNotFound): the stone is put back all the same, and left out.
          if (r.status != tasks::ServiceStatus::kOk &&
              r.status != tasks::ServiceStatus::kNotFound) {
            failed(r.status, "reconstruction of " + job_->stone);
            break;
          }
          if (digitize_held_) digitize_held_->reconstructed = true;
          job_->stage = DigitizeStage::kPutBack;
          plan_job_motion(now, tasks::MotionGoal::kPlace, "digitize_put_back");
        } else if (job_->stage == DigitizeStage::kLocate && job_->phase == Phase::kPlanning) {
          // The sweep towards where it was set down: streamed (recorded), or none (an empty or
          // failed plan): found from where the machine stands.
          if (r.motion.status == tasks::ServiceStatus::kOk &&
              r.motion.trajectory.points.size() >= 2) {
            start_follow(r.motion.trajectory);
          } else {
            log_.write(now, "work",
                       "\"event\":\"no_scan_sweep\",\"work_id\":" + std::to_string(job_->work_id) +
                           ",\"status\":" + json_string(to_string(r.motion.status)) +
                           ",\"detail\":" + json_string(r.motion.detail));
            digitize_localize(now, false);
          }
        } else if (job_->stage == DigitizeStage::kLocate) {
          if (r.status != tasks::ServiceStatus::kOk &&
              r.status != tasks::ServiceStatus::kNotFound) {
            failed(r.status, "locating " + job_->stone);
            break;
          }
          // Not found where it was set down: left out of the build (the service says so).
          e.kind = fsm::EventKind::kDigitizeDone;
          e.index = r.digitize.remaining;
          e.detail = job_->stone + (r.status == tasks::ServiceStatus::kOk
                                        ? " digitized"
                                        : " digitized, not found again: left out");
          complete_job(now, std::move(e));
        }
        break;
      case fsm::WorkKind::kPlan:
        if (r.placement.status == tasks::ServiceStatus::kNoSolution) {
          e.kind = fsm::EventKind::kNoSolution;
          e.detail = r.placement.detail;
        } else if (r.placement.status == tasks::ServiceStatus::kEmpty) {
          e.kind = fsm::EventKind::kInventoryEmpty;
        } else if (r.placement.status == tasks::ServiceStatus::kOk && !r.placement.ranked.empty()) {
          e.kind = fsm::EventKind::kPlanReady;
          placement_ = r.placement.ranked;
          for (const auto& c : placement_) e.solutions.push_back({c.stone_id, c.score, c.summary});
        } else {
          failed(r.placement.status, r.placement.detail);
          break;
        }
        complete_job(now, std::move(e));
        break;
      case fsm::WorkKind::kGrasp:
        if (r.grasp.status == tasks::ServiceStatus::kNeedsFlip &&
            job_->kind == fsm::WorkKind::kDigitize) {
          failed(r.grasp.status, "no grasp to pick " + job_->stone + " up as it lies");
        } else if (r.grasp.status == tasks::ServiceStatus::kNeedsFlip) {
          e.kind = fsm::EventKind::kFlipRequired;
          e.detail = r.grasp.detail;
          complete_job(now, std::move(e));
        } else if (r.grasp.goal_blocked && job_->kind == fsm::WorkKind::kGrasp &&
                   job_->index < placement_.size()) {
          // No grasp of the stone works at its placement: plan the build again without that
          // placement for it (Select), rather than stop and have it left out.
          const std::string stone = job_->stone;
          auto& failed_here = failed_targets_[stone];
          failed_here.push_back(placement_[job_->index].site_T_stone.translation());
          log_.write(now, "work",
                     "\"event\":\"grasp_blocked_at_placement\",\"stone\":" + json_string(stone) +
                         ",\"failed_targets\":" + std::to_string(failed_here.size()));
          if (failed_here.size() >= config_.blocked_placements_max) {
            world_.exclude_stone(stone);
            console("grasp " + stone + ": no grasp works at " + std::to_string(failed_here.size()) +
                    " of its placements; left out");
          } else {
            console("grasp " + stone + ": no grasp works at its placement (" + r.grasp.detail +
                    "); planning again without it");
          }
          e.kind = fsm::EventKind::kNoSolution;
          e.detail = "no grasp of " + stone + " at its placement";
          complete_job(now, std::move(e));
        } else if (r.grasp.status != tasks::ServiceStatus::kOk || r.grasp.approach.points.empty()) {
          failed(r.grasp.status, r.grasp.detail);
        } else {
          grapple_command_ = {hal::GrappleMode::kOpen, r.grasp.open_m, 0.0};
          grasp_open_m_ = r.grasp.open_m;
          if (r.grasp.release_open_m > 0.0) release_open_m_ = r.grasp.release_open_m;
          job_->phase = Phase::kOpening;
          job_->phase_start = now;
        }
        break;
      case fsm::WorkKind::kLift:
      case fsm::WorkKind::kPlace:
      case fsm::WorkKind::kSetAside:  // acts as kPlace: here for the switch's completeness
        if (job_->phase == Phase::kLocalizing) {
          if (r.status != tasks::ServiceStatus::kOk) {
            failed(r.status, "in-grapple localisation");
            break;
          }
          e.kind = fsm::EventKind::kLiftDone;
          complete_job(now, std::move(e));
        } else if (job_->kind == fsm::WorkKind::kDigitize && job_->stage == DigitizeStage::kSpin &&
                   r.motion.status == tasks::ServiceStatus::kUnreachable) {
          // No collision-free spin here: nothing to reconstruct from (reconstruct_held says so);
          // the stone is put back and left out, the build goes on without it.
          log_.write(now, "work",
                     "\"event\":\"no_spin_scan\",\"stone\":" + json_string(job_->stone) +
                         ",\"detail\":" + json_string(r.motion.detail));
          console("digitize " + job_->stone + ": no spin scan (" + r.motion.detail + ")");
          job_->stage = DigitizeStage::kReconstruct;
          digitize_localize(now, true);
        } else if (job_->replanning && (r.placement.status == tasks::ServiceStatus::kNoSolution ||
                                        r.placement.status == tasks::ServiceStatus::kEmpty)) {
          // Nowhere else for it on the wall: SetAside puts it back where it was picked up. A
          // safe stop here looped (the reset retried the same place: 8 targets, 375 s and 25
          // alerts for one stone in a 40-stone run).
          e.kind = fsm::EventKind::kNoSolution;
          e.detail = "no other placement for the held " + job_->stone +
                     (r.placement.detail.empty() ? "" : ": " + r.placement.detail);
          complete_job(now, std::move(e));
        } else if (job_->replanning && (r.placement.status != tasks::ServiceStatus::kOk ||
                                        r.placement.ranked.empty())) {
          failed(r.placement.status, "re-planning the held " + job_->stone +
                                         (r.placement.detail.empty() ? "" : ": ") +
                                         r.placement.detail);
        } else if (r.motion.status != tasks::ServiceStatus::kOk ||
                   r.motion.trajectory.points.empty()) {
          // No motion there is not a reason to plan elsewhere: in the 12-stone run the carry
          // from where the arm had stopped was blocked (the held stone against a wall stone)
          // for seven re-planned targets in a row, while the first target's motion was found on
          // a later try. A set-down blocked at the placement itself is: retried, a 12-stone
          // run's stone was stopped four times on it, then set down 6 cm high on a neighbour
          // and fell off the wall.
          if (r.motion.goal_blocked && job_->acts_as() == fsm::WorkKind::kPlace)
            remember_failed_target();
          failed(r.motion.status, r.motion.detail);
        } else {
          if (job_->replanning) {
            // From here on the held stone's placement is the new one (the retreat, the
            // rescan and the report refer to it).
            job_->replanning = false;
            const tasks::CandidatePlacement& chosen = r.placement.ranked.front();
            if (job_->index < placement_.size()) placement_[job_->index] = chosen;
            ++stats_.placements_replanned;
            const model::Vector3 p = chosen.site_T_stone.translation();
            log_.write(now, "work",
                       "\"event\":\"replanned\",\"stone\":" + json_string(job_->stone) +
                           ",\"score\":" + num(chosen.score) + ",\"target_m\":[" + num(p.x()) +
                           "," + num(p.y()) + "," + num(p.z()) + "]");
            console("place " + job_->stone + ": new placement at (" + fixed(p.x(), 2) + ", " +
                    fixed(p.y(), 2) + ", " + fixed(p.z(), 2) + ") m, score " +
                    fixed(chosen.score, 3));
          }
          start_follow(r.motion.trajectory);
        }
        break;
      case fsm::WorkKind::kRelocalize:
        if (r.status != tasks::ServiceStatus::kOk) {
          failed(r.status, "");
          break;
        }
        e.kind = fsm::EventKind::kRelocalizeDone;
        complete_job(now, std::move(e));
        break;
      case fsm::WorkKind::kRelocalizeFlipped:
        if (job_->phase != Phase::kLocalizing) {
          follow_sweep_or_localize("no_scan_sweep");
        } else if (r.status != tasks::ServiceStatus::kOk) {
          failed(r.status, "turned stone not found");
        } else {
          e.kind = fsm::EventKind::kStoneFound;
          complete_job(now, std::move(e));
        }
        break;
    }
  }
}

void Runtime::advance_job(hal::Time now) {
  if (!job_ || !fsm_.in(fsm::State::kOperational)) return;
  Job& j = *job_;
  const hal::Duration in_phase = now - j.phase_start;
  const auto fail = [&](const std::string& why) {
    fsm::Event e;
    e.kind = fsm::EventKind::kWorkFailed;
    e.detail = std::string(to_string(j.kind)) + ": " + why;
    follow_.reset();
    stopping_ = true;
    complete_job(now, std::move(e));
  };
  switch (j.phase) {
    case Phase::kPlanning:
    case Phase::kLocalizing:
      return;
    case Phase::kOpening:
      // A grasp's approach, or a survey's back-out after a contact (Job::open_first_m).
      if (grapple_.valid && grapple_.opening >= j.open_first_m.value_or(j.r->grasp.open_m) - 0.02) {
        follow_.emplace();
        follow_->trajectory = j.open_first_m ? j.r->motion.trajectory : j.r->grasp.approach;
        follow_->start = now;
        begin_at_current_setpoint();
        stopping_ = false;
        j.phase = Phase::kFollowing;
        j.phase_start = now;
      } else if (in_phase > config_.grapple_timeout) {
        fail("grapple did not open");
      }
      return;
    case Phase::kFollowing: {
      const tasks::Trajectory& t = follow_->trajectory;
      const double ts = secs(now - follow_->start);
      if (j.acts_as() == fsm::WorkKind::kPlace && !j.retreating && carry_contact(now)) {
        // The held stone (or the grapple) met something on the way: stop at once, keep the
        // grip. Streamed on, the motion would push a wall stone aside (the simulated 12-stone
        // run's carry after a reset pushed one 7.6 cm).
        const Eigen::Vector3d change = guard_load(now) - *follow_->carry_tare_N;
        log_.write(now, "runtime",
                   "\"event\":\"carry_contact\",\"stone\":" + json_string(j.stone) +
                       ",\"force_change_N\":" + num(change.norm()) + ",\"free_load_N\":" +
                       num(follow_->carry_tare_N->norm()) + ",\"t_s\":" + num(ts));
        ++stats_.obstacle_contacts;
        remember_failed_target();
        remember_way_back(now);
        fail("carry met an obstacle " + fixed(ts, 1) +
             " s into the motion (wrist force changed by " + fixed(change.norm(), 0) + " N)");
        return;
      }
      if (free_contact(now)) {
        // The empty grapple met something where its motion expects nothing (a stone the model
        // has elsewhere, an unseen obstacle): stop before the jaws shove it along.
        const double change =
            load_change(guard_load(now), *follow_->free_tare_N, Eigen::Vector3d::Zero());
        log_.write(now, "runtime",
                   "\"event\":\"transit_contact\",\"stone\":" + json_string(j.stone) +
                       ",\"force_change_N\":" + num(change) + ",\"t_s\":" + num(ts));
        ++stats_.transit_contacts;
        fail("the empty grapple met an obstacle " + fixed(ts, 1) +
             " s into the motion (wrist force changed by " + fixed(change, 0) + " N)");
        return;
      }
      if (j.acts_as() == fsm::WorkKind::kPlace && !j.retreating && set_down_contact(now)) {
        // Descend until contact: the stone has met its support. Stop the arm where it is and
        // let go there, rather than force the held stone on to the planned pose (a kinematically
        // held stone pushed a wall stone 4.4 cm aside that way in the simulated 12-stone run).
        bool measured = false;
        const double remaining_m = guarded_remaining_m(ts, measured);
        const double change_N = (guard_load(now) - *follow_->guarded_tare_N).norm();
        log_.write(now, "runtime",
                   "\"event\":\"set_down_contact\",\"stone\":" + json_string(j.stone) +
                       ",\"force_change_N\":" + num(change_N) +
                       ",\"free_load_N\":" + num(follow_->guarded_tare_N->norm()) +
                       ",\"above_release_m\":" + num(remaining_m) +
                       ",\"height_from\":" + json_string(measured ? "joints" : "time"));
        if (remaining_m > config_.set_down_contact_early_m) {
          ++stats_.obstacle_contacts;
          remember_failed_target();
          remember_way_back(now);
          fail("set-down met an obstacle " + fixed(remaining_m, 3) +
               " m above the release pose (wrist force changed by " + fixed(change_N, 0) + " N)");
          return;
        }
        ++stats_.set_down_contacts;
        console("set-down of " + j.stone + ": contact " + fixed(std::abs(remaining_m), 3) +
                (remaining_m >= 0.0 ? " m above" : " m below") +
                " the release pose (wrist force changed by " + fixed(change_N, 0) +
                " N); releasing there");
        follow_.reset();
        stopping_ = true;  // ramp to a stop and hold: no further push on the support
      } else if (j.acts_as() == fsm::WorkKind::kGrasp && grasp_descent_contact(now)) {
        // The open jaws met the stone (or the ground) on their way down around it: the stone is
        // not quite where its model has it (a survey hull is one side seen, extruded to the
        // ground). Streamed on, they shove it along; stopped near the grasp pose, they close
        // there and the Lift measures the grasp they got.
        bool measured = false;
        const double remaining_m = guarded_remaining_m(ts, measured);
        const double change_N =
            load_change(guard_load(now), *follow_->guarded_tare_N, Eigen::Vector3d::Zero());
        log_.write(now, "runtime",
                   "\"event\":\"grasp_contact\",\"stone\":" + json_string(j.stone) +
                       ",\"force_change_N\":" + num(change_N) +
                       ",\"above_grasp_m\":" + num(remaining_m) +
                       ",\"height_from\":" + json_string(measured ? "joints" : "time"));
        if (remaining_m > config_.grasp_contact_early_m) {
          ++stats_.transit_contacts;
          remember_way_back(now);  // the reset's first motion comes off it the way it came
          fail("the pick-up descent met an obstacle " + fixed(remaining_m, 3) +
               " m above the grasp pose (wrist force changed by " + fixed(change_N, 0) + " N)");
          return;
        }
        ++stats_.grasp_contacts;
        console("pick-up of " + j.stone + ": contact " + fixed(remaining_m, 3) +
                " m above the grasp pose (wrist force changed by " + fixed(change_N, 0) +
                " N); closing there");
        if (joints_.valid) grasp_closed_short_ = ClosedShort{j.stone, joints_.position};
        follow_.reset();
        stopping_ = true;  // ramp to a stop and hold: no further push on the stone
      } else {
        if (ts < t.duration_s()) return;
        const model::JointVector& goal = t.points.back().position;
        bool arrived = joints_.valid;
        for (std::size_t k = 0; k < model::kJointCount && arrived; ++k)
          arrived = joint_error(k, goal[k], joints_.position[k]) <= config_.arrival_tolerance;
        if (!arrived) {
          if (ts - t.duration_s() > secs(config_.arrival_timeout)) fail("did not arrive");
          return;
        }
      }
      // Arrived: hold the final setpoint (position mode) while the grapple works.
      j.phase_start = now;
      way_back_.reset();  // the arm stands where a planned motion put it, not at a contact
      const fsm::WorkKind as = j.acts_as();
      if (as == fsm::WorkKind::kGrasp) {
        j.phase = Phase::kClosing;
        grapple_command_ = {hal::GrappleMode::kClose, 0.0, j.r->grasp.close_pressure_pa};
      } else if (as == fsm::WorkKind::kPlace && j.retreating &&
                 j.kind == fsm::WorkKind::kDigitize) {
        follow_.reset();
        stopping_ = true;
        j.retreating = false;
        j.stage = DigitizeStage::kLocate;  // sweep the LiDARs across it, then find it
        plan_job_motion(now, tasks::MotionGoal::kScanSweep, "digitize_scan_sweep");
      } else if (as == fsm::WorkKind::kPlace && j.retreating) {
        follow_.reset();
        stopping_ = true;
        fsm::Event e;
        e.kind = fsm::EventKind::kPlaceDone;
        if (j.kind == fsm::WorkKind::kSetAside) {
          e.kind = fsm::EventKind::kSetAsideDone;
          ++stats_.stones_set_aside;
          log_.write(now, "set_aside", "\"stone\":" + json_string(j.stone));
          console("set-aside " + j.stone + ": set down where it was picked up, left out");
        }
        complete_job(now, std::move(e));
      } else if (j.kind == fsm::WorkKind::kRelocalizeFlipped || j.kind == fsm::WorkKind::kSurvey) {
        start_localizing_after_sweep(now);  // the arm holds the sweep's last setpoint meanwhile
      } else if (j.kind == fsm::WorkKind::kDigitize && j.stage == DigitizeStage::kLocate) {
        digitize_localize(now, false);  // the arm holds the sweep's last setpoint meanwhile
      } else if (j.kind == fsm::WorkKind::kDigitize && j.stage == DigitizeStage::kLift) {
        j.stage = DigitizeStage::kSpin;  // at the scan station: spin the stone there
        plan_job_motion(now, tasks::MotionGoal::kSpinScan, "digitize_spin_scan");
      } else if (j.kind == fsm::WorkKind::kDigitize && j.stage == DigitizeStage::kSpin) {
        j.stage = DigitizeStage::kReconstruct;  // the arm holds the spin's last setpoint
        digitize_localize(now, true);
      } else if (j.kind == fsm::WorkKind::kLift) {
        j.phase = Phase::kLocalizing;
        auto r = j.r;
        tasks::WorldService& world = world_;
        const std::string stone = j.stone;
        tasks::TaskGraph g("localize_in_grapple");
        g.add("in_grapple_icp", [r, &world, stone](tasks::TaskContext& ctx) {
          r->status = world.localize_in_grapple(stone, ctx.token());
          return tasks::TaskResult::ok();
        });
        j.run = submit(std::move(g));
      } else {
        j.phase = Phase::kReleasing;
        expect_holding_ = false;  // letting go on purpose
        grapple_command_ = {hal::GrappleMode::kOpen, release_target(), 0.0};
      }
      return;
    }
    case Phase::kClosing:
      if (grapple_.valid && grapple_.holding && grasp_closed_short_ &&
          grasp_closed_short_->stone == j.stone && joints_.valid)
        // Where the arm came to rest as the jaws took hold (the joints read at the contact lag
        // the setpoints; a stone placed from them sat in the ground below the lift's start).
        grasp_closed_short_->joints = joints_.position;
      if (grapple_.valid && grapple_.holding && j.kind == fsm::WorkKind::kDigitize) {
        expect_holding_ = true;
        grapple_command_ = hal::GrappleCommand{};  // hold the grip
        j.stage = DigitizeStage::kLift;
        plan_job_motion(now, tasks::MotionGoal::kLift, "digitize_lift");
      } else if (grapple_.valid && grapple_.holding) {
        expect_holding_ = true;
        grapple_command_ = hal::GrappleCommand{};  // hold the grip
        fsm::Event e;
        e.kind = fsm::EventKind::kGraspDone;
        complete_job(now, std::move(e));
      } else if (in_phase > config_.grapple_timeout) {
        fail("grapple closed on nothing");
      }
      return;
    case Phase::kReleasing: {
      // Released once the jaws are open to the release opening (checked free at the placement):
      // jaws left near the stone drag it along on the retreat. Jaws that stop short (a map
      // error) but let go and opened beyond release_opening_m count as released at the timeout.
      const bool let_go = grapple_.valid && !grapple_.holding;
      const bool open = let_go && grapple_.opening >= release_target() - 0.02;
      const bool stalled =
          let_go && in_phase > config_.grapple_timeout &&
          grapple_.opening >= std::min(config_.release_opening_m, release_target() - 0.02);
      if (stalled && !open) {
        log_.write(now, "runtime",
                   "\"event\":\"release_short\",\"opening_m\":" + num(grapple_.opening) +
                       ",\"target_m\":" + num(release_target()));
        console("jaws stopped at " + num(grapple_.opening) + " m of the release opening " +
                num(release_target()) + " m");
      }
      if (open || stalled) {
        // Released: hold the jaws open and the arm at the release pose (the last setpoint) while
        // the retreat is planned from here; PlaceDone once the jaws are off the stone.
        grapple_command_ = hal::GrappleCommand{};
        if (j.kind == fsm::WorkKind::kDigitize) digitize_held_.reset();  // set back down
        j.retreating = true;
        plan_job_motion(now, tasks::MotionGoal::kRetreat, "retreat");
      } else if (in_phase > config_.grapple_timeout) {
        fail("grapple did not release");
      }
      return;
    }
  }
}

namespace {
// One guard's contact test on a wrist force reading: the first reading is the reference; a
// change of more than `fraction` of it (and at least `min_N`) for `cycles` readings in a row,
// or of more than `hard_N` at once, is contact.
struct ContactRule {
  double fraction, min_N;
  int cycles;
  double hard_N;
};
bool contact_seen(const Eigen::Vector3d& load, std::optional<Eigen::Vector3d>& tare, int& seen,
                  const ContactRule& rule,
                  const std::optional<Eigen::Vector3d>& free_air = std::nullopt) {
  if (!tare) {
    tare = load;
    return false;
  }
  const double change = load_change(load, *tare, free_air);
  const double limit = std::max(rule.min_N, rule.fraction * tare->norm());
  seen = change > limit ? seen + 1 : 0;
  return seen >= rule.cycles || change > std::max(limit, rule.hard_N);
}
}  // namespace

double Runtime::guarded_remaining_m(double ts, bool& from_joints) const {
  // The measured joints on the planned path; without the motion service's distances, from the
  // time into the guarded part (overstated early in a trapezoidal descent).
  const tasks::Trajectory& t = follow_->trajectory;
  const std::optional<double> measured =
      joints_.valid ? t.guarded_remaining_at(joints_.position) : std::nullopt;
  from_joints = measured.has_value();
  if (measured) return *measured;
  const double from = t.guarded_from_s.value_or(0.0);
  const double progress =
      t.duration_s() > from ? std::clamp((ts - from) / (t.duration_s() - from), 0.0, 1.0) : 1.0;
  return (1.0 - progress) * t.guarded_length_m;
}

bool Runtime::grasp_descent_contact(hal::Time now) {
  Follow& f = *follow_;
  const tasks::Trajectory& t = f.trajectory;
  if (!t.guarded_from_s || secs(now - f.start) < *t.guarded_from_s) return false;
  if (expect_holding_ || !grapple_.valid || !grapple_.load_valid) {
    f.contact_cycles = 0;  // no reading: the descent runs to its planned end
    return false;
  }
  // The empty grapple's rule (absolute, from the nearer of the descent's first reading and
  // zero), as on the transit before it.
  return contact_seen(
      guard_load(now), f.guarded_tare_N, f.contact_cycles,
      {0.0, config_.free_contact_min_N, config_.free_contact_cycles, config_.free_contact_hard_N},
      Eigen::Vector3d::Zero());
}

bool Runtime::set_down_contact(hal::Time now) {
  Follow& f = *follow_;
  const tasks::Trajectory& t = f.trajectory;
  if (!t.guarded_from_s || secs(now - f.start) < *t.guarded_from_s) return false;
  if (!grapple_.valid || !grapple_.load_valid) {
    f.contact_cycles = 0;  // no reading: the descent runs to its planned end
    return false;
  }
  // The reference is taken as the guarded part begins: the stone hangs in free air there, so
  // the reading is its weight as the sensor sees it (no stone mass from the model needed).
  return contact_seen(guard_load(now), f.guarded_tare_N, f.contact_cycles,
                      {config_.set_down_contact_fraction, config_.set_down_contact_min_N,
                       config_.set_down_contact_cycles, std::numeric_limits<double>::infinity()});
}

namespace {
// Where on the followed path the measured joints are looked up: from this long before the
// streamed time to this long after (the measured pose lags the setpoints).
constexpr double kMeasuredLagBefore_s = 3.0;
constexpr double kMeasuredLagAfter_s = 1.0;
}  // namespace

Eigen::Vector3d Runtime::guard_load(hal::Time now) const {
  // In the site frame when the motion gives the grapple's orientation along it (the nearest
  // point of the path to the measured joints, a few seconds around the streamed time: the
  // measured pose lags the setpoints); else as measured, in the grapple frame.
  const tasks::Trajectory& t = follow_->trajectory;
  const double ts = secs(now - follow_->start);
  if (joints_.valid)
    if (const auto site_R_grapple = t.site_R_grapple_at(joints_.position, ts - kMeasuredLagBefore_s,
                                                        ts + kMeasuredLagAfter_s))
      return *site_R_grapple * grapple_.load_N;
  return grapple_.load_N;
}

bool Runtime::carry_contact(hal::Time now) {
  Follow& f = *follow_;
  const tasks::Trajectory& t = f.trajectory;
  // Only a place with a guarded set-down carries a stone to it; the set-down has its own guard.
  if (!t.guarded_from_s || secs(now - f.start) >= *t.guarded_from_s) return false;
  if (!grapple_.valid || !grapple_.load_valid) {
    f.carry_contact_cycles = 0;
    return false;
  }
  // The reference is the first reading of the motion: the stone hangs still after the lift.
  return contact_seen(guard_load(now), f.carry_tare_N, f.carry_contact_cycles,
                      {config_.carry_contact_fraction, config_.carry_contact_min_N,
                       config_.carry_contact_cycles, config_.carry_contact_hard_N});
}

bool Runtime::free_contact(hal::Time now) {
  Follow& f = *follow_;
  const tasks::Trajectory& t = f.trajectory;
  if (!t.contact_free_until_s || secs(now - f.start) >= *t.contact_free_until_s) return false;
  if (expect_holding_ || !grapple_.valid || !grapple_.load_valid) {
    f.free_contact_cycles = 0;
    return false;
  }
  // The reference is the first reading of the motion (zero in free air: the sensor compensates
  // the grapple's weight); the limit is absolute (fraction 0). A motion may begin with the jaws
  // pressing on a stone: a safe stop holds the arm where it met it, and the next motion starts
  // from there. Coming off that stone the reading shrinks, and turns as the contact slides and
  // lets go (a 40-stone run's reset survey sweep was stopped 170 times in a row, 1-21 kN, on its
  // way off a stone): until it is back near free air only a reading larger than the first one
  // counts; from there on, any change from zero.
  const Eigen::Vector3d load = guard_load(now);
  if (!f.free_tare_N) {
    f.free_tare_N = load;
    f.free_coming_off = load.norm() >= config_.free_contact_min_N;
    return false;
  }
  if (f.free_coming_off) {
    if (load.norm() < config_.free_contact_min_N) {
      f.free_coming_off = false;
      f.free_tare_N = Eigen::Vector3d::Zero();
      f.free_contact_cycles = 0;
      return false;
    }
    const double growth = load.norm() - f.free_tare_N->norm();
    f.free_contact_cycles = growth > config_.free_contact_min_N ? f.free_contact_cycles + 1 : 0;
    return f.free_contact_cycles >= config_.free_contact_cycles ||
           growth > config_.free_contact_hard_N;
  }
  return contact_seen(
      load, f.free_tare_N, f.free_contact_cycles,
      {0.0, config_.free_contact_min_N, config_.free_contact_cycles, config_.free_contact_hard_N},
      Eigen::Vector3d::Zero());
}

void Runtime::remember_failed_target() {
  const Job& j = *job_;
  // Digitize's put-back has only the one goal (where the stone lay); nothing to re-plan.
  if (j.kind != fsm::WorkKind::kPlace || j.index >= placement_.size()) return;
  // A re-planned place that fails before its placement is taken over failed at its new target,
  // not yet in placement_.
  const tasks::PlacementResult& replanned = j.r->placement;
  const bool new_target =
      j.replanning && replanned.status == tasks::ServiceStatus::kOk && !replanned.ranked.empty();
  const model::Vector3 target =
      new_target ? model::Vector3(replanned.ranked.front().site_T_stone.translation())
                 : model::Vector3(placement_[j.index].site_T_stone.translation());
  failed_targets_[j.stone].push_back(target);
  replan_held_ = j.stone;
}

void Runtime::remember_way_back(hal::Time now) {
  const Job& j = *job_;
  if (!follow_ || !joints_.valid) return;
  const double ts = secs(now - follow_->start);
  // Searched near the streamed time: the measured pose lags the setpoints (as guard_load).
  auto path = follow_->trajectory.path_back_from(joints_.position, ts - kMeasuredLagBefore_s,
                                                 ts + kMeasuredLagAfter_s);
  if (path.size() < 2) return;
  way_back_ = WayBack{j.stone, std::move(path)};
}

std::optional<double> Runtime::measured_opening() const {
  if (!grapple_.valid || !std::isfinite(grapple_.opening)) return std::nullopt;
  return grapple_.opening;
}

void Runtime::plan_job_motion(hal::Time now, tasks::MotionGoal goal, const char* graph_name) {
  Job& j = *job_;
  j.phase = Phase::kPlanning;
  j.phase_start = now;
  tasks::MotionRequest req;
  req.goal = goal;
  req.stone_id = j.stone;
  // From the setpoint the arm holds (the last one streamed): the measured joints lag it.
  req.start = last_command_ && last_command_->mode == hal::JointCommandMode::kPosition
                  ? last_command_->setpoint
                  : joints_.position;
  req.start_opening_m = measured_opening();
  if (goal == tasks::MotionGoal::kLift && grasp_closed_short_ &&
      grasp_closed_short_->stone == j.stone)
    req.grasp_closed_at = grasp_closed_short_->joints;
  if (j.kind != fsm::WorkKind::kDigitize && j.index < placement_.size())
    req.site_T_stone_goal = placement_[j.index].site_T_stone;
  if (way_back_ && way_back_->stone == j.stone && goal != tasks::MotionGoal::kRetreat)
    req.back_out = way_back_->path;
  tasks::TaskGraph g(graph_name);
  add_motion_task(g, "plan_motion", j.r, grasp_motion_, req, config_.plan_budget);
  j.run = submit(std::move(g));
}

void Runtime::digitize_localize(hal::Time now, bool reconstruct) {
  Job& j = *job_;
  j.phase = Phase::kLocalizing;
  j.phase_start = now;
  auto r = j.r;
  tasks::WorldService& world = world_;
  const std::string stone = j.stone;
  tasks::TaskGraph g(reconstruct ? "reconstruct" : "locate_digitized");
  if (reconstruct)
    g.add("reconstruct_held", [r, &world, stone](tasks::TaskContext& ctx) {
      r->status = world.reconstruct_held(stone, ctx.token());
      return tasks::TaskResult::ok();
    });
  else
    g.add("locate_digitized", [r, &world, stone](tasks::TaskContext& ctx) {
      r->status = world.locate_digitized(stone, ctx.token());
      return tasks::TaskResult::ok();
    });
  j.run = submit(std::move(g));
}

void Runtime::start_localizing_after_sweep(hal::Time now) {
  Job& j = *job_;
  j.phase = Phase::kLocalizing;
  j.phase_start = now;
  auto r = j.r;
  tasks::WorldService& world = world_;
  const std::string stone = j.stone;
  if (j.kind == fsm::WorkKind::kSurvey) {
    tasks::TaskGraph g("survey");
    g.add("detect_stones", [r, &world](tasks::TaskContext& ctx) {
      r->survey = world.survey(ctx.token());
      return tasks::TaskResult::ok();
    });
    j.run = submit(std::move(g));
  } else {
    tasks::TaskGraph g("relocalize_flipped");
    g.add("multi_start_icp", [r, &world, stone](tasks::TaskContext& ctx) {
      r->status = world.relocalize_stone(stone, ctx.token());
      return tasks::TaskResult::ok();
    });
    j.run = submit(std::move(g));
  }
}

bool Runtime::scan_sweeping() const {
  return job_ &&
         (job_->kind == fsm::WorkKind::kRelocalizeFlipped || job_->kind == fsm::WorkKind::kSurvey ||
          (job_->kind == fsm::WorkKind::kDigitize && job_->stage == DigitizeStage::kLocate)) &&
         job_->phase == Phase::kFollowing && follow_.has_value();
}

bool Runtime::retreating() const {
  return job_ && job_->acts_as() == fsm::WorkKind::kPlace && job_->retreating &&
         job_->phase == Phase::kFollowing && follow_.has_value();
}

std::string Runtime::work_stone() const {
  return job_ ? job_->stone : std::string();
}

bool Runtime::spin_scanning() const {
  return job_ && job_->kind == fsm::WorkKind::kDigitize && job_->stage == DigitizeStage::kSpin &&
         job_->phase == Phase::kFollowing && follow_.has_value();
}

double Runtime::release_target() const {
  // As wide as the grasp plan allows at the placement (GraspPlan::release_open_m: checked free at
  // the place pose and along the retreat), else as wide as at the pick, never wider.
  if (release_open_m_) return *release_open_m_;
  return grasp_open_m_ ? *grasp_open_m_ : config_.release_target_m;
}

void Runtime::begin_shutdown(hal::Time now) {
  if (job_) cancel_job(job_->work_id, "shutdown");
  follow_.reset();
  stopping_ = true;
  grapple_command_ = hal::GrappleCommand{};
  log_.write(now, "runtime",
             "\"event\":\"shutdown\",\"state\":" + json_string(to_string(fsm_.state())));
}

bool Runtime::arm_at_rest() const {
  if (!joints_.valid) return true;
  for (double v : joints_.velocity)
    if (std::abs(v) > 0.01) return false;
  return true;
}

void Runtime::begin_at_current_setpoint() {
  // Setpoints stay continuous: a new trajectory starts at the position still being commanded
  // (the last trajectory's end, held), or where the arm is when it was holding still.
  if (!follow_ || follow_->trajectory.points.empty()) return;
  auto& points = follow_->trajectory.points;
  auto& first = points.front().position;
  std::optional<model::JointVector> from;
  if (last_command_ && last_command_->mode == hal::JointCommandMode::kPosition)
    from = last_command_->setpoint;
  else if (joints_.valid)
    from = joints_.position;
  if (!from) return;
  // Continuous joints (cabin slew, grapple yaw) are unwrapped along the trajectory from the held
  // value: a plan at 2.93 rad after a setpoint of -3.35 rad (the same angle) was interpolated the
  // long way round, a jump of 0.84 rad in one cycle that the arm refused (rate limit), and every
  // later setpoint with it: a tracking-error stop.
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    if (!continuous_joint(j)) continue;
    double previous = (*from)[j];
    for (auto& p : points) {
      p.position[j] = previous + hal::wrap_angle(p.position[j] - previous);
      previous = p.position[j];
    }
  }
  first = *from;
}

void Runtime::carry_out(hal::Time now, const fsm::Action& a) {
  switch (a.kind) {
    case fsm::ActionKind::kStartWork:
      start_job(now, a);
      break;
    case fsm::ActionKind::kCancelWork:
      cancel_job(a.work_id, a.text);
      break;
    case fsm::ActionKind::kStopArm:
      follow_.reset();
      stopping_ = true;
      grapple_command_ = hal::GrappleCommand{};  // hold: the grapple keeps its grip
      break;
    case fsm::ActionKind::kRaiseAlert: {
      hal::Alert alert;
      alert.id = a.alert_id;
      alert.severity = static_cast<hal::AlertSeverity>(a.severity);
      alert.code = static_cast<std::uint16_t>(a.code);
      alert.text = a.text;
      const hal::IoStatus io = link_.operator_channel().raise_alert(alert, now);
      ++stats_.alerts;
      log_.write(now, "alert",
                 "\"id\":" + std::to_string(a.alert_id) +
                     ",\"severity\":" + json_string(to_string(a.severity)) + ",\"code\":" +
                     std::to_string(static_cast<int>(a.code)) + ",\"text\":" + json_string(a.text) +
                     ",\"can\":" + json_string(hal::to_string(io)));
      console("ALERT " + std::to_string(a.alert_id) + " [" + std::string(to_string(a.severity)) +
              "] " + a.text + "  (acknowledge: ack " + std::to_string(a.alert_id) + ")");
      break;
    }
    case fsm::ActionKind::kAwaitOperator:
      log_.write(now, "pending", "\"text\":" + json_string(a.text));
      console("NEXT " + a.text + "\n  -> step | pause | abort | skip" +
              (fsm_.state() == fsm::State::kSelect ? " | pick N" : ""));
      break;
    case fsm::ActionKind::kExcludeStone:
      world_.exclude_stone(a.stone_id);
      log_.write(now, "exclude", "\"stone\":" + json_string(a.stone_id));
      break;
    case fsm::ActionKind::kFinish:
      log_.write(now, "done",
                 "\"reason\":" + json_string(a.text) +
                     ",\"placed\":" + std::to_string(fsm_.stones_placed()));
      console("DONE: " + a.text + " (" + std::to_string(fsm_.stones_placed()) + " stones placed)");
      break;
  }
}

void Runtime::log_fsm(hal::Time now) {
  for (const fsm::LogRecord& r : fsm_.take_log()) {
    log_.write(r.time, to_string(r.kind),
               "\"from\":" + json_string(to_string(r.from)) + ",\"to\":" +
                   json_string(to_string(r.to)) + ",\"event\":" + json_string(to_string(r.event)) +
                   ",\"guard\":" + json_string(r.guard) + ",\"reason\":" + json_string(r.reason));
  }
  (void)now;
}

void Runtime::command_arm(hal::Time now) {
  const bool stopped_state =
      fsm_.state() == fsm::State::kSafeStop || fsm_.state() == fsm::State::kEStop;
  if (stopped_state && !stats_.first_stop_command) stats_.first_stop_command = now;
  // Without valid joint states there is nothing to reference: the stop is the machine-side
  // deadman's (no command reaches the machine over a lost link anyway).
  if (!joints_.valid) return;
  hal::JointCommand cmd;
  if (follow_ && !stopping_) {
    cmd.mode = hal::JointCommandMode::kPosition;
    cmd.setpoint = follow_->trajectory.sample(secs(now - follow_->start));
  } else {
    // Stop and hold: ramp every joint's velocity to zero at (just under) its deceleration limit.
    cmd.mode = hal::JointCommandMode::kVelocity;
    const bool ramping = last_command_ && last_command_->mode == hal::JointCommandMode::kVelocity;
    const model::JointVector& base = ramping ? last_command_->setpoint : joints_.velocity;
    const double dt = secs(config_.cycle);
    const model::JointLimits& limits = link_.arm().joint_limits();
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      const double dv = 0.95 * limits[j].max_acceleration * dt;
      const double v = base[j];
      cmd.setpoint[j] = std::abs(v) <= dv ? 0.0 : v - std::copysign(dv, v);
    }
  }
  const hal::CommandStatus st = link_.arm().command_joints(cmd, now);
  if (st == hal::CommandStatus::kAccepted) {
    ++stats_.commands_sent;
    last_command_ = cmd;
  } else {
    ++stats_.commands_refused;
    if (st != stats_.last_refusal)
      log_.write(
          now, "command",
          "\"refused\":" + json_string(hal::to_string(st)) + ",\"mode\":" +
              json_string(cmd.mode == hal::JointCommandMode::kPosition ? "position" : "velocity"));
    stats_.last_refusal = st;
    last_command_.reset();
  }
}

void Runtime::command_grapple(hal::Time now) {
  if (!grapple_.valid) return;
  (void)link_.grapple().command_grapple(grapple_command_, now);
}

}  // namespace drystone::firmware_like

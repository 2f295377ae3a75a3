#pragma once
/// @file runtime.hpp
/// The controller runtime: one fixed-rate control cycle (the DBC's command rate, 50 Hz) that
///  1. services the machine link (CAN I/O, heartbeat, deadman) and reads the machine's state,
///  2. detects faults and sets fsm::FaultFlags (communication loss, E-stop, tracking error,
///     stone slipped, internal error, ...),
///  3. takes operator commands (console lines, script, OPERATOR_ACK on CAN) and the completions
///     of the task graphs, and feeds them to the state machine as events,
///  4. carries out the machine's actions: starts/cancels work (task graphs on the Executor, never
///     run on the cycle's thread), raises alerts (operator channel = CAN OPERATOR_ALERT, the
///     event log, the console), and stops the arm,
///  5. streams the active trajectory's position setpoints, or a stop-and-hold ramp (velocity to
///     zero at the joints' deceleration limits; the grapple keeps its grip).
/// The cycle never blocks on planning: completions are polled. Time is an input (cycle(now)).
///
/// Seams for the end-to-end run: the world (perception + placement planner) and grasp/motion
/// planning are tasks::WorldService and tasks::GraspMotionService; the machine is a MachineLink
/// (HeapCanDriver over any CAN transport, or the HAL mock).
/// Thread-safety: cycle() and the getters from one thread; post_command() from any thread.

#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "drystone/fsm/state_machine.hpp"
#include "drystone/hal/arm.hpp"
#include "drystone/hal/grapple.hpp"
#include "drystone/hal/machine_pose.hpp"
#include "drystone/hal/operator_channel.hpp"
#include "drystone/hal/time.hpp"
#include "drystone/tasks/services.hpp"
#include "drystone/tasks/task_graph.hpp"

namespace drystone::hal {
class HeapCanDriver;
class Dbc;
namespace mock {
class MockMachine;
}
}  // namespace drystone::hal

namespace drystone::firmware_like {

/// What the link itself reports each cycle; false == healthy.
struct LinkStatus {
  bool communication_lost{false};
  bool estop_active{false};
  bool integrity_fault{false};
  bool machine_fault{false};
  bool pose_valid{true};
};

/// The machine as the control cycle sees it. Not thread-safe.
class MachineLink {
 public:
  virtual ~MachineLink() = default;
  /// Brings the link to its active state (commands accepted). false: why() says why.
  virtual bool start(hal::Time now) = 0;
  /// Services I/O and the heartbeat; called first in every cycle.
  virtual void update(hal::Time now) = 0;
  virtual LinkStatus status(hal::Time now) const = 0;
  virtual hal::Arm& arm() = 0;
  virtual hal::Grapple& grapple() = 0;
  virtual hal::OperatorChannel& operator_channel() = 0;
  /// The operator's reset reaches the machine side too (clears a latched driver Fault and
  /// re-activates when the cause is gone). false: still faulted.
  virtual bool operator_reset(hal::Time now) = 0;
  /// Leaves the active state (clean shutdown).
  virtual void stop(hal::Time now) = 0;
  virtual std::string why() const { return {}; }
};

/// Over the HEAP CAN driver (real machine via SocketCAN, or the simulator via cannelloni/inproc).
std::unique_ptr<MachineLink> make_driver_link(hal::HeapCanDriver& driver);
/// Over the HAL mock; the link steps the mock's dynamics in update().
std::unique_ptr<MachineLink> make_mock_link(hal::mock::MockMachine& machine);

/// Structured event log: one JSON object per line ({"t": s, "type": ..., ...}). Not thread-safe.
class EventLog {
 public:
  explicit EventLog(std::ostream* out) : out_(out) {}
  /// `fields` is the inside of a JSON object without braces, e.g. "\"state\":\"Lift\"".
  void write(hal::Time now, std::string_view type, const std::string& fields);
  std::size_t lines() const { return lines_; }
  /// Every line written, kept in memory when keep_lines (tests).
  bool keep_lines{false};
  std::vector<std::string> kept;

 private:
  std::ostream* out_;
  std::size_t lines_{0};
};

/// JSON string literal with escapes.
std::string json_string(std::string_view s);

struct RuntimeConfig {
  hal::Duration cycle{std::chrono::milliseconds(20)};     ///< ARM_CMD_1 GenMsgCycleTime
  hal::Duration deadman{std::chrono::milliseconds(100)};  ///< DrystoneDeadmanTimeMs
  fsm::Mode mode{fsm::Mode::kAutonomous};
  std::size_t top_k{5};             ///< solutions shown in supervised Select
  double tracking_tolerance{0.25};  ///< rad|m, |setpoint - measured| per joint
  int tracking_cycles{10};          ///< consecutive cycles over tolerance -> fault
  double arrival_tolerance{0.03};   ///< rad|m, end of a trajectory reached
  hal::Duration arrival_timeout{std::chrono::seconds(10)};  ///< after the trajectory's end
  hal::Duration grapple_timeout{std::chrono::seconds(10)};  ///< open/close must finish by then
  /// Place: released once the jaws reach the release target; jaws that stop short count as
  /// released at grapple_timeout when they let go and opened beyond this.
  double release_opening_m{0.3};
  /// Place: jaw opening commanded to let go, m, when the grasp did not say (else the grasp's
  /// approach opening). After the release the Place work retreats (MotionGoal::kRetreat) before
  /// it reports PlaceDone.
  double release_target_m{1.0};
  /// A survey that first backs the empty jaws off a stone (after a safe stop on a pick-up
  /// descent that met it high) opens them to at least this first, m, and streams its motion
  /// once they are open (within grapple_timeout, else the work fails). 0: backs out as they
  /// stand.
  double contact_back_out_opening_m{1.2};
  hal::Duration plan_budget{std::chrono::seconds(60)};  ///< budget of planning tasks (reported)
  /// Place's guarded set-down (tasks::Trajectory::guarded_from_s): contact is a change of the
  /// wrist force sensor's reading from what it read when the set-down began (the held stone in
  /// free air) of more than set_down_contact_fraction of that reading, and at least
  /// set_down_contact_min_N, for set_down_contact_cycles consecutive cycles. The arm stops and
  /// the stone is released there; a contact met more than set_down_contact_early_m above the
  /// release pose is an obstacle, not the support: the work fails (SafeStop, stone held).
  double set_down_contact_fraction{0.2};
  double set_down_contact_min_N{500.0};
  int set_down_contact_cycles{2};
  double set_down_contact_early_m{0.12};
  /// Place's guarded carry: before its set-down, a change of the wrist force reading from what
  /// it read as the carry began of more than carry_contact_fraction of that reading, and at
  /// least carry_contact_min_N, for carry_contact_cycles consecutive cycles, is an obstacle:
  /// the arm stops and the work fails (SafeStop, stone held). Looser than the set-down's: the
  /// carry swings the stone (a real arm's inertial load).
  double carry_contact_fraction{0.3};
  double carry_contact_min_N{1000.0};
  int carry_contact_cycles{3};
  /// A change this large stops the carry at its first cycle (a hard hit: the 12-stone run's
  /// carry read 60 kN and had pushed a wall stone 8.7 cm by the third cycle).
  double carry_contact_hard_N{5000.0};
  /// The empty grapple's transit (tasks::Trajectory::contact_free_until_s: the grasp approach
  /// before its descent, the scan sweeps): a change of the wrist force reading from the
  /// motion's first reading of at least free_contact_min_N for free_contact_cycles cycles, or
  /// of more than free_contact_hard_N at once, is an obstacle: the arm stops and the work fails
  /// (SafeStop). An empty grapple in free air reads zero, so the limit is absolute; a motion that
  /// starts pressing on something (a first reading of free_contact_min_N or more, after a safe
  /// stop) counts only a reading that much larger than its first one until the reading is back
  /// below free_contact_min_N, then any change from zero: coming off the contact (the reading
  /// shrinks and turns) is no obstacle.
  double free_contact_min_N{1000.0};
  int free_contact_cycles{3};
  double free_contact_hard_N{5000.0};
  /// A grasp approach's guarded descent around the stone (tasks::Trajectory::guarded_from_s of
  /// GraspPlan::approach): a contact by the free_contact rule stops the arm. Within this
  /// distance of the grasp pose (m) the jaws close there (the stone's unseen side, or the
  /// ground, is a little off its model); farther up it is an obstacle: the work fails
  /// (SafeStop).
  double grasp_contact_early_m{0.2};
  /// A stone whose grasp was found blocked at this many of its placements (GraspPlan::
  /// goal_blocked; each is avoided for it when Select plans again) is left out of the build.
  std::size_t blocked_placements_max{3};
  /// Reads DrystoneDeadmanTimeMs and ARM_CMD_1's GenMsgCycleTime; throws hal::DbcError.
  static RuntimeConfig from_dbc(const hal::Dbc& dbc);
};

/// Counters for status lines, reports and the benchmark.
struct RuntimeStats {
  std::uint64_t cycles{0};
  std::uint64_t commands_sent{0};
  std::uint64_t commands_refused{0};
  std::uint64_t alerts{0};
  std::optional<hal::Time> first_stop_command;  ///< first cycle a stop ramp was commanded
  std::uint64_t set_down_contacts{0};     ///< guarded set-downs ended by contact before their end
  std::uint64_t obstacle_contacts{0};     ///< carries and set-downs stopped on an obstacle
  std::uint64_t transit_contacts{0};      ///< empty-grapple motions stopped on an obstacle
  std::uint64_t grasp_contacts{0};        ///< grasp descents ended by contact, jaws closed there
  std::uint64_t placements_replanned{0};  ///< held stones given a new placement after one failed
  std::uint64_t stones_set_aside{0};      ///< held stones set back down where picked up (SetAside)
  hal::CommandStatus last_refusal{hal::CommandStatus::kAccepted};
};

class Runtime {
 public:
  /// All references must outlive the runtime.
  Runtime(MachineLink& link, tasks::Executor& executor, tasks::WorldService& world,
          tasks::GraspMotionService& grasp_motion, EventLog& log, RuntimeConfig config);
  ~Runtime();

  /// Activates the link; false (and logged) if it cannot. Call once before cycle().
  bool start(hal::Time now);
  /// One control cycle at `now` (monotonic, about config.cycle after the previous one).
  void cycle(hal::Time now);
  /// Operator line command (console, script); thread-safe, executed in the next cycle.
  /// start step pause resume abort skip pick N reset flipped ack N status mode
  /// autonomous|supervised
  void post_command(std::string line);

  /// Called with every readable status or operator-facing line (alerts, pending steps, replies).
  std::function<void(const std::string&)> on_console;

  const fsm::StateMachine& machine() const { return fsm_; }
  bool finished() const { return fsm_.state() == fsm::State::kDone; }
  std::string status_line() const;
  const RuntimeStats& stats() const { return stats_; }
  const RuntimeConfig& config() const { return config_; }
  /// Clean shutdown: cancels the work in flight, ramps the arm to a stop (grapple keeps its
  /// grip); keep cycling until arm_at_rest().
  void begin_shutdown(hal::Time now);
  /// Every joint slower than 0.01 rad/s (m/s), or no valid state to tell.
  bool arm_at_rest() const;
  fsm::FaultFlags last_flags() const { return flags_; }
  /// True while a trajectory is being streamed.
  bool following() const { return follow_.has_value(); }
  /// True while Place streams the motion after the release (the retreat, and whatever the
  /// motion service appended to it, e.g. a rescan sweep).
  bool retreating() const;
  /// True while RelocalizeFlipped streams its scan sweep (MotionGoal::kScanSweep) towards the
  /// turned stone (relocalize_stone runs once it has arrived), or Survey its sweep across the
  /// site (MotionGoal::kSurveySweep; survey runs once it has arrived), or Digitize its sweep
  /// towards a stone it has set back down (locate_digitized runs once it has arrived).
  bool scan_sweeping() const;
  /// True while Digitize streams the spin of the held stone in front of the LiDARs
  /// (MotionGoal::kSpinScan; reconstruct_held runs on its returns once it has ended).
  bool spin_scanning() const;
  /// The stone the current work is about (Digitize: the one it picks up, scans and puts back;
  /// the build cycle: the selected one); empty without one.
  std::string work_stone() const;

 private:
  struct Job;
  /// Submits the planning of the job's next motion (phase kPlanning): Place's retreat, and
  /// Digitize's lift, spin, put-back and scan sweep (see poll_work).
  void plan_job_motion(hal::Time now, tasks::MotionGoal goal, const char* graph_name);
  /// The jaws' opening as the grapple last reported it, m; nullopt when it has not.
  std::optional<double> measured_opening() const;
  /// Digitize: reconstruct_held (true) or locate_digitized (phase kLocalizing).
  void digitize_localize(hal::Time now, bool reconstruct);
  /// After the sweep (or without one): Survey submits survey, RelocalizeFlipped
  /// relocalize_stone.
  void start_localizing_after_sweep(hal::Time now);
  struct Follow {
    tasks::Trajectory trajectory;
    hal::Time start{0};
    /// The wrist force reading when the guarded part began (set once it has), and the cycles
    /// in a row a contact has been seen since.
    std::optional<Eigen::Vector3d> guarded_tare_N;
    int contact_cycles{0};
    /// The same for the carry before the set-down (from the motion's first reading).
    std::optional<Eigen::Vector3d> carry_tare_N;
    int carry_contact_cycles{0};
    /// The same for the empty grapple's transit.
    std::optional<Eigen::Vector3d> free_tare_N;
    bool free_coming_off{false};  ///< began with a load on the jaws, not yet back to free air
    int free_contact_cycles{0};
  };
  /// Place's guarded set-down: true once a contact ends it (see RuntimeConfig).
  bool set_down_contact(hal::Time now);
  /// Place's guarded carry: true once an obstacle contact stops it (see RuntimeConfig).
  bool carry_contact(hal::Time now);
  /// The empty grapple's transit: true once an obstacle contact stops it (see RuntimeConfig).
  bool free_contact(hal::Time now);
  /// A grasp's guarded descent around the stone: true once a contact stops it (see
  /// RuntimeConfig::grasp_contact_early_m).
  bool grasp_descent_contact(hal::Time now);
  /// How far the followed motion's guarded part still has to go where the arm is, m, at `ts`
  /// s into the motion; `from_joints` says whether the measured joints gave it (else the time).
  double guarded_remaining_m(double ts, bool& from_joints) const;
  /// The wrist force reading the guards compare (see carry_contact).
  Eigen::Vector3d guard_load(hal::Time now) const;
  /// A build Place that met an obstacle with the stone held (on the carry, or the set-down far
  /// above the release pose): that target is not tried again for that stone, and the next
  /// Place of the held stone re-plans its placement first.
  void remember_failed_target();
  /// Where a contact stopped the held stone's motion: the way the arm came there (the followed
  /// path back from the measured joints), which the next motion of that stone backs out along.
  void remember_way_back(hal::Time now);
  void detect_faults(hal::Time now);
  void take_operator_input(hal::Time now);
  void execute_command(hal::Time now, const std::string& line);
  void poll_work(hal::Time now);
  void advance_job(hal::Time now);
  void carry_out(hal::Time now, const fsm::Action& a);
  void start_job(hal::Time now, const fsm::Action& a);
  void cancel_job(std::uint64_t work_id, const std::string& why);
  void complete_job(hal::Time now, fsm::Event e);
  void begin_at_current_setpoint();
  double release_target() const;
  void command_arm(hal::Time now);
  void command_grapple(hal::Time now);
  void log_fsm(hal::Time now);
  void console(const std::string& line);
  std::uint64_t submit(tasks::TaskGraph graph);

  MachineLink& link_;
  tasks::Executor& executor_;
  tasks::WorldService& world_;
  tasks::GraspMotionService& grasp_motion_;
  EventLog& log_;
  RuntimeConfig config_;
  fsm::StateMachine fsm_;

  std::mutex input_mutex_;
  std::deque<std::string> input_;

  std::unique_ptr<Job> job_;
  std::vector<tasks::CandidatePlacement> placement_;  ///< the last plan's ranked solutions
  std::optional<Follow> follow_;
  bool stopping_{true};  ///< stop-and-hold ramp (no trajectory)
  std::optional<hal::JointCommand> last_command_;
  hal::GrappleCommand grapple_command_{};
  bool grapple_dirty_{false};
  bool expect_holding_{false};
  std::optional<double> grasp_open_m_;    ///< the approach opening of the current stone's grasp
  std::optional<double> release_open_m_;  ///< its release opening (GraspPlan::release_open_m)
  /// The stone a Digitize job picks up, from its pick-up until it is let go of again: a reset
  /// after a safe stop that left it in the jaws carries on with it (to the scan station and
  /// spin, or straight to the put-back once reconstructed) instead of a manual set-down.
  struct DigitizeHeld {
    std::string stone;
    bool reconstructed{false};
  };
  std::optional<DigitizeHeld> digitize_held_;
  /// Per stone, the targets (site frame, m) where its place met an obstacle or no grasp of it
  /// worked (Select's plans avoid them for it); and the held stone whose next Place re-plans its
  /// placement (plan_placement_for, avoiding those).
  std::map<std::string, std::vector<model::Vector3>> failed_targets_;
  std::optional<std::string> replan_held_;
  /// The way back from a contact stop (MotionRequest::back_out): the stone held on a carry or a
  /// set-down, or the open jaws on a pick-up descent that met the stone high; kept until the arm
  /// has followed a motion to its end again.
  struct WayBack {
    std::string stone;
    std::vector<model::JointVector> path;
  };
  std::optional<WayBack> way_back_;
  /// Where the jaws closed on a stone after a contact stopped the grasp's descent short of the
  /// pick pose (MotionRequest::grasp_closed_at of its Lift), until the next grasp.
  struct ClosedShort {
    std::string stone;
    model::JointVector joints;
  };
  std::optional<ClosedShort> grasp_closed_short_;
  int tracking_over_{0};
  fsm::FaultFlags flags_;
  hal::JointState joints_;
  hal::GrappleState grapple_;
  bool over_budget_seen_{false};
  RuntimeStats stats_;
  std::string last_status_;
  hal::Time now_{0};
};

/// Operator commands from a script file (tests, rehearsals), one per line:
///  - `COMMAND`: issued as soon as the previous line was;
///  - `when STATE COMMAND`: issued once the machine is in STATE (`when AwaitFlip flipped`);
///  - `when pending COMMAND`: issued once a supervised transition waits (`when pending step`);
///  - `when pending STATE COMMAND`: the same, in STATE only (`when pending Select pick 1`);
///  - `on CONDITION COMMAND`: a standing rule, CONDITION as after `when` (`on pending step`,
///    `on AwaitFlip flipped`), issued each time its condition becomes true, wherever it stands.
/// `#` starts a comment. Sequential (`when` and plain) lines are issued in order; at most one
/// command per cycle, a ready sequential line before a standing rule.
class OperatorScript {
 public:
  /// Throws InputError naming the source and line for an unknown state name.
  static OperatorScript parse(const std::string& text, const std::string& source = "<script>");
  /// The next command if its condition holds now (then it is consumed), else nullopt.
  std::optional<std::string> next(const fsm::StateMachine& machine);
  /// Every sequential line issued (standing rules do not count).
  bool finished() const { return index_ >= lines_.size(); }
  std::size_t issued() const { return index_; }  ///< sequential lines issued so far
  std::size_t size() const { return lines_.size(); }
  std::size_t rules_fired() const { return rules_fired_; }  ///< commands of standing rules

 private:
  struct Line {
    enum class When { kNow, kState, kPending } when{When::kNow};
    std::optional<fsm::State> state;  ///< kState: the state; kPending: an optional filter
    std::string command;
    bool armed{true};  ///< standing rules: the condition was false since the last firing
  };
  static bool ready(const Line& l, const fsm::StateMachine& machine);
  std::vector<Line> lines_;
  std::vector<Line> rules_;
  std::size_t index_{0};
  std::size_t rules_fired_{0};
};

/// Marks an internal error (assertion hook, missed cycle). Thread-safe; read by every Runtime.
void report_internal_error(std::string_view what);

}  // namespace drystone::firmware_like

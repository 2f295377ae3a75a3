#pragma once
/// @file state_machine.hpp
/// The controller's hierarchical state machine (states.hpp, transition_table.hpp), pure logic:
/// events, fault flags and the time go in; actions and log records come out. No threads, sockets
/// or clocks; the caller passes `now` (monotonic) with every call.
///
/// Transition semantics:
///  - the table is searched from the active leaf up to Root (unhandled events bubble up);
///  - an external transition enters the new states (outermost first) and only when every entry
///    succeeded exits the old ones (innermost first); an entry that is refused (e.g. Grasp
///    without a selected solution) leaves the old state active and goes to SafeStop instead;
///  - every transition, internal transition, refusal, stale completion and pending step is
///    appended to the log with its reason;
///  - work completions carry the work_id of their StartWork; others are stale and dropped.
/// Supervised mode: a `kStep`-gated row does not fire; it becomes the pending transition
/// (described in an AwaitOperator action) until the operator sends step (carry it out), pick
/// (Select: choose another solution, the description is refreshed), skip, pause or abort.
/// Faults never wait for the operator.
///
/// Thread-safety: not thread-safe; one owner (the control cycle) calls it.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "drystone/fsm/events.hpp"
#include "drystone/fsm/failsafe.hpp"
#include "drystone/fsm/states.hpp"
#include "drystone/fsm/transition_table.hpp"

namespace drystone::fsm {

enum class Mode : std::uint8_t { kAutonomous, kSupervised };

/// What the machine observes each cycle besides events.
struct Inputs {
  FaultFlags flags;
  bool grapple_holding{false};  ///< the grapple reports a gripped object
};

enum class RecordKind : std::uint8_t {
  kTransition,  ///< state change (from -> to)
  kInternal,    ///< internal transition (no state change)
  kPending,     ///< supervised: transition waiting for the operator
  kRefused,     ///< event handled by no row, or every guard failed, or entry refused
  kStale,       ///< completion of work that is no longer current
  kAlert,       ///< a new failsafe rule became active (warn-level rules only raise an alert)
};
std::string_view to_string(RecordKind kind);

struct LogRecord {
  Time time{0};
  RecordKind kind{RecordKind::kTransition};
  State from{State::kRoot};
  State to{State::kRoot};
  EventKind event{EventKind::kStart};
  std::string_view guard;  ///< guard of the row that fired, empty if none
  std::string reason;
};

struct PendingTransition {
  std::size_t row{0};  ///< index into kTransitions
  Event event;
  std::string description;
};

class StateMachine {
 public:
  explicit StateMachine(Mode mode = Mode::kAutonomous);

  /// Feeds one event. Returns true if a row fired (or the event became pending / was absorbed).
  bool handle(Time now, const Event& event);
  /// Runs fault arbitration on the cycle's inputs; escalations become kFault* events.
  void update(Time now, const Inputs& inputs);

  /// Drains the actions produced since the last call, in order.
  std::vector<Action> take_actions();
  /// Drains the log records produced since the last call, in order.
  std::vector<LogRecord> take_log();

  State state() const { return state_; }  ///< the active leaf
  bool in(State s) const { return is_in(state_, s); }
  Mode mode() const { return mode_; }
  void set_mode(Mode mode) { mode_ = mode; }
  const std::optional<PendingTransition>& pending() const { return pending_; }
  /// The solutions of the last PlanReady and the chosen one (nullopt before/after).
  const std::vector<Solution>& solutions() const { return solutions_; }
  std::optional<std::size_t> selected() const { return selected_; }
  /// Id of the active state's work (0 if the state has none); completions must carry it.
  std::uint64_t current_work_id() const { return work_id_; }
  const std::string& done_reason() const { return done_reason_; }
  const std::string& stop_reason() const { return stop_reason_; }
  std::size_t stones_placed() const { return placed_; }
  /// True from SetAside's entry until its stone is set down (a reset while holding it goes back
  /// to SetAside, not to Lift).
  bool setting_aside() const { return setting_aside_; }
  std::size_t transition_count() const { return transitions_; }
  /// Alerts raised and not yet acknowledged (ids).
  const std::vector<std::uint16_t>& open_alerts() const { return open_alerts_; }
  const Arbiter& arbiter() const { return arbiter_; }

 private:
  bool guard_holds(Guard g, const Event& e) const;
  std::string explain_refusal(const Event& e) const;
  void absorb(const Transition& row, const Event& e);
  void fire(Time now, std::size_t row, const Event& e);
  bool transit(Time now, State target, const Event& e, std::string_view guard, std::string reason);
  std::optional<std::string> entry_refusal(State s) const;
  void enter(Time now, State s);
  void exit(State s);
  void raise_alert(Severity severity, AlertCode code, std::string text);
  std::string describe(const Transition& row, const Event& e) const;
  void log(Time now, RecordKind kind, State to, EventKind ev, std::string_view guard,
           std::string reason);
  void emit(Action a) { actions_.push_back(std::move(a)); }
  bool alerts_blocking_reset() const;

  Mode mode_;
  State state_{State::kIdle};
  State history_{State::kIdle};
  Arbiter arbiter_;
  Inputs inputs_;
  std::optional<PendingTransition> pending_;
  std::vector<Solution> solutions_;
  std::optional<std::size_t> selected_;
  std::string flip_detail_;
  std::string placed_stone_;  // set by PlaceDone, handed to the next Relocalize
  std::string done_reason_;
  std::string stop_reason_;
  bool build_started_{false};
  bool setting_aside_{false};  // SetAside entered for the selected stone, not done yet
  bool paused_by_fault_{false};
  std::size_t placed_{0};
  std::size_t transitions_{0};
  std::uint64_t next_work_id_{1};
  std::uint64_t work_id_{0};
  bool work_running_{false};  // work_id_ started and not yet completed
  std::uint16_t next_alert_id_{1};
  struct OpenAlert {
    std::uint16_t id;
    Severity severity;
  };
  std::vector<OpenAlert> alerts_;
  std::vector<std::uint16_t> open_alerts_;
  std::optional<std::uint16_t> flip_alert_;
  FailsafeAction fired_action_{FailsafeAction::kNone};
  std::uint32_t fired_rules_{0};
  std::vector<Action> actions_;
  std::vector<LogRecord> log_;
};

}  // namespace drystone::fsm

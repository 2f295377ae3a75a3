#include "drystone/fsm/state_machine.hpp"

#include <algorithm>
#include <cstdio>
#include <utility>

#include "drystone/model/assert.hpp"

namespace drystone::fsm {
namespace {

bool is_completion(EventKind k) {
  return k >= EventKind::kSurveyDone && k <= EventKind::kWorkFailed;
}

std::optional<WorkKind> work_of(State s) {
  switch (s) {
    case State::kSurvey:
      return WorkKind::kSurvey;
    case State::kDigitize:
      return WorkKind::kDigitize;
    case State::kSelect:
      return WorkKind::kPlan;
    case State::kGrasp:
      return WorkKind::kGrasp;
    case State::kLift:
      return WorkKind::kLift;
    case State::kPlace:
      return WorkKind::kPlace;
    case State::kRelocalize:
      return WorkKind::kRelocalize;
    case State::kRelocalizeFlipped:
      return WorkKind::kRelocalizeFlipped;
    case State::kSetAside:
      return WorkKind::kSetAside;
    default:
      return std::nullopt;
  }
}

template <class Fill>
Action make_action(ActionKind kind, Fill&& fill) {
  Action a;
  a.kind = kind;
  fill(a);
  return a;
}

std::string fmt_score(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

}  // namespace

StateMachine::StateMachine(Mode mode) : mode_(mode) {}

std::vector<Action> StateMachine::take_actions() {
  return std::exchange(actions_, {});
}
std::vector<LogRecord> StateMachine::take_log() {
  return std::exchange(log_, {});
}

void StateMachine::log(Time now, RecordKind kind, State to, EventKind ev, std::string_view guard,
                       std::string reason) {
  log_.push_back(LogRecord{now, kind, state_, to, ev, guard, std::move(reason)});
}

bool StateMachine::alerts_blocking_reset() const {
  return std::any_of(alerts_.begin(), alerts_.end(),
                     [](const OpenAlert& a) { return a.severity >= Severity::kPause; });
}

bool StateMachine::guard_holds(Guard g, const Event& e) const {
  const bool reset_ok = arbiter_.can_reset(inputs_.flags) && !alerts_blocking_reset();
  switch (g) {
    case Guard::kAlways:
      return true;
    case Guard::kStonesFound:
      return e.index > 0;
    case Guard::kNoStonesFound:
      return e.index == 0;
    case Guard::kMoreToDigitize:
      return e.index > 0;
    case Guard::kAllDigitized:
      return e.index == 0;
    case Guard::kPickInRange:
      return e.index < solutions_.size();
    case Guard::kNotHolding:
      return !inputs_.grapple_holding;
    case Guard::kHolding:
      return inputs_.grapple_holding && selected_.has_value();
    case Guard::kPauseCleared: {
      for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
        if (kFailsafeRules[i].action == FailsafeAction::kPause && (arbiter_.active() & (1U << i)))
          return false;
      }
      return true;
    }
    case Guard::kResetSettingAside:
      return reset_ok && inputs_.grapple_holding && build_started_ && selected_.has_value() &&
             setting_aside_;
    case Guard::kResetHoldingStone:
      return reset_ok && inputs_.grapple_holding && build_started_ && selected_.has_value();
    case Guard::kResetDigitizeHolding:
      // Before the build only Digitize picks stones up: the runtime carries on with it.
      return reset_ok && inputs_.grapple_holding && !build_started_;
    case Guard::kResetInBuild:
      return reset_ok && build_started_ && !inputs_.grapple_holding;
    case Guard::kResetBeforeBuild:
      return reset_ok && !build_started_ && !inputs_.grapple_holding;
    case Guard::kEStopReleased:
      return !inputs_.flags.estop_active && !alerts_blocking_reset();
  }
  return false;
}

std::string StateMachine::explain_refusal(const Event& e) const {
  if (e.kind == EventKind::kReset && (in(State::kSafeStop) || in(State::kEStop))) {
    std::string why;
    for (const FailsafeRule& rule : kFailsafeRules) {
      if (rule.latched && inputs_.flags.*rule.flag) why += std::string(rule.name) + " still set; ";
    }
    if (alerts_blocking_reset()) {
      why += "unacknowledged alerts:";
      for (const OpenAlert& a : alerts_)
        if (a.severity >= Severity::kPause) why += " " + std::to_string(a.id);
      why += "; ";
    }
    if (why.empty() && inputs_.grapple_holding)
      why = "grapple holds a stone that is not the selected one: set it down manually; ";
    if (!why.empty()) return "reset refused: " + why.substr(0, why.size() - 2);
  }
  if (e.kind == EventKind::kResume && in(State::kPaused))
    return "resume refused: a pause-level failsafe is still active";
  if (e.kind == EventKind::kPick)
    return "pick " + std::to_string(e.index) + " refused: " + std::to_string(solutions_.size()) +
           " solutions";
  if (e.kind == EventKind::kSkip && inputs_.grapple_holding)
    return "skip refused: the grapple holds the stone";
  return "no transition for " + std::string(to_string(e.kind)) + " in " +
         std::string(to_string(state_));
}

bool StateMachine::handle(Time now, const Event& e) {
  if (is_completion(e.kind) && (!work_running_ || e.work_id != work_id_)) {
    log(now, RecordKind::kStale, state_, e.kind, "",
        "completion of work " + std::to_string(e.work_id) + " (current " +
            std::to_string(work_id_) + ") dropped");
    return false;
  }
  if (is_completion(e.kind)) work_running_ = false;  // finished: nothing left to cancel
  if (e.kind == EventKind::kStep) {
    if (!pending_) {
      log(now, RecordKind::kRefused, state_, e.kind, "", "step refused: nothing pending");
      return false;
    }
    PendingTransition p = std::move(*pending_);
    pending_.reset();
    fire(now, p.row, p.event);
    return true;
  }
  if (e.kind == EventKind::kAcknowledge) {
    const auto it = std::find_if(alerts_.begin(), alerts_.end(),
                                 [&](const OpenAlert& a) { return a.id == e.alert_id; });
    if (it == alerts_.end()) {
      log(now, RecordKind::kRefused, state_, e.kind, "",
          "no open alert " + std::to_string(e.alert_id));
      return false;
    }
  }
  for (State s = state_;; s = parent(s)) {
    for (std::size_t i = 0; i < kTransitions.size(); ++i) {
      const Transition& row = kTransitions[i];
      if (row.from != s || row.on != e.kind || !guard_holds(row.guard, e)) continue;
      absorb(row, e);
      if (mode_ == Mode::kSupervised && row.gate == Gate::kStep) {
        pending_ = PendingTransition{i, e, describe(row, e)};
        const State to = row.to == State::kHistory ? history_ : leaf_of(row.to);
        log(now, RecordKind::kPending, to, e.kind, to_string(row.guard), pending_->description);
        emit(make_action(ActionKind::kAwaitOperator,
                         [&](Action& a) { a.text = pending_->description; }));
        return true;
      }
      fire(now, i, e);
      return true;
    }
    if (s == State::kRoot) break;
  }
  log(now, RecordKind::kRefused, state_, e.kind, "", explain_refusal(e));
  return false;
}

void StateMachine::absorb(const Transition& row, const Event& e) {
  switch (e.kind) {
    case EventKind::kPlanReady:
      solutions_ = e.solutions;
      selected_ = 0;
      break;
    case EventKind::kPick:
      selected_ = e.index;
      if (pending_) {
        pending_->description = describe(kTransitions[pending_->row], pending_->event);
        emit(make_action(ActionKind::kAwaitOperator,
                         [&](Action& a) { a.text = pending_->description; }));
      }
      break;
    case EventKind::kFlipRequired:
      flip_detail_ = e.detail;
      break;
    case EventKind::kFlipped:
    case EventKind::kSkip:
      if (flip_alert_) {  // both answer the flip alert
        std::erase_if(alerts_, [&](const OpenAlert& a) { return a.id == *flip_alert_; });
        flip_alert_.reset();
      }
      // A held stone is not dropped from the selection: SetAside (entered on this skip) sets it
      // down and leaves it out.
      if (e.kind == EventKind::kSkip && !inputs_.grapple_holding && selected_ &&
          *selected_ < solutions_.size()) {
        emit(make_action(ActionKind::kExcludeStone, [&](Action& a) {
          a.stone_id = solutions_[*selected_].stone_id;
          a.text = "skipped by the operator";
        }));
        selected_.reset();
      }
      break;
    case EventKind::kSetAsideDone:
      setting_aside_ = false;
      break;
    case EventKind::kPlaceDone:
      ++placed_;
      placed_stone_ =
          selected_ && *selected_ < solutions_.size() ? solutions_[*selected_].stone_id : "";
      break;
    case EventKind::kReset:
      arbiter_.reset(inputs_.flags);
      break;
    case EventKind::kAcknowledge:
      std::erase_if(alerts_, [&](const OpenAlert& a) { return a.id == e.alert_id; });
      if (flip_alert_ == e.alert_id) flip_alert_.reset();
      break;
    case EventKind::kPause:
      paused_by_fault_ = false;
      break;
    case EventKind::kFaultPause:
      paused_by_fault_ = true;
      break;
    default:
      break;
  }
  open_alerts_.clear();
  for (const OpenAlert& a : alerts_) open_alerts_.push_back(a.id);
  (void)row;
}

void StateMachine::fire(Time now, std::size_t index, const Event& e) {
  const Transition& row = kTransitions[index];
  std::string reason(row.reason);
  if (!e.detail.empty()) reason += ": " + e.detail;
  if (row.internal) {
    log(now, RecordKind::kInternal, state_, e.kind, to_string(row.guard), std::move(reason));
    return;
  }
  const State target = row.to == State::kHistory ? history_ : row.to;
  transit(now, target, e, to_string(row.guard), std::move(reason));
}

std::optional<std::string> StateMachine::entry_refusal(State s) const {
  const bool has_selection = selected_ && *selected_ < solutions_.size();
  switch (s) {
    case State::kGrasp:
    case State::kLift:
    case State::kPlace:
    case State::kSetAside:
    case State::kAlertForFlip:
      if (!has_selection) return "no solution selected";
      return std::nullopt;
    default:
      return std::nullopt;
  }
}

bool StateMachine::transit(Time now, State target, const Event& e, std::string_view guard,
                           std::string reason) {
  DRYSTONE_DEMAND(target != State::kRoot && target != State::kHistory, "transit to a non-state");
  const State target_leaf = leaf_of(target);
  State lca = target;
  while (!is_in(state_, lca)) lca = parent(lca);
  if (lca == target) lca = parent(target);  // self or ancestor: exit and re-enter it

  std::vector<State> entering;
  for (State s = target_leaf; s != lca; s = parent(s)) entering.push_back(s);
  std::reverse(entering.begin(), entering.end());

  // The new states must be enterable before anything of the old one is torn down.
  for (State s : entering) {
    if (auto why = entry_refusal(s)) {
      const std::string msg =
          "entry of " + std::string(to_string(s)) + " refused: " + *why + " (" + reason + ")";
      log(now, RecordKind::kRefused, target_leaf, e.kind, guard, msg);
      if (target == State::kSafeStop) return false;  // cannot happen: SafeStop never refuses
      return transit(now, State::kSafeStop, e, "", "internal error: " + msg);
    }
  }

  const State old = state_;
  const std::uint64_t old_work = std::exchange(work_id_, 0);
  const bool old_work_running = std::exchange(work_running_, false);
  pending_.reset();
  if (target_leaf == State::kPaused) history_ = old;
  if (target_leaf == State::kSafeStop || target_leaf == State::kEStop) stop_reason_ = reason;
  if (target_leaf == State::kDone) done_reason_ = reason;
  log(now, RecordKind::kTransition, target_leaf, e.kind, guard, reason);
  state_ = target_leaf;
  ++transitions_;
  for (State s : entering) enter(now, s);
  // Exits, innermost first: the work of the old leaf is cancelled (after the new work started).
  for (State s = old; s != lca; s = parent(s)) {
    if (work_of(s) && old_work_running) {
      emit(make_action(ActionKind::kCancelWork, [&](Action& a) {
        a.work = *work_of(s);
        a.work_id = old_work;
        a.text = "left " + std::string(to_string(s));
      }));
    }
  }
  return true;
}

void StateMachine::raise_alert(Severity severity, AlertCode code, std::string text) {
  const std::uint16_t id = next_alert_id_++;
  if (next_alert_id_ == 0) next_alert_id_ = 1;
  if (severity >= Severity::kWarn) alerts_.push_back({id, severity});
  open_alerts_.clear();
  for (const OpenAlert& a : alerts_) open_alerts_.push_back(a.id);
  if (code == AlertCode::kFlipRequired) flip_alert_ = id;
  emit(make_action(ActionKind::kRaiseAlert, [&](Action& a) {
    a.alert_id = id;
    a.severity = severity;
    a.code = code;
    a.text = std::move(text);
  }));
}

void StateMachine::enter(Time now, State s) {
  (void)now;
  const auto stone = [&]() -> std::string {
    return selected_ && *selected_ < solutions_.size() ? solutions_[*selected_].stone_id : "";
  };
  if (auto work = work_of(s)) {
    if (s == State::kSelect) {
      solutions_.clear();
      selected_.reset();
      setting_aside_ = false;
    }
    if (s == State::kSetAside) {
      // Out of the planning from now on: the work sets it down where it was picked up.
      setting_aside_ = true;
      emit(make_action(ActionKind::kExcludeStone, [&](Action& a) {
        a.stone_id = stone();
        a.text = "set aside";
      }));
    }
    work_id_ = next_work_id_++;
    work_running_ = true;
    // Relocalize refines the stone just placed; after a SafeStop it only rescans.
    const std::string work_stone =
        s == State::kRelocalize ? std::exchange(placed_stone_, {}) : stone();
    emit(make_action(ActionKind::kStartWork, [&](Action& a) {
      a.work = *work;
      a.work_id = work_id_;
      a.stone_id = work_stone;
      a.index = selected_.value_or(0);
    }));
    return;
  }
  switch (s) {
    case State::kIdle:
      emit(make_action(ActionKind::kStopArm, [&](Action& a) { a.text = "idle"; }));
      break;
    case State::kBuild:
      build_started_ = true;
      break;
    case State::kAwaitFlip:
      raise_alert(Severity::kPause, AlertCode::kFlipRequired,
                  "stone " + stone() + " must be turned over" +
                      (flip_detail_.empty() ? "" : " (" + flip_detail_ + ")") +
                      "; answer `flipped` when done or `skip`");
      break;
    case State::kPaused:
      emit(make_action(ActionKind::kStopArm, [&](Action& a) { a.text = "paused"; }));
      if (paused_by_fault_) raise_alert(Severity::kPause, AlertCode::kFaultPause, "paused: fault");
      break;
    case State::kSafeStop:
      emit(make_action(ActionKind::kStopArm, [&](Action& a) { a.text = stop_reason_; }));
      raise_alert(Severity::kSafeStop, AlertCode::kSafeStop, "safe stop: " + stop_reason_);
      break;
    case State::kEStop:
      emit(make_action(ActionKind::kStopArm, [&](Action& a) { a.text = stop_reason_; }));
      raise_alert(Severity::kEStop, AlertCode::kEStop, "E-stop: " + stop_reason_);
      break;
    case State::kDone:
      emit(make_action(ActionKind::kStopArm, [&](Action& a) { a.text = "done"; }));
      emit(make_action(ActionKind::kFinish, [&](Action& a) { a.text = done_reason_; }));
      break;
    default:
      break;
  }
}

std::string StateMachine::describe(const Transition& row, const Event& e) const {
  const State to = row.to == State::kHistory ? history_ : leaf_of(row.to);
  std::string d = std::string(to_string(state_)) + " -> " + std::string(to_string(to)) + ": " +
                  std::string(row.reason);
  if (!e.detail.empty()) d += " (" + e.detail + ")";
  if (row.on == EventKind::kPlanReady) {
    for (std::size_t i = 0; i < solutions_.size(); ++i) {
      d += "\n  " + std::string(selected_ == i ? "*" : " ") + " [" + std::to_string(i) + "] " +
           solutions_[i].stone_id + " score " + fmt_score(solutions_[i].score);
      if (!solutions_[i].summary.empty()) d += " " + solutions_[i].summary;
    }
  }
  return d;
}

void StateMachine::update(Time now, const Inputs& inputs) {
  inputs_ = inputs;
  const FailsafeDecision d = arbiter_.update(now, inputs.flags);
  for (std::size_t i = 0; i < kFailsafeRules.size(); ++i) {
    if ((d.newly_active & (1U << i)) && kFailsafeRules[i].action == FailsafeAction::kWarn) {
      const std::string text = "warning: " + std::string(kFailsafeRules[i].name);
      log(now, RecordKind::kAlert, state_, EventKind::kFaultPause, "", text);
      raise_alert(Severity::kWarn, AlertCode::kWarning, text);
    }
  }
  // Escalations become events once per change of action or of the active rule set.
  const bool changed = d.action != fired_action_ || arbiter_.active() != fired_rules_;
  if (d.action >= FailsafeAction::kPause && changed) {
    fired_action_ = d.action;
    fired_rules_ = arbiter_.active();
    Event ev;
    ev.kind = d.action == FailsafeAction::kEStop      ? EventKind::kFaultEStop
              : d.action == FailsafeAction::kSafeStop ? EventKind::kFaultSafeStop
                                                      : EventKind::kFaultPause;
    ev.detail = d.causes;
    handle(now, ev);
  } else if (d.action < FailsafeAction::kPause) {
    fired_action_ = d.action;
    fired_rules_ = arbiter_.active();
  }
}

}  // namespace drystone::fsm

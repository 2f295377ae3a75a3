// String names of the fsm vocabulary (logs, JSON event log, diagram labels).
#include "drystone/fsm/events.hpp"
#include "drystone/fsm/failsafe.hpp"
#include "drystone/fsm/state_machine.hpp"
#include "drystone/fsm/states.hpp"
#include "drystone/fsm/transition_table.hpp"

namespace drystone::fsm {

std::string_view to_string(State s) {
  if (s == State::kHistory) return "History";
  return info(s).name;
}

std::string_view to_string(EventKind kind) {
  switch (kind) {
    case EventKind::kStart:
      return "start";
    case EventKind::kStep:
      return "step";
    case EventKind::kPause:
      return "pause";
    case EventKind::kResume:
      return "resume";
    case EventKind::kAbort:
      return "abort";
    case EventKind::kSkip:
      return "skip";
    case EventKind::kPick:
      return "pick";
    case EventKind::kReset:
      return "reset";
    case EventKind::kFlipped:
      return "flipped";
    case EventKind::kAcknowledge:
      return "ack";
    case EventKind::kSurveyDone:
      return "survey_done";
    case EventKind::kDigitizeDone:
      return "digitize_done";
    case EventKind::kPlanReady:
      return "plan_ready";
    case EventKind::kNoSolution:
      return "no_solution";
    case EventKind::kInventoryEmpty:
      return "inventory_empty";
    case EventKind::kGraspDone:
      return "grasp_done";
    case EventKind::kFlipRequired:
      return "flip_required";
    case EventKind::kLiftDone:
      return "lift_done";
    case EventKind::kPlaceDone:
      return "place_done";
    case EventKind::kRelocalizeDone:
      return "relocalize_done";
    case EventKind::kStoneFound:
      return "stone_found";
    case EventKind::kSetAsideDone:
      return "set_aside_done";
    case EventKind::kWorkFailed:
      return "work_failed";
    case EventKind::kFaultPause:
      return "fault_pause";
    case EventKind::kFaultSafeStop:
      return "fault_safe_stop";
    case EventKind::kFaultEStop:
      return "fault_estop";
  }
  return "?";
}

std::string_view to_string(WorkKind kind) {
  switch (kind) {
    case WorkKind::kSurvey:
      return "survey";
    case WorkKind::kDigitize:
      return "digitize";
    case WorkKind::kPlan:
      return "plan";
    case WorkKind::kGrasp:
      return "grasp";
    case WorkKind::kLift:
      return "lift";
    case WorkKind::kPlace:
      return "place";
    case WorkKind::kRelocalize:
      return "relocalize";
    case WorkKind::kRelocalizeFlipped:
      return "relocalize_flipped";
    case WorkKind::kSetAside:
      return "set_aside";
  }
  return "?";
}

std::string_view to_string(ActionKind kind) {
  switch (kind) {
    case ActionKind::kStartWork:
      return "start_work";
    case ActionKind::kCancelWork:
      return "cancel_work";
    case ActionKind::kStopArm:
      return "stop_arm";
    case ActionKind::kRaiseAlert:
      return "raise_alert";
    case ActionKind::kAwaitOperator:
      return "await_operator";
    case ActionKind::kExcludeStone:
      return "exclude_stone";
    case ActionKind::kFinish:
      return "finish";
  }
  return "?";
}

std::string_view to_string(Severity severity) {
  switch (severity) {
    case Severity::kInfo:
      return "info";
    case Severity::kWarn:
      return "warn";
    case Severity::kPause:
      return "pause";
    case Severity::kSafeStop:
      return "safe_stop";
    case Severity::kEStop:
      return "estop";
  }
  return "?";
}

std::string_view to_string(FailsafeAction action) {
  switch (action) {
    case FailsafeAction::kNone:
      return "none";
    case FailsafeAction::kWarn:
      return "warn";
    case FailsafeAction::kPause:
      return "pause";
    case FailsafeAction::kSafeStop:
      return "safe_stop";
    case FailsafeAction::kEStop:
      return "estop";
  }
  return "?";
}

std::string_view to_string(Guard guard) {
  switch (guard) {
    case Guard::kAlways:
      return "";
    case Guard::kStonesFound:
      return "stones_found";
    case Guard::kNoStonesFound:
      return "no_stones_found";
    case Guard::kMoreToDigitize:
      return "more_to_digitize";
    case Guard::kAllDigitized:
      return "all_digitized";
    case Guard::kPickInRange:
      return "pick_in_range";
    case Guard::kNotHolding:
      return "not_holding";
    case Guard::kHolding:
      return "holding";
    case Guard::kPauseCleared:
      return "pause_cleared";
    case Guard::kResetSettingAside:
      return "reset_ok_setting_aside";
    case Guard::kResetHoldingStone:
      return "reset_ok_holding_stone";
    case Guard::kResetDigitizeHolding:
      return "reset_ok_digitize_holding";
    case Guard::kResetInBuild:
      return "reset_ok_in_build";
    case Guard::kResetBeforeBuild:
      return "reset_ok_before_build";
    case Guard::kEStopReleased:
      return "estop_released";
  }
  return "?";
}

std::string_view to_string(RecordKind kind) {
  switch (kind) {
    case RecordKind::kTransition:
      return "transition";
    case RecordKind::kInternal:
      return "internal";
    case RecordKind::kPending:
      return "pending";
    case RecordKind::kRefused:
      return "refused";
    case RecordKind::kStale:
      return "stale";
    case RecordKind::kAlert:
      return "alert";
  }
  return "?";
}

}  // namespace drystone::fsm

#pragma once
/// @file events.hpp
/// What goes into the state machine (events) and what comes out (actions). Plain data; the
/// runtime translates operator commands, work completions and fault decisions into events, and
/// actions into task graphs, arm/grapple commands and alerts.

#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace drystone::fsm {

/// Time as an input: nanoseconds since the epoch of the caller's clock (same as hal::Time).
using Time = std::chrono::nanoseconds;
using Duration = std::chrono::nanoseconds;

enum class EventKind : std::uint8_t {
  // ---- operator (console, script file or OPERATOR_ACK on CAN) ----
  kStart,        ///< begin the build (in Idle)
  kStep,         ///< supervised: carry out the pending transition
  kPause,        ///< stop and hold; `resume` continues where it left
  kResume,       ///< leave Paused
  kAbort,        ///< end the run (-> Done "operator abort")
  kSkip,         ///< skip the current stone (also the answer "skip stone" to a flip alert)
  kPick,         ///< supervised, in Select: choose solution number `index` (0 = best)
  kReset,        ///< operator reset of a latched SafeStop / EStop
  kFlipped,      ///< the operator turned the stone over as asked (answers the flip alert)
  kAcknowledge,  ///< acknowledges alert `alert_id`
  // ---- work completions (the runtime's task graphs and motions) ----
  kSurveyDone,      ///< `index` = number of stones detected
  kDigitizeDone,    ///< one stone digitized; `index` = stones still to digitize
  kPlanReady,       ///< `solutions` = the top-k placements, best first (non-empty)
  kNoSolution,      ///< nothing fits; `detail` says why (planner status and reason). In Place:
                    ///< no other placement for the held stone after its place failed. In
                    ///< Grasp: no grasp of the stone works at its chosen placement
  kInventoryEmpty,  ///< no stone left to place
  kGraspDone,       ///< stone gripped
  kFlipRequired,    ///< the solution cannot be grasped as the stone lies; `detail` = face down
  kLiftDone,        ///< stone lifted and re-localised in the grapple
  kPlaceDone,       ///< stone released at its place
  kRelocalizeDone,  ///< wall rescanned, as-built model updated
  kStoneFound,      ///< flipped stone found again (multi-start ICP)
  kSetAsideDone,    ///< the held stone set back down where it was picked up, the jaws clear
  kWorkFailed,      ///< the state's work failed; `detail` says why
  // ---- arbitration (raised by the machine itself from the fault flags) ----
  kFaultPause,
  kFaultSafeStop,
  kFaultEStop,
};

std::string_view to_string(EventKind kind);

/// One candidate placement as the operator sees it.
struct Solution {
  std::string stone_id;
  double score{0.0};    ///< lower is better (planner convention)
  std::string summary;  ///< e.g. "course 2, rim 14, gap 1.2 cm"
};

struct Event {
  EventKind kind{EventKind::kStart};
  /// Work completions: the work_id of the StartWork action they answer. Completions of any other
  /// work (cancelled, superseded) are dropped as stale.
  std::uint64_t work_id{0};
  std::size_t index{0};             ///< see EventKind
  std::vector<Solution> solutions;  ///< kPlanReady
  std::uint16_t alert_id{0};        ///< kAcknowledge
  std::string detail;               ///< reason text (failures, no solution, face down)
};

/// The kinds of work the machine asks for; one per working state.
enum class WorkKind : std::uint8_t {
  kSurvey,
  kDigitize,
  kPlan,
  kGrasp,
  kLift,
  kPlace,
  kRelocalize,
  kRelocalizeFlipped,
  kSetAside,
};
std::string_view to_string(WorkKind kind);

enum class ActionKind : std::uint8_t {
  kStartWork,      ///< start `work` (id `work_id`) for `stone_id` / solution `index`
  kCancelWork,     ///< cancel work `work_id` at once (planning cancelled within one granule)
  kStopArm,        ///< arm stops and holds; the grapple keeps its grip (never opens)
  kRaiseAlert,     ///< manual-intervention alert `alert_id`, `severity`, `code`, `text`
  kAwaitOperator,  ///< supervised: `text` describes the pending transition (step/pause/abort/skip)
  kExcludeStone,   ///< leave `stone_id` out of further planning (skipped, or set aside)
  kFinish,         ///< the run ended (Done); `text` = reason
};
std::string_view to_string(ActionKind kind);

/// Same order and numbers as hal::AlertSeverity / OPERATOR_ALERT.Severity.
enum class Severity : std::uint8_t { kInfo = 0, kWarn = 1, kPause = 2, kSafeStop = 3, kEStop = 4 };
std::string_view to_string(Severity severity);

/// Alert codes carried in OPERATOR_ALERT.AlertCode.
enum class AlertCode : std::uint16_t {
  kFlipRequired = 1,
  kSafeStop = 2,
  kEStop = 3,
  kFaultPause = 4,
  kWarning = 5,
  kWorkFailed = 6,
};

struct Action {
  ActionKind kind{ActionKind::kStopArm};
  WorkKind work{WorkKind::kSurvey};
  std::uint64_t work_id{0};
  std::string stone_id;
  std::size_t index{0};  ///< kStartWork kGrasp..kPlace: rank of the chosen solution
  std::uint16_t alert_id{0};
  Severity severity{Severity::kInfo};
  AlertCode code{AlertCode::kWarning};
  std::string text;
};

}  // namespace drystone::fsm

#pragma once
/// @file transition_table.hpp
/// The one transition table that defines the controller's state machine.
///
/// Lookup: for the active leaf state, the rows whose `from` is that leaf are tried in table order,
/// then those of its parent, and so on up to Root (unhandled events bubble to the parent). The
/// first row whose event matches and whose guard holds fires. Internal rows change no state (no
/// exit, no entry). `gate = kStep` rows wait for the operator's `step` in supervised mode; every
/// other row (operator commands, faults) fires at once in both modes. `step` itself is not in the
/// table: it carries out the pending transition, whichever row that is.
/// docs/fsm-diagram.md is generated from this table (`drystone fsm-diagram`); a test keeps it in
/// sync.

#include <array>
#include <string_view>

#include "drystone/fsm/events.hpp"
#include "drystone/fsm/states.hpp"

namespace drystone::fsm {

enum class Guard : std::uint8_t {
  kAlways,
  kStonesFound,           ///< SurveyDone.index > 0
  kNoStonesFound,         ///< SurveyDone.index == 0
  kMoreToDigitize,        ///< DigitizeDone.index > 0
  kAllDigitized,          ///< DigitizeDone.index == 0
  kPickInRange,           ///< Pick.index < number of solutions
  kNotHolding,            ///< the grapple holds no stone
  kHolding,               ///< the grapple holds the selected stone
  kPauseCleared,          ///< no pause-level failsafe rule active
  kResetSettingAside,     ///< reset allowed, holding the selected stone, which was being set aside
  kResetHoldingStone,     ///< reset allowed, grapple holding the selected stone
  kResetDigitizeHolding,  ///< reset allowed, build not started, holding (Digitize pick-up)
  kResetInBuild,          ///< reset allowed, build cycle started, not holding
  kResetBeforeBuild,      ///< reset allowed, build cycle not started, not holding
  kEStopReleased,         ///< E-stop released and its alert acknowledged
};
std::string_view to_string(Guard guard);

enum class Gate : std::uint8_t { kImmediate, kStep };

struct Transition {
  State from;
  EventKind on;
  Guard guard;
  State to;  ///< kHistory: the state Paused was entered from
  Gate gate;
  bool internal;
  std::string_view reason;
};

using S = State;
using E = EventKind;
using G = Guard;
inline constexpr Gate kNow = Gate::kImmediate;
inline constexpr Gate kStep = Gate::kStep;

// clang-format off
inline constexpr std::array<Transition, 42> kTransitions = {{
//  from                  event               guard                   to                    gate   internal reason
  {S::kIdle,              E::kStart,          G::kAlways,             S::kOperational,      kNow,  false, "operator start"},
  {S::kSurvey,            E::kSurveyDone,     G::kStonesFound,        S::kDigitize,         kStep, false, "site scanned, stones detected"},
  {S::kSurvey,            E::kSurveyDone,     G::kNoStonesFound,      S::kDone,             kStep, false, "no stones found on the site"},
  {S::kDigitize,          E::kDigitizeDone,   G::kMoreToDigitize,     S::kDigitize,         kStep, false, "stone digitized, next one"},
  {S::kDigitize,          E::kDigitizeDone,   G::kAllDigitized,       S::kBuild,            kStep, false, "every stone digitized"},
  {S::kSelect,            E::kPlanReady,      G::kAlways,             S::kGrasp,            kStep, false, "solution selected"},
  {S::kSelect,            E::kPick,           G::kPickInRange,        S::kSelect,           kNow,  true,  "operator picked another solution"},
  {S::kSelect,            E::kNoSolution,     G::kAlways,             S::kDone,             kStep, false, "nothing fits"},
  {S::kSelect,            E::kInventoryEmpty, G::kAlways,             S::kDone,             kStep, false, "inventory used"},
  {S::kGrasp,             E::kGraspDone,      G::kAlways,             S::kLift,             kStep, false, "stone gripped"},
  {S::kGrasp,             E::kFlipRequired,   G::kAlways,             S::kAlertForFlip,     kNow,  false, "stone must be turned over"},
  {S::kGrasp,             E::kNoSolution,     G::kAlways,             S::kSelect,           kStep, false, "no grasp at the placement: plan again without it"},
  {S::kLift,              E::kLiftDone,       G::kAlways,             S::kPlace,            kStep, false, "stone lifted and re-localised in the grapple"},
  {S::kPlace,             E::kPlaceDone,      G::kAlways,             S::kRelocalize,       kStep, false, "stone released at its place"},
  {S::kRelocalize,        E::kRelocalizeDone, G::kAlways,             S::kSelect,           kStep, false, "as-built model updated"},
  {S::kPlace,             E::kNoSolution,     G::kAlways,             S::kSetAside,         kStep, false, "no other placement for the held stone: set it aside"},
  {S::kSetAside,          E::kSetAsideDone,   G::kAlways,             S::kSelect,           kStep, false, "stone set aside where it was picked up"},
  {S::kSetAside,          E::kSkip,           G::kAlways,             S::kSetAside,         kNow,  true,  "the stone is being set aside already"},
  {S::kAwaitFlip,         E::kFlipped,        G::kAlways,             S::kRelocalizeFlipped,kNow,  false, "operator turned the stone over"},
  {S::kRelocalizeFlipped, E::kStoneFound,     G::kAlways,             S::kGrasp,            kStep, false, "turned stone found again"},
  {S::kAlertForFlip,      E::kSkip,           G::kAlways,             S::kSelect,           kNow,  false, "operator skipped the stone"},
  {S::kBuild,             E::kSkip,           G::kNotHolding,         S::kSelect,           kNow,  false, "operator skipped the stone"},
  {S::kBuild,             E::kSkip,           G::kHolding,            S::kSetAside,         kNow,  false, "operator skipped the held stone: set it aside"},
  {S::kOperational,       E::kWorkFailed,     G::kAlways,             S::kSafeStop,         kNow,  false, "work failed"},
  {S::kOperational,       E::kPause,          G::kAlways,             S::kPaused,           kNow,  false, "operator pause"},
  {S::kOperational,       E::kFaultPause,     G::kAlways,             S::kPaused,           kNow,  false, "failsafe: pause"},
  {S::kOperational,       E::kAbort,          G::kAlways,             S::kDone,             kNow,  false, "operator abort"},
  {S::kIdle,              E::kAbort,          G::kAlways,             S::kDone,             kNow,  false, "operator abort"},
  {S::kPaused,            E::kResume,         G::kPauseCleared,       S::kHistory,          kNow,  false, "operator resume"},
  {S::kPaused,            E::kAbort,          G::kAlways,             S::kDone,             kNow,  false, "operator abort"},
  {S::kSafeStop,          E::kReset,          G::kResetSettingAside,  S::kSetAside,         kNow,  false, "operator reset: set the held stone aside"},
  {S::kSafeStop,          E::kReset,          G::kResetHoldingStone,  S::kLift,             kNow,  false, "operator reset: re-localise the held stone"},
  {S::kSafeStop,          E::kReset,          G::kResetDigitizeHolding, S::kDigitize,       kNow,  false, "operator reset: finish the held stone's spin scan, put it back"},
  {S::kSafeStop,          E::kReset,          G::kResetInBuild,       S::kRelocalize,       kNow,  false, "operator reset: rescan, then re-plan"},
  {S::kSafeStop,          E::kReset,          G::kResetBeforeBuild,   S::kIdle,             kNow,  false, "operator reset: wait for start"},
  {S::kSafeStop,          E::kFaultSafeStop,  G::kAlways,             S::kSafeStop,         kNow,  true,  "further fault while stopped"},
  {S::kEStop,             E::kReset,          G::kEStopReleased,      S::kSafeStop,         kNow,  false, "E-stop released (still latched in SafeStop)"},
  {S::kEStop,             E::kFaultEStop,     G::kAlways,             S::kEStop,            kNow,  true,  "E-stop still active"},
  {S::kDone,              E::kFaultSafeStop,  G::kAlways,             S::kDone,             kNow,  true,  "fault after the run (arm holds)"},
  {S::kRoot,              E::kFaultSafeStop,  G::kAlways,             S::kSafeStop,         kNow,  false, "failsafe: safe stop"},
  {S::kRoot,              E::kFaultEStop,     G::kAlways,             S::kEStop,            kNow,  false, "failsafe: E-stop"},
  {S::kRoot,              E::kAcknowledge,    G::kAlways,             S::kRoot,             kNow,  true,  "alert acknowledged"},
}};
// clang-format on

}  // namespace drystone::fsm

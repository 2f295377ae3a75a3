#pragma once
/// @file states.hpp
/// Every state of the controller's hierarchical state machine, declared in one place.
///
///   Root
///   ├─ Idle                      waiting for the operator's `start` (after the start-up self-test)
///   ├─ Operational
///   │   ├─ Survey                scan the site, detect the stones
///   │   ├─ Digitize              per stone not yet scanned: grasp, lift, spin-scan, reconstruct,
///   │   │                        put back (one work item per stone)
///   │   ├─ Build                 the build cycle
///   │   │   ├─ Select            plan the next placement (top-k solutions)
///   │   │   ├─ Grasp             plan grasp + approach, move, close the grapple
///   │   │   ├─ Lift              lift, re-localise the stone in the grapple (ICP)
///   │   │   ├─ Place             move, approach, descend until contact, release
///   │   │   ├─ Relocalize        rescan the wall, refine the placed stone, update the as-built
///   │   │   └─ SetAside          the held stone fits nowhere (or the operator skipped it): set
///   │   │                        it back down where it was picked up, leave it out
///   │   └─ AlertForFlip          the selected solution needs the stone turned over
///   │       ├─ AwaitFlip         alert raised; wait for `flipped` or `skip`
///   │       └─ RelocalizeFlipped find the turned stone again (multi-start ICP)
///   ├─ Paused                    arm holds; `resume` returns to the state it left (history)
///   ├─ SafeStop                  latched: arm stops and holds, the grapple keeps its grip
///   ├─ EStop                     latched: as SafeStop, until the E-stop is released and reset
///   └─ Done                      terminal, with the reason
///
/// A composite state is never active on its own: entering it enters its initial child.

#include <array>
#include <cstdint>
#include <string_view>

namespace drystone::fsm {

enum class State : std::uint8_t {
  kRoot,
  kIdle,
  kOperational,
  kSurvey,
  kDigitize,
  kBuild,
  kSelect,
  kGrasp,
  kLift,
  kPlace,
  kRelocalize,
  kSetAside,
  kAlertForFlip,
  kAwaitFlip,
  kRelocalizeFlipped,
  kPaused,
  kSafeStop,
  kEStop,
  kDone,
  /// Not a state: the target "the state Paused was entered from" in the transition table.
  kHistory,
};

inline constexpr std::size_t kStateCount = static_cast<std::size_t>(State::kHistory);

struct StateInfo {
  State state;
  State parent;         ///< kRoot for top-level states; kRoot's own parent is kRoot
  State initial_child;  ///< the child a composite enters first; the state itself if a leaf
  std::string_view name;
};

/// The hierarchy, indexed by State.
inline constexpr std::array<StateInfo, kStateCount> kStates = {{
    {State::kRoot, State::kRoot, State::kIdle, "Root"},
    {State::kIdle, State::kRoot, State::kIdle, "Idle"},
    {State::kOperational, State::kRoot, State::kSurvey, "Operational"},
    {State::kSurvey, State::kOperational, State::kSurvey, "Survey"},
    {State::kDigitize, State::kOperational, State::kDigitize, "Digitize"},
    {State::kBuild, State::kOperational, State::kSelect, "Build"},
    {State::kSelect, State::kBuild, State::kSelect, "Select"},
    {State::kGrasp, State::kBuild, State::kGrasp, "Grasp"},
    {State::kLift, State::kBuild, State::kLift, "Lift"},
    {State::kPlace, State::kBuild, State::kPlace, "Place"},
    {State::kRelocalize, State::kBuild, State::kRelocalize, "Relocalize"},
    {State::kSetAside, State::kBuild, State::kSetAside, "SetAside"},
    {State::kAlertForFlip, State::kOperational, State::kAwaitFlip, "AlertForFlip"},
    {State::kAwaitFlip, State::kAlertForFlip, State::kAwaitFlip, "AwaitFlip"},
    {State::kRelocalizeFlipped, State::kAlertForFlip, State::kRelocalizeFlipped,
     "RelocalizeFlipped"},
    {State::kPaused, State::kRoot, State::kPaused, "Paused"},
    {State::kSafeStop, State::kRoot, State::kSafeStop, "SafeStop"},
    {State::kEStop, State::kRoot, State::kEStop, "EStop"},
    {State::kDone, State::kRoot, State::kDone, "Done"},
}};

constexpr const StateInfo& info(State s) {
  return kStates[static_cast<std::size_t>(s)];
}
constexpr State parent(State s) {
  return info(s).parent;
}
constexpr bool is_composite(State s) {
  return info(s).initial_child != s;
}
std::string_view to_string(State s);

/// True if `s` is `ancestor` or lies inside it.
constexpr bool is_in(State s, State ancestor) {
  for (;;) {
    if (s == ancestor) return true;
    if (s == State::kRoot) return false;
    s = parent(s);
  }
}

/// Descends from `s` through initial children to a leaf.
constexpr State leaf_of(State s) {
  while (is_composite(s)) s = info(s).initial_child;
  return s;
}

}  // namespace drystone::fsm

#pragma once
/// @file failsafe.hpp
/// Detection -> flags -> arbitration -> action (in the style of PX4's failsafe):
/// fault detection (the runtime) only sets fields of FaultFlags, named so that false == healthy;
/// one Arbiter maps them to one ordered action None < Warn < Pause < SafeStop < EStop, each rule
/// with its debounce time and latch policy. No state repeats a failsafe branch of its own.
///
/// Latched rules stay active after their flag clears, until reset() is called while the flag is
/// false (the operator reset). Unlatched rules follow their flag (after the debounce).
/// Time is an input; nothing here reads a clock. Not thread-safe.

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "drystone/fsm/events.hpp"

namespace drystone::fsm {

/// Conditions detected by the runtime; false == healthy.
struct FaultFlags {
  bool communication_lost{false};    ///< machine heartbeat/state older than the deadman
  bool tracking_error{false};        ///< measured joints too far from the streamed setpoint
  bool stone_slipped{false};         ///< grapple lost the stone it was carrying
  bool internal_error{false};        ///< assertion hook fired, or the runtime missed its cycle
  bool integrity_fault{false};       ///< latched CAN E2E fault (CRC/counter)
  bool machine_fault{false};         ///< machine reports MachineMode Fault
  bool estop_active{false};          ///< E-stop pressed (machine or operator)
  bool localisation_invalid{false};  ///< machine pose invalid (GNSS/INS)
  bool lidar_unavailable{false};     ///< no LiDAR scans
  bool task_over_budget{false};      ///< a planning task exceeded its budget (reported)
};

enum class FailsafeAction : std::uint8_t { kNone, kWarn, kPause, kSafeStop, kEStop };
std::string_view to_string(FailsafeAction action);

struct FailsafeRule {
  bool FaultFlags::*flag;
  std::string_view name;
  FailsafeAction action;
  bool latched;
  Time debounce;  ///< the flag must be set this long before the rule fires
};

/// The rules, one line each. Debounce times are short for safety faults (the deadman already
/// filters communication loss) and longer for conditions that recover on their own.
inline constexpr std::array<FailsafeRule, 10> kFailsafeRules = {{
    {&FaultFlags::estop_active, "estop_active", FailsafeAction::kEStop, true, Time{0}},
    {&FaultFlags::communication_lost, "communication_lost", FailsafeAction::kSafeStop, true,
     Time{0}},
    {&FaultFlags::integrity_fault, "integrity_fault", FailsafeAction::kSafeStop, true, Time{0}},
    {&FaultFlags::machine_fault, "machine_fault", FailsafeAction::kSafeStop, true, Time{0}},
    {&FaultFlags::tracking_error, "tracking_error", FailsafeAction::kSafeStop, true, Time{0}},
    {&FaultFlags::stone_slipped, "stone_slipped", FailsafeAction::kSafeStop, true, Time{0}},
    {&FaultFlags::internal_error, "internal_error", FailsafeAction::kSafeStop, true, Time{0}},
    {&FaultFlags::localisation_invalid, "localisation_invalid", FailsafeAction::kPause, false,
     std::chrono::milliseconds(500)},
    {&FaultFlags::lidar_unavailable, "lidar_unavailable", FailsafeAction::kPause, false,
     std::chrono::seconds(2)},
    {&FaultFlags::task_over_budget, "task_over_budget", FailsafeAction::kWarn, false, Time{0}},
}};

struct FailsafeDecision {
  FailsafeAction action{FailsafeAction::kNone};
  std::string causes;  ///< names of the active rules at that action level, comma-separated
  /// Rules that became active in this update (bit i = kFailsafeRules[i]).
  std::uint32_t newly_active{0};
};

class Arbiter {
 public:
  /// Evaluates every rule at `now` (monotonic) and returns the highest active action.
  FailsafeDecision update(Time now, const FaultFlags& flags);
  /// True if no latched rule's flag is still set (an operator reset would clear them all).
  bool can_reset(const FaultFlags& flags) const;
  /// Clears latched rules whose flag is clear; returns can_reset(flags).
  bool reset(const FaultFlags& flags);
  /// Active rules as a bit set (bit i = kFailsafeRules[i]).
  std::uint32_t active() const { return active_; }

 private:
  std::uint32_t active_{0};
  std::array<Time, kFailsafeRules.size()> set_since_{};
  std::array<bool, kFailsafeRules.size()> was_set_{};
};

}  // namespace drystone::fsm

#pragma once
/// @file lifecycle.hpp
/// The lifecycle of a hardware component, in the style of ros2_control:
///
///   Unconfigured --configure--> Inactive --activate--> Active
///   Active --deactivate--> Inactive --cleanup--> Unconfigured
///   Inactive | Active --fault--> Fault --operator_reset--> Inactive
///
/// Inactive: states readable, commands refused. Active: commands accepted. Fault is latched until
/// an explicit operator reset; the component decides whether the reset may succeed (its guard).
/// Every transition carries a reason and is logged. Not thread-safe.

#include <optional>
#include <string>
#include <string_view>

namespace drystone::hal {

enum class LifecycleState { kUnconfigured, kInactive, kActive, kFault };
enum class LifecycleTransition {
  kConfigure,
  kActivate,
  kDeactivate,
  kCleanup,
  kFault,
  kOperatorReset
};

std::string_view to_string(LifecycleState state);
std::string_view to_string(LifecycleTransition transition);

/// The target state of a transition from `from`, or nullopt if the table does not allow it.
std::optional<LifecycleState> lifecycle_target(LifecycleState from, LifecycleTransition transition);

class Lifecycle {
 public:
  /// component_name appears in the log lines.
  explicit Lifecycle(std::string component_name) : component_name_(std::move(component_name)) {}

  LifecycleState state() const { return state_; }
  bool is_active() const { return state_ == LifecycleState::kActive; }
  /// Reason given with the last successful transition.
  const std::string& last_reason() const { return last_reason_; }

  /// Applies the transition if the table allows it; returns false (and logs) if not.
  /// Faulting an already faulted component is a no-op that returns true.
  [[nodiscard]] bool apply(LifecycleTransition transition, std::string_view reason);

 private:
  std::string component_name_;
  LifecycleState state_{LifecycleState::kUnconfigured};
  std::string last_reason_;
};

}  // namespace drystone::hal

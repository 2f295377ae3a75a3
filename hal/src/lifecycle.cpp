#include "drystone/hal/lifecycle.hpp"

#include <spdlog/spdlog.h>

namespace drystone::hal {

std::string_view to_string(LifecycleState state) {
  switch (state) {
    case LifecycleState::kUnconfigured:
      return "Unconfigured";
    case LifecycleState::kInactive:
      return "Inactive";
    case LifecycleState::kActive:
      return "Active";
    case LifecycleState::kFault:
      return "Fault";
  }
  return "?";
}

std::string_view to_string(LifecycleTransition transition) {
  switch (transition) {
    case LifecycleTransition::kConfigure:
      return "configure";
    case LifecycleTransition::kActivate:
      return "activate";
    case LifecycleTransition::kDeactivate:
      return "deactivate";
    case LifecycleTransition::kCleanup:
      return "cleanup";
    case LifecycleTransition::kFault:
      return "fault";
    case LifecycleTransition::kOperatorReset:
      return "operator_reset";
  }
  return "?";
}

// The whole transition table, in one place.
std::optional<LifecycleState> lifecycle_target(LifecycleState from,
                                               LifecycleTransition transition) {
  using S = LifecycleState;
  using T = LifecycleTransition;
  switch (transition) {
    case T::kConfigure:
      return from == S::kUnconfigured ? std::optional(S::kInactive) : std::nullopt;
    case T::kActivate:
      return from == S::kInactive ? std::optional(S::kActive) : std::nullopt;
    case T::kDeactivate:
      return from == S::kActive ? std::optional(S::kInactive) : std::nullopt;
    case T::kCleanup:
      return from == S::kInactive ? std::optional(S::kUnconfigured) : std::nullopt;
    case T::kFault:
      return from == S::kInactive || from == S::kActive || from == S::kFault
                 ? std::optional(S::kFault)
                 : std::nullopt;
    case T::kOperatorReset:
      return from == S::kFault ? std::optional(S::kInactive) : std::nullopt;
  }
  return std::nullopt;
}

bool Lifecycle::apply(LifecycleTransition transition, std::string_view reason) {
  const auto target = lifecycle_target(state_, transition);
  if (!target) {
    spdlog::warn("{}: lifecycle transition {} refused in state {} ({})", component_name_,
                 to_string(transition), to_string(state_), reason);
    return false;
  }
  if (state_ == LifecycleState::kFault && *target == LifecycleState::kFault) return true;
  const auto log_level =
      *target == LifecycleState::kFault ? spdlog::level::err : spdlog::level::info;
  spdlog::log(log_level, "{}: {} -> {} ({}: {})", component_name_, to_string(state_),
              to_string(*target), to_string(transition), reason);
  state_ = *target;
  last_reason_ = std::string(reason);
  return true;
}

}  // namespace drystone::hal

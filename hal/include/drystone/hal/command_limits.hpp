#pragma once
/// @file command_limits.hpp
/// The plausibility check every Arm implementation applies before acting on a joint command:
/// joint (position) limits, velocity limits and rate limits (acceleration for velocity commands,
/// velocity for streamed position setpoints). Shared by HeapCanDriver and the HAL mock so both
/// refuse exactly the same commands.

#include <optional>

#include "drystone/hal/arm.hpp"

namespace drystone::hal {

/// measured: the current (valid) joint state. previous: the last accepted command, if it was in
/// the same mode and recent (the caller decides); dt_s: time since it, or the nominal command
/// period when there is none. Continuous joints (limit.continuous, cabin slew, grapple yaw) have
/// no position limit and wrap.
CommandStatus check_joint_command(const JointCommand& command, const JointState& measured,
                                  const model::JointLimits& limits,
                                  const std::optional<JointCommand>& previous, double dt_s);

}  // namespace drystone::hal

#include "drystone/hal/command_limits.hpp"

#include <cmath>

#include "drystone/hal/heap_protocol.hpp"

namespace drystone::hal {

namespace {
// Absorbs floating-point noise of setpoints computed exactly at a limit.
constexpr double kLimitSlack = 1e-9;
}  // namespace

CommandStatus check_joint_command(const JointCommand& command, const JointState& measured,
                                  const model::JointLimits& limits,
                                  const std::optional<JointCommand>& previous, double dt_s) {
  for (double v : command.setpoint) {
    if (!std::isfinite(v)) return CommandStatus::kNotFinite;
  }
  const bool follows = previous.has_value() && previous->mode == command.mode;
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const model::JointLimit& limit = limits[j];
    const bool continuous = limit.continuous || j == model::index(model::JointId::kCabinSlew) ||
                            j == model::index(model::JointId::kGrappleYaw);
    const double setpoint = command.setpoint[j];
    if (command.mode == JointCommandMode::kPosition) {
      if (!continuous &&
          (setpoint < limit.lower - kLimitSlack || setpoint > limit.upper + kLimitSlack)) {
        return CommandStatus::kPositionLimit;
      }
      const double reference = follows ? previous->setpoint[j] : measured.position[j];
      const double step = continuous ? wrap_angle(setpoint - reference) : setpoint - reference;
      // A streamed position setpoint must be reachable at max_velocity within one period.
      if (std::abs(step) > limit.max_velocity * dt_s + kLimitSlack)
        return CommandStatus::kRateLimit;
    } else {
      if (std::abs(setpoint) > limit.max_velocity + kLimitSlack)
        return CommandStatus::kVelocityLimit;
      if (!continuous && ((measured.position[j] <= limit.lower && setpoint < 0.0) ||
                          (measured.position[j] >= limit.upper && setpoint > 0.0))) {
        return CommandStatus::kPositionLimit;
      }
      const double reference = follows ? previous->setpoint[j] : measured.velocity[j];
      if (std::abs(setpoint - reference) > limit.max_acceleration * dt_s + kLimitSlack) {
        return CommandStatus::kRateLimit;
      }
    }
  }
  return CommandStatus::kAccepted;
}

}  // namespace drystone::hal

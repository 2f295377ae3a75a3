#pragma once
/// @file arm.hpp
/// The excavator arm: joint states and joint commands for the 7 joints of model/joints.hpp.
///
/// Units: rad, rad/s for revolute joints; m, m/s for the telescope. Continuous joints (cabin slew,
/// grapple yaw) report positions wrapped to [-pi, pi].

#include <string_view>

#include "drystone/hal/time.hpp"
#include "drystone/model/joints.hpp"

namespace drystone::hal {

enum class JointCommandMode { kVelocity = 0, kPosition = 1 };

/// One setpoint per joint, all in the same mode.
struct JointCommand {
  JointCommandMode mode{JointCommandMode::kVelocity};
  model::JointVector setpoint{};  ///< rad|m (position mode) or rad/s|m/s (velocity mode)
};

struct JointState {
  Time stamp{0};  ///< time the newest contributing frame/sample was accepted
  model::JointVector position{};
  model::JointVector velocity{};
  bool valid{false};  ///< false until every part was received, and again when any part is stale
};

/// Why a command was accepted or refused. Refused commands are never sent to the machine.
enum class CommandStatus {
  kAccepted,
  kNotActive,      ///< component not in LifecycleState::kActive
  kNotFinite,      ///< NaN/inf setpoint
  kPositionLimit,  ///< position setpoint outside [lower, upper], or velocity pushing outward at a
                   ///< limit
  kVelocityLimit,  ///< |velocity| > max_velocity
  kRateLimit,   ///< change since the previous command exceeds the acceleration (or velocity) limit
  kValueLimit,  ///< a non-joint value (grapple opening/pressure) outside its limit
  kCommunicationLost,  ///< machine heartbeat/states stale
  kTransportError,     ///< the CAN bus refused the frame
};

std::string_view to_string(CommandStatus status);

/// Arm interface. Implementations: HeapCanDriver (CAN), MockArm (in-memory).
/// Thread-safety: not thread-safe; call from the control loop thread.
class Arm {
 public:
  virtual ~Arm() = default;
  virtual JointState joint_state() const = 0;
  /// Validates against limits() and, if accepted, sends it. now: the caller's current time.
  [[nodiscard]] virtual CommandStatus command_joints(const JointCommand& command, Time now) = 0;
  virtual const model::JointLimits& joint_limits() const = 0;
};

}  // namespace drystone::hal

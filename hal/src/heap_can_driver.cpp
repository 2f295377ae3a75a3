#include "drystone/hal/heap_can_driver.hpp"

#include "drystone/hal/command_limits.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <stdexcept>

namespace drystone::hal {

namespace {

// Bounded drain: a flooded bus must not starve the control loop of its other work.
constexpr int kMaxFramesPerUpdate = 4096;

void check_limits(const model::JointLimits& limits) {
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const auto& l = limits[j];
    const std::string joint(model::kJointNames[j]);
    if (!(l.max_velocity > 0.0)) {
      throw std::invalid_argument("HeapDriverConfig.joint_limits[" + joint + "].max_velocity = " +
                                  std::to_string(l.max_velocity) + " must be > 0");
    }
    if (!(l.max_acceleration > 0.0)) {
      throw std::invalid_argument("HeapDriverConfig.joint_limits[" + joint +
                                  "].max_acceleration = " + std::to_string(l.max_acceleration) +
                                  " must be > 0");
    }
    if (!l.continuous && !(l.lower <= l.upper)) {
      throw std::invalid_argument("HeapDriverConfig.joint_limits[" + joint + "]: lower " +
                                  std::to_string(l.lower) + " > upper " + std::to_string(l.upper));
    }
  }
}

}  // namespace

HeapCanDriver::HeapCanDriver(CanBus& bus, const Dbc& dbc, HeapDriverConfig config)
    : bus_(bus), config_(config), protocol_(dbc, config.protocol) {
  check_limits(config_.joint_limits);
}

IoStatus HeapCanDriver::send(const CanFrame& frame) {
  const IoStatus status = bus_.send(frame);
  if (status == IoStatus::Ok) {
    ++frames_sent_;
  } else if (status == IoStatus::Error) {
    flags_.transport_error = true;
    spdlog::error("heap_can_driver: send {} failed: {}", to_string(frame), bus_.last_error());
  }
  return status;
}

bool HeapCanDriver::configure(Time now) {
  protocol_.start(now);
  configured_at_ = now;
  now_ = now;
  last_heartbeat_sent_.reset();
  return lifecycle_.apply(LifecycleTransition::kConfigure, "driver configured on " + bus_.name());
}

bool HeapCanDriver::activate(Time now) {
  evaluate_faults(now);
  if (lifecycle_.state() != LifecycleState::kInactive) {
    return lifecycle_.apply(LifecycleTransition::kActivate,
                            "activate requested");  // refused, logged
  }
  std::string blocker;
  if (flags_.communication_lost)
    blocker = "communication lost";
  else if (flags_.integrity_fault)
    blocker = "integrity fault";
  else if (flags_.estop_active)
    blocker = "E-stop active";
  else if (flags_.machine_fault)
    blocker = "machine in fault";
  else if (!protocol_.joint_state(now).valid)
    blocker = "joint states not fresh";
  else if (!protocol_.machine_status(now).valid)
    blocker = "machine status not fresh";
  if (!blocker.empty()) {
    spdlog::warn("heap_can_driver: activate refused: {}", blocker);
    return false;
  }
  last_command_time_.reset();
  return lifecycle_.apply(LifecycleTransition::kActivate, "communication fresh, E-stop released");
}

bool HeapCanDriver::deactivate(Time now) {
  now_ = now;
  return lifecycle_.apply(LifecycleTransition::kDeactivate, "deactivate requested");
}

bool HeapCanDriver::operator_reset(Time now) {
  if (lifecycle_.state() != LifecycleState::kFault) {
    return lifecycle_.apply(LifecycleTransition::kOperatorReset, "operator reset requested");
  }
  protocol_.e2e().reset_integrity_fault();
  flags_.transport_error = false;
  evaluate_faults(now);
  if (flags_.communication_lost || flags_.estop_active || flags_.machine_fault) {
    spdlog::warn("heap_can_driver: operator reset refused: cause still present");
    return false;
  }
  return lifecycle_.apply(LifecycleTransition::kOperatorReset, "operator reset, causes cleared");
}

void HeapCanDriver::update(Time now) {
  now_ = now;
  if (lifecycle_.state() == LifecycleState::kUnconfigured) return;
  bool receive_error = false;
  for (int i = 0; i < kMaxFramesPerUpdate; ++i) {
    CanFrame frame;
    const IoStatus status = bus_.receive(frame);
    if (status == IoStatus::WouldBlock) break;
    if (status == IoStatus::Error) {
      receive_error = true;
      spdlog::error("heap_can_driver: receive failed: {}", bus_.last_error());
      break;
    }
    const FrameVerdict verdict = protocol_.handle(frame, now);
    if (verdict != FrameVerdict::kAccepted && verdict != FrameVerdict::kUnknownId) {
      spdlog::debug("heap_can_driver: dropped {} ({})", to_string(frame), to_string(verdict));
    }
  }
  flags_.transport_error = receive_error;
  protocol_.update(now);

  const Duration cycle = std::chrono::milliseconds(
      protocol_.e2e().dbc().message(heap_dbc::kControllerHeartbeat).cycle_time_ms);
  if (!last_heartbeat_sent_ || now - *last_heartbeat_sent_ >= cycle) {
    CanFrame heartbeat;
    if (protocol_.encode_heartbeat(now - configured_at_, lifecycle_.state(), heartbeat) ==
        CodecStatus::kOk) {
      (void)send(heartbeat);  // a lost heartbeat shows up at the machine's deadman
    }
    last_heartbeat_sent_ = (!last_heartbeat_sent_ || now - *last_heartbeat_sent_ >= 2 * cycle)
                               ? now
                               : *last_heartbeat_sent_ + cycle;
  }
  evaluate_faults(now);
}

void HeapCanDriver::evaluate_faults(Time now) {
  now_ = std::max(now_, now);
  const MachineStatus status = protocol_.machine_status(now);
  flags_.communication_lost = protocol_.communication_lost(now);
  flags_.integrity_fault = protocol_.e2e().integrity_fault();
  flags_.estop_active = status.valid && status.estop_active;
  flags_.machine_fault = status.valid && status.mode == MachineMode::kFault;
  flags_.machine_reports_controller_timeout = status.valid && status.controller_timeout;

  const LifecycleState state = lifecycle_.state();
  if (state != LifecycleState::kInactive && state != LifecycleState::kActive) return;
  std::string reason;
  if (flags_.communication_lost) {
    reason = "communication lost: oldest machine message " +
             std::to_string(to_seconds(protocol_.oldest_state_age(now)) * 1e3) + " ms old";
  } else if (flags_.integrity_fault) {
    reason = "integrity fault: repeated bad frames";
  } else if (flags_.estop_active) {
    reason = "machine E-stop";
  } else if (flags_.machine_fault) {
    reason = "machine fault code " + std::to_string(status.fault_code);
  }
  if (!reason.empty()) (void)lifecycle_.apply(LifecycleTransition::kFault, reason);
}

JointState HeapCanDriver::joint_state() const {
  return protocol_.joint_state(now_);
}
GrappleState HeapCanDriver::grapple_state() const {
  return protocol_.grapple_state(now_);
}
MachinePose HeapCanDriver::machine_pose() const {
  return protocol_.machine_pose(now_);
}
MachineStatus HeapCanDriver::machine_status() const {
  return protocol_.machine_status(now_);
}

CommandStatus HeapCanDriver::validate(const JointCommand& command, Time now) const {
  const JointState measured = protocol_.joint_state(now);
  if (!measured.valid) return CommandStatus::kCommunicationLost;
  const bool recent = last_command_time_ && now >= *last_command_time_ &&
                      now - *last_command_time_ <= config_.protocol.deadman;
  const double dt =
      recent ? to_seconds(now - *last_command_time_) : to_seconds(config_.nominal_command_period);
  return check_joint_command(command, measured, config_.joint_limits,
                             recent ? std::optional(last_command_) : std::nullopt, dt);
}

CommandStatus HeapCanDriver::command_joints(const JointCommand& command, Time now) {
  if (!lifecycle_.is_active()) return CommandStatus::kNotActive;
  if (protocol_.communication_lost(now)) return CommandStatus::kCommunicationLost;
  const CommandStatus status = validate(command, now);
  if (status != CommandStatus::kAccepted) {
    spdlog::debug("heap_can_driver: joint command refused: {}", to_string(status));
    return status;
  }
  std::array<CanFrame, 3> frames;
  if (protocol_.encode_arm_command(command, frames) != CodecStatus::kOk)
    return CommandStatus::kValueLimit;
  for (const auto& f : frames) {
    if (send(f) != IoStatus::Ok) return CommandStatus::kTransportError;
  }
  last_command_ = command;
  last_command_time_ = now;
  return CommandStatus::kAccepted;
}

CommandStatus HeapCanDriver::command_grapple(const GrappleCommand& command, Time now) {
  if (!lifecycle_.is_active()) return CommandStatus::kNotActive;
  if (protocol_.communication_lost(now)) return CommandStatus::kCommunicationLost;
  if (!std::isfinite(command.target_opening) || !std::isfinite(command.closing_pressure)) {
    return CommandStatus::kNotFinite;
  }
  if (command.target_opening < 0.0 || command.target_opening > config_.grapple_limits.max_opening ||
      command.closing_pressure < 0.0 ||
      command.closing_pressure > config_.grapple_limits.max_closing_pressure) {
    return CommandStatus::kValueLimit;
  }
  CanFrame frame;
  if (protocol_.encode_grapple_command(command, frame) != CodecStatus::kOk)
    return CommandStatus::kValueLimit;
  return send(frame) == IoStatus::Ok ? CommandStatus::kAccepted : CommandStatus::kTransportError;
}

IoStatus HeapCanDriver::raise_alert(const Alert& alert, Time now) {
  CanFrame frame;
  if (protocol_.encode_alert(alert, frame) != CodecStatus::kOk) return IoStatus::Error;
  spdlog::warn("heap_can_driver: alert {} (code {}, severity {}): {}", alert.id, alert.code,
               static_cast<int>(alert.severity), alert.text);
  return send(frame);
}

std::optional<OperatorAck> HeapCanDriver::take_acknowledgement() {
  return protocol_.take_acknowledgement();
}

}  // namespace drystone::hal

#include "drystone/hal/heap_protocol.hpp"

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <numbers>

#include "drystone/model/assert.hpp"

namespace drystone::hal {

namespace {

struct JointSignalNames {
  std::string_view position_message;
  std::string_view position;
  std::string_view velocity_message;
  std::string_view velocity;
  std::size_t command_part;
  std::string_view setpoint;
};

// Indexed by model::JointId; the only place that maps joints to DBC signals.
constexpr std::array<JointSignalNames, model::kJointCount> kJointSignalNames = {{
    {"JOINT_POS_1", "SlewPosition", "JOINT_VEL_1", "SlewVelocity", 0, "SlewSetpoint"},
    {"JOINT_POS_1", "BoomPosition", "JOINT_VEL_1", "BoomVelocity", 0, "BoomSetpoint"},
    {"JOINT_POS_1", "DipperPosition", "JOINT_VEL_1", "DipperVelocity", 0, "DipperSetpoint"},
    {"JOINT_POS_2", "TelescopePosition", "JOINT_VEL_2", "TelescopeVelocity", 1,
     "TelescopeSetpoint"},
    {"JOINT_POS_2", "GrapplePitchPosition", "JOINT_VEL_2", "GrapplePitchVelocity", 1,
     "GrapplePitchSetpoint"},
    {"JOINT_POS_2", "GrappleRollPosition", "JOINT_VEL_2", "GrappleRollVelocity", 1,
     "GrappleRollSetpoint"},
    {"JOINT_YAW", "GrappleYawPosition", "JOINT_YAW", "GrappleYawVelocity", 2, "GrappleYawSetpoint"},
}};

bool is_continuous(std::size_t joint) {
  return joint == model::index(model::JointId::kCabinSlew) ||
         joint == model::index(model::JointId::kGrappleYaw);
}

// Missing messages/signals are configuration errors: stop start-up naming them.
const MessageDef* require(const Dbc& dbc, std::string_view message,
                          std::initializer_list<std::string_view> signals) {
  const MessageDef& m = dbc.message(message);
  for (auto s : signals) {
    if (m.find_signal(s) == nullptr) {
      throw DbcError(dbc.source_name(), m.source_line,
                     "message " + m.name + " lacks required signal " + std::string(s));
    }
  }
  if (m.find_signal("Counter") == nullptr) {
    throw DbcError(dbc.source_name(), m.source_line,
                   "message " + m.name + " must be protected (Counter and Crc8 signals)");
  }
  return &m;
}

std::array<JointSignals, model::kJointCount> resolve_joints(const Dbc& dbc) {
  std::array<JointSignals, model::kJointCount> joints{};
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    const auto& n = kJointSignalNames[i];
    joints[i].position_message = require(dbc, n.position_message, {n.position});
    joints[i].position = joints[i].position_message->find_signal(n.position);
    joints[i].velocity_message = require(dbc, n.velocity_message, {n.velocity});
    joints[i].velocity = joints[i].velocity_message->find_signal(n.velocity);
    joints[i].command_part = n.command_part;
    const MessageDef* cmd = require(dbc, heap_dbc::kArmCommand[n.command_part], {n.setpoint});
    joints[i].setpoint = cmd->find_signal(n.setpoint);
  }
  return joints;
}

// Encodes one signal, keeping the first failure in `status`.
void put(const MessageDef& m, std::string_view signal, double value, CanFrame& frame,
         CodecStatus& status) {
  if (status != CodecStatus::kOk) return;
  status = m.find_signal(signal)->encode(value, frame.bytes());
}

double get(const MessageDef& m, std::string_view signal, const CanFrame& frame) {
  return m.find_signal(signal)->decode(frame.bytes());
}

bool same_message(const MessageDef* m, const CanFrame& frame) {
  return m->id == frame.id && m->extended == frame.extended;
}

// Intrinsic Z-Y-X (yaw, pitch, roll), the convention of CABIN_POSE_ORIENTATION.
Eigen::Vector3d roll_pitch_yaw(const Eigen::Matrix3d& r) {
  const double pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  return {std::atan2(r(2, 1), r(2, 2)), pitch, std::atan2(r(1, 0), r(0, 0))};
}

Eigen::Matrix3d rotation_from_rpy(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

}  // namespace

double wrap_angle(double angle) {
  if (!std::isfinite(angle)) return angle;
  double wrapped = std::remainder(angle, 2.0 * std::numbers::pi);
  if (wrapped < -std::numbers::pi) wrapped += 2.0 * std::numbers::pi;
  return wrapped;
}

// ---- controller side
// -------------------------------------------------------------------------------

ControllerSideProtocol::ControllerSideProtocol(const Dbc& dbc)
    : ControllerSideProtocol(dbc, ProtocolConfig::from_dbc(dbc)) {}

HeapMessages::HeapMessages(const Dbc& dbc) {
  for (std::size_t i = 0; i < 3; ++i)
    arm_command[i] = require(dbc, heap_dbc::kArmCommand[i], {"CommandMode"});
  for (std::size_t i = 0; i < 5; ++i) joint_state[i] = require(dbc, heap_dbc::kJointState[i], {});
  grapple_command =
      require(dbc, heap_dbc::kGrappleCommand, {"GrappleMode", "TargetOpening", "ClosingPressure"});
  controller_heartbeat =
      require(dbc, heap_dbc::kControllerHeartbeat, {"ControllerUptime", "ControllerState"});
  operator_alert = require(dbc, heap_dbc::kOperatorAlert, {"AlertId", "Severity", "AlertCode"});
  machine_heartbeat = require(dbc, heap_dbc::kMachineHeartbeat, {"MachineUptime"});
  machine_status = require(dbc, heap_dbc::kMachineStatus,
                           {"EstopActive", "PilotPressureEnabled", "ControllerTimeout",
                            "MachineMode", "FaultCode", "SystemPressure"});
  grapple_state = require(dbc, heap_dbc::kGrappleState,
                          {"Opening", "MeasuredPressure", "Holding", "ActiveMode"});
  grapple_load = require(dbc, heap_dbc::kGrappleLoad, {"ForceX", "ForceY", "ForceZ"});
  pose_position = require(dbc, heap_dbc::kPosePosition, {"East", "North", "Up"});
  pose_orientation =
      require(dbc, heap_dbc::kPoseOrientation, {"Roll", "Pitch", "Yaw", "PoseValid", "GnssFix"});
  operator_ack = require(dbc, heap_dbc::kOperatorAck, {"AlertId", "AckKind"});
}

ControllerSideProtocol::ControllerSideProtocol(const Dbc& dbc, ProtocolConfig config)
    : dbc_(dbc),
      e2e_(dbc, heap_dbc::kControllerNode, config),
      joints_(resolve_joints(dbc)),
      m_(dbc) {
  supervised_ = {m_.machine_heartbeat, m_.machine_status, m_.grapple_state,
                 m_.grapple_load,      m_.pose_position,  m_.pose_orientation};
  supervised_.insert(supervised_.end(), m_.joint_state.begin(), m_.joint_state.end());
}

CodecStatus ControllerSideProtocol::encode_arm_command(const JointCommand& command,
                                                       std::array<CanFrame, 3>& frames) {
  std::array<CanFrame, 3> out;
  CodecStatus status = CodecStatus::kOk;
  for (std::size_t p = 0; p < 3; ++p) {
    out[p] = E2eEndpoint::blank_frame(*m_.arm_command[p]);
    put(*m_.arm_command[p], "CommandMode", static_cast<double>(command.mode), out[p], status);
  }
  for (std::size_t j = 0; j < model::kJointCount && status == CodecStatus::kOk; ++j) {
    double value = command.setpoint[j];
    if (command.mode == JointCommandMode::kPosition && is_continuous(j)) value = wrap_angle(value);
    status = joints_[j].setpoint->encode(value, out[joints_[j].command_part].bytes());
  }
  if (status != CodecStatus::kOk) return status;
  for (std::size_t p = 0; p < 3; ++p) e2e_.protect(*m_.arm_command[p], out[p]);
  frames = out;
  return CodecStatus::kOk;
}

CodecStatus ControllerSideProtocol::encode_grapple_command(const GrappleCommand& command,
                                                           CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.grapple_command);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.grapple_command, "GrappleMode", static_cast<double>(command.mode), out, status);
  put(*m_.grapple_command, "TargetOpening", command.target_opening, out, status);
  put(*m_.grapple_command, "ClosingPressure", command.closing_pressure, out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.grapple_command, out);
  frame = out;
  return status;
}

CodecStatus ControllerSideProtocol::encode_heartbeat(Duration uptime, LifecycleState state,
                                                     CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.controller_heartbeat);
  CodecStatus status = CodecStatus::kOk;
  // The uptime field wraps after ~49.7 days; it is informative, the counter carries liveness.
  const double uptime_s = std::fmod(to_seconds(uptime), 4294967.296);
  put(*m_.controller_heartbeat, "ControllerUptime", uptime_s, out, status);
  put(*m_.controller_heartbeat, "ControllerState", static_cast<double>(state), out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.controller_heartbeat, out);
  frame = out;
  return status;
}

CodecStatus ControllerSideProtocol::encode_alert(const Alert& alert, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.operator_alert);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.operator_alert, "AlertId", alert.id, out, status);
  put(*m_.operator_alert, "Severity", static_cast<double>(alert.severity), out, status);
  put(*m_.operator_alert, "AlertCode", alert.code, out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.operator_alert, out);
  frame = out;
  return status;
}

FrameVerdict ControllerSideProtocol::handle(const CanFrame& frame, Time now) {
  const FrameVerdict verdict = e2e_.check(frame, now);
  if (verdict != FrameVerdict::kAccepted) return verdict;
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const JointSignals& js = joints_[j];
    if (same_message(js.position_message, frame))
      joints_decoded_.position[j] = js.position->decode(frame.bytes());
    if (same_message(js.velocity_message, frame))
      joints_decoded_.velocity[j] = js.velocity->decode(frame.bytes());
  }
  if (same_message(m_.machine_status, frame)) {
    status_decoded_.estop_active = get(*m_.machine_status, "EstopActive", frame) != 0.0;
    status_decoded_.pilot_pressure_enabled =
        get(*m_.machine_status, "PilotPressureEnabled", frame) != 0.0;
    status_decoded_.controller_timeout = get(*m_.machine_status, "ControllerTimeout", frame) != 0.0;
    status_decoded_.mode = static_cast<MachineMode>(get(*m_.machine_status, "MachineMode", frame));
    status_decoded_.fault_code =
        static_cast<std::uint8_t>(get(*m_.machine_status, "FaultCode", frame));
    status_decoded_.system_pressure = get(*m_.machine_status, "SystemPressure", frame);
  } else if (same_message(m_.grapple_state, frame)) {
    grapple_decoded_.opening = get(*m_.grapple_state, "Opening", frame);
    grapple_decoded_.pressure = get(*m_.grapple_state, "MeasuredPressure", frame);
    grapple_decoded_.holding = get(*m_.grapple_state, "Holding", frame) != 0.0;
    grapple_decoded_.active_mode =
        static_cast<GrappleMode>(get(*m_.grapple_state, "ActiveMode", frame));
  } else if (same_message(m_.grapple_load, frame)) {
    grapple_decoded_.load_N = {get(*m_.grapple_load, "ForceX", frame),
                               get(*m_.grapple_load, "ForceY", frame),
                               get(*m_.grapple_load, "ForceZ", frame)};
  } else if (same_message(m_.pose_position, frame)) {
    position_decoded_ = {get(*m_.pose_position, "East", frame),
                         get(*m_.pose_position, "North", frame),
                         get(*m_.pose_position, "Up", frame)};
  } else if (same_message(m_.pose_orientation, frame)) {
    rpy_decoded_ = {get(*m_.pose_orientation, "Roll", frame),
                    get(*m_.pose_orientation, "Pitch", frame),
                    get(*m_.pose_orientation, "Yaw", frame)};
    pose_valid_flag_ = get(*m_.pose_orientation, "PoseValid", frame) != 0.0;
    fix_decoded_ = static_cast<GnssFix>(get(*m_.pose_orientation, "GnssFix", frame));
  } else if (same_message(m_.operator_ack, frame)) {
    OperatorAck ack;
    ack.alert_id = static_cast<std::uint16_t>(get(*m_.operator_ack, "AlertId", frame));
    ack.kind = static_cast<AckKind>(get(*m_.operator_ack, "AckKind", frame));
    ack.stamp = now;
    acks_.push_back(ack);
  }
  return verdict;
}

JointState ControllerSideProtocol::joint_state(Time now) const {
  JointState state = joints_decoded_;
  state.valid = true;
  Time newest{0};
  for (const MessageDef* m : m_.joint_state) {
    state.valid = state.valid && e2e_.fresh(*m, now);
    if (auto t = e2e_.last_accepted(*m)) newest = std::max(newest, *t);
  }
  state.stamp = newest;
  return state;
}

GrappleState ControllerSideProtocol::grapple_state(Time now) const {
  GrappleState state = grapple_decoded_;
  state.valid = e2e_.fresh(*m_.grapple_state, now);
  state.stamp = e2e_.last_accepted(*m_.grapple_state).value_or(Time{0});
  state.load_valid = e2e_.fresh(*m_.grapple_load, now);
  if (!state.load_valid) state.load_N.setZero();
  return state;
}

MachinePose ControllerSideProtocol::machine_pose(Time now) const {
  MachinePose pose;
  pose.cabin_in_site.linear() = rotation_from_rpy(rpy_decoded_);
  pose.cabin_in_site.translation() = position_decoded_;
  pose.fix = fix_decoded_;
  pose.valid = pose_valid_flag_ && e2e_.fresh(*m_.pose_position, now) &&
               e2e_.fresh(*m_.pose_orientation, now);
  pose.stamp = std::max(e2e_.last_accepted(*m_.pose_position).value_or(Time{0}),
                        e2e_.last_accepted(*m_.pose_orientation).value_or(Time{0}));
  return pose;
}

MachineStatus ControllerSideProtocol::machine_status(Time now) const {
  MachineStatus status = status_decoded_;
  status.valid = e2e_.fresh(*m_.machine_status, now);
  status.stamp = e2e_.last_accepted(*m_.machine_status).value_or(Time{0});
  return status;
}

std::optional<OperatorAck> ControllerSideProtocol::take_acknowledgement() {
  if (acks_.empty()) return std::nullopt;
  OperatorAck ack = acks_.front();
  acks_.pop_front();
  return ack;
}

Duration ControllerSideProtocol::oldest_state_age(Time now) const {
  Duration oldest{0};
  for (const MessageDef* m : supervised_) oldest = std::max(oldest, e2e_.age(*m, now));
  return oldest;
}

bool ControllerSideProtocol::communication_lost(Time now) const {
  return oldest_state_age(now) > e2e_.config().deadman;
}

// ---- machine side
// ----------------------------------------------------------------------------------

MachineSideProtocol::MachineSideProtocol(const Dbc& dbc)
    : MachineSideProtocol(dbc, ProtocolConfig::from_dbc(dbc)) {}

MachineSideProtocol::MachineSideProtocol(const Dbc& dbc, ProtocolConfig config)
    : dbc_(dbc), e2e_(dbc, heap_dbc::kMachineNode, config), joints_(resolve_joints(dbc)), m_(dbc) {}

CodecStatus MachineSideProtocol::encode_joint_state(const JointState& state,
                                                    std::array<CanFrame, 5>& frames) {
  std::array<CanFrame, 5> out;
  for (std::size_t i = 0; i < 5; ++i) out[i] = E2eEndpoint::blank_frame(*m_.joint_state[i]);
  auto frame_of = [&](const MessageDef* m) -> CanFrame& {
    for (std::size_t i = 0; i < 5; ++i) {
      if (m_.joint_state[i] == m) return out[i];
    }
    DRYSTONE_DEMAND(false, "joint signal in a message outside the joint-state group");
    return out[0];
  };
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const double position = is_continuous(j) ? wrap_angle(state.position[j]) : state.position[j];
    CodecStatus status =
        joints_[j].position->encode(position, frame_of(joints_[j].position_message).bytes());
    if (status == CodecStatus::kOk) {
      status = joints_[j].velocity->encode(state.velocity[j],
                                           frame_of(joints_[j].velocity_message).bytes());
    }
    if (status != CodecStatus::kOk) return status;
  }
  for (std::size_t i = 0; i < 5; ++i) e2e_.protect(*m_.joint_state[i], out[i]);
  frames = out;
  return CodecStatus::kOk;
}

CodecStatus MachineSideProtocol::encode_grapple_state(const GrappleState& state, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.grapple_state);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.grapple_state, "Opening", state.opening, out, status);
  put(*m_.grapple_state, "MeasuredPressure", state.pressure, out, status);
  put(*m_.grapple_state, "Holding", state.holding ? 1.0 : 0.0, out, status);
  put(*m_.grapple_state, "ActiveMode", static_cast<double>(state.active_mode), out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.grapple_state, out);
  frame = out;
  return status;
}

CodecStatus MachineSideProtocol::encode_grapple_load(const GrappleState& state, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.grapple_load);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.grapple_load, "ForceX", std::round(state.load_N.x()), out, status);
  put(*m_.grapple_load, "ForceY", std::round(state.load_N.y()), out, status);
  put(*m_.grapple_load, "ForceZ", std::round(state.load_N.z()), out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.grapple_load, out);
  frame = out;
  return status;
}

CodecStatus MachineSideProtocol::encode_machine_pose(const MachinePose& pose,
                                                     std::array<CanFrame, 2>& frames) {
  std::array<CanFrame, 2> out{E2eEndpoint::blank_frame(*m_.pose_position),
                              E2eEndpoint::blank_frame(*m_.pose_orientation)};
  CodecStatus status = CodecStatus::kOk;
  const Eigen::Vector3d p = pose.cabin_in_site.translation();
  put(*m_.pose_position, "East", p.x(), out[0], status);
  put(*m_.pose_position, "North", p.y(), out[0], status);
  put(*m_.pose_position, "Up", p.z(), out[0], status);
  const Eigen::Vector3d rpy = roll_pitch_yaw(pose.cabin_in_site.linear());
  put(*m_.pose_orientation, "Roll", rpy.x(), out[1], status);
  put(*m_.pose_orientation, "Pitch", rpy.y(), out[1], status);
  put(*m_.pose_orientation, "Yaw", rpy.z(), out[1], status);
  put(*m_.pose_orientation, "PoseValid", pose.valid ? 1.0 : 0.0, out[1], status);
  put(*m_.pose_orientation, "GnssFix", static_cast<double>(pose.fix), out[1], status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.pose_position, out[0]);
  e2e_.protect(*m_.pose_orientation, out[1]);
  frames = out;
  return status;
}

CodecStatus MachineSideProtocol::encode_machine_status(const MachineStatus& s, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.machine_status);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.machine_status, "EstopActive", s.estop_active ? 1.0 : 0.0, out, status);
  put(*m_.machine_status, "PilotPressureEnabled", s.pilot_pressure_enabled ? 1.0 : 0.0, out,
      status);
  put(*m_.machine_status, "ControllerTimeout", s.controller_timeout ? 1.0 : 0.0, out, status);
  put(*m_.machine_status, "MachineMode", static_cast<double>(s.mode), out, status);
  put(*m_.machine_status, "FaultCode", s.fault_code, out, status);
  put(*m_.machine_status, "SystemPressure", s.system_pressure, out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.machine_status, out);
  frame = out;
  return status;
}

CodecStatus MachineSideProtocol::encode_heartbeat(Duration uptime, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.machine_heartbeat);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.machine_heartbeat, "MachineUptime", std::fmod(to_seconds(uptime), 4294967.296), out,
      status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.machine_heartbeat, out);
  frame = out;
  return status;
}

CodecStatus MachineSideProtocol::encode_acknowledgement(const OperatorAck& ack, CanFrame& frame) {
  CanFrame out = E2eEndpoint::blank_frame(*m_.operator_ack);
  CodecStatus status = CodecStatus::kOk;
  put(*m_.operator_ack, "AlertId", ack.alert_id, out, status);
  put(*m_.operator_ack, "AckKind", static_cast<double>(ack.kind), out, status);
  if (status != CodecStatus::kOk) return status;
  e2e_.protect(*m_.operator_ack, out);
  frame = out;
  return status;
}

bool MachineSideProtocol::append_due_frames(Time now, const MachineSnapshot& snapshot,
                                            std::vector<CanFrame>& out) {
  // One entry per group of messages encoded together; the group's first message sets the cycle.
  if (!emitted_once_) {
    last_emitted_ = {{m_.machine_heartbeat, now},
                     {m_.machine_status, now},
                     {m_.joint_state[0], now},
                     {m_.grapple_state, now},
                     {m_.pose_position, now}};
  }
  bool all_ok = true;
  for (auto& [message, last] : last_emitted_) {
    const Duration cycle = std::chrono::milliseconds(message->cycle_time_ms);
    if (emitted_once_ && now - last < cycle) continue;
    // Keep the cadence without drift, but never try to catch up on missed cycles.
    if (emitted_once_) last = (now - last >= 2 * cycle) ? now : last + cycle;
    CodecStatus status = CodecStatus::kOk;
    if (message == m_.machine_heartbeat) {
      CanFrame f;
      status = encode_heartbeat(snapshot.uptime, f);
      if (status == CodecStatus::kOk) out.push_back(f);
    } else if (message == m_.machine_status) {
      CanFrame f;
      status = encode_machine_status(snapshot.status, f);
      if (status == CodecStatus::kOk) out.push_back(f);
    } else if (message == m_.joint_state[0]) {
      std::array<CanFrame, 5> f;
      status = encode_joint_state(snapshot.joints, f);
      if (status == CodecStatus::kOk) out.insert(out.end(), f.begin(), f.end());
    } else if (message == m_.grapple_state) {
      // GRAPPLE_LOAD travels with GRAPPLE_STATE (same cycle).
      CanFrame f, load;
      status = encode_grapple_state(snapshot.grapple, f);
      if (status == CodecStatus::kOk) out.push_back(f);
      const CodecStatus load_status = encode_grapple_load(snapshot.grapple, load);
      if (load_status == CodecStatus::kOk) out.push_back(load);
      if (status == CodecStatus::kOk) status = load_status;
    } else {
      std::array<CanFrame, 2> f;
      status = encode_machine_pose(snapshot.pose, f);
      if (status == CodecStatus::kOk) out.insert(out.end(), f.begin(), f.end());
    }
    all_ok = all_ok && status == CodecStatus::kOk;
  }
  emitted_once_ = true;
  return all_ok;
}

FrameVerdict MachineSideProtocol::handle(const CanFrame& frame, Time now) {
  const FrameVerdict verdict = e2e_.check(frame, now);
  if (verdict != FrameVerdict::kAccepted) return verdict;
  for (std::size_t p = 0; p < 3; ++p) {
    if (!same_message(m_.arm_command[p], frame)) continue;
    part_mode_[p] = static_cast<JointCommandMode>(get(*m_.arm_command[p], "CommandMode", frame));
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      if (joints_[j].command_part == p) setpoints_[j] = joints_[j].setpoint->decode(frame.bytes());
    }
  }
  if (same_message(m_.grapple_command, frame)) {
    grapple_decoded_.mode =
        static_cast<GrappleMode>(get(*m_.grapple_command, "GrappleMode", frame));
    grapple_decoded_.target_opening = get(*m_.grapple_command, "TargetOpening", frame);
    grapple_decoded_.closing_pressure = get(*m_.grapple_command, "ClosingPressure", frame);
  } else if (same_message(m_.controller_heartbeat, frame)) {
    controller_state_ =
        static_cast<LifecycleState>(get(*m_.controller_heartbeat, "ControllerState", frame));
  } else if (same_message(m_.operator_alert, frame)) {
    Alert alert;
    alert.id = static_cast<std::uint16_t>(get(*m_.operator_alert, "AlertId", frame));
    alert.severity = static_cast<AlertSeverity>(get(*m_.operator_alert, "Severity", frame));
    alert.code = static_cast<std::uint16_t>(get(*m_.operator_alert, "AlertCode", frame));
    alerts_.push_back(alert);
  }
  return verdict;
}

std::optional<JointCommand> MachineSideProtocol::arm_command(Time now) const {
  const Duration deadman = e2e_.config().deadman;
  for (std::size_t p = 0; p < 3; ++p) {
    if (!e2e_.last_accepted(*m_.arm_command[p]) || e2e_.age(*m_.arm_command[p], now) > deadman)
      return std::nullopt;
    if (part_mode_[p] != part_mode_[0]) return std::nullopt;
  }
  return JointCommand{part_mode_[0], setpoints_};
}

std::optional<GrappleCommand> MachineSideProtocol::grapple_command(Time now) const {
  if (!e2e_.last_accepted(*m_.grapple_command) ||
      e2e_.age(*m_.grapple_command, now) > e2e_.config().deadman) {
    return std::nullopt;
  }
  return grapple_decoded_;
}

bool MachineSideProtocol::controller_timed_out(Time now) const {
  const bool heartbeat_fresh = e2e_.last_accepted(*m_.controller_heartbeat).has_value() &&
                               e2e_.age(*m_.controller_heartbeat, now) <= e2e_.config().deadman;
  return !heartbeat_fresh || !arm_command(now).has_value();
}

std::optional<Alert> MachineSideProtocol::take_alert() {
  if (alerts_.empty()) return std::nullopt;
  Alert alert = alerts_.front();
  alerts_.pop_front();
  return alert;
}

}  // namespace drystone::hal

#pragma once
/// @file heap_protocol.hpp
/// Both ends of the HEAP CAN protocol defined by hal/dbc/heap.dbc, as codecs with validation:
/// ControllerSideProtocol (used by HeapCanDriver) and MachineSideProtocol (used by the simulated
/// HEAP, or a real machine-side gateway). Both share E2eEndpoint's checks, so they speak the same
/// bytes and enforce the same deadman.
///
/// Neither class touches a bus or a clock: encoders fill CanFrames, handle() consumes received
/// frames, and every query takes `now`. The referenced Dbc must outlive the protocol object.
/// Construction throws DbcError if the DBC lacks a message or signal the protocol needs.
/// Thread-safety: not thread-safe.

#include <array>
#include <deque>
#include <optional>
#include <string_view>
#include <vector>

#include "drystone/hal/arm.hpp"
#include "drystone/hal/can_frame.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/e2e.hpp"
#include "drystone/hal/grapple.hpp"
#include "drystone/hal/lifecycle.hpp"
#include "drystone/hal/machine_pose.hpp"
#include "drystone/hal/operator_channel.hpp"

namespace drystone::hal {

/// Message and node names in heap.dbc.
namespace heap_dbc {
inline constexpr std::string_view kControllerNode = "CONTROLLER";
inline constexpr std::string_view kMachineNode = "MACHINE";
inline constexpr std::string_view kMachineStatus = "MACHINE_STATUS";
inline constexpr std::string_view kMachineHeartbeat = "MACHINE_HEARTBEAT";
inline constexpr std::string_view kControllerHeartbeat = "CONTROLLER_HEARTBEAT";
inline constexpr std::array<std::string_view, 3> kArmCommand = {"ARM_CMD_1", "ARM_CMD_2",
                                                                "ARM_CMD_3"};
inline constexpr std::string_view kGrappleCommand = "GRAPPLE_CMD";
inline constexpr std::array<std::string_view, 5> kJointState = {
    "JOINT_POS_1", "JOINT_POS_2", "JOINT_VEL_1", "JOINT_VEL_2", "JOINT_YAW"};
inline constexpr std::string_view kGrappleState = "GRAPPLE_STATE";
inline constexpr std::string_view kGrappleLoad = "GRAPPLE_LOAD";
inline constexpr std::string_view kPosePosition = "CABIN_POSE_POSITION";
inline constexpr std::string_view kPoseOrientation = "CABIN_POSE_ORIENTATION";
inline constexpr std::string_view kOperatorAlert = "OPERATOR_ALERT";
inline constexpr std::string_view kOperatorAck = "OPERATOR_ACK";
}  // namespace heap_dbc

/// Wraps an angle to [-pi, pi] (continuous joints and yaw are sent wrapped).
double wrap_angle(double angle);

/// Signal handles of one joint, resolved once from the DBC.
struct JointSignals {
  const MessageDef* position_message{nullptr};
  const SignalDef* position{nullptr};
  const MessageDef* velocity_message{nullptr};
  const SignalDef* velocity{nullptr};
  std::size_t command_part{0};  ///< index into heap_dbc::kArmCommand
  const SignalDef* setpoint{nullptr};
};

/// The controller's end: encodes commands/heartbeat/alerts, validates and decodes machine frames.
/// The protocol's messages, looked up in a DBC once and checked for every signal the protocol
/// uses (throws DbcError naming the first one missing). Both sides hold one.
struct HeapMessages {
  explicit HeapMessages(const Dbc& dbc);
  std::array<const MessageDef*, 3> arm_command{};
  std::array<const MessageDef*, 5> joint_state{};
  const MessageDef* grapple_command{nullptr};
  const MessageDef* controller_heartbeat{nullptr};
  const MessageDef* operator_alert{nullptr};
  const MessageDef* machine_heartbeat{nullptr};
  const MessageDef* machine_status{nullptr};
  const MessageDef* grapple_state{nullptr};
  const MessageDef* grapple_load{nullptr};
  const MessageDef* pose_position{nullptr};
  const MessageDef* pose_orientation{nullptr};
  const MessageDef* operator_ack{nullptr};
};

class ControllerSideProtocol {
 public:
  explicit ControllerSideProtocol(const Dbc& dbc);
  ControllerSideProtocol(const Dbc& dbc, ProtocolConfig config);

  /// Restarts freshness timing (configure time).
  void start(Time now) { e2e_.start(now); }

  // ---- transmit (each call advances that message's counter) ----
  /// Three frames ARM_CMD_1..3. Fails (frames untouched, counters unchanged) if any setpoint cannot
  /// be encoded; limit checks against the machine model are the driver's job.
  [[nodiscard]] CodecStatus encode_arm_command(const JointCommand& command,
                                               std::array<CanFrame, 3>& frames);
  [[nodiscard]] CodecStatus encode_grapple_command(const GrappleCommand& command, CanFrame& frame);
  [[nodiscard]] CodecStatus encode_heartbeat(Duration uptime, LifecycleState state,
                                             CanFrame& frame);
  [[nodiscard]] CodecStatus encode_alert(const Alert& alert, CanFrame& frame);

  // ---- receive ----
  /// Validates a received frame; if accepted, its values update the decoded machine state.
  FrameVerdict handle(const CanFrame& frame, Time now);
  /// Staleness bookkeeping; call once per cycle.
  void update(Time now) { e2e_.update(now); }

  /// valid == every part fresh (stale_after_cycles x cycle).
  JointState joint_state(Time now) const;
  GrappleState grapple_state(Time now) const;
  MachinePose machine_pose(Time now) const;
  MachineStatus machine_status(Time now) const;
  std::optional<OperatorAck> take_acknowledgement();

  /// True when the machine heartbeat or any periodic state message is older than the deadman
  /// (counted from start() if never received).
  bool communication_lost(Time now) const;
  /// The age of the oldest of those messages.
  Duration oldest_state_age(Time now) const;

  const E2eEndpoint& e2e() const { return e2e_; }
  E2eEndpoint& e2e() { return e2e_; }
  const std::array<JointSignals, model::kJointCount>& joint_signals() const { return joints_; }

 private:
  const Dbc& dbc_;
  E2eEndpoint e2e_;
  std::array<JointSignals, model::kJointCount> joints_{};
  HeapMessages m_;
  std::vector<const MessageDef*> supervised_;  // deadman applies to these

  JointState joints_decoded_;
  GrappleState grapple_decoded_;
  MachineStatus status_decoded_;
  Eigen::Vector3d position_decoded_{Eigen::Vector3d::Zero()};
  Eigen::Vector3d rpy_decoded_{Eigen::Vector3d::Zero()};
  bool pose_valid_flag_{false};
  GnssFix fix_decoded_{GnssFix::kNoFix};
  std::deque<OperatorAck> acks_;
};

/// Everything the machine reports in one cycle.
struct MachineSnapshot {
  JointState joints;
  GrappleState grapple;
  MachinePose pose;
  MachineStatus status;
  Duration uptime{0};
};

/// The machine's end: encodes states/heartbeat/acks, validates and decodes controller frames and
/// enforces the machine-side deadman.
class MachineSideProtocol {
 public:
  explicit MachineSideProtocol(const Dbc& dbc);
  MachineSideProtocol(const Dbc& dbc, ProtocolConfig config);

  void start(Time now) { e2e_.start(now); }

  // ---- transmit ----
  [[nodiscard]] CodecStatus encode_joint_state(const JointState& state,
                                               std::array<CanFrame, 5>& frames);
  [[nodiscard]] CodecStatus encode_grapple_state(const GrappleState& state, CanFrame& frame);
  /// GRAPPLE_LOAD from state.load_N (each component within +-32767 N, else kOutOfRange).
  [[nodiscard]] CodecStatus encode_grapple_load(const GrappleState& state, CanFrame& frame);
  /// CABIN_POSE_POSITION and CABIN_POSE_ORIENTATION (intrinsic Z-Y-X angles).
  [[nodiscard]] CodecStatus encode_machine_pose(const MachinePose& pose,
                                                std::array<CanFrame, 2>& frames);
  [[nodiscard]] CodecStatus encode_machine_status(const MachineStatus& status, CanFrame& frame);
  [[nodiscard]] CodecStatus encode_heartbeat(Duration uptime, CanFrame& frame);
  [[nodiscard]] CodecStatus encode_acknowledgement(const OperatorAck& ack, CanFrame& frame);

  /// Appends every periodic message whose GenMsgCycleTime elapsed since it was last emitted
  /// (all of them on the first call). Returns false if a snapshot value could not be encoded
  /// (that message is skipped; the others are still appended).
  bool append_due_frames(Time now, const MachineSnapshot& snapshot, std::vector<CanFrame>& out);

  // ---- receive ----
  FrameVerdict handle(const CanFrame& frame, Time now);
  void update(Time now) { e2e_.update(now); }

  /// The controller's arm command if all three parts were accepted within the deadman and agree
  /// on the mode; nullopt means "stop and hold".
  std::optional<JointCommand> arm_command(Time now) const;
  /// Latest grapple command within the deadman; nullopt means "keep the grip / hold".
  std::optional<GrappleCommand> grapple_command(Time now) const;
  /// Machine-side deadman: no valid controller heartbeat or complete arm command for the deadman.
  bool controller_timed_out(Time now) const;
  /// Controller lifecycle state from its heartbeat (kUnconfigured until one arrives).
  LifecycleState controller_state() const { return controller_state_; }
  std::optional<Alert> take_alert();

  const E2eEndpoint& e2e() const { return e2e_; }
  E2eEndpoint& e2e() { return e2e_; }

 private:
  const Dbc& dbc_;
  E2eEndpoint e2e_;
  std::array<JointSignals, model::kJointCount> joints_{};
  HeapMessages m_;

  std::array<JointCommandMode, 3> part_mode_{};
  model::JointVector setpoints_{};
  GrappleCommand grapple_decoded_;
  LifecycleState controller_state_{LifecycleState::kUnconfigured};
  std::deque<Alert> alerts_;
  std::vector<std::pair<const MessageDef*, Time>> last_emitted_;
  bool emitted_once_{false};
};

}  // namespace drystone::hal

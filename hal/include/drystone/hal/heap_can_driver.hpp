#pragma once
/// @file heap_can_driver.hpp
/// The HEAP CAN driver: Arm, Grapple, PoseSource and OperatorChannel over a CanBus, speaking
/// hal/dbc/heap.dbc through ControllerSideProtocol.
///
/// Cycle: call update(now) every control cycle (e.g. every 10-20 ms). It drains the bus, checks
/// every frame (DLC, CRC, counter, range; see e2e.hpp), sends the controller heartbeat at its DBC
/// cycle time and evaluates the fault flags. Commands are validated against the machine model's
/// limits and sent immediately; the driver never repeats a command on its own, so a stalled
/// control loop starves the machine-side deadman, as it must.
///
/// Lifecycle (lifecycle.hpp): configure -> Inactive (states readable); activate -> Active
/// (commands accepted) only with fresh communication, no integrity fault and E-stop released.
/// In Inactive/Active, communication loss, a latched integrity fault or an E-stop move the driver
/// to Fault; only operator_reset() leaves it, and only when the cause is gone.
///
/// Time: every call takes `now` from the caller's Clock; the driver reads no clock.
/// Thread-safety: not thread-safe; one control-loop thread. The bus and Dbc must outlive it.

#include <array>
#include <deque>
#include <optional>
#include <string>

#include "drystone/hal/arm.hpp"
#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/grapple.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/hal/lifecycle.hpp"
#include "drystone/hal/machine_pose.hpp"
#include "drystone/hal/operator_channel.hpp"

namespace drystone::hal {

struct HeapDriverConfig {
  model::JointLimits joint_limits{};  ///< from the machine model (URDF)
  GrappleLimits grapple_limits{};
  ProtocolConfig protocol{};  ///< use ProtocolConfig::from_dbc() for the DBC's deadman
  /// Time step assumed for the rate check of the first command after a pause (> deadman).
  Duration nominal_command_period{std::chrono::milliseconds(20)};
};

/// Detected conditions; false == healthy.
struct DriverFaultFlags {
  bool communication_lost{false};  ///< heartbeat or a state message older than the deadman
  bool integrity_fault{false};     ///< latched: repeated bad frames (see e2e.hpp)
  bool estop_active{false};        ///< machine reports E-stop
  bool machine_fault{false};       ///< machine reports MachineMode::kFault
  bool machine_reports_controller_timeout{false};  ///< machine-side deadman tripped
  bool transport_error{false};  ///< the last send or receive returned IoStatus::Error

  bool any() const {
    return communication_lost || integrity_fault || estop_active || machine_fault ||
           machine_reports_controller_timeout || transport_error;
  }
};

class HeapCanDriver final : public Arm, public Grapple, public PoseSource, public OperatorChannel {
 public:
  /// Throws DbcError if the DBC lacks what the protocol needs; std::invalid_argument if a joint
  /// limit is not usable (max_velocity/max_acceleration <= 0, lower > upper).
  HeapCanDriver(CanBus& bus, const Dbc& dbc, HeapDriverConfig config);

  // ---- lifecycle ----
  [[nodiscard]] bool configure(Time now);
  [[nodiscard]] bool activate(Time now);
  [[nodiscard]] bool deactivate(Time now);
  /// Operator reset: clears latched integrity faults and leaves Fault if the cause is gone.
  [[nodiscard]] bool operator_reset(Time now);
  LifecycleState lifecycle_state() const { return lifecycle_.state(); }
  const Lifecycle& lifecycle() const { return lifecycle_; }

  /// One cycle: receive and check frames, heartbeat, fault evaluation.
  void update(Time now);

  // ---- Arm / Grapple / PoseSource / OperatorChannel ----
  JointState joint_state() const override;
  [[nodiscard]] CommandStatus command_joints(const JointCommand& command, Time now) override;
  const model::JointLimits& joint_limits() const override { return config_.joint_limits; }
  GrappleState grapple_state() const override;
  [[nodiscard]] CommandStatus command_grapple(const GrappleCommand& command, Time now) override;
  MachinePose machine_pose() const override;
  [[nodiscard]] IoStatus raise_alert(const Alert& alert, Time now) override;
  std::optional<OperatorAck> take_acknowledgement() override;

  MachineStatus machine_status() const;
  DriverFaultFlags fault_flags() const { return flags_; }
  const RxStatistics& rx_statistics() const { return protocol_.e2e().statistics(); }
  /// Frames the driver gave to the bus successfully.
  std::uint64_t frames_sent() const { return frames_sent_; }

  /// Checks a command against the limits without sending it (also used by command_joints()).
  CommandStatus validate(const JointCommand& command, Time now) const;

 private:
  IoStatus send(const CanFrame& frame);
  void evaluate_faults(Time now);

  CanBus& bus_;
  HeapDriverConfig config_;
  ControllerSideProtocol protocol_;
  Lifecycle lifecycle_{"heap_can_driver"};
  DriverFaultFlags flags_;
  Time now_{0};  // time of the last update(), for the const state getters
  Time configured_at_{0};
  std::optional<Time> last_heartbeat_sent_;
  std::optional<Time> last_command_time_;
  JointCommand last_command_;
  std::uint64_t frames_sent_{0};
};

}  // namespace drystone::hal

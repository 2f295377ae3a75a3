#pragma once
/// @file mock_machine.hpp
/// The HAL mock: an in-memory arm, grapple, LiDAR, pose source and operator channel with simple
/// dynamics, configuration knobs and fault knobs. A product, not test-only code: the state
/// machine's unit tests and the functional tests run on it.
///
/// Dynamics (step(now), called by the test or runtime with its clock):
///  - arm: each joint's velocity follows its command through a first-order lag (time constant
///    arm_time_constant_s), limited by max_acceleration and max_velocity; positions integrate and
///    stop at joint limits; position commands become a proportional velocity command. No valid
///    command for the deadman -> velocity command 0 (stop and hold).
///  - grapple: jaws move at grapple_speed towards the target opening (Open) or closed (Close);
///    closing on an object of object_width grips it (holding = true, pressure = command).
///  - LiDAR: one scan per lidar_period of a flat ground plane z = ground_height (site frame) as
///    seen from a sensor mounted at lidar_mount on the cabin, 16 rings, -15..+15 deg.
///  - pose: a fixed cabin pose (configurable), the slew joint turns the cabin about z.
/// Fault knobs (MockFaults) can be changed at any time between steps.
/// Commands follow the same plausibility check as the real driver (command_limits.hpp) and need
/// lifecycle Active. Thread-safety: not thread-safe. Time: step(now) only; nothing reads a clock.

#include <cstdint>
#include <deque>
#include <optional>
#include <string>

#include "drystone/hal/arm.hpp"
#include "drystone/hal/grapple.hpp"
#include "drystone/hal/lidar.hpp"
#include "drystone/hal/lifecycle.hpp"
#include "drystone/hal/machine_pose.hpp"
#include "drystone/hal/operator_channel.hpp"

namespace drystone::hal::mock {

struct MockConfig {
  model::JointLimits joint_limits{};
  model::JointVector initial_position{};
  double arm_time_constant_s{0.15};
  double position_gain{2.0};  ///< 1/s, position error -> velocity command
  Duration state_period{
      std::chrono::milliseconds(20)};  ///< how often a new state sample is published
  double stale_after_cycles{2.5};
  Duration deadman{std::chrono::milliseconds(100)};
  Duration nominal_command_period{std::chrono::milliseconds(20)};
  GrappleLimits grapple_limits{};
  double grapple_speed{0.4};  ///< m/s jaw opening change
  double initial_opening{1.0};
  Eigen::Isometry3d base_in_site{Eigen::Isometry3d::Identity()};  ///< undercarriage pose
  Eigen::Isometry3d lidar_mount{Eigen::Isometry3d::Identity()};   ///< cabin_T_sensor
  double ground_height{0.0};  ///< m, site z of the ground plane the LiDAR sees
  Duration lidar_period{std::chrono::milliseconds(100)};
  int lidar_firings_per_scan{360};
};

struct MockFaults {
  unsigned drop_every_nth_sample{0};         ///< 0 = off; else every n-th state sample is lost
  std::optional<Time> silent_from;           ///< from then on no state, pose or grapple sample
  std::optional<std::size_t> stuck_encoder;  ///< this joint's reported position freezes
  std::optional<Time> slip_stone_at;         ///< a held object slips out of the jaws at that time
  std::optional<Time> lidar_dropout_from;    ///< no scans from then on...
  std::optional<Time> lidar_dropout_until;   ///< ...until then (open-ended if unset)
  bool lidar_failed{false};                  ///< read_scan() returns IoStatus::Error
  bool estop{false};                         ///< machine E-stop: lifecycle goes to Fault
};

class MockMachine;

class MockArm final : public Arm {
 public:
  explicit MockArm(MockMachine& machine) : machine_(machine) {}
  JointState joint_state() const override;
  [[nodiscard]] CommandStatus command_joints(const JointCommand& command, Time now) override;
  const model::JointLimits& joint_limits() const override;

 private:
  MockMachine& machine_;
};

class MockGrapple final : public Grapple {
 public:
  explicit MockGrapple(MockMachine& machine) : machine_(machine) {}
  GrappleState grapple_state() const override;
  [[nodiscard]] CommandStatus command_grapple(const GrappleCommand& command, Time now) override;

 private:
  MockMachine& machine_;
};

class MockPose final : public PoseSource {
 public:
  explicit MockPose(MockMachine& machine) : machine_(machine) {}
  MachinePose machine_pose() const override;

 private:
  MockMachine& machine_;
};

class MockLidar final : public LidarSource {
 public:
  explicit MockLidar(MockMachine& machine) : machine_(machine) {}
  std::string sensor_id() const override { return "mock_lidar"; }
  [[nodiscard]] IoStatus read_scan(LidarScan& scan) override;

 private:
  MockMachine& machine_;
};

/// Records alerts; the test plays the operator with acknowledge().
class MockOperatorChannel final : public OperatorChannel {
 public:
  [[nodiscard]] IoStatus raise_alert(const Alert& alert, Time now) override;
  std::optional<OperatorAck> take_acknowledgement() override;
  void acknowledge(std::uint16_t alert_id, AckKind kind, Time now);
  const std::deque<Alert>& raised() const { return raised_; }

 private:
  std::deque<Alert> raised_;
  std::deque<OperatorAck> acks_;
};

/// The whole mock machine; its parts are views onto one shared state.
class MockMachine {
 public:
  /// Throws std::invalid_argument naming the field if a config value is unusable.
  explicit MockMachine(MockConfig config);
  MockMachine(const MockMachine&) = delete;
  MockMachine& operator=(const MockMachine&) = delete;

  /// Advances the dynamics to now (no-op if now is not later than the last step).
  void step(Time now);

  MockArm& arm() { return arm_; }
  MockGrapple& grapple() { return grapple_; }
  MockPose& pose() { return pose_; }
  MockLidar& lidar() { return lidar_; }
  MockOperatorChannel& operator_channel() { return operator_; }

  MockFaults& faults() { return faults_; }
  const MockConfig& config() const { return config_; }

  /// Lifecycle like the real driver: Active accepts commands; E-stop or silence -> Fault.
  [[nodiscard]] bool configure(Time now);
  [[nodiscard]] bool activate(Time now);
  [[nodiscard]] bool deactivate(Time now);
  [[nodiscard]] bool operator_reset(Time now);
  LifecycleState lifecycle_state() const { return lifecycle_.state(); }

  /// Places an object of this width (m) between the jaws (nullopt: nothing there).
  void set_object_between_jaws(std::optional<double> width) { object_width_ = width; }
  bool stone_slipped() const { return stone_slipped_; }
  /// What the wrist force sensor reads from the next published sample on (grapple frame, N; see
  /// GrappleState::load_N): the test plays the load of a held stone and of its support.
  void set_grapple_load(const Eigen::Vector3d& load_N) { load_N_ = load_N; }
  /// Ground truth, unaffected by sensor faults.
  const model::JointVector& true_position() const { return position_; }
  const model::JointVector& true_velocity() const { return velocity_; }
  double true_opening() const { return opening_; }  ///< m, jaw tip distance
  Time now() const { return now_; }

 private:
  friend class MockArm;
  friend class MockGrapple;
  friend class MockPose;
  friend class MockLidar;
  bool silent(Time t) const { return faults_.silent_from && t >= *faults_.silent_from; }
  void publish_samples();
  Eigen::Isometry3d cabin_in_site() const;
  void produce_scan();

  MockConfig config_;
  MockFaults faults_;
  Lifecycle lifecycle_{"hal_mock"};
  MockArm arm_{*this};
  MockGrapple grapple_{*this};
  MockPose pose_{*this};
  MockLidar lidar_{*this};
  MockOperatorChannel operator_;

  Time now_{0};
  bool started_{false};
  model::JointVector position_{};
  model::JointVector velocity_{};
  std::optional<JointCommand> command_;
  std::optional<Time> command_time_;
  JointState published_;
  std::uint64_t sample_index_{0};
  Time next_sample_{0};

  GrappleCommand grapple_command_;
  double opening_{0.0};
  double pressure_{0.0};
  bool holding_{false};
  std::optional<double> object_width_;
  bool stone_slipped_{false};
  Eigen::Vector3d load_N_{Eigen::Vector3d::Zero()};
  GrappleState grapple_published_;
  MachinePose pose_published_;

  Time next_scan_{0};
  std::deque<LidarScan> scans_;
};

}  // namespace drystone::hal::mock

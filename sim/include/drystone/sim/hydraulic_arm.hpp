#pragma once
/// @file hydraulic_arm.hpp
/// Hydraulic-like joint dynamics of the simulated arm: each joint's velocity follows its target
/// through a first-order lag (the valve and oil compliance, time constant from the machine model)
/// with the velocity and acceleration limits of the machine model; positions stop at the joint
/// limits (cylinder end stops). Position commands become velocity targets that arrive without
/// overshoot (capped by sqrt(2 a |e|)).
///
/// Hold (no valid command, deadman): the valves close and the joints lock where they are within
/// one step, as a pilot-pressure cut-off does on the real machine; the lag does not apply.
///
/// Units: rad, rad/s (revolute), m, m/s (telescope). Continuous joints are unwrapped internally;
/// positions() reports them wrapped to [-pi, pi]. Time: step(dt) only; no clock.
/// Thread-safety: not thread-safe.

#include "drystone/hal/arm.hpp"
#include "drystone/model/machine_model.hpp"

#include <optional>

namespace drystone::sim {

class HydraulicArm {
 public:
  /// DEMAND: every limit has max_velocity, max_acceleration > 0 and every time constant > 0.
  HydraulicArm(const model::JointLimits& limits,
               const std::array<model::JointDynamics, model::kJointCount>& dynamics,
               const model::JointVector& initial);

  /// The command to follow from now on; nullopt = hold (valves closed).
  void set_command(const std::optional<hal::JointCommand>& command) { command_ = command; }
  bool holding() const { return !command_.has_value(); }
  void step(double dt_s);

  /// Positions as the encoders report them (continuous joints wrapped).
  model::JointVector positions() const;
  /// Unwrapped positions (for kinematics, identical except for continuous joints).
  const model::JointVector& raw_positions() const { return q_; }
  const model::JointVector& velocities() const { return v_; }
  /// Teleports the joints (start-up pose, tests); velocities are zeroed.
  void set_positions(const model::JointVector& q) {
    q_ = q;
    v_ = {};
  }

 private:
  model::JointLimits limits_;
  std::array<model::JointDynamics, model::kJointCount> dynamics_;
  model::JointVector q_{};
  model::JointVector v_{};
  std::optional<hal::JointCommand> command_;
};

}  // namespace drystone::sim

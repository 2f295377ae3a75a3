#include "drystone/sim/hydraulic_arm.hpp"

#include "drystone/hal/heap_protocol.hpp"
#include "drystone/model/assert.hpp"

#include <algorithm>
#include <cmath>

namespace drystone::sim {

HydraulicArm::HydraulicArm(const model::JointLimits& limits,
                           const std::array<model::JointDynamics, model::kJointCount>& dynamics,
                           const model::JointVector& initial)
    : limits_(limits), dynamics_(dynamics), q_(initial) {
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    DRYSTONE_DEMAND(limits_[i].max_velocity > 0.0 && limits_[i].max_acceleration > 0.0,
                    "joint limits must be positive");
    DRYSTONE_DEMAND(dynamics_[i].time_constant_s > 0.0, "time constants must be positive");
  }
}

void HydraulicArm::step(double dt_s) {
  DRYSTONE_DEMAND(dt_s > 0.0, "time step must be > 0");
  if (!command_) {
    v_ = {};  // valves closed: the cylinders lock
    return;
  }
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    const model::JointLimit& l = limits_[i];
    double target = 0.0;
    if (command_->mode == hal::JointCommandMode::kVelocity) {
      target = command_->setpoint[i];
    } else {
      double error = command_->setpoint[i] - q_[i];
      if (l.continuous) error = hal::wrap_angle(error);
      // The lag carries the joint about v * tau further: aim at the error left after it.
      error -= v_[i] * dynamics_[i].time_constant_s;
      // Arrive without overshoot: the speed from which the joint can still brake in time, and a
      // proportional tail so the last centimetres converge instead of chattering.
      const double brake = std::sqrt(2.0 * l.max_acceleration * std::abs(error) * 0.8);
      const double tail = std::abs(error) / (2.0 * dynamics_[i].time_constant_s);
      target = std::copysign(std::min({l.max_velocity, brake, tail}), error);
    }
    if (!std::isfinite(target)) target = 0.0;
    target = std::clamp(target, -l.max_velocity, l.max_velocity);
    // First-order lag towards the target, saturated at the acceleration limit.
    double dv = (target - v_[i]) * std::min(1.0, dt_s / dynamics_[i].time_constant_s);
    dv = std::clamp(dv, -l.max_acceleration * dt_s, l.max_acceleration * dt_s);
    v_[i] += dv;
    q_[i] += v_[i] * dt_s;
    if (!l.continuous) {
      if (q_[i] < l.lower) {
        q_[i] = l.lower;
        v_[i] = std::max(v_[i], 0.0);
      } else if (q_[i] > l.upper) {
        q_[i] = l.upper;
        v_[i] = std::min(v_[i], 0.0);
      }
    }
  }
}

model::JointVector HydraulicArm::positions() const {
  model::JointVector q = q_;
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    if (limits_[i].continuous) q[i] = hal::wrap_angle(q[i]);
  }
  return q;
}

}  // namespace drystone::sim

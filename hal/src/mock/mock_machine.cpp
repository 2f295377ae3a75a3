#include "drystone/hal/mock/mock_machine.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "drystone/hal/command_limits.hpp"
#include "drystone/hal/heap_protocol.hpp"

namespace drystone::hal::mock {

namespace {

bool is_continuous(const model::JointLimit& limit, std::size_t j) {
  return limit.continuous || j == model::index(model::JointId::kCabinSlew) ||
         j == model::index(model::JointId::kGrappleYaw);
}

void require_positive(double value, const std::string& field) {
  if (!(value > 0.0))
    throw std::invalid_argument("MockConfig." + field + " = " + std::to_string(value) +
                                " must be > 0");
}

}  // namespace

MockMachine::MockMachine(MockConfig config) : config_(std::move(config)) {
  for (std::size_t j = 0; j < model::kJointCount; ++j) {
    const std::string joint(model::kJointNames[j]);
    require_positive(config_.joint_limits[j].max_velocity,
                     "joint_limits[" + joint + "].max_velocity");
    require_positive(config_.joint_limits[j].max_acceleration,
                     "joint_limits[" + joint + "].max_acceleration");
  }
  require_positive(config_.arm_time_constant_s, "arm_time_constant_s");
  require_positive(config_.grapple_speed, "grapple_speed");
  require_positive(to_seconds(config_.state_period), "state_period");
  require_positive(to_seconds(config_.lidar_period), "lidar_period");
  if (config_.lidar_firings_per_scan < 1)
    throw std::invalid_argument("MockConfig.lidar_firings_per_scan must be >= 1");
  position_ = config_.initial_position;
  opening_ = config_.initial_opening;
}

bool MockMachine::configure(Time now) {
  step(now);
  return lifecycle_.apply(LifecycleTransition::kConfigure, "mock configured");
}
bool MockMachine::activate(Time now) {
  step(now);
  if (faults_.estop || silent(now)) return false;
  command_.reset();
  return lifecycle_.apply(LifecycleTransition::kActivate, "mock activated");
}
bool MockMachine::deactivate(Time now) {
  step(now);
  return lifecycle_.apply(LifecycleTransition::kDeactivate, "mock deactivated");
}
bool MockMachine::operator_reset(Time now) {
  step(now);
  if (faults_.estop || silent(now)) return false;
  return lifecycle_.apply(LifecycleTransition::kOperatorReset, "operator reset");
}

void MockMachine::step(Time now) {
  if (!started_) {
    started_ = true;
    now_ = now;
    next_sample_ = now;
    next_scan_ = now + config_.lidar_period;
    publish_samples();
    return;
  }
  if (now <= now_) return;
  // Integrate in at most 5 ms sub-steps so a coarse caller step does not change the dynamics.
  while (now_ < now) {
    const Duration dt_ns = std::min<Duration>(now - now_, std::chrono::milliseconds(5));
    const double dt = to_seconds(dt_ns);
    now_ += dt_ns;
    const bool command_fresh = command_ && command_time_ &&
                               now_ - *command_time_ <= config_.deadman && lifecycle_.is_active();
    const double lag = 1.0 - std::exp(-dt / config_.arm_time_constant_s);
    for (std::size_t j = 0; j < model::kJointCount; ++j) {
      const auto& limit = config_.joint_limits[j];
      double target_velocity = 0.0;  // no fresh command: stop and hold
      if (command_fresh) {
        if (command_->mode == JointCommandMode::kVelocity) {
          target_velocity = command_->setpoint[j];
        } else {
          const double error = is_continuous(limit, j)
                                   ? wrap_angle(command_->setpoint[j] - position_[j])
                                   : command_->setpoint[j] - position_[j];
          target_velocity = config_.position_gain * error;
        }
      }
      target_velocity = std::clamp(target_velocity, -limit.max_velocity, limit.max_velocity);
      const double max_change = limit.max_acceleration * dt;
      velocity_[j] += std::clamp((target_velocity - velocity_[j]) * lag, -max_change, max_change);
      position_[j] += velocity_[j] * dt;
      if (is_continuous(limit, j)) {
        position_[j] = wrap_angle(position_[j]);
      } else if (position_[j] <= limit.lower || position_[j] >= limit.upper) {
        position_[j] = std::clamp(position_[j], limit.lower, limit.upper);
        velocity_[j] = 0.0;  // hard stop at the cylinder end
      }
    }
    // Grapple.
    double target_opening = opening_;
    if (grapple_command_.mode == GrappleMode::kOpen)
      target_opening = grapple_command_.target_opening;
    if (grapple_command_.mode == GrappleMode::kClose) target_opening = object_width_.value_or(0.0);
    if (grapple_command_.mode == GrappleMode::kOpen) holding_ = false;
    const double max_step = config_.grapple_speed * dt;
    opening_ += std::clamp(target_opening - opening_, -max_step, max_step);
    if (grapple_command_.mode == GrappleMode::kClose) {
      const bool contact = object_width_ && opening_ <= *object_width_ + 1e-6;
      holding_ = contact;
      pressure_ = contact || opening_ <= 1e-6 ? grapple_command_.closing_pressure : 0.0;
    } else if (grapple_command_.mode == GrappleMode::kOpen) {
      pressure_ = 0.0;
    }
    if (faults_.slip_stone_at && now_ >= *faults_.slip_stone_at && holding_) {
      holding_ = false;
      stone_slipped_ = true;
      object_width_.reset();
    }
  }
  if (faults_.estop && lifecycle_.state() != LifecycleState::kUnconfigured) {
    (void)lifecycle_.apply(LifecycleTransition::kFault, "mock E-stop");
  }
  if (silent(now_) &&
      (lifecycle_.state() == LifecycleState::kActive ||
       lifecycle_.state() == LifecycleState::kInactive) &&
      now_ - *faults_.silent_from > config_.deadman) {
    (void)lifecycle_.apply(LifecycleTransition::kFault, "mock went silent: communication lost");
  }
  while (next_sample_ <= now_) {
    publish_samples();
    next_sample_ += config_.state_period;
  }
  while (next_scan_ <= now_) {
    produce_scan();
    next_scan_ += config_.lidar_period;
  }
}

void MockMachine::publish_samples() {
  ++sample_index_;
  if (silent(now_)) return;
  if (faults_.drop_every_nth_sample > 0 && sample_index_ % faults_.drop_every_nth_sample == 0) {
    return;  // this sample is lost: the consumer sees an older stamp
  }
  JointState s;
  s.stamp = now_;
  s.position = position_;
  s.velocity = velocity_;
  if (faults_.stuck_encoder) {
    const std::size_t j = *faults_.stuck_encoder;
    s.position[j] = published_.stamp != Time{0} ? published_.position[j] : position_[j];
    s.velocity[j] = 0.0;
  }
  s.valid = true;
  published_ = s;
  grapple_published_ = {now_, opening_, pressure_, holding_, grapple_command_.mode,
                        true, load_N_,  true};
  pose_published_.stamp = now_;
  pose_published_.cabin_in_site = cabin_in_site();
  pose_published_.fix = GnssFix::kRtkFixed;
  pose_published_.valid = true;
}

Eigen::Isometry3d MockMachine::cabin_in_site() const {
  Eigen::Isometry3d cabin = config_.base_in_site;
  cabin.rotate(Eigen::AngleAxisd(position_[model::index(model::JointId::kCabinSlew)],
                                 Eigen::Vector3d::UnitZ()));
  return cabin;
}

void MockMachine::produce_scan() {
  LidarScan scan;
  scan.sensor_id = lidar_.sensor_id();
  const int n = config_.lidar_firings_per_scan;
  const double slew_rate = velocity_[model::index(model::JointId::kCabinSlew)];
  const double slew_now = position_[model::index(model::JointId::kCabinSlew)];
  for (int k = 0; k < n; ++k) {
    LidarFiring firing;
    firing.stamp = now_ - config_.lidar_period + config_.lidar_period * (k + 1) / n;
    // The cabin kept slewing while the head spun: pose at each firing from the slew rate.
    const double slew = slew_now - slew_rate * to_seconds(now_ - firing.stamp);
    Eigen::Isometry3d cabin = config_.base_in_site;
    cabin.rotate(Eigen::AngleAxisd(slew, Eigen::Vector3d::UnitZ()));
    firing.sensor_in_site = cabin * config_.lidar_mount;
    firing.first_point = static_cast<std::uint32_t>(scan.points.size());
    const double azimuth = 2.0 * std::numbers::pi * k / n;
    for (int ring = 0; ring < 16; ++ring) {
      const double elevation = (-15.0 + 2.0 * ring) * std::numbers::pi / 180.0;
      const Eigen::Vector3d d(std::cos(elevation) * std::cos(azimuth),
                              std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const Eigen::Vector3d origin = firing.sensor_in_site.translation();
      const Eigen::Vector3d dw = firing.sensor_in_site.linear() * d;
      if (dw.z() >= -1e-9) continue;
      const double range = (config_.ground_height - origin.z()) / dw.z();
      if (range <= 0.0 || range > 100.0) continue;
      const Eigen::Vector3d p = d * range;
      scan.points.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()),
                             static_cast<float>(p.z()), 100.0F, static_cast<std::uint16_t>(ring)});
    }
    firing.point_count = static_cast<std::uint32_t>(scan.points.size()) - firing.first_point;
    scan.firings.push_back(firing);
  }
  scan.start = scan.firings.front().stamp;
  scan.end = scan.firings.back().stamp;
  const bool dropout = faults_.lidar_dropout_from && now_ >= *faults_.lidar_dropout_from &&
                       (!faults_.lidar_dropout_until || now_ < *faults_.lidar_dropout_until);
  if (dropout) return;
  scans_.push_back(std::move(scan));
  if (scans_.size() > 4) scans_.pop_front();  // a slow consumer gets the newest scans
}

// ---- parts
// ---------------------------------------------------------------------------------------

JointState MockArm::joint_state() const {
  JointState s = machine_.published_;
  const Duration stale_after = std::chrono::duration_cast<Duration>(
      machine_.config_.state_period * machine_.config_.stale_after_cycles);
  s.valid = s.valid && machine_.now_ - s.stamp <= stale_after;
  return s;
}

const model::JointLimits& MockArm::joint_limits() const {
  return machine_.config_.joint_limits;
}

CommandStatus MockArm::command_joints(const JointCommand& command, Time now) {
  MockMachine& m = machine_;
  if (!m.lifecycle_.is_active()) return CommandStatus::kNotActive;
  const JointState measured = joint_state();
  if (!measured.valid) return CommandStatus::kCommunicationLost;
  const bool recent = m.command_ && m.command_time_ && now - *m.command_time_ <= m.config_.deadman;
  const double dt =
      recent ? to_seconds(now - *m.command_time_) : to_seconds(m.config_.nominal_command_period);
  const CommandStatus status = check_joint_command(command, measured, m.config_.joint_limits,
                                                   recent ? m.command_ : std::nullopt, dt);
  if (status != CommandStatus::kAccepted) return status;
  m.command_ = command;
  m.command_time_ = now;
  return status;
}

GrappleState MockGrapple::grapple_state() const {
  GrappleState s = machine_.grapple_published_;
  const Duration stale_after = std::chrono::duration_cast<Duration>(
      machine_.config_.state_period * machine_.config_.stale_after_cycles);
  s.valid = s.valid && machine_.now_ - s.stamp <= stale_after;
  s.load_valid = s.load_valid && s.valid;
  if (!s.load_valid) s.load_N.setZero();
  return s;
}

CommandStatus MockGrapple::command_grapple(const GrappleCommand& command, Time now) {
  MockMachine& m = machine_;
  if (!m.lifecycle_.is_active()) return CommandStatus::kNotActive;
  if (!std::isfinite(command.target_opening) || !std::isfinite(command.closing_pressure))
    return CommandStatus::kNotFinite;
  if (command.target_opening < 0.0 ||
      command.target_opening > m.config_.grapple_limits.max_opening ||
      command.closing_pressure < 0.0 ||
      command.closing_pressure > m.config_.grapple_limits.max_closing_pressure) {
    return CommandStatus::kValueLimit;
  }
  m.grapple_command_ = command;
  return CommandStatus::kAccepted;
}

MachinePose MockPose::machine_pose() const {
  MachinePose p = machine_.pose_published_;
  const Duration stale_after = std::chrono::duration_cast<Duration>(
      machine_.config_.state_period * machine_.config_.stale_after_cycles);
  p.valid = p.valid && machine_.now_ - p.stamp <= stale_after;
  return p;
}

IoStatus MockLidar::read_scan(LidarScan& scan) {
  if (machine_.faults_.lidar_failed) return IoStatus::Error;
  if (machine_.scans_.empty()) return IoStatus::WouldBlock;
  scan = std::move(machine_.scans_.front());
  machine_.scans_.pop_front();
  return IoStatus::Ok;
}

IoStatus MockOperatorChannel::raise_alert(const Alert& alert, Time) {
  raised_.push_back(alert);
  return IoStatus::Ok;
}

std::optional<OperatorAck> MockOperatorChannel::take_acknowledgement() {
  if (acks_.empty()) return std::nullopt;
  OperatorAck ack = acks_.front();
  acks_.pop_front();
  return ack;
}

void MockOperatorChannel::acknowledge(std::uint16_t alert_id, AckKind kind, Time now) {
  acks_.push_back({alert_id, kind, now});
}

}  // namespace drystone::hal::mock

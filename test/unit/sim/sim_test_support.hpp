#pragma once
// Test support for the simulated HEAP: a minimal controller speaking the CAN protocol directly
// (ControllerSideProtocol, no limit checks), a numeric grapple IK and a scripted grasp. Shared by
// the unit, scenario and functional sim tests. Time is always passed in.
#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/model/machine_model.hpp"

#include <Eigen/Dense>

#include <cmath>
#include <functional>
#include <optional>

namespace drystone::sim::testing {

/// Sends heartbeat (Active), arm and grapple commands each cycle; decodes the machine's frames.
class TestController {
 public:
  TestController(hal::CanBus& bus, const hal::Dbc& dbc)
      : bus_(bus), protocol_(dbc, hal::ProtocolConfig::from_dbc(dbc)) {}

  void start(hal::Time now) { protocol_.start(now); }
  /// Drains the bus, then (if `send`) sends heartbeat, the arm command and the grapple command.
  void cycle(hal::Time now, bool send = true) {
    hal::CanFrame f;
    while (bus_.receive(f) == hal::IoStatus::Ok) (void)protocol_.handle(f, now);
    protocol_.update(now);
    if (!send) return;
    hal::CanFrame hb;
    if (protocol_.encode_heartbeat(now, hal::LifecycleState::kActive, hb) == hal::CodecStatus::kOk)
      (void)bus_.send(hb);
    std::array<hal::CanFrame, 3> arm;
    if (protocol_.encode_arm_command(arm_command, arm) == hal::CodecStatus::kOk)
      for (const auto& a : arm) (void)bus_.send(a);
    hal::CanFrame g;
    if (protocol_.encode_grapple_command(grapple_command, g) == hal::CodecStatus::kOk)
      (void)bus_.send(g);
  }
  hal::JointState joints(hal::Time now) const { return protocol_.joint_state(now); }
  hal::GrappleState grapple(hal::Time now) const { return protocol_.grapple_state(now); }
  hal::MachineStatus status(hal::Time now) const { return protocol_.machine_status(now); }
  bool communication_lost(hal::Time now) const { return protocol_.communication_lost(now); }

  hal::JointCommand arm_command{hal::JointCommandMode::kVelocity, {}};
  hal::GrappleCommand grapple_command{};

 private:
  hal::CanBus& bus_;
  hal::ControllerSideProtocol protocol_;
};

/// Joint positions that put the grapple's closing centre at `p_base`, approach straight down,
/// jaws across the horizontal direction `jaw_axis_base`. Damped least squares on slew, boom,
/// dipper, telescope and pitch from `seed`; roll 0; yaw closed-form. nullopt if it does not
/// converge within 1 mm inside the limits.
inline std::optional<model::JointVector> grapple_ik(const model::MachineModel& m,
                                                    const model::Vector3& p_base,
                                                    const model::Vector3& jaw_axis_base,
                                                    model::JointVector q) {
  using model::JointId;
  const auto& lim = m.joint_limits();
  q[model::index(JointId::kGrappleRoll)] = 0.0;
  q[model::index(JointId::kGrappleYaw)] = 0.0;
  const std::array<std::size_t, 5> free = {0, 1, 2, 3, 4};
  auto residual = [&](const model::JointVector& x) {
    const model::Transform g = m.base_T_grapple(x);
    Eigen::Matrix<double, 5, 1> r;
    r.head<3>() = g.translation() - p_base;
    r(3) = g.linear()(0, 2);  // approach x, y -> 0 (pointing down)
    r(4) = g.linear()(1, 2);
    return r;
  };
  for (int it = 0; it < 200; ++it) {
    const auto r = residual(q);
    if (r.norm() < 1e-4) break;
    Eigen::Matrix<double, 5, 5> J;
    for (std::size_t k = 0; k < 5; ++k) {
      model::JointVector d = q;
      d[free[k]] += 1e-6;
      J.col(static_cast<Eigen::Index>(k)) = (residual(d) - r) / 1e-6;
    }
    const Eigen::Matrix<double, 5, 5> A =
        J.transpose() * J + 1e-4 * Eigen::Matrix<double, 5, 5>::Identity();
    const Eigen::Matrix<double, 5, 1> dq = -A.ldlt().solve(J.transpose() * r);
    for (std::size_t k = 0; k < 5; ++k) {
      const auto& l = lim[free[k]];
      q[free[k]] += std::clamp(dq(static_cast<Eigen::Index>(k)), -0.2, 0.2);
      if (!l.continuous) q[free[k]] = std::clamp(q[free[k]], l.lower + 0.01, l.upper - 0.01);
    }
  }
  if (residual(q).head<3>().norm() > 1e-3 || residual(q).tail<2>().norm() > 1e-3)
    return std::nullopt;
  const model::Transform g = m.base_T_grapple(q);
  const model::Vector3 y0 = g.linear().col(1), z = g.linear().col(2);
  model::Vector3 d = jaw_axis_base - jaw_axis_base.dot(z) * z;
  d.normalize();
  double yaw = std::atan2(y0.cross(d).dot(z), y0.dot(d));
  if (yaw > M_PI / 2) yaw -= M_PI;  // the jaws are symmetric: turn the short way
  if (yaw < -M_PI / 2) yaw += M_PI;
  q[model::index(JointId::kGrappleYaw)] = yaw;
  return q;
}

inline double max_joint_error(const model::JointVector& a, const model::JointVector& b) {
  double e = 0.0;
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    double d = a[i] - b[i];
    if (i == 0 || i == 6) d = std::remainder(d, 2.0 * M_PI);
    e = std::max(e, std::abs(d));
  }
  return e;
}

}  // namespace drystone::sim::testing

#include "drystone/model/site.hpp"

#include <fstream>
#include <sstream>

namespace drystone::sim::testing {

/// The paper-wall site with a smaller inventory (fast start-up for tests).
inline model::SiteSpec small_site(int stones = 6) {
  const std::string path = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  std::string yaml = text.str();
  const auto pos = yaml.find("count: 40");
  if (pos != std::string::npos) yaml.replace(pos, 9, "count: " + std::to_string(stones));
  return model::parse_site(yaml, path);
}

}  // namespace drystone::sim::testing

#include "drystone/sim/heap_simulator.hpp"

namespace drystone::sim::testing {

/// Streams a position command until the joints are within `tol` of it (true) or timeout.
inline bool drive_to(HeapSimulator& sim, TestController& c, const model::JointVector& target,
                     double timeout_s, double tol = 0.01) {
  c.arm_command = {hal::JointCommandMode::kPosition, target};
  const hal::Time end = sim.now() + hal::from_seconds(timeout_s);
  while (sim.now() < end) {
    c.cycle(sim.now());
    sim.step();
    if (max_joint_error(sim.joint_positions(), target) < tol) return true;
  }
  return false;
}

/// Runs `seconds` of controller cycles with the current commands.
inline void hold_for(HeapSimulator& sim, TestController& c, double seconds) {
  const hal::Time end = sim.now() + hal::from_seconds(seconds);
  while (sim.now() < end) {
    c.cycle(sim.now());
    sim.step();
  }
}

struct GraspPlan {
  std::size_t stone{0};
  double open_m{0.0};
  model::JointVector above{}, at{}, lifted{};
};

/// Picks the lightest reachable stone and plans: above it (1 m up), at it (closing centre at the
/// stone's centroid height), lifted (1 m up), jaws across its canonical y axis.
inline std::optional<GraspPlan> plan_grasp(const model::MachineModel& m,
                                           const model::Transform& site_T_base,
                                           const std::vector<model::Transform>& site_T_stones,
                                           const std::vector<model::Vector3>& extents,
                                           const model::JointVector& seed) {
  std::optional<GraspPlan> best;
  double best_volume = 1e9;
  for (std::size_t i = 0; i < site_T_stones.size(); ++i) {
    const model::Transform base_T_stone = site_T_base.inverse() * site_T_stones[i];
    const model::Vector3 c = base_T_stone.translation();
    const double r = std::hypot(c.x(), c.y());
    const double volume = extents[i].prod();
    if (r < 4.0 || r > 7.0 || extents[i].y() > 1.2 || volume >= best_volume) continue;
    const model::Vector3 jaw_axis = base_T_stone.linear().col(1);
    GraspPlan plan;
    plan.stone = i;
    plan.open_m = std::min(1.6, extents[i].y() + 0.4);
    const auto above = grapple_ik(m, c + model::Vector3(0, 0, 1.0), jaw_axis, seed);
    if (!above) continue;
    const auto at = grapple_ik(m, c + model::Vector3(0, 0, 0.05), jaw_axis, *above);
    if (!at) continue;
    plan.above = *above;
    plan.at = *at;
    plan.lifted = *above;
    best = plan;
    best_volume = volume;
  }
  return best;
}

}  // namespace drystone::sim::testing

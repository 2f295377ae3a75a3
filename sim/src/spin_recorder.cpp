// In-grapple scan recording on the simulated HEAP: stations by a small damped-least-squares IK,
// spins on the rotator, VLP-16 packets decoded per firing and paired with the grapple pose.
#include "drystone/sim/spin_recorder.hpp"

#include "drystone/hal/heap_protocol.hpp"
#include "drystone/sim/vlp16.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <optional>

namespace drystone::sim {

const char* to_string(SpinRecordingStatus status) {
  switch (status) {
    case SpinRecordingStatus::kOk:
      return "ok";
    case SpinRecordingStatus::kNotHolding:
      return "not_holding";
    case SpinRecordingStatus::kNoLidars:
      return "no_lidars";
    case SpinRecordingStatus::kUnreachable:
      return "unreachable";
    case SpinRecordingStatus::kStoneLost:
      return "stone_lost";
  }
  return "unknown";
}

namespace {

using model::JointId;
using model::Transform;
using model::Vector3;

constexpr std::size_t idx(JointId j) {
  return model::index(j);
}

// The controller side for the duration of the recording: heartbeat, arm and grapple commands
// every control period; the machine's frames are drained (nothing here needs them).
class Controller {
 public:
  Controller(hal::CanBus& bus, const hal::Dbc& dbc)
      : bus_(bus), protocol_(dbc, hal::ProtocolConfig::from_dbc(dbc)) {}
  void start(hal::Time now) { protocol_.start(now); }
  void cycle(hal::Time now) {
    hal::CanFrame f;
    while (bus_.receive(f) == hal::IoStatus::Ok) (void)protocol_.handle(f, now);
    protocol_.update(now);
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
  hal::JointCommand arm_command{hal::JointCommandMode::kVelocity, {}};
  hal::GrappleCommand grapple_command{};

 private:
  hal::CanBus& bus_;
  hal::ControllerSideProtocol protocol_;
};

// Boom, dipper, telescope and pitch that put the grapple origin `reach` ahead of the slew axis
// (along the cabin's x) at `height`, rotator vertical (grapple z down); slew, roll and yaw stay as
// in `q` (roll set to 0 while solving). Damped least squares from `q`; nullopt if the residual
// stays above 1 mm / 1 mrad inside the joint limits.
std::optional<model::JointVector> station_ik(const model::MachineModel& m, model::JointVector q,
                                             double reach, double height) {
  const auto& lim = m.joint_limits();
  const double slew = q[idx(JointId::kCabinSlew)];
  const Vector3 ahead(std::cos(slew), std::sin(slew), 0.0);
  q[idx(JointId::kGrappleRoll)] = 0.0;
  const std::array<std::size_t, 4> free = {idx(JointId::kBoom), idx(JointId::kDipper),
                                           idx(JointId::kTelescope), idx(JointId::kGrapplePitch)};
  auto residual = [&](const model::JointVector& x) {
    const Transform g = m.base_T_grapple(x);
    return Eigen::Vector3d(g.translation().dot(ahead) - reach, g.translation().z() - height,
                           g.linear().col(2).dot(ahead));
  };
  for (int it = 0; it < 300; ++it) {
    const Eigen::Vector3d r = residual(q);
    if (r.norm() < 1e-5) break;
    Eigen::Matrix<double, 3, 4> J;
    for (std::size_t k = 0; k < 4; ++k) {
      model::JointVector d = q;
      d[free[k]] += 1e-6;
      J.col(static_cast<Eigen::Index>(k)) = (residual(d) - r) / 1e-6;
    }
    const Eigen::Matrix3d A = J * J.transpose() + 1e-4 * Eigen::Matrix3d::Identity();
    const Eigen::Vector4d dq = -J.transpose() * A.ldlt().solve(r);
    for (std::size_t k = 0; k < 4; ++k) {
      const auto& l = lim[free[k]];
      q[free[k]] += std::clamp(dq(static_cast<Eigen::Index>(k)), -0.1, 0.1);
      q[free[k]] = std::clamp(q[free[k]], l.lower + 0.02, l.upper - 0.02);
    }
  }
  const Eigen::Vector3d r = residual(q);
  if (r.head<2>().norm() > 1e-3 || std::abs(r(2)) > 1e-3) return std::nullopt;
  return q;
}

double joint_error(const model::JointVector& a, const model::JointVector& b,
                   const model::JointLimits& lim) {
  double e = 0.0;
  for (std::size_t i = 0; i < model::kJointCount; ++i) {
    double d = a[i] - b[i];
    if (lim[i].continuous) d = std::remainder(d, 2.0 * M_PI);
    e = std::max(e, std::abs(d));
  }
  return e;
}

// What the machine looked like at the end of one control step, for pairing the returns fired in it.
struct StepPose {
  hal::Time end{0};
  Transform site_T_grapple{Transform::Identity()};
  std::vector<perception::ConvexPolytope> self;  ///< machine links, site frame
};

}  // namespace

SpinRecording record_spin_scan(HeapSimulator& sim, hal::CanBus& controller_bus, const hal::Dbc& dbc,
                               const SpinRecordingPlan& plan) {
  SpinRecording rec;
  const auto& machine = sim.machine();
  const auto& lim = machine.joint_limits();
  if (!sim.grapple_holding() || !sim.held_stone()) {
    rec.status = SpinRecordingStatus::kNotHolding;
    rec.message = "spin recording: the grapple holds no stone; grasp one first";
    return rec;
  }
  if (machine.sensor_mounts().empty() || sim.counters().lidar_packets == 0) {
    // lidar_packets counts from start-up; a simulator with LiDARs has sent some by now (or will
    // in its first step: check once more after it).
    sim.step();
    if (sim.counters().lidar_packets == 0) {
      rec.status = SpinRecordingStatus::kNoLidars;
      rec.message = "spin recording: the simulator runs without LiDARs";
      return rec;
    }
  }
  rec.stone = *sim.held_stone();
  for (const auto& shape : machine.grapple_collision(sim.grapple_opening()))
    rec.grapple_geometry.push_back(perception::ConvexPolytope::from_vertices(shape.vertices));

  Controller controller(controller_bus, dbc);
  controller.start(sim.now());
  controller.grapple_command = {hal::GrappleMode::kClose, 0.0, plan.closing_pressure_pa};
  const hal::Time t_start = sim.now();

  // Packets of the current step, per sensor.
  std::vector<std::pair<std::size_t, Vlp16Bytes>> packets;
  sim.set_lidar_sink([&packets](std::size_t sensor, const Vlp16Bytes& bytes) {
    packets.emplace_back(sensor, bytes);
  });

  auto pose_now = [&] {
    StepPose p;
    p.end = sim.now();
    p.site_T_grapple = sim.site_T_grapple();
    p.self =
        perception::machine_self_geometry(machine, sim.joint_positions(), sim.grapple_opening(),
                                          sim.site_T_base(), /*include_undercarriage=*/false);
    return p;
  };
  StepPose previous = pose_now();
  const double keep2 = plan.keep_radius_m * plan.keep_radius_m;

  // One control step; when `record`, the returns fired in it become scans.
  auto step = [&](bool record) {
    packets.clear();
    const hal::Time from = sim.now();
    controller.cycle(sim.now());
    sim.step();
    StepPose current = record ? pose_now() : StepPose{};
    if (record) {
      perception::GrappleScan scan_prev, scan_cur;
      scan_prev.site_T_grapple = previous.site_T_grapple;
      scan_cur.site_T_grapple = current.site_T_grapple;
      const auto hour =
          std::chrono::duration_cast<std::chrono::microseconds>(from).count() / 3600000000LL;
      Vlp16Packet packet;
      for (const auto& [sensor, bytes] : packets) {
        if (!decode_vlp16_packet(bytes, packet).ok()) continue;
        const Transform site_T_sensor = sim.site_T_sensor(sensor);  // the cabin does not move here
        // Firing times from the packet stamp (us past the hour of its first firing).
        auto first_ns =
            (hour * 3600000000LL + static_cast<long long>(packet.timestamp_us)) * 1000LL;
        if (first_ns > sim.now().count())
          first_ns -= 3600000000000LL;  // stamped before the hour turned
        for (std::size_t f = 0; f < kVlp16FiringsPerPacket; ++f) {
          const auto t_ns = first_ns + static_cast<long long>(
                                           std::llround(double(f) * kVlp16FiringPeriod_s * 1e9));
          const bool in_previous = t_ns <= from.count() + 500;  // fired in the previous step
          const StepPose& pose = in_previous ? previous : current;
          auto& scan = in_previous ? scan_prev : scan_cur;
          const auto& block = packet.blocks[f / 2];
          const double azimuth = vlp16_firing_azimuth(packet, f);
          for (std::size_t c = 0; c < kVlp16Lasers; ++c) {
            const double r = block.distance_m[(f % 2) * kVlp16Lasers + c];
            if (r <= 0.0) continue;
            const Vector3 p = site_T_sensor * (r * vlp16_direction(azimuth, c));
            if ((p - pose.site_T_grapple.translation()).squaredNorm() > keep2) continue;
            bool self = false;
            for (const auto& shape : pose.self)
              if (shape.contains(p, plan.self_filter_margin_m)) {
                self = true;
                break;
              }
            if (self) {
              ++rec.dropped_self;
              continue;
            }
            scan.points_site.push_back(p);
            ++rec.points;
          }
        }
      }
      if (!scan_prev.points_site.empty()) rec.scans.push_back(std::move(scan_prev));
      if (!scan_cur.points_site.empty()) rec.scans.push_back(std::move(scan_cur));
      previous = std::move(current);
    }
    return sim.grapple_holding();
  };
  auto finish = [&](SpinRecordingStatus status, std::string message) {
    controller.arm_command = {hal::JointCommandMode::kVelocity, {}};
    for (int k = 0; k < 20 && sim.grapple_holding(); ++k) step(false);  // come to rest, grip kept
    sim.set_lidar_sink({});
    rec.status = status;
    rec.simulated_s = hal::to_seconds(sim.now() - t_start);
    rec.message = std::move(message);
    return std::move(rec);
  };

  const int steps_per_second =
      static_cast<int>(std::lround(1.0 / hal::to_seconds(sim.control_period())));
  for (std::size_t s = 0; s < plan.stations.size(); ++s) {
    const SpinStation& st = plan.stations[s];
    const std::string where =
        "station " + std::to_string(s + 1) + "/" + std::to_string(plan.stations.size());
    auto q = station_ik(machine, sim.joint_positions(), plan.reach_m,
                        plan.height_m + st.height_offset_m);
    if (!q) {
      return finish(SpinRecordingStatus::kUnreachable,
                    "spin recording: " + where + " (reach " + std::to_string(plan.reach_m) +
                        " m, height " + std::to_string(plan.height_m + st.height_offset_m) +
                        " m) has no joint solution");
    }
    (*q)[idx(JointId::kGrappleRoll)] = st.roll_rad;
    (*q)[idx(JointId::kGrapplePitch)] += st.pitch_offset_rad;
    for (std::size_t i = 0; i < model::kJointCount; ++i)
      if (!lim[i].within((*q)[i]))
        return finish(SpinRecordingStatus::kUnreachable, "spin recording: " + where +
                                                             " puts joint " + std::to_string(i) +
                                                             " outside its limits");
    controller.arm_command = {hal::JointCommandMode::kPosition, *q};
    const hal::Time deadline = sim.now() + hal::from_seconds(plan.move_timeout_s);
    bool arrived = false;
    while (sim.now() < deadline) {
      if (!step(false))
        return finish(SpinRecordingStatus::kStoneLost,
                      "spin recording: the stone slipped (" + where + ")");
      // Wait until the arm is there and at rest: recording while it swings would smear the cloud.
      const auto v = sim.joint_velocities();
      double speed = 0.0;
      for (const double vi : v) speed = std::max(speed, std::abs(vi));
      if (joint_error(sim.joint_positions(), *q, lim) < plan.move_tolerance_rad && speed < 0.01) {
        arrived = true;
        break;
      }
    }
    if (!arrived)
      return finish(SpinRecordingStatus::kUnreachable,
                    "spin recording: the arm did not reach " + where + " within " +
                        std::to_string(plan.move_timeout_s) + " s");
    // Spin: rotator velocity only; every other joint held (zero velocity).
    previous = pose_now();
    hal::JointCommand spin{hal::JointCommandMode::kVelocity, {}};
    spin.setpoint[idx(JointId::kGrappleYaw)] = plan.yaw_rate_rad_s;
    controller.arm_command = spin;
    // Plus the rotator's spin-up (hydraulic lag): a little more than the revolutions asked for.
    const double spin_s =
        plan.revolutions * 2.0 * M_PI / std::max(1e-3, std::abs(plan.yaw_rate_rad_s)) + 0.3;
    const int spin_steps = static_cast<int>(std::ceil(spin_s * steps_per_second));
    for (int k = 0; k < spin_steps; ++k)
      if (!step(true))
        return finish(SpinRecordingStatus::kStoneLost,
                      "spin recording: the stone slipped (" + where + ")");
    controller.arm_command = {hal::JointCommandMode::kVelocity, {}};
    ++rec.stations_done;
  }
  return finish(SpinRecordingStatus::kOk,
                "spin recording: " + std::to_string(rec.stations_done) + " stations, " +
                    std::to_string(rec.points) + " returns of the held stone in " +
                    std::to_string(rec.scans.size()) + " scans (" +
                    std::to_string(rec.dropped_self) + " on the machine removed)");
}

}  // namespace drystone::sim

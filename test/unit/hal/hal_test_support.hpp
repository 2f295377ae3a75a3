#pragma once
// Shared fixtures for the hal unit tests: the project DBC, HEAP-like joint limits and a minimal
// simulated machine that speaks MachineSideProtocol over a CanBus.

#include <string>
#include <vector>

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/model/joints.hpp"

namespace drystone::hal::test {

inline const Dbc& heap_dbc_for_tests() {
  static const Dbc dbc = Dbc::from_file(default_heap_dbc_path());
  return dbc;
}

// From the public HEAP figures (engineering.md); velocities/accelerations plausible for the arm.
inline model::JointLimits heap_joint_limits() {
  model::JointLimits l{};
  l[0] = {0.0, 0.0, 1.047, 2.0, true};      // cabin slew
  l[1] = {-1.34, 0.44, 0.5, 2.0, false};    // boom
  l[2] = {0.58, 2.78, 0.8, 2.0, false};     // dipper
  l[3] = {0.0, 1.8, 0.755, 2.0, false};     // telescope (m)
  l[4] = {-0.35, 2.28, 1.0, 2.0, false};    // grapple pitch
  l[5] = {-0.698, 0.698, 0.8, 2.0, false};  // grapple roll
  l[6] = {0.0, 0.0, 0.898, 2.0, true};      // grapple yaw
  return l;
}

inline model::JointVector mid_joint_positions() {
  return {0.3, -0.5, 1.5, 0.9, 0.8, 0.1, -1.2};
}

// A machine that reports a fixed (or test-set) state at its DBC cycle times and records the
// controller commands it accepted.
struct FakeMachine {
  FakeMachine(CanBus& bus, const Dbc& dbc) : bus(bus), protocol(dbc) {
    snapshot.joints.position = mid_joint_positions();
    snapshot.grapple.opening = 0.8;
    snapshot.grapple.pressure = 2.0e6;
    snapshot.pose.valid = true;
    snapshot.pose.fix = GnssFix::kRtkFixed;
    snapshot.pose.cabin_in_site.translation() = Eigen::Vector3d(12.5, -7.25, 1.5);
    snapshot.status.mode = MachineMode::kRemoteReady;
    snapshot.status.pilot_pressure_enabled = true;
    snapshot.status.system_pressure = 2.5e7;
  }
  void step(Time now) {
    CanFrame f;
    while (bus.receive(f) == IoStatus::Ok) verdicts.push_back(protocol.handle(f, now));
    protocol.update(now);
    if (silent) return;
    snapshot.uptime = now;
    std::vector<CanFrame> frames;
    protocol.append_due_frames(now, snapshot, frames);
    for (const auto& frame : frames) {
      if (bus.send(frame) == IoStatus::Ok) last_sent = now;
    }
  }
  CanBus& bus;
  MachineSideProtocol protocol;
  MachineSnapshot snapshot;
  bool silent{false};
  Time last_sent{0};
  std::vector<FrameVerdict> verdicts;
};

}  // namespace drystone::hal::test

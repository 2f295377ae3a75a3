// Prints simulated seconds per wall-clock second of the simulated HEAP on the paper-wall site:
// idle arm (LiDARs off and on) and a full-speed arm motion with both VLP-16s running.
#include "drystone/hal/inproc_bus.hpp"
#include "drystone/sim/heap_simulator.hpp"
#include "sim_test_support.hpp"

#include <chrono>
#include <cstdio>

namespace ds = drystone::sim;
namespace dm = drystone::model;
namespace dh = drystone::hal;

namespace {
double measure(ds::HeapSimulator& sim, ds::testing::TestController& c, double seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  ds::testing::hold_for(sim, c, seconds);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return seconds / wall;
}
}  // namespace

int main(int argc, char** argv) {
  const int stones = argc > 1 ? std::atoi(argv[1]) : 40;
  const dm::MachineModel machine = dm::MachineModel::load(dm::default_machine_urdf_path());
  const dh::Dbc dbc = dh::Dbc::from_file(dh::default_heap_dbc_path());
  for (const bool lidars : {false, true}) {
    dh::InprocNetwork net;
    auto mb = net.open("can");
    auto cb = net.open("can");
    ds::HeapSimConfig cfg;
    cfg.lidars_enabled = lidars;
    const auto t0 = std::chrono::steady_clock::now();
    ds::HeapSimulator sim(ds::testing::small_site(stones), machine, dbc, *mb, cfg);
    const double startup =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::size_t packets = 0;
    sim.set_lidar_sink([&](std::size_t, const ds::Vlp16Bytes&) { ++packets; });
    ds::testing::TestController c(*cb, dbc);
    c.start(sim.now());
    const double idle = measure(sim, c, 5.0);
    // Full speed: every joint at its velocity limit (slew, rotator continuous; others reverse).
    c.arm_command.mode = dh::JointCommandMode::kVelocity;
    for (std::size_t i = 0; i < dm::kJointCount; ++i)
      c.arm_command.setpoint[i] = machine.joint_limits()[i].max_velocity;
    c.arm_command.setpoint[1] = -machine.joint_limits()[1].max_velocity;
    const double moving = measure(sim, c, 5.0);
    std::printf(
        "stones %d, lidars %s: start-up %.1f s wall; idle arm %.2f sim s / wall s; full-speed arm "
        "%.2f sim s / wall s; %zu VLP-16 packets\n",
        stones, lidars ? "2 x VLP-16" : "off", startup, idle, moving, packets);
  }
  return 0;
}

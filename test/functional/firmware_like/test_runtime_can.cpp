// The runtime over the HEAP CAN driver on an in-process bus, against a minimal machine side
// speaking the DBC protocol (MachineSideProtocol): alerts leave as OPERATOR_ALERT frames, the
// operator's OPERATOR_ACK frames acknowledge them and reset the latched SafeStop.
#include <gtest/gtest.h>

#include "drystone/firmware_like/runtime.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/hal/inproc_bus.hpp"
#include "runtime_harness.hpp"

using namespace drystone::firmware_like;
using namespace drystone::firmware_like::testing;
using drystone::fsm::State;
namespace dh = drystone::hal;

namespace {

// An ideal machine: joints go where they are commanded; reports RemoteActive, pose valid.
struct FakeMachineSide {
  FakeMachineSide(dh::CanBus& bus, const dh::Dbc& dbc)
      : bus(bus), msp(dbc, dh::ProtocolConfig::from_dbc(dbc)) {}
  dh::CanBus& bus;
  dh::MachineSideProtocol msp;
  bool silent{false};
  std::vector<dh::Alert> alerts;
  drystone::model::JointVector q{0.0, -0.5, 1.2, 0.5, 0.8, 0.0, 0.0};
  bool started{false};

  void step(dh::Time now) {
    if (!started) {
      msp.start(now);
      started = true;
    }
    dh::CanFrame f;
    while (bus.receive(f) == dh::IoStatus::Ok) (void)msp.handle(f, now);
    msp.update(now);
    while (auto a = msp.take_alert()) alerts.push_back(*a);
    if (auto cmd = msp.arm_command(now); cmd && cmd->mode == dh::JointCommandMode::kPosition)
      q = cmd->setpoint;
    if (silent) return;
    dh::MachineSnapshot s;
    s.joints.stamp = now;
    s.joints.position = q;
    s.joints.valid = true;
    s.grapple.stamp = now;
    s.grapple.opening = 1.0;
    s.grapple.valid = true;
    s.pose.stamp = now;
    s.pose.valid = true;
    s.pose.fix = dh::GnssFix::kRtkFixed;
    s.status.stamp = now;
    s.status.mode = dh::MachineMode::kRemoteActive;
    s.status.pilot_pressure_enabled = true;
    s.status.valid = true;
    s.uptime = now;
    std::vector<dh::CanFrame> out;
    (void)msp.append_due_frames(now, s, out);
    for (const dh::CanFrame& frame : out) (void)bus.send(frame);
  }
  void send_ack(std::uint16_t id, dh::AckKind kind, dh::Time now) {
    dh::CanFrame f;
    ASSERT_EQ(msp.encode_acknowledgement({id, kind, now}, f), dh::CodecStatus::kOk);
    ASSERT_EQ(bus.send(f), dh::IoStatus::Ok);
  }
};

}  // namespace

TEST(RuntimeCan, SafeStopAlertGoesOutOnCanAndTheOperatorsCanAckAndResetComeBack) {
  const dh::Dbc dbc = dh::Dbc::from_file(dh::default_heap_dbc_path());
  dh::InprocNetwork net;
  auto controller_bus = net.open("can");
  auto machine_bus = net.open("can");
  FakeMachineSide machine(*machine_bus, dbc);
  dh::HeapDriverConfig dc;
  dc.joint_limits = mock_config().joint_limits;
  dc.protocol = dh::ProtocolConfig::from_dbc(dbc);
  dh::HeapCanDriver driver(*controller_bus, dbc, dc);
  auto link = make_driver_link(driver);
  FakeWorld world(1);
  FakeGraspMotion gm(world);
  drystone::tasks::ManualTime time;
  drystone::tasks::Executor executor(time, 2);
  EventLog log(nullptr);
  log.keep_lines = true;
  Runtime runtime(*link, executor, world, gm, log, RuntimeConfig::from_dbc(dbc));

  dh::Time t{0};
  const auto cycle = [&] {
    t += 20ms;
    time.set(t);
    machine.step(t);
    runtime.cycle(t);
  };
  // Start-up: the driver activates once the machine's states are fresh.
  machine.step(t);
  bool started = false;
  for (int i = 0; i < 20 && !started; ++i) {
    t += 20ms;
    machine.step(t);
    driver.update(t);
    started = runtime.start(t);
  }
  ASSERT_TRUE(started) << link->why();
  for (int i = 0; i < 10; ++i) cycle();
  EXPECT_EQ(runtime.machine().state(), State::kIdle);
  EXPECT_FALSE(runtime.last_flags().communication_lost);

  machine.silent = true;  // the machine's heartbeat and states stop
  for (int i = 0; i < 10 && runtime.machine().state() != State::kSafeStop; ++i) cycle();
  ASSERT_EQ(runtime.machine().state(), State::kSafeStop);
  cycle();
  ASSERT_EQ(machine.alerts.size(), 1U);  // OPERATOR_ALERT arrived at the machine side
  EXPECT_EQ(machine.alerts[0].severity, dh::AlertSeverity::kSafeStop);
  EXPECT_EQ(machine.alerts[0].code, 2U);
  const std::uint16_t id = machine.alerts[0].id;
  EXPECT_EQ(runtime.machine().open_alerts(), std::vector<std::uint16_t>{id});

  machine.silent = false;
  for (int i = 0; i < 10; ++i) cycle();
  EXPECT_EQ(runtime.machine().state(), State::kSafeStop);  // latched
  machine.send_ack(id, dh::AckKind::kAcknowledge, t);      // the operator's panel: acknowledge
  cycle();
  EXPECT_TRUE(runtime.machine().open_alerts().empty());
  machine.send_ack(0, dh::AckKind::kOperatorReset, t);  // ...then operator reset
  cycle();
  EXPECT_EQ(runtime.machine().state(), State::kIdle);
  EXPECT_EQ(driver.lifecycle_state(), dh::LifecycleState::kActive);
  const auto from_can = std::count_if(log.kept.begin(), log.kept.end(), [](const std::string& l) {
    return l.find("\"source\":\"can\"") != std::string::npos;
  });
  EXPECT_EQ(from_can, 2);
}

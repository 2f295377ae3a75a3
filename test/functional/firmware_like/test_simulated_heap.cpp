// The two simulated machines of `drystone simulate` (simulated_heap.hpp): `drystone heap-sim`
// as a lockstep child process (CAN over cannelloni, VLP-16 packets over UDP, ground truth over
// its debug port) must be the in-process simulator bit for bit. Each rig gets its own HEAP
// driver; the same commands go to both (activate, turn the cabin and raise the boom with the
// LiDARs on, turn a stone over sim-side), and after every 10 ms step the stone poses, the
// joints, the grip and every LiDAR packet byte must be equal. A child that is asked for a wrong
// inventory, or a --can URI that is not on loopback, is refused with a message naming it.
// Simulated time only, no sleeps; the child dies with the test.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "drystone/firmware_like/simulated_heap.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"

namespace dfl = drystone::firmware_like;
namespace model = drystone::model;
namespace hal = drystone::hal;

namespace {

const std::string kSiteFile = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/paper-wall.yaml";
const std::string kDrystone = std::string(DRYSTONE_BINARY_DIR) + "/bin/drystone";

model::SiteSpec two_stone_site() {
  auto s = model::load_site(kSiteFile);
  s.inventory.count = 2;
  return s;
}

// One simulated machine with its controller-side driver; records every LiDAR packet.
struct Rig {
  model::MachineModel machine{model::MachineModel::load(model::default_machine_urdf_path())};
  hal::Dbc dbc{hal::Dbc::from_file(hal::default_heap_dbc_path())};
  std::vector<std::pair<std::size_t, drystone::sim::Vlp16Bytes>> packets;
  std::unique_ptr<dfl::SimulatedHeap> heap;
  std::unique_ptr<hal::HeapCanDriver> driver;
  model::JointVector setpoint{};
  bool lidars{false};

  explicit Rig(bool child) {
    const auto site = two_stone_site();
    auto sink = [this](std::size_t sensor, const drystone::sim::Vlp16Bytes& p) {
      packets.emplace_back(sensor, p);
    };
    if (child) {
      dfl::ChildHeapOptions o;
      o.executable = kDrystone;
      o.site_file = kSiteFile;
      o.stones = 2;
      o.seed = site.inventory.seed;
      heap = dfl::make_child_process_heap(site, o, sink);
    } else {
      heap = dfl::make_in_process_heap(site, machine, dbc, site.inventory.seed, sink);
    }
    hal::HeapDriverConfig dc;
    dc.joint_limits = machine.joint_limits();
    dc.protocol = hal::ProtocolConfig::from_dbc(dbc);
    driver = std::make_unique<hal::HeapCanDriver>(heap->controller_bus(), dbc, dc);
  }
  // One 20 ms control cycle: two simulator steps, then the driver holds `setpoint`.
  void cycle() {
    for (int k = 0; k < 2; ++k) {
      heap->set_lidars_active(lidars);
      heap->step();
    }
    driver->update(heap->now());
    if (driver->lifecycle_state() == hal::LifecycleState::kUnconfigured)
      (void)driver->configure(heap->now());
    else if (driver->lifecycle_state() == hal::LifecycleState::kInactive &&
             driver->activate(heap->now()))
      setpoint = heap->joint_positions();
    else if (driver->lifecycle_state() == hal::LifecycleState::kActive)
      (void)driver->command_joints({hal::JointCommandMode::kPosition, setpoint}, heap->now());
  }
};

void expect_same_state(const Rig& a, const Rig& b, int cycle) {
  ASSERT_EQ(a.heap->now(), b.heap->now()) << "cycle " << cycle;
  ASSERT_EQ(a.heap->joint_positions(), b.heap->joint_positions()) << "cycle " << cycle;
  ASSERT_EQ(a.heap->grapple_opening(), b.heap->grapple_opening()) << "cycle " << cycle;
  ASSERT_EQ(a.heap->held_stone(), b.heap->held_stone()) << "cycle " << cycle;
  ASSERT_EQ(a.heap->site_T_grapple().matrix(), b.heap->site_T_grapple().matrix())
      << "cycle " << cycle;
  ASSERT_EQ(a.heap->stone_count(), b.heap->stone_count());
  for (std::size_t i = 0; i < a.heap->stone_count(); ++i)
    ASSERT_EQ(a.heap->stone_pose(i).matrix(), b.heap->stone_pose(i).matrix())
        << "stone " << i << ", cycle " << cycle;
  ASSERT_EQ(a.packets.size(), b.packets.size()) << "cycle " << cycle;
  ASSERT_EQ(a.driver->lifecycle_state(), b.driver->lifecycle_state()) << "cycle " << cycle;
}

}  // namespace

TEST(SimulatedHeap, TheHeapSimChildIsTheInProcessSimulatorBitForBit) {
  Rig local(false), child(true);
  ASSERT_EQ(local.heap->stone_count(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(local.heap->stone(i).id, child.heap->stone(i).id);
    EXPECT_EQ(local.heap->stone_pose(i).matrix(), child.heap->stone_pose(i).matrix());
  }
  // Activation, then the cabin turns 0.3 rad and the boom rises 0.1 rad with the LiDARs on.
  const std::size_t slew = model::index(model::JointId::kCabinSlew);
  const std::size_t boom = model::index(model::JointId::kBoom);
  int cycle = 0;
  for (; cycle < 50; ++cycle) {
    local.cycle(), child.cycle();
    expect_same_state(local, child, cycle);
  }
  ASSERT_EQ(local.driver->lifecycle_state(), hal::LifecycleState::kActive);
  local.lidars = child.lidars = true;
  // Setpoints ramp at a third of the joints' velocity limits (a jump is refused by the driver's
  // rate-limit check).
  const double slew_start = local.heap->joint_positions()[slew];
  const double slew_step = local.machine.joint_limits()[slew].max_velocity / 3.0 * 0.02;
  const double boom_step = local.machine.joint_limits()[boom].max_velocity / 3.0 * 0.02;
  const double slew_goal = local.setpoint[slew] + 0.3, boom_goal = local.setpoint[boom] + 0.1;
  for (; cycle < 150; ++cycle) {
    for (Rig* r : {&local, &child}) {
      r->setpoint[slew] = std::min(slew_goal, r->setpoint[slew] + slew_step);
      r->setpoint[boom] = std::min(boom_goal, r->setpoint[boom] + boom_step);
    }
    local.cycle(), child.cycle();
    expect_same_state(local, child, cycle);
  }
  EXPECT_GT(std::abs(local.heap->joint_positions()[slew] - slew_start), 0.05)
      << "the cabin did not move: the commands did not reach the machine";
  EXPECT_GT(local.packets.size(), 100u);
  for (std::size_t k = 0; k < local.packets.size(); ++k) {
    ASSERT_EQ(local.packets[k].first, child.packets[k].first) << "packet " << k;
    ASSERT_EQ(local.packets[k].second, child.packets[k].second) << "packet " << k;
  }
  // The operator turns stone 1 over sim-side; it falls and settles the same in both.
  local.lidars = child.lidars = false;
  const model::Vector3 face(0.0, -1.0, 0.0);
  ASSERT_TRUE(local.heap->flip_stone(1, face));
  ASSERT_TRUE(child.heap->flip_stone(1, face));
  EXPECT_EQ(local.heap->stone_pose(1).matrix(), child.heap->stone_pose(1).matrix());
  for (; cycle < 250; ++cycle) {
    local.cycle(), child.cycle();
    expect_same_state(local, child, cycle);
  }
}

TEST(SimulatedHeap, AChildWithAnotherInventoryIsRefused) {
  // The controller builds 3 stones, the child is told 2: the inventories differ.
  auto site = two_stone_site();
  site.inventory.count = 3;
  dfl::ChildHeapOptions o;
  o.executable = kDrystone;
  o.site_file = kSiteFile;
  o.stones = 2;
  try {
    (void)dfl::make_child_process_heap(site, o, {});
    FAIL() << "a different inventory was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("stones"), std::string::npos) << e.what();
  }
}

TEST(SimulatedHeap, ACanUriOffLoopbackOrNotCannelloniIsBadInput) {
  dfl::ChildHeapOptions o;
  o.executable = kDrystone;
  o.site_file = kSiteFile;
  o.can_uri = "cannelloni:192.168.0.10:20000:20001";
  EXPECT_THROW((void)dfl::make_child_process_heap(two_stone_site(), o, {}), drystone::InputError);
  o.can_uri = "socketcan:can0";
  EXPECT_THROW((void)dfl::make_child_process_heap(two_stone_site(), o, {}), drystone::InputError);
  o.can_uri = "cannelloni:127.0.0.1:70000:0";
  EXPECT_THROW((void)dfl::make_child_process_heap(two_stone_site(), o, {}), drystone::InputError);
  o.can_uri = "cannelloni:127.0.0.1:20000:20000";
  EXPECT_THROW((void)dfl::make_child_process_heap(two_stone_site(), o, {}), drystone::InputError);
}

TEST(SimulatedHeap, AHeapSimThatCannotStartIsReportedWithItsExitStatus) {
  dfl::ChildHeapOptions o;
  o.executable = kDrystone;
  o.site_file = std::string(DRYSTONE_SOURCE_DIR) + "/config/sites/no-such-site.yaml";
  try {
    (void)dfl::make_child_process_heap(two_stone_site(), o, {});
    FAIL() << "a child that cannot load its site was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("did not start"), std::string::npos) << e.what();
  }
}

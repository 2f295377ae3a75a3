// MachineLink adapters: the HEAP CAN driver (real machine or simulator over CAN) and the HAL mock.
#include "drystone/firmware_like/runtime.hpp"
#include "drystone/hal/heap_can_driver.hpp"
#include "drystone/hal/mock/mock_machine.hpp"

namespace drystone::firmware_like {
namespace {

class DriverLink final : public MachineLink {
 public:
  explicit DriverLink(hal::HeapCanDriver& d) : d_(d) {}
  bool start(hal::Time now) override {
    if (d_.lifecycle_state() == hal::LifecycleState::kUnconfigured && !d_.configure(now)) {
      why_ = "driver configure refused: " + d_.lifecycle().last_reason();
      return false;
    }
    // The machine needs a few cycles of traffic before the link is fresh; the caller retries.
    d_.update(now);
    if (!d_.activate(now)) {
      why_ = "driver activate refused (communication not fresh, integrity fault or E-stop)";
      return false;
    }
    return true;
  }
  void update(hal::Time now) override { d_.update(now); }
  LinkStatus status(hal::Time) const override {
    const hal::DriverFaultFlags f = d_.fault_flags();
    LinkStatus s;
    s.communication_lost = f.communication_lost || f.transport_error;
    s.estop_active = f.estop_active;
    s.integrity_fault = f.integrity_fault;
    s.machine_fault = f.machine_fault;
    s.pose_valid = d_.machine_pose().valid || f.communication_lost;  // loss is its own flag
    return s;
  }
  hal::Arm& arm() override { return d_; }
  hal::Grapple& grapple() override { return d_; }
  hal::OperatorChannel& operator_channel() override { return d_; }
  bool operator_reset(hal::Time now) override {
    if (d_.lifecycle_state() == hal::LifecycleState::kFault && !d_.operator_reset(now))
      return false;
    return d_.lifecycle_state() == hal::LifecycleState::kActive || d_.activate(now);
  }
  void stop(hal::Time now) override { (void)d_.deactivate(now); }
  std::string why() const override { return why_; }

 private:
  hal::HeapCanDriver& d_;
  std::string why_;
};

class MockLink final : public MachineLink {
 public:
  explicit MockLink(hal::mock::MockMachine& m) : m_(m) {}
  bool start(hal::Time now) override {
    if (!m_.configure(now) || !m_.activate(now)) {
      why_ = "mock refused to activate (E-stop or silent)";
      return false;
    }
    return true;
  }
  void update(hal::Time now) override { m_.step(now); }
  LinkStatus status(hal::Time now) const override {
    LinkStatus s;
    const hal::JointState js = m_.arm().joint_state();
    s.communication_lost = now - js.stamp > m_.config().deadman;
    s.estop_active = m_.faults().estop;
    s.machine_fault = false;
    s.pose_valid = m_.pose().machine_pose().valid || s.communication_lost;
    return s;
  }
  hal::Arm& arm() override { return m_.arm(); }
  hal::Grapple& grapple() override { return m_.grapple(); }
  hal::OperatorChannel& operator_channel() override { return m_.operator_channel(); }
  bool operator_reset(hal::Time now) override {
    if (m_.lifecycle_state() == hal::LifecycleState::kFault && !m_.operator_reset(now))
      return false;
    return m_.lifecycle_state() == hal::LifecycleState::kActive || m_.activate(now);
  }
  void stop(hal::Time now) override { (void)m_.deactivate(now); }
  std::string why() const override { return why_; }

 private:
  hal::mock::MockMachine& m_;
  std::string why_;
};

}  // namespace

std::unique_ptr<MachineLink> make_driver_link(hal::HeapCanDriver& driver) {
  return std::make_unique<DriverLink>(driver);
}
std::unique_ptr<MachineLink> make_mock_link(hal::mock::MockMachine& machine) {
  return std::make_unique<MockLink>(machine);
}

}  // namespace drystone::firmware_like

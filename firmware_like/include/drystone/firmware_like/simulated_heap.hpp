#pragma once
/// @file simulated_heap.hpp
/// The simulated HEAP as `drystone simulate`'s loop drives it: in this process (a
/// sim::HeapSimulator on an in-process CAN bus) or as a separate `drystone heap-sim` child
/// process (CAN over cannelloni/UDP, VLP-16 packets over UDP, both on loopback), which is what
/// the machine issue's process split asks for and the closest the simulated site gets to the
/// real machine's wiring.
///
/// Both run in lockstep with the controller (ArduPilot SITL's lockstep, over the child's debug
/// port): step() advances the simulator by one of its control periods and returns only when
/// every CAN frame and LiDAR packet it sent during that step has been received here, and the
/// child steps only once it holds every frame the controller sent before. Planning therefore
/// takes no simulated time and a run is deterministic either way: the same site, seed and
/// commands give the same states (the child's replies carry its doubles exactly).
///
/// Ground truth (stone poses, the held stone, the grapple) is what the services and the report
/// read as the simulator's truth; over the child it comes with each step's reply. LiDAR packets
/// go to the sink given at construction, during step(), in emission order per sensor.
///
/// Errors: a child that does not start, dies, or stops answering throws std::runtime_error
/// naming what happened (the run cannot go on without its machine); bad --can URIs throw
/// InputError. Thread-safety: one thread (the simulation loop).

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/time.hpp"
#include "drystone/model/geometry.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/sim/heap_simulator.hpp"
#include "drystone/sim/vlp16.hpp"

namespace drystone::firmware_like {

using LidarSink = std::function<void(std::size_t sensor, const sim::Vlp16Bytes& packet)>;

class SimulatedHeap {
 public:
  virtual ~SimulatedHeap() = default;
  /// The CAN bus the controller's driver uses to talk to this machine.
  virtual hal::CanBus& controller_bus() = 0;
  /// One simulator control period (10 ms); LiDAR packets reach the sink meanwhile.
  virtual void step() = 0;
  virtual hal::Time now() const = 0;
  virtual hal::Duration control_period() const = 0;
  /// The LiDARs cast rays (and send packets) only while active.
  virtual void set_lidars_active(bool active) = 0;

  virtual std::size_t stone_count() const = 0;
  virtual const model::Stone& stone(std::size_t i) const = 0;
  virtual model::Transform stone_pose(std::size_t i) const = 0;
  virtual std::optional<std::size_t> held_stone() const = 0;
  virtual model::Transform site_T_grapple() const = 0;
  virtual double grapple_opening() const = 0;
  /// The stones the grapple or the held stone touched during the last step (the simulator's
  /// ground truth, sim::HeapSimulator::machine_contacts).
  virtual std::vector<sim::MachineContact> machine_contacts() const = 0;
  virtual model::JointVector joint_positions() const = 0;
  /// Turns stone i over where it lies with `face_down` (stone frame) down (the operator's flip
  /// on another machine); false when the stone is held.
  virtual bool flip_stone(std::size_t i, const model::Vector3& face_down) = 0;
  /// Human-readable: "in-process" or "heap-sim child pid N over cannelloni ...".
  virtual std::string description() const = 0;
};

/// A sim::HeapSimulator in this process on an in-process CAN bus; `seed` as HeapSimConfig::seed.
/// `machine` and `dbc` must outlive it.
std::unique_ptr<SimulatedHeap> make_in_process_heap(const model::SiteSpec& site,
                                                    const model::MachineModel& machine,
                                                    const hal::Dbc& dbc, std::uint64_t seed,
                                                    LidarSink sink);

struct ChildHeapOptions {
  /// The controller's view: cannelloni:HOST:REMOTE_PORT:LOCAL_PORT, HOST a loopback address;
  /// port 0 picks a free one.
  std::string can_uri{"cannelloni:127.0.0.1:0:0"};
  std::string executable;                       ///< the drystone binary (default: /proc/self/exe)
  std::string site_file;                        ///< given to the child
  std::optional<std::size_t> stones;            ///< --stones for the child
  std::optional<std::uint64_t> inventory_seed;  ///< --inventory-seed for the child
  std::uint64_t seed{0};                        ///< --seed (HeapSimConfig::seed)
  int reply_timeout_ms{10000};  ///< a step the child does not answer within this is fatal
};

/// Starts `drystone heap-sim --lockstep` as a child process (it dies with this process) and
/// talks to it over loopback UDP. `site` must be the site the child loads with the same
/// overrides: its inventory is built here too and checked against the child's (ids, masses).
std::unique_ptr<SimulatedHeap> make_child_process_heap(const model::SiteSpec& site,
                                                       const ChildHeapOptions& options,
                                                       LidarSink sink);

}  // namespace drystone::firmware_like

#pragma once
/// @file heap_simulator.hpp
/// The simulated HEAP: an ODE world (terrain + every inventory stone as a rigid body at its
/// staging pose, settled at start-up), the arm driven through hydraulic-like dynamics
/// (hydraulic_arm.hpp), a two-jaw grapple that grips, two simulated VLP-16s on the cabin roof,
/// and the machine side of the HEAP CAN protocol (hal::MachineSideProtocol over any hal::CanBus).
///
/// Lockstep: step() advances the simulator's own clock by one control period (default 10 ms):
/// drain and check the received CAN frames, apply the controller's commands, run the physics
/// sub-steps (2 ms), fire the LiDARs, send every periodic frame that is due (heartbeat, status,
/// joints, grapple, cabin pose at their DBC cycle times), from the first step on, whether or not
/// a controller listens. No wall clock is read: the same site, seed and received frames give the
/// same states and bytes. Pacing against real time is the caller's business (heap-sim command).
///
/// Machine-side safety: arm commands are followed only while the controller's heartbeat says
/// Active and a complete valid arm command is younger than the deadman (DBC DrystoneDeadmanTimeMs);
/// otherwise the arm stops and holds (valves closed) and the grapple keeps its grip.
///
/// Grip: while closing, a stone touched by both jaws with at least grip_force_N normal force each
/// becomes held: it follows the grapple rigidly (a kinematic body) until the grapple opens, or it
/// slips (fault knob, or when 2 x friction x closing force cannot carry its weight). A released or
/// slipped stone is a dynamic body again and settles under physics.
///
/// Frames: site (ENU) -> base (site.machine pose) -> machine links (model::MachineModel).
/// Errors: bad site/URDF/DBC input throws at construction (InputError / DbcError /
/// std::invalid_argument); runtime faults are counters and flags, never exceptions.
/// Thread-safety: not thread-safe; one thread drives step() and the accessors.

#include "drystone/hal/can_bus.hpp"
#include "drystone/hal/dbc.hpp"
#include "drystone/hal/heap_protocol.hpp"
#include "drystone/hal/time.hpp"
#include "drystone/model/machine_model.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/model/site.hpp"
#include "drystone/physics/world.hpp"
#include "drystone/sim/hydraulic_arm.hpp"
#include "drystone/sim/simulated_vlp16.hpp"

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

namespace drystone::sim {

/// A transport-friendly initial pose: boom raised, dipper folded, grapple hanging 1 m above the
/// ground in front of the machine, jaws open 1.2 m.
model::JointVector default_initial_joints();

struct HeapSimConfig {
  hal::Duration control_period{std::chrono::milliseconds(10)};  ///< step() length (CAN cadence)
  /// Physics sub-step = world.time_step_s (divides the period). The ground is the same rigid
  /// terrain collider the planner's worlds use (TerrainContactModel::kHeightFunction): a stone
  /// rests on the ground's high points, as the planner expects.
  physics::WorldSettings world{};
  bool lidars_enabled{true};
  Vlp16Config lidar{};    ///< range noise and seeds are taken from the site's sensors section
  std::uint64_t seed{0};  ///< mixed into every RNG seed (LiDAR noise, pose noise, solver)
  model::JointVector initial_joints{default_initial_joints()};
  double initial_opening_m{1.2};
  double grip_force_N{1500.0};             ///< per-jaw normal force that counts as a grip
  double closing_flow_pressure_pa{2.0e6};  ///< pressure while the jaws move without load
  double jaw_stone_friction{0.8};          ///< for the weight-carrying check of a grip
  double settle_time_s{15.0};  ///< start-up settling budget (simulated; 40 staged stones were still
                               ///< creeping after 4 s and then counted as disturbed by the arm)
  bool pose_noise{true};       ///< add the site's pose noise to the reported cabin pose
  /// The wrist force sensor (GRAPPLE_LOAD): a held stone is driven kinematically and ODE makes
  /// no contacts between it and the (static) terrain, so its pressing into the ground is
  /// modelled as a spring on its deepest hull vertex below the terrain, N/m (compacted gravel
  /// under a tonne-class stone). Contacts with other stones come from the physics.
  double held_terrain_stiffness_N_m{5.0e6};
};

/// Fault knobs and counters.
struct HeapSimFaults {
  bool slip{false};            ///< the held stone slips out (and nothing can be gripped)
  bool machine_silent{false};  ///< the machine sends nothing (heartbeat loss seen by the driver)
};

struct HeapSimCounters {
  std::uint64_t frames_received{0};
  std::uint64_t frames_rejected{0};  ///< failed the E2E/range checks (never acted on)
  std::uint64_t frames_sent{0};
  std::uint64_t send_failures{0};
  std::uint64_t grips{0};
  std::uint64_t releases{0};
  std::uint64_t slips{0};
  std::uint64_t lidar_packets{0};
};

/// The machine touched a stone during the last step: the grapple (housing or jaws) or the stone
/// it holds pressed on it. Ground truth for the collision figures of `drystone simulate`; the
/// controller never sees it (its wrist force sensor is all it has).
struct MachineContact {
  std::size_t stone{0};            ///< the touched stone (never the held one)
  bool by_held_stone{false};       ///< pressed by the held stone, else by the grapple itself
  double max_normal_force_N{0.0};  ///< the largest contact normal force of the step's sub-steps
};

/// Adds `contact` to `contacts`: a new entry, or the larger force on the entry for the same
/// stone touched the same way.
void add_machine_contact(std::vector<MachineContact>& contacts, const MachineContact& contact);

/// Receives every emitted VLP-16 packet: sensor index (0 = lidar_left, 1 = lidar_right), bytes.
using LidarPacketSink = std::function<void(std::size_t sensor, const Vlp16Bytes& packet)>;

class HeapSimulator {
 public:
  /// Builds the world from the site (terrain, inventory, staging poses), settles it, and starts
  /// the protocol at time 0. `machine`, `dbc` and `bus` must outlive the simulator.
  HeapSimulator(const model::SiteSpec& site, const model::MachineModel& machine,
                const hal::Dbc& dbc, hal::CanBus& bus, HeapSimConfig config = {});
  ~HeapSimulator();
  HeapSimulator(const HeapSimulator&) = delete;
  HeapSimulator& operator=(const HeapSimulator&) = delete;

  /// One control period (see the file comment).
  void step();
  /// Steps until now() >= now() + duration (at least one step for duration > 0).
  void run_for(hal::Duration duration);
  hal::Time now() const { return now_; }
  hal::Duration control_period() const { return config_.control_period; }

  void set_lidar_sink(LidarPacketSink sink) { lidar_sink_ = std::move(sink); }
  /// While inactive the LiDARs spin on without casting rays or emitting packets (a listener that
  /// only needs scans now and then saves the ray casting); active by default.
  void set_lidars_active(bool active) { lidars_active_ = active; }
  bool lidars_active() const { return lidars_active_; }

  // ---- state (for tests, the debug channel and the benchmark) ----
  model::JointVector joint_positions() const { return arm_.positions(); }
  model::JointVector joint_velocities() const { return arm_.velocities(); }
  bool arm_holding() const { return arm_.holding(); }  ///< valves closed (no valid command)
  bool controller_timed_out() const;
  double grapple_opening() const { return opening_; }
  bool grapple_holding() const { return held_.has_value(); }
  std::optional<std::size_t> held_stone() const { return held_; }
  hal::GrappleMode grapple_mode() const { return grapple_mode_; }
  model::Transform site_T_base() const { return site_T_base_; }
  model::Transform site_T_grapple() const;
  model::Transform site_T_sensor(std::size_t sensor) const;
  std::size_t stone_count() const { return stones_.size(); }
  const model::Stone& stone(std::size_t i) const { return stones_.at(i).stone; }
  /// site_T_stone (canonical stone frame).
  model::Transform stone_pose(std::size_t i) const;
  const model::MachineModel& machine() const { return machine_; }
  const model::Heightfield& terrain() const { return terrain_; }
  /// The ray-cast scene the LiDARs see (terrain, stones, arm links), poses as of the last step.
  const model::RayCaster& scene() const { return scene_; }
  const HeapSimCounters& counters() const { return counters_; }
  /// The stones the machine touched during the last step (see MachineContact), by stone index.
  const std::vector<MachineContact>& machine_contacts() const { return machine_contacts_; }
  const hal::MachineSideProtocol& protocol() const { return protocol_; }

  // ---- sim-side commands ----
  HeapSimFaults& faults() { return faults_; }
  /// Turns stone i over where it lies (rotated pi about its horizontal long axis, lifted clear of
  /// the terrain, then left to settle). False if the stone is held (or i is out of range).
  bool flip_stone(std::size_t i);
  /// Same, but laid with `face_down` (a unit direction in the stone's canonical frame, e.g. -y)
  /// pointing down: the smallest rotation that turns that side to the ground (as the operator
  /// asked to "put face -y down"), pi about the long axis when it points straight up.
  bool flip_stone(std::size_t i, const model::Vector3& face_down);

 private:
  struct SimStone {
    model::Stone stone;
    physics::ConvexHull hull;
    physics::BodyId body;
    model::GeometryId geometry{model::kNoGeometry};
  };
  struct LinkGeometry {
    model::MachineLink link;
    model::GeometryId geometry;
  };
  void receive_frames();
  void apply_commands();
  void physics_substep(double h);
  void update_grip();
  /// This sub-step's force on the grapple, site frame, N (see HeapSimConfig and GRAPPLE_LOAD).
  model::Vector3 grapple_load_site() const;
  /// Adds this sub-step's machine contacts to machine_contacts_.
  void record_machine_contacts();
  void grip(std::size_t stone);
  void release(bool slipped);
  void update_scene();
  void fire_lidars(hal::Time from, hal::Time to);
  void send_due_frames();
  hal::MachineSnapshot snapshot() const;
  model::LinkPoses link_poses() const;

  const model::MachineModel& machine_;
  const hal::Dbc& dbc_;
  hal::CanBus& bus_;
  HeapSimConfig config_;
  hal::MachineSideProtocol protocol_;
  physics::PhysicsWorld world_;
  model::Heightfield terrain_;
  model::Transform site_T_base_{model::Transform::Identity()};
  HydraulicArm arm_;
  std::vector<SimStone> stones_;
  struct GrappleBody {
    model::MachineLink link;
    model::Transform link_T_body;
    physics::BodyId body;
  };
  std::vector<GrappleBody> grapple_bodies_;
  physics::BodyId jaw_left_, jaw_right_, housing_;
  model::RayCaster scene_;
  std::vector<LinkGeometry> link_geometry_;
  std::vector<SimulatedVlp16> lidars_;
  std::vector<model::Transform> last_sensor_pose_;
  LidarPacketSink lidar_sink_;
  bool lidars_active_{true};
  std::vector<Vlp16Bytes> packet_buffer_;
  std::vector<hal::CanFrame> tx_buffer_;

  hal::Time now_{0};
  double opening_{0.0};
  double target_opening_{0.0};
  double closing_pressure_{0.0};
  hal::GrappleMode grapple_mode_{hal::GrappleMode::kHold};
  std::optional<std::size_t> held_;
  bool regrip_blocked_{false};
  model::Transform grapple_T_held_{model::Transform::Identity()};
  // The wrist force sensor: the force on the grapple (site frame), summed over the sub-steps of
  // the current cycle, and the last full cycle's mean (what GRAPPLE_LOAD reports).
  model::Vector3 load_sum_site_N_{model::Vector3::Zero()};
  int load_substeps_{0};
  model::Vector3 load_site_N_{model::Vector3::Zero()};
  HeapSimFaults faults_;
  HeapSimCounters counters_;
  std::vector<MachineContact> machine_contacts_;
  struct PoseNoise;
  std::unique_ptr<PoseNoise> pose_noise_;
};

}  // namespace drystone::sim

#include "drystone/sim/heap_simulator.hpp"

#include "drystone/model/assert.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace drystone::sim {

namespace {

using model::MachineLink;
using model::Transform;
using model::Vector3;

constexpr double kGravity = 9.81;
constexpr double kSystemPressurePa = 30.0e6;
constexpr std::size_t kMaxFramesPerStep = 2000;  // bounds the receive loop against a flood

// A polytope (vertex list) as a closed triangle mesh for the ray caster: its hull,
// fan-triangulated.
model::TriangleMesh polytope_mesh(const model::ConvexPolytope& polytope) {
  const physics::ConvexHull hull = physics::compute_convex_hull(polytope.vertices);
  model::TriangleMesh mesh;
  mesh.vertices = hull.vertices;
  for (const auto& face : hull.faces) {
    for (std::size_t k = 1; k + 1 < face.vertices.size(); ++k) {
      mesh.faces.push_back({static_cast<std::int32_t>(face.vertices[0]),
                            static_cast<std::int32_t>(face.vertices[k]),
                            static_cast<std::int32_t>(face.vertices[k + 1])});
    }
  }
  return mesh;
}

std::vector<Vector3> link_vertices(const model::MachineModel& machine, MachineLink link) {
  std::vector<Vector3> v;
  for (const auto& c : machine.link_collisions()) {
    if (c.link == link) v.insert(v.end(), c.polytope.vertices.begin(), c.polytope.vertices.end());
  }
  return v;
}

std::uint64_t mix_seed(std::uint64_t a, std::uint64_t b) {
  // splitmix64 step: decorrelates nearby seeds.
  std::uint64_t z = a + 0x9E3779B97F4A7C15ULL * (b + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

}  // namespace

struct HeapSimulator::PoseNoise {
  std::mt19937_64 rng;
  std::normal_distribution<double> normal{0.0, 1.0};
  double position_sigma{0.0};
  double yaw_sigma{0.0};
};

model::JointVector default_initial_joints() {
  // Boom up 0.8 rad, dipper folded to point 1 rad below the horizontal, grapple pitched to hang
  // vertically: the closing centre ~0.9 m above the ground about 4.7 m ahead.
  return {0.0, -0.6, 1.8, 0.0, 0.57, 0.0, 0.0};
}

HeapSimulator::HeapSimulator(const model::SiteSpec& site, const model::MachineModel& machine,
                             const hal::Dbc& dbc, hal::CanBus& bus, HeapSimConfig config)
    : machine_(machine),
      dbc_(dbc),
      bus_(bus),
      config_(config),
      protocol_(dbc, hal::ProtocolConfig::from_dbc(dbc)),
      world_([&] {
        physics::WorldSettings w = config.world;
        w.solver_seed = static_cast<std::uint32_t>(mix_seed(config.seed, 1));
        return w;
      }()),
      arm_(machine.joint_limits(), machine.joint_dynamics(), config.initial_joints) {
  const double h = config_.world.time_step_s;
  const double period = hal::to_seconds(config_.control_period);
  DRYSTONE_DEMAND(period > 0.0 && h > 0.0, "control period and time step must be > 0");
  DRYSTONE_DEMAND(std::abs(period / h - std::round(period / h)) < 1e-6,
                  "the physics step must divide the control period");

  terrain_ = model::build_terrain(site.terrain);
  world_.set_terrain(terrain_);
  site_T_base_ = site.machine.site_T_base();

  // Stones at their staging poses.
  std::vector<model::Stone> inventory = model::build_inventory(site.inventory);
  const std::vector<Transform> poses = model::staging_poses(site, inventory, terrain_);
  stones_.reserve(inventory.size());
  scene_.add_mesh(terrain_.to_mesh());  // geometry 0
  for (std::size_t i = 0; i < inventory.size(); ++i) {
    SimStone s;
    s.stone = std::move(inventory[i]);
    s.hull =
        physics::compute_simplified_hull(s.stone.mesh.vertices, config_.world.stone_hull_level);
    s.body = world_.add_convex(s.stone.id, s.hull, s.stone.mass_properties, poses[i]);
    s.geometry = scene_.add_mesh(s.stone.mesh, poses[i]);
    stones_.push_back(std::move(s));
  }

  // Kinematic grapple bodies: housing and jaws follow forward kinematics.
  opening_ = std::clamp(config_.initial_opening_m, 0.0, machine_.grapple().max_opening);
  target_opening_ = opening_;
  const model::LinkPoses lp = link_poses();
  // ODE's convex geometry needs its body origin inside the solid (a jaw's link frame lies on its
  // inner face), so each body frame is its solid's centroid: link_T_body = translation(centroid).
  auto add_grapple_body = [&](const char* body_name, MachineLink link) {
    std::vector<Vector3> v = link_vertices(machine_, link);
    Vector3 centroid = Vector3::Zero();
    for (const Vector3& p : v) centroid += p;
    centroid /= static_cast<double>(v.size());
    for (Vector3& p : v) p -= centroid;
    const Transform link_T_body{Eigen::Translation3d(centroid)};
    const physics::BodyId body = world_.add_kinematic_convex(
        body_name, v, site_T_base_ * lp[model::index(link)] * link_T_body);
    grapple_bodies_.push_back({link, link_T_body, body});
    return body;
  };
  housing_ = add_grapple_body("grapple_housing", MachineLink::kGrapple);
  jaw_left_ = add_grapple_body("jaw_left", MachineLink::kJawLeft);
  jaw_right_ = add_grapple_body("jaw_right", MachineLink::kJawRight);

  // The LiDARs see the arm from the boom on (base and cabin are static in the sensors' view and
  // cropped by any self-filter anyway).
  for (const auto& c : machine_.link_collisions()) {
    if (c.link == MachineLink::kBase || c.link == MachineLink::kCabin) continue;
    link_geometry_.push_back({c.link, scene_.add_mesh(polytope_mesh(c.polytope))});
  }

  const physics::RestCriteria rest{config_.settle_time_s, 0.01, 0.02, 0.3, {}};
  const physics::RestResult settled = world_.run_until_rest(rest);
  spdlog::info("heap-sim: {} stones settled in {:.2f} s (at rest: {})", stones_.size(),
               settled.simulated_s, settled.at_rest);

  pose_noise_ = std::make_unique<PoseNoise>();
  pose_noise_->rng.seed(mix_seed(config_.seed, site.sensors.seed));
  if (config_.pose_noise) {
    pose_noise_->position_sigma = site.sensors.pose_noise_position_m;
    pose_noise_->yaw_sigma = site.sensors.pose_noise_yaw_rad;
  }

  if (config_.lidars_enabled) {
    for (std::size_t s = 0; s < machine_.sensor_mounts().size(); ++s) {
      Vlp16Config lc = config_.lidar;
      lc.range_noise_m = site.sensors.lidar_range_noise_m;
      lc.seed = mix_seed(mix_seed(config_.seed, site.sensors.seed), 100 + s);
      lidars_.emplace_back(machine_.sensor_mounts()[s].name, lc, now_);
      const std::size_t stone_count = stones_.size();
      lidars_.back().set_reflectivity([stone_count](model::GeometryId g) -> std::uint8_t {
        if (g == 0) return 20;                                               // soil
        if (g > 0 && static_cast<std::size_t>(g) <= stone_count) return 45;  // gneiss
        return 90;                                                           // painted steel
      });
      last_sensor_pose_.push_back(site_T_sensor(s));
    }
  }
  update_scene();
  protocol_.start(now_);
  send_due_frames();  // from start-up, whether or not a controller listens
}

HeapSimulator::~HeapSimulator() = default;

// Machine links use the arm's unwrapped positions; the jaws the current opening.
model::LinkPoses HeapSimulator::link_poses() const {
  return machine_.forward_kinematics(arm_.raw_positions(), opening_);
}

Transform HeapSimulator::site_T_grapple() const {
  return site_T_base_ * machine_.base_T_grapple(arm_.raw_positions());
}

Transform HeapSimulator::site_T_sensor(std::size_t sensor) const {
  const auto& mount = machine_.sensor_mounts().at(sensor);
  return site_T_base_ * machine_.base_T_sensor(
                            mount, arm_.raw_positions()[model::index(model::JointId::kCabinSlew)]);
}

Transform HeapSimulator::stone_pose(std::size_t i) const {
  return world_.pose(stones_.at(i).body);
}

bool HeapSimulator::controller_timed_out() const {
  return protocol_.controller_timed_out(now_);
}

void HeapSimulator::run_for(hal::Duration duration) {
  const hal::Time end = now_ + duration;
  do {
    step();
  } while (now_ < end);
}

void HeapSimulator::step() {
  const hal::Time from = now_;
  receive_frames();
  apply_commands();
  machine_contacts_.clear();
  const double h = config_.world.time_step_s;
  const auto substeps = static_cast<int>(std::lround(hal::to_seconds(config_.control_period) / h));
  for (int k = 0; k < substeps; ++k) physics_substep(h);
  // The sensor reports the cycle's mean: a single 2 ms contact solve jitters.
  load_site_N_ = load_substeps_ > 0 ? model::Vector3(load_sum_site_N_ / load_substeps_)
                                    : model::Vector3::Zero();
  load_sum_site_N_.setZero();
  load_substeps_ = 0;
  now_ += config_.control_period;
  update_scene();
  fire_lidars(from, now_);
  send_due_frames();
}

void HeapSimulator::receive_frames() {
  hal::CanFrame frame;
  for (std::size_t n = 0; n < kMaxFramesPerStep; ++n) {
    const hal::IoStatus status = bus_.receive(frame);
    if (status != hal::IoStatus::Ok) break;
    ++counters_.frames_received;
    const hal::FrameVerdict verdict = protocol_.handle(frame, now_);
    if (verdict != hal::FrameVerdict::kAccepted && verdict != hal::FrameVerdict::kUnknownId) {
      ++counters_.frames_rejected;
    }
  }
}

void HeapSimulator::apply_commands() {
  protocol_.update(now_);
  const bool active = protocol_.controller_state() == hal::LifecycleState::kActive &&
                      !protocol_.controller_timed_out(now_);
  std::optional<hal::JointCommand> arm = active ? protocol_.arm_command(now_) : std::nullopt;
  arm_.set_command(arm);
  const std::optional<hal::GrappleCommand> g =
      active ? protocol_.grapple_command(now_) : std::nullopt;
  if (g) {
    grapple_mode_ = g->mode;
    if (g->mode == hal::GrappleMode::kOpen) target_opening_ = g->target_opening;
    if (g->mode == hal::GrappleMode::kClose) closing_pressure_ = g->closing_pressure;
  } else if (!active && grapple_mode_ == hal::GrappleMode::kOpen) {
    // Never keep opening on a fault; closing (or holding a stone) continues: keep the grip.
    grapple_mode_ = hal::GrappleMode::kHold;
  }
}

void HeapSimulator::physics_substep(double h) {
  arm_.step(h);
  const double rate = 2.0 * machine_.grapple().jaw_speed;
  if (grapple_mode_ == hal::GrappleMode::kOpen) {
    if (held_) release(false);
    regrip_blocked_ = false;
    const double target = std::clamp(target_opening_, 0.0, machine_.grapple().max_opening);
    opening_ += std::clamp(target - opening_, -rate * h, rate * h);
  } else if (grapple_mode_ == hal::GrappleMode::kClose && !held_) {
    opening_ = std::max(0.0, opening_ - rate * h);
  }
  const model::LinkPoses lp = link_poses();
  for (const GrappleBody& g : grapple_bodies_) {
    world_.drive_kinematic(g.body, site_T_base_ * lp[model::index(g.link)] * g.link_T_body);
  }
  if (held_) {
    world_.drive_kinematic(
        stones_[*held_].body,
        site_T_base_ * lp[model::index(MachineLink::kGrapple)] * grapple_T_held_);
  }
  world_.step();
  load_sum_site_N_ += grapple_load_site();
  ++load_substeps_;
  record_machine_contacts();
  update_grip();
}

void add_machine_contact(std::vector<MachineContact>& contacts, const MachineContact& contact) {
  const auto same = std::find_if(contacts.begin(), contacts.end(), [&](const MachineContact& m) {
    return m.stone == contact.stone && m.by_held_stone == contact.by_held_stone;
  });
  if (same == contacts.end())
    contacts.push_back(contact);
  else
    same->max_normal_force_N = std::max(same->max_normal_force_N, contact.max_normal_force_N);
}

void HeapSimulator::record_machine_contacts() {
  const std::optional<physics::BodyId> held_body =
      held_ ? std::optional<physics::BodyId>(stones_[*held_].body) : std::nullopt;
  for (const physics::ContactPoint& c : world_.contacts()) {
    // A contact with a kinematic body has the dynamic one as `a` (PhysicsWorld's order).
    const bool by_held = held_body && c.b == *held_body;
    const bool by_grapple = std::any_of(grapple_bodies_.begin(), grapple_bodies_.end(),
                                        [&](const GrappleBody& g) { return g.body == c.b; });
    if (!by_held && !by_grapple) continue;
    for (std::size_t i = 0; i < stones_.size(); ++i) {
      if (stones_[i].body != c.a || held_ == i) continue;
      add_machine_contact(machine_contacts_, {i, by_held, std::max(0.0, c.normal_force_N)});
      break;
    }
  }
}

model::Vector3 HeapSimulator::grapple_load_site() const {
  // Quasi-static (no inertial term): what the jaws hold pulls with its weight, and every contact
  // force on it or on the grapple's own bodies passes through the wrist. The force on the
  // grapple from a contact is minus the force on the dynamic body (ContactPoint::a).
  model::Vector3 load = model::Vector3::Zero();
  std::optional<physics::BodyId> held_body;
  if (held_) {
    const SimStone& s = stones_[*held_];
    held_body = s.body;
    load.z() -= s.stone.mass() * kGravity;
    const Transform pose = world_.pose(s.body);
    double deepest = 0.0;
    for (const Vector3& v : s.hull.vertices) {
      const Vector3 p = pose * v;
      deepest = std::max(deepest, terrain_.height_at(p.x(), p.y()) - p.z());
    }
    load.z() += config_.held_terrain_stiffness_N_m * deepest;
  }
  for (const physics::ContactPoint& c : world_.contacts()) {
    const bool on_held = held_body && c.b == *held_body;
    const bool on_grapple = std::any_of(grapple_bodies_.begin(), grapple_bodies_.end(),
                                        [&](const GrappleBody& g) { return g.body == c.b; });
    if (on_held || on_grapple) load -= c.force_on_a_N;
  }
  return load;
}

void HeapSimulator::update_grip() {
  const double force = closing_pressure_ * machine_.grapple().cylinder_area_m2;
  if (held_) {
    const double weight = stones_[*held_].stone.mass() * kGravity;
    if (faults_.slip || 2.0 * config_.jaw_stone_friction * force < weight) release(true);
    return;
  }
  // After a slip the jaws must open before they can grip again (no grip-slip chatter).
  if (grapple_mode_ != hal::GrappleMode::kClose || faults_.slip || regrip_blocked_) return;
  // Sum each stone's normal force from either jaw over this step's contact points.
  std::vector<std::pair<double, double>> jaw_force(stones_.size(), {0.0, 0.0});
  for (const physics::ContactPoint& c : world_.contacts()) {
    if (c.b != jaw_left_ && c.b != jaw_right_) continue;
    for (std::size_t i = 0; i < stones_.size(); ++i) {
      if (stones_[i].body != c.a) continue;
      (c.b == jaw_left_ ? jaw_force[i].first : jaw_force[i].second) += c.normal_force_N;
      break;
    }
  }
  for (std::size_t i = 0; i < stones_.size(); ++i) {
    if (jaw_force[i].first >= config_.grip_force_N && jaw_force[i].second >= config_.grip_force_N) {
      grip(i);
      return;
    }
  }
}

void HeapSimulator::grip(std::size_t i) {
  SimStone& s = stones_[i];
  const Transform pose = world_.pose(s.body);
  world_.remove_body(s.body);
  s.body = world_.add_convex(s.stone.id, s.hull, s.stone.mass_properties, pose,
                             physics::Motion::kKinematic);
  grapple_T_held_ = site_T_grapple().inverse() * pose;
  held_ = i;
  ++counters_.grips;
  spdlog::debug("heap-sim: gripped {} at opening {:.3f} m", s.stone.id, opening_);
}

void HeapSimulator::release(bool slipped) {
  SimStone& s = stones_[*held_];
  const Transform pose = world_.pose(s.body);
  const Vector3 v = world_.linear_velocity(s.body);
  const Vector3 w = world_.angular_velocity(s.body);
  world_.remove_body(s.body);
  s.body = world_.add_convex(s.stone.id, s.hull, s.stone.mass_properties, pose);
  world_.set_state(s.body, pose, v, w);
  held_.reset();
  regrip_blocked_ = slipped;
  ++(slipped ? counters_.slips : counters_.releases);
  spdlog::debug("heap-sim: {} {}", s.stone.id, slipped ? "slipped" : "released");
}

bool HeapSimulator::flip_stone(std::size_t i) {
  return flip_stone(i, Vector3::Zero());
}

bool HeapSimulator::flip_stone(std::size_t i, const model::Vector3& face_down) {
  if (i >= stones_.size() || held_ == i) return false;
  SimStone& s = stones_[i];
  const Transform pose = world_.pose(s.body);
  Vector3 axis = pose.linear().col(0);  // the long axis, made horizontal
  axis.z() = 0.0;
  if (axis.norm() < 1e-6) axis = Vector3::UnitX();
  Eigen::Matrix3d turn = Eigen::AngleAxisd(M_PI, axis.normalized()).toRotationMatrix();
  if (face_down.norm() > 1e-9) {
    // The side's outward direction in the site frame, turned onto -z by the smallest rotation.
    const Vector3 d = (pose.linear() * face_down.normalized()).normalized();
    const Vector3 down(0.0, 0.0, -1.0);
    const Vector3 c = d.cross(down);
    if (c.norm() > 1e-6)
      turn =
          Eigen::AngleAxisd(std::atan2(c.norm(), d.dot(down)), c.normalized()).toRotationMatrix();
    else if (d.dot(down) > 0.0)
      turn = Eigen::Matrix3d::Identity();  // already down
  }
  Transform flipped = pose;
  flipped.linear() = turn * pose.linear();
  // Lift so that every vertex clears the terrain under it by 3 cm; it then drops and settles.
  double lift = -std::numeric_limits<double>::infinity();
  for (const Vector3& v : s.stone.mesh.vertices) {
    const Vector3 p = flipped.linear() * v + pose.translation();
    lift = std::max(lift, terrain_.height_at(p.x(), p.y()) + 0.03 - p.z());
  }
  flipped.translation().z() += lift;
  world_.set_state(s.body, flipped, Vector3::Zero(), Vector3::Zero());
  return true;
}

void HeapSimulator::update_scene() {
  for (const SimStone& s : stones_) scene_.set_pose(s.geometry, world_.pose(s.body));
  const model::LinkPoses lp = link_poses();
  for (const LinkGeometry& g : link_geometry_) {
    scene_.set_pose(g.geometry, site_T_base_ * lp[model::index(g.link)]);
  }
  scene_.commit();
}

void HeapSimulator::fire_lidars(hal::Time from, hal::Time to) {
  (void)from;
  for (std::size_t s = 0; s < lidars_.size(); ++s) {
    const Transform end = site_T_sensor(s);
    packet_buffer_.clear();
    if (!lidars_active_) {
      lidars_[s].skip(to);
      last_sensor_pose_[s] = end;
      continue;
    }
    lidars_[s].advance(to, last_sensor_pose_[s], end, scene_, packet_buffer_);
    last_sensor_pose_[s] = end;
    counters_.lidar_packets += packet_buffer_.size();
    if (lidar_sink_) {
      for (const Vlp16Bytes& p : packet_buffer_) lidar_sink_(s, p);
    }
  }
}

hal::MachineSnapshot HeapSimulator::snapshot() const {
  hal::MachineSnapshot snap;
  snap.uptime = now_;
  snap.joints.stamp = now_;
  snap.joints.position = arm_.positions();
  snap.joints.velocity = arm_.velocities();
  snap.joints.valid = true;
  snap.grapple.stamp = now_;
  snap.grapple.opening = opening_;
  snap.grapple.holding = held_.has_value();
  snap.grapple.active_mode = grapple_mode_;
  snap.grapple.pressure = held_ ? closing_pressure_
                                : (grapple_mode_ == hal::GrappleMode::kClose && opening_ > 0.0
                                       ? config_.closing_flow_pressure_pa
                                       : 0.0);
  snap.grapple.valid = true;
  // In the grapple frame, clipped to the sensor's range (GRAPPLE_LOAD's +-32767 N) as a real
  // load cell saturates.
  snap.grapple.load_N =
      (site_T_grapple().linear().transpose() * load_site_N_).cwiseMax(-32767.0).cwiseMin(32767.0);
  snap.grapple.load_valid = true;
  snap.pose.stamp = now_;
  snap.pose.cabin_in_site =
      site_T_base_ *
      machine_.joint_transform(MachineLink::kCabin,
                               arm_.raw_positions()[model::index(model::JointId::kCabinSlew)]);
  snap.pose.fix = hal::GnssFix::kRtkFixed;
  snap.pose.valid = true;
  const bool timed_out = protocol_.controller_timed_out(now_);
  snap.status.stamp = now_;
  snap.status.pilot_pressure_enabled = true;
  snap.status.controller_timeout = timed_out;
  snap.status.mode = timed_out ? hal::MachineMode::kRemoteReady : hal::MachineMode::kRemoteActive;
  snap.status.system_pressure = kSystemPressurePa;
  snap.status.valid = true;
  return snap;
}

void HeapSimulator::send_due_frames() {
  hal::MachineSnapshot snap = snapshot();
  // The fused pose carries the site's GNSS/IMU noise (seeded); drawn every cycle so the noise
  // sequence does not depend on which frames happen to be due.
  PoseNoise& n = *pose_noise_;
  const Vector3 dp(n.normal(n.rng), n.normal(n.rng), n.normal(n.rng));
  const double dyaw = n.normal(n.rng);
  snap.pose.cabin_in_site.translation() += n.position_sigma * dp;
  snap.pose.cabin_in_site.linear() =
      Eigen::AngleAxisd(n.yaw_sigma * dyaw, Vector3::UnitZ()).toRotationMatrix() *
      snap.pose.cabin_in_site.linear();
  if (faults_.machine_silent) return;
  tx_buffer_.clear();
  protocol_.append_due_frames(now_, snap, tx_buffer_);
  for (const hal::CanFrame& f : tx_buffer_) {
    if (bus_.send(f) == hal::IoStatus::Ok) {
      ++counters_.frames_sent;
    } else {
      ++counters_.send_failures;
    }
  }
}

}  // namespace drystone::sim

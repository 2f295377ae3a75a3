#pragma once
/// @file world.hpp
/// PhysicsWorld: an ODE rigid-body world holding the terrain, stones (dynamic or static) and
/// kinematically driven bodies (e.g. the grapple's jaws). ODE stays behind a pimpl: including this
/// header pulls in no ODE macros.
///
/// Units: SI (m, s, kg, N, rad). Frames: every pose is `site_T_<body>` (site frame, z up); a stone
/// body's frame is the stone's canonical frame (the frame of `model::Stone::mesh`).
///
/// Thread-safety: one PhysicsWorld must be used by one thread at a time. Different worlds may run
/// concurrently on different threads (the planner validates candidates in parallel); ODE's
/// per-thread data is set up automatically on first use in each thread. Results are
/// deterministic: the same sequence of calls gives bit-identical poses, in any thread, whatever
/// other worlds run concurrently.
///
/// Errors: bad input (a stone whose mass properties are not physical, a degenerate hull, an unknown
/// body id) throws std::invalid_argument naming the problem; misuse that can only be a programmer
/// bug (non-positive time step in settings) is a DRYSTONE_DEMAND.

#include "drystone/model/geometry.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/convex_hull.hpp"

#include <compare>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace drystone::physics {

using model::Transform;

/// Handle of a body in one world. Value 0 is never a valid body.
struct BodyId {
  std::uint32_t value{0};
  bool valid() const { return value != 0; }
  auto operator<=>(const BodyId&) const = default;
};

enum class Motion {
  kDynamic,    ///< moved by gravity and contacts
  kStatic,     ///< fixed in the site, infinite mass (terrain, fixed stones)
  kKinematic,  ///< pose and velocity set by the caller each step; pushes dynamic bodies, is never
               ///< pushed back (infinite mass)
};

/// ODE's auto-disable ("sleep"): a body whose speeds, averaged over `average_samples` steps, stay
/// below the thresholds for `idle_time_s` is frozen until something touches it. Our stones rest
/// with a residual jitter of about 1 cm/s on convex contacts, so thresholds sit just above it.
struct AutoDisableSettings {
  bool enabled{true};
  double linear_speed_m_s{0.02};
  double angular_speed_rad_s{0.04};
  int average_samples{10};  ///< steps averaged
  double idle_time_s{0.4};  ///< s below threshold before sleeping
};

/// How convex bodies touch the terrain heightfield.
enum class TerrainContactModel {
  /// Rigid ground: hull vertices under the bilinear surface and terrain samples inside the hull
  /// (physics/src/terrain_contact.hpp). A flat face rests on the ground's high points. 14 times
  /// cheaper than ODE's collider for 40 boulders on the paper-wall ground (bench_physics).
  kHeightFunction,
  /// ODE's dHeightfield collider. A flat face sinks into the bumps under it (up to 1.5 cm on the
  /// paper-wall site's 1.5 cm roughness), much as a boulder beds into soil. Used by nothing by
  /// default since session 29 (the simulated machine moved to kHeightFunction); bench_physics
  /// compares the two.
  kOdeHeightfield,
};

/// Everything that tunes the simulation. Defaults are chosen for 200-1600 kg dry stones.
struct WorldSettings {
  double time_step_s{0.002};   ///< fixed step of QuickStep, s (> 0)
  int solver_iterations{50};   ///< QuickStep SOR iterations per step
  double sor_relaxation{1.3};  ///< QuickStep over-relaxation
  Vector3 gravity_m_s2{0.0, 0.0, -9.81};
  double friction_stone_stone{0.65};  ///< Coulomb mu, dry gneiss on gneiss
  double friction_stone_ground{0.7};  ///< Coulomb mu, stone on compacted soil/gravel
  double friction_kinematic{0.8};     ///< Coulomb mu, steel jaw (with teeth) on stone
  double restitution{0.0};            ///< 0 = no bounce
  /// Contact softness as ERP/CFM (per contact point). Equivalent spring: stiffness
  /// k = erp / (h * cfm) = 1e8 N/m and damping c = (1 - erp) / cfm = 8e5 N s/m at the defaults.
  double contact_erp{0.2};
  double contact_cfm{1e-6};
  double contact_surface_layer_m{0.0005};  ///< penetration allowed without correction (less jitter)
  double max_correcting_speed_m_s{0.5};    ///< cap on penetration push-out speed
  double global_erp{0.2};                  ///< for non-contact joints
  double global_cfm{1e-9};
  double linear_damping{1e-4};      ///< fraction of linear velocity removed per step
  double angular_damping{1e-3};     ///< fraction of angular velocity removed per step
  int max_contacts_per_pair{8};     ///< kept after manifold reduction (>= 1)
  double terrain_thickness_m{1.0};  ///< solid depth under the lowest terrain sample
  TerrainContactModel terrain_contact{TerrainContactModel::kHeightFunction};
  /// Collision hull detail for add_stone (see compute_simplified_hull): 0 = exact hull.
  int stone_hull_level{3};
  AutoDisableSettings auto_disable{};
  std::uint32_t solver_seed{0};  ///< seed of QuickStep's constraint-order randomisation
};

/// One contact point of the last step. `a` is always a dynamic body; `b` is the other body
/// (dynamic, static, kinematic or terrain). For two dynamic bodies a < b.
struct ContactPoint {
  BodyId a;
  BodyId b;
  Vector3 position{Vector3::Zero()};      ///< site frame, m
  Vector3 normal{Vector3::UnitZ()};       ///< unit, from b into a (the direction b pushes a)
  double depth_m{0.0};                    ///< penetration
  Vector3 force_on_a_N{Vector3::Zero()};  ///< contact force (normal + friction) on a, site frame
  double normal_force_N{0.0};             ///< force_on_a_N . normal (> 0 when pressing)
};

/// Contacts between one body and one other body, summed over the contact points of the last
/// step, seen from `body`: `normal` points from `other` into `body`, forces act on `body`.
struct ContactPair {
  BodyId body;
  BodyId other;
  std::size_t points{0};
  Vector3 normal{Vector3::Zero()};   ///< unit mean normal (force-weighted when forces are non-zero)
  double normal_force_N{0.0};        ///< sum of the points' normal forces on `body`
  Vector3 force_N{Vector3::Zero()};  ///< total contact force on `body`, site frame
};

/// When `run_until_rest` calls the world at rest: no tracked body drifts further from where it was
/// at the start of a `window_s` window than the given mean speeds allow (speed * window_s), for a
/// whole window. Windowed displacement, not instantaneous velocity, so that the ~1 cm/s contact
/// jitter of resting convex bodies does not count as motion.
struct RestCriteria {
  double max_time_s{5.0};            ///< simulated time budget, s
  double linear_speed_m_s{0.01};     ///< mean COM speed over the window, m/s
  double angular_speed_rad_s{0.02};  ///< mean rotation rate over the window, rad/s
  double window_s{0.3};              ///< s (>= one time step)
  std::vector<BodyId> bodies{};      ///< bodies to watch; empty = every dynamic body
};

struct RestResult {
  bool at_rest{false};
  double rest_time_s{0.0};  ///< world time at the start of the quiet window (valid if at_rest)
  double simulated_s{0.0};  ///< simulated time spent in this call
  std::size_t steps{0};
};

class PhysicsWorld {
 public:
  explicit PhysicsWorld(const WorldSettings& settings = {});
  ~PhysicsWorld();
  PhysicsWorld(PhysicsWorld&&) noexcept;
  PhysicsWorld& operator=(PhysicsWorld&&) noexcept;
  PhysicsWorld(const PhysicsWorld&) = delete;
  PhysicsWorld& operator=(const PhysicsWorld&) = delete;

  const WorldSettings& settings() const;

  /// Sets (or replaces) the terrain: an ODE heightfield over the grid's extent, solid down to
  /// `terrain_thickness_m` below its lowest sample. Outside the grid there is no ground.
  /// Throws std::invalid_argument for an empty heightfield.
  BodyId set_terrain(const model::Heightfield& terrain);
  BodyId terrain() const;  ///< invalid when no terrain is set

  /// Adds a stone with its convex hull (computed here, simplified to `stone_hull_level`) and its
  /// mass properties (inertia about the
  /// centre of mass, canonical axes). `site_T_stone` maps canonical coordinates into the site.
  /// Throws std::invalid_argument (naming stone.id) for non-positive mass or a non-positive-
  /// definite inertia (dynamic stones only) or a degenerate hull.
  BodyId add_stone(const model::Stone& stone, const Transform& site_T_stone,
                   Motion motion = Motion::kDynamic);
  /// Same with a precomputed hull (in the stone's canonical frame), to avoid re-running qhull.
  BodyId add_convex(std::string name, const ConvexHull& hull, const model::MassProperties& mass,
                    const Transform& site_T_body, Motion motion = Motion::kDynamic);
  /// Kinematic convex polytope from vertices in its own frame (hull computed here).
  BodyId add_kinematic_convex(std::string name, std::span<const Vector3> vertices,
                              const Transform& site_T_body);
  /// Kinematic box centred on its frame.
  BodyId add_kinematic_box(std::string name, const Vector3& half_extents,
                           const Transform& site_T_body);

  /// Removes a body (its contacts disappear from the next step). Throws for an unknown id.
  void remove_body(BodyId body);
  bool contains(BodyId body) const;
  std::vector<BodyId> bodies() const;  ///< ascending ids, terrain included
  std::size_t body_count() const;
  Motion motion(BodyId body) const;
  const std::string& name(BodyId body) const;

  /// Teleports a dynamic or kinematic body and sets its velocities (site frame, at the body
  /// frame's origin for linear velocity). Wakes it. Throws for static bodies and unknown ids.
  void set_state(BodyId body, const Transform& site_T_body, const Vector3& linear_velocity_m_s,
                 const Vector3& angular_velocity_rad_s);
  /// Drives a kinematic body so that it reaches `site_T_body` at the end of the next step,
  /// by setting its velocities (contacts see the true jaw speed, which friction needs).
  void drive_kinematic(BodyId body, const Transform& site_T_body);

  /// One fixed step of `settings().time_step_s`.
  void step();
  /// Steps round(duration_s / time_step) times (at least once for duration_s > 0).
  void advance(double duration_s);
  /// Steps until the tracked bodies are at rest (see RestCriteria) or max_time_s elapsed.
  RestResult run_until_rest(const RestCriteria& criteria = {});

  double time_s() const;  ///< simulated time since construction
  std::uint64_t step_count() const;

  Transform pose(BodyId body) const;            ///< site_T_body (canonical frame for stones)
  Vector3 linear_velocity(BodyId body) const;   ///< of the body frame origin, site frame, m/s
  Vector3 angular_velocity(BodyId body) const;  ///< site frame, rad/s
  bool is_sleeping(BodyId body) const;          ///< auto-disabled dynamic body

  /// Contact points of the last step, with forces from that step's solve.
  std::span<const ContactPoint> contacts() const;
  /// Contacts of the last step involving `body`, one entry per other body, ascending `other`.
  std::vector<ContactPair> contact_pairs(BodyId body) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// ODE's configuration string (features of the installed build), for logs and diagnostics.
std::string ode_configuration();

}  // namespace drystone::physics

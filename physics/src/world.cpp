#include "drystone/physics/world.hpp"

#include "contact_manifold.hpp"
#include "ode_runtime.hpp"
#include "rest_monitor.hpp"
#include "terrain_contact.hpp"

#include "drystone/model/assert.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>
#include <utility>

namespace drystone::physics {
namespace {

using model::Matrix3;

constexpr int kMaxRawContacts = 32;
// Reference faces within ~20 deg of the MPR normal give a face manifold; otherwise (edge-edge)
// the single MPR point is the better answer.
constexpr double kManifoldMinAlignment = 0.94;

Transform ode_pose(const dReal* position, const dReal* rotation) {
  Transform t = Transform::Identity();
  Matrix3 r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r(i, j) = rotation[i * 4 + j];  // dMatrix3 rows are padded to 4
  }
  t.linear() = r;
  t.translation() = Vector3(position[0], position[1], position[2]);
  return t;
}

void to_ode_rotation(const Matrix3& r, dMatrix3 out) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[i * 4 + j] = r(i, j);
    out[i * 4 + 3] = 0.0;
  }
}

std::string id_text(BodyId id) {
  return std::to_string(id.value);
}

}  // namespace

struct PhysicsWorld::Impl {
  enum class Kind { kTerrain, kConvex };

  struct Body {
    BodyId id;
    Kind kind{Kind::kConvex};
    Motion motion{Motion::kDynamic};
    std::string name;
    dBodyID body{nullptr};  // null for static geoms and terrain
    dGeomID geom{nullptr};
    dHeightfieldDataID heightfield{nullptr};
    ConvexHull hull;  // in the body (centre of mass) frame
    Transform body_T_user{Transform::Identity()};
    // ODE keeps pointers into these arrays for the geom's lifetime.
    std::vector<dReal> planes;
    std::vector<dReal> points;
    std::vector<unsigned int> polygons;
    Transform static_pose{Transform::Identity()};  // site_T_body for static convex geoms
    bool has_kinematic_target{false};
    Transform kinematic_target{Transform::Identity()};
  };

  struct PendingContact {
    Body* a;
    Body* b;
    Vector3 position;
    Vector3 normal;  // from b into a
    double depth;
  };

  WorldSettings settings;
  dWorldID world{nullptr};
  dSpaceID space{nullptr};
  dJointGroupID contact_group{nullptr};
  dThreadingImplementationID threading{nullptr};
  std::map<std::uint32_t, std::unique_ptr<Body>> bodies;  // ordered: deterministic iteration
  std::uint32_t next_id{1};
  BodyId terrain_id;
  double time{0.0};
  std::uint64_t steps{0};
  std::uint32_t solver_seed{0};
  std::vector<ContactPoint> contacts;
  std::vector<dJointFeedback> feedback;
  // Scratch buffers reused across steps.
  std::vector<std::pair<Body*, Body*>> candidate_pairs;
  std::vector<PendingContact> pending;
  std::vector<detail::ManifoldPoint> manifold;
  // The terrain as a height function, for the terrain contacts (the ODE heightfield geom is
  // kept for the broad phase only).
  model::Heightfield terrain_model;
  double terrain_floor_z{0.0};
  detail::TerrainContactScratch terrain_scratch;
  std::vector<detail::TerrainContact> terrain_points;

  explicit Impl(const WorldSettings& s) : settings(s) {
    DRYSTONE_DEMAND(s.time_step_s > 0.0 && std::isfinite(s.time_step_s),
                    "WorldSettings::time_step_s must be positive");
    DRYSTONE_DEMAND(s.solver_iterations > 0, "WorldSettings::solver_iterations must be positive");
    DRYSTONE_DEMAND(s.max_contacts_per_pair >= 1, "WorldSettings::max_contacts_per_pair >= 1");
    detail::ensure_ode_for_this_thread();
    world = dWorldCreate();
    // ODE's default stepping "threading implementation" is one process-global object that is not
    // safe to use from two threads at once; give each world its own self-threaded one.
    threading = dThreadingAllocateSelfThreadedImplementation();
    dWorldSetStepThreadingImplementation(world, dThreadingImplementationGetFunctions(threading),
                                         threading);
    space = dHashSpaceCreate(nullptr);
    dHashSpaceSetLevels(space, -3, 5);  // cells 0.125 m .. 32 m
    contact_group = dJointGroupCreate(0);
    dWorldSetGravity(world, s.gravity_m_s2.x(), s.gravity_m_s2.y(), s.gravity_m_s2.z());
    dWorldSetERP(world, s.global_erp);
    dWorldSetCFM(world, s.global_cfm);
    dWorldSetQuickStepNumIterations(world, s.solver_iterations);
    dWorldSetQuickStepW(world, s.sor_relaxation);
    dWorldSetContactSurfaceLayer(world, s.contact_surface_layer_m);
    dWorldSetContactMaxCorrectingVel(world, s.max_correcting_speed_m_s);
    dWorldSetLinearDamping(world, s.linear_damping);
    dWorldSetAngularDamping(world, s.angular_damping);
    // ODE damps only above these speeds; we want damping everywhere (it is tiny).
    dWorldSetLinearDampingThreshold(world, 0.0);
    dWorldSetAngularDampingThreshold(world, 0.0);
    dWorldSetAutoDisableFlag(world, s.auto_disable.enabled ? 1 : 0);
    dWorldSetAutoDisableLinearThreshold(world, s.auto_disable.linear_speed_m_s);
    dWorldSetAutoDisableAngularThreshold(world, s.auto_disable.angular_speed_rad_s);
    dWorldSetAutoDisableAverageSamplesCount(world,
                                            static_cast<unsigned>(s.auto_disable.average_samples));
    dWorldSetAutoDisableSteps(world, 0);
    dWorldSetAutoDisableTime(world, s.auto_disable.idle_time_s);
    solver_seed = s.solver_seed;
  }

  ~Impl() {
    if (world == nullptr) return;
    detail::ensure_ode_for_this_thread();
    dJointGroupEmpty(contact_group);
    for (auto& [id, body] : bodies) destroy(*body);
    bodies.clear();
    dJointGroupDestroy(contact_group);
    dSpaceDestroy(space);
    dWorldSetStepThreadingImplementation(world, nullptr, nullptr);
    dWorldDestroy(world);
    dThreadingFreeImplementation(threading);
  }

  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  static void destroy(Body& body) {
    if (body.geom != nullptr) dGeomDestroy(body.geom);
    if (body.heightfield != nullptr) dGeomHeightfieldDataDestroy(body.heightfield);
    if (body.body != nullptr) dBodyDestroy(body.body);
  }

  Body& get(BodyId id) {
    auto it = bodies.find(id.value);
    if (it == bodies.end())
      throw std::invalid_argument("PhysicsWorld: unknown body id " + id_text(id));
    return *it->second;
  }
  const Body& get(BodyId id) const { return const_cast<Impl*>(this)->get(id); }

  Body& insert(std::unique_ptr<Body> body) {
    body->id = BodyId{next_id++};
    Body& ref = *body;
    dGeomSetData(ref.geom, &ref);
    bodies.emplace(ref.id.value, std::move(body));
    return ref;
  }

  Transform body_pose(const Body& b) const {
    if (b.body != nullptr) return ode_pose(dBodyGetPosition(b.body), dBodyGetRotation(b.body));
    return b.static_pose;
  }

  void set_body_pose(Body& b, const Transform& site_T_body) {
    dMatrix3 r;
    to_ode_rotation(site_T_body.linear(), r);
    const Vector3& t = site_T_body.translation();
    if (b.body != nullptr) {
      dBodySetPosition(b.body, t.x(), t.y(), t.z());
      dBodySetRotation(b.body, r);
    } else {
      dGeomSetPosition(b.geom, t.x(), t.y(), t.z());
      dGeomSetRotation(b.geom, r);
      b.static_pose = site_T_body;
    }
  }

  BodyId add_convex(std::string name, const ConvexHull& hull_user,
                    const model::MassProperties& mass, const Transform& site_T_user,
                    Motion motion) {
    if (hull_user.faces.size() < 4 || hull_user.vertices.size() < 4) {
      throw std::invalid_argument("PhysicsWorld: body '" + name + "' has a degenerate hull");
    }
    if (motion == Motion::kDynamic) {
      if (!(mass.mass > 0.0) || !std::isfinite(mass.mass)) {
        throw std::invalid_argument("PhysicsWorld: body '" + name +
                                    "' needs a positive mass, got " + std::to_string(mass.mass));
      }
      const Matrix3 sym = 0.5 * (mass.inertia + mass.inertia.transpose());
      const Eigen::SelfAdjointEigenSolver<Matrix3> eig(sym);
      const Vector3 p = eig.eigenvalues();
      const bool triangle = p(0) + p(1) >= p(2) * (1.0 - 1e-9);
      if (!mass.inertia.allFinite() || !(p.minCoeff() > 0.0) || !triangle) {
        throw std::invalid_argument("PhysicsWorld: body '" + name +
                                    "' has an inertia tensor that is not physical (principal "
                                    "moments must be positive and obey the triangle inequality)");
      }
    }
    auto body = std::make_unique<Body>();
    body->name = std::move(name);
    body->motion = motion;
    // ODE needs the body origin at the centre of mass: shift the hull into a COM frame.
    const Vector3 com = motion == Motion::kDynamic ? mass.center_of_mass : Vector3::Zero();
    body->body_T_user = Transform(Eigen::Translation3d(-com));
    body->hull = hull_user.transformed(body->body_T_user);
    for (const HullFace& f : body->hull.faces) {
      body->planes.insert(body->planes.end(), {f.normal.x(), f.normal.y(), f.normal.z(), f.offset});
      body->polygons.push_back(static_cast<unsigned int>(f.vertices.size()));
      body->polygons.insert(body->polygons.end(), f.vertices.begin(), f.vertices.end());
    }
    for (const Vector3& v : body->hull.vertices) {
      body->points.insert(body->points.end(), {v.x(), v.y(), v.z()});
    }
    body->geom =
        dCreateConvex(space, body->planes.data(), static_cast<unsigned>(body->hull.faces.size()),
                      body->points.data(), static_cast<unsigned>(body->hull.vertices.size()),
                      body->polygons.data());
    if (motion != Motion::kStatic) {
      body->body = dBodyCreate(world);
      dMass m;
      if (motion == Motion::kDynamic) {
        const Matrix3& i = mass.inertia;
        dMassSetParameters(&m, mass.mass, 0, 0, 0, i(0, 0), i(1, 1), i(2, 2), i(0, 1), i(0, 2),
                           i(1, 2));
      } else {
        dMassSetBoxTotal(&m, 1.0, 1.0, 1.0, 1.0);  // ignored by ODE for kinematic bodies
      }
      dBodySetMass(body->body, &m);
      dGeomSetBody(body->geom, body->body);
      if (motion == Motion::kKinematic) {
        dBodySetKinematic(body->body);
        dBodySetAutoDisableFlag(body->body, 0);
      }
    }
    Body& ref = insert(std::move(body));
    set_body_pose(ref, site_T_user * ref.body_T_user.inverse());
    return ref.id;
  }

  BodyId set_terrain(const model::Heightfield& terrain) {
    if (terrain.columns() < 2 || terrain.rows() < 2 || terrain.heights().empty()) {
      throw std::invalid_argument("PhysicsWorld::set_terrain: empty heightfield");
    }
    if (terrain_id.valid()) remove(terrain_id);
    const std::size_t cols = terrain.columns();
    const std::size_t rows = terrain.rows();
    const double width = terrain.cell_size() * static_cast<double>(cols - 1);
    const double depth = terrain.cell_size() * static_cast<double>(rows - 1);
    // ODE heightfields are y-up with samples along local x (width) and local z (depth). We rotate
    // local y onto site z (+90 deg about x), so local z points along site -y: rows flip.
    std::vector<double> samples(cols * rows);
    double lo = std::numeric_limits<double>::infinity();
    double hi = -lo;
    for (std::size_t k = 0; k < rows; ++k) {
      for (std::size_t i = 0; i < cols; ++i) {
        const double h = terrain.height(i, rows - 1 - k);
        if (!std::isfinite(h)) {
          throw std::invalid_argument("PhysicsWorld::set_terrain: non-finite height at sample (" +
                                      std::to_string(i) + ", " + std::to_string(rows - 1 - k) +
                                      ")");
        }
        samples[k * cols + i] = h;
        lo = std::min(lo, h);
        hi = std::max(hi, h);
      }
    }
    auto body = std::make_unique<Body>();
    body->kind = Kind::kTerrain;
    body->motion = Motion::kStatic;
    body->name = "terrain";
    body->heightfield = dGeomHeightfieldDataCreate();
    dGeomHeightfieldDataBuildDouble(body->heightfield, samples.data(), 1, width, depth,
                                    static_cast<int>(cols), static_cast<int>(rows), 1.0, 0.0,
                                    settings.terrain_thickness_m, 0);
    dGeomHeightfieldDataSetBounds(body->heightfield, lo - settings.terrain_thickness_m, hi);
    terrain_model = terrain;
    terrain_floor_z = lo - settings.terrain_thickness_m;
    body->geom = dCreateHeightfield(space, body->heightfield, 1);
    Transform pose = Transform::Identity();
    pose.linear() = Eigen::AngleAxisd(0.5 * M_PI, Vector3::UnitX()).toRotationMatrix();
    pose.translation() =
        Vector3(terrain.origin().x() + 0.5 * width, terrain.origin().y() + 0.5 * depth, 0.0);
    Body& ref = insert(std::move(body));
    set_body_pose(ref, pose);
    terrain_id = ref.id;
    return ref.id;
  }

  void remove(BodyId id) {
    Body& b = get(id);
    destroy(b);
    if (id == terrain_id) terrain_id = BodyId{};
    bodies.erase(id.value);
    // Contacts of the last step may name the removed body; drop them so that queries stay valid.
    std::erase_if(contacts, [&](const ContactPoint& c) { return c.a == id || c.b == id; });
  }

  static bool is_dynamic(const Body* b) { return b->motion == Motion::kDynamic; }
  static bool awake(const Body* b) { return b->body != nullptr && dBodyIsEnabled(b->body) != 0; }

  static void near_callback(void* data, dGeomID g1, dGeomID g2) {
    auto* self = static_cast<Impl*>(data);
    auto* a = static_cast<Body*>(dGeomGetData(g1));
    auto* b = static_cast<Body*>(dGeomGetData(g2));
    if (!is_dynamic(a) && !is_dynamic(b)) return;
    // Only pairs that can change something: at least one awake dynamic body, or a kinematic body
    // touching a sleeping one (it must wake it; ODE's islands do not do that for kinematics).
    const bool a_active = is_dynamic(a) && awake(a);
    const bool b_active = is_dynamic(b) && awake(b);
    const bool kinematic = a->motion == Motion::kKinematic || b->motion == Motion::kKinematic;
    if (!a_active && !b_active && !kinematic) return;
    self->candidate_pairs.emplace_back(a, b);
  }

  double friction(const Body* a, const Body* b) const {
    if (a->motion == Motion::kKinematic || b->motion == Motion::kKinematic) {
      return settings.friction_kinematic;
    }
    if (a->kind == Kind::kTerrain || b->kind == Kind::kTerrain) {
      return settings.friction_stone_ground;
    }
    return settings.friction_stone_stone;
  }

  // Terrain-convex contacts in ODE's raw form (normal pushing a away from b), at most
  // kMaxRawContacts, the deepest kept.
  int terrain_narrowphase(const Body& a, const Body& b, dContactGeom* raw) {
    const bool terrain_first = a.kind == Kind::kTerrain;
    const Body& stone = terrain_first ? b : a;
    detail::terrain_contacts(stone.hull, body_pose(stone), terrain_model, terrain_floor_z,
                             terrain_scratch, terrain_points);
    if (terrain_points.size() > std::size_t(kMaxRawContacts)) {
      std::stable_sort(terrain_points.begin(), terrain_points.end(),
                       [](const auto& p, const auto& q) { return p.depth > q.depth; });
      terrain_points.resize(kMaxRawContacts);
    }
    const double sign = terrain_first ? -1.0 : 1.0;
    for (std::size_t i = 0; i < terrain_points.size(); ++i) {
      const auto& p = terrain_points[i];
      dContactGeom& c = raw[i];
      c = dContactGeom{};
      for (int k = 0; k < 3; ++k) {
        c.pos[k] = p.position[k];
        c.normal[k] = sign * p.normal[k];
      }
      c.depth = p.depth;
      c.g1 = a.geom;
      c.g2 = b.geom;
    }
    return int(terrain_points.size());
  }

  void narrowphase(Body* a, Body* b) {
    dContactGeom raw[kMaxRawContacts];
    const bool terrain_pair = a->kind == Kind::kTerrain || b->kind == Kind::kTerrain;
    const int n = (terrain_pair && settings.terrain_contact == TerrainContactModel::kHeightFunction)
                      ? terrain_narrowphase(*a, *b, raw)
                      : dCollide(a->geom, b->geom, kMaxRawContacts, raw, sizeof(dContactGeom));
    manifold.clear();
    Vector3 normal = Vector3::Zero();
    for (int i = 0; i < n; ++i) {
      const Vector3 ni(raw[i].normal[0], raw[i].normal[1], raw[i].normal[2]);
      const Vector3 pi(raw[i].pos[0], raw[i].pos[1], raw[i].pos[2]);
      // libccd reports exactly touching convexes with a zero normal; such a contact would make
      // the solver produce NaNs.
      if (!ni.allFinite() || !pi.allFinite() || !std::isfinite(raw[i].depth) ||
          std::abs(ni.norm() - 1.0) > 1e-3) {
        continue;
      }
      if (manifold.empty()) normal = ni.normalized();
      // ODE's normal pushes g1 (a) away from g2 (b). Heightfield contacts may differ in normal
      // per point; keep each point's own normal by emitting directly when they differ.
      if (ni.dot(normal) < 0.999) {
        pending.push_back({a, b, pi, ni.normalized(), std::max(0.0, double(raw[i].depth))});
        continue;
      }
      manifold.push_back({pi, std::max(0.0, double(raw[i].depth))});
    }
    if (manifold.empty()) return;
    if (a->kind == Kind::kConvex && b->kind == Kind::kConvex) {
      // libccd's MPR gives one point per pair; a resting stone needs a support polygon.
      std::vector<detail::ManifoldPoint> clipped;
      Vector3 clip_normal = normal;
      if (detail::clip_convex_manifold(a->hull, body_pose(*a), b->hull, body_pose(*b), clip_normal,
                                       settings.max_contacts_per_pair, kManifoldMinAlignment,
                                       clipped)) {
        manifold.swap(clipped);
        normal = clip_normal;
      }
    }
    detail::reduce_points(manifold, settings.max_contacts_per_pair);
    for (const detail::ManifoldPoint& p : manifold) {
      pending.push_back({a, b, p.position, normal, p.depth});
    }
  }

  void collide() {
    candidate_pairs.clear();
    pending.clear();
    dSpaceCollide(space, this, &near_callback);
    // The space's pair order follows its internal hashing; sort so that contact creation (and
    // thus the solver's row order) depends only on body ids.
    for (auto& [p, q] : candidate_pairs) {
      if (p->id > q->id) std::swap(p, q);
    }
    std::sort(candidate_pairs.begin(), candidate_pairs.end(), [](const auto& x, const auto& y) {
      return std::pair(x.first->id, x.second->id) < std::pair(y.first->id, y.second->id);
    });
    for (auto& [p, q] : candidate_pairs) narrowphase(p, q);
  }

  void create_contact_joints() {
    contacts.clear();
    feedback.assign(pending.size(), dJointFeedback{});
    contacts.reserve(pending.size());
    for (std::size_t i = 0; i < pending.size(); ++i) {
      PendingContact c = pending[i];
      // Orient so that `a` is dynamic (and the lower id of two dynamic bodies): feedback f1 is
      // then the force on a.
      const bool swap = !is_dynamic(c.a) || (is_dynamic(c.b) && c.b->id < c.a->id);
      if (swap) {
        std::swap(c.a, c.b);
        c.normal = -c.normal;
      }
      if (c.b->motion == Motion::kKinematic && !awake(c.a)) dBodyEnable(c.a->body);
      dContact contact{};
      contact.geom.pos[0] = c.position.x();
      contact.geom.pos[1] = c.position.y();
      contact.geom.pos[2] = c.position.z();
      contact.geom.normal[0] = c.normal.x();
      contact.geom.normal[1] = c.normal.y();
      contact.geom.normal[2] = c.normal.z();
      contact.geom.depth = c.depth;
      contact.geom.g1 = c.a->geom;
      contact.geom.g2 = c.b->geom;
      contact.surface.mode = dContactApprox1 | dContactSoftERP | dContactSoftCFM;
      if (settings.restitution > 0.0) contact.surface.mode |= dContactBounce;
      contact.surface.mu = friction(c.a, c.b);
      contact.surface.soft_erp = settings.contact_erp;
      contact.surface.soft_cfm = settings.contact_cfm;
      contact.surface.bounce = settings.restitution;
      contact.surface.bounce_vel = 0.05;
      dJointID joint = dJointCreateContact(world, contact_group, &contact);
      dJointAttach(joint, c.a->body, c.b->body);
      dJointSetFeedback(joint, &feedback[i]);
      ContactPoint out;
      out.a = c.a->id;
      out.b = c.b->id;
      out.position = c.position;
      out.normal = c.normal;
      out.depth_m = c.depth;
      contacts.push_back(out);
    }
  }

  void step() {
    detail::ensure_ode_for_this_thread();
    const double h = settings.time_step_s;
    // Kinematic bodies: velocities that reach the target this step (set in drive_kinematic).
    collide();
    create_contact_joints();
    detail::quick_step(world, h, solver_seed);
    for (std::size_t i = 0; i < contacts.size(); ++i) {
      const dJointFeedback& f = feedback[i];
      contacts[i].force_on_a_N = Vector3(f.f1[0], f.f1[1], f.f1[2]);
      contacts[i].normal_force_N = contacts[i].force_on_a_N.dot(contacts[i].normal);
    }
    dJointGroupEmpty(contact_group);
    // Snap driven kinematic bodies exactly onto their targets (ODE's rotation update is only
    // first order); the velocities stay as driven.
    for (auto& [id, body] : bodies) {
      if (body->motion == Motion::kKinematic && body->has_kinematic_target) {
        const dReal* lv = dBodyGetLinearVel(body->body);
        const dReal* av = dBodyGetAngularVel(body->body);
        const Vector3 v(lv[0], lv[1], lv[2]);
        const Vector3 w(av[0], av[1], av[2]);
        set_body_pose(*body, body->kinematic_target);
        dBodySetLinearVel(body->body, v.x(), v.y(), v.z());
        dBodySetAngularVel(body->body, w.x(), w.y(), w.z());
        body->has_kinematic_target = false;
      }
    }
    time += h;
    ++steps;
  }
};

PhysicsWorld::PhysicsWorld(const WorldSettings& settings)
    : impl_(std::make_unique<Impl>(settings)) {}
PhysicsWorld::~PhysicsWorld() = default;
PhysicsWorld::PhysicsWorld(PhysicsWorld&&) noexcept = default;
PhysicsWorld& PhysicsWorld::operator=(PhysicsWorld&&) noexcept = default;

const WorldSettings& PhysicsWorld::settings() const {
  return impl_->settings;
}

BodyId PhysicsWorld::set_terrain(const model::Heightfield& terrain) {
  detail::ensure_ode_for_this_thread();
  return impl_->set_terrain(terrain);
}

BodyId PhysicsWorld::terrain() const {
  return impl_->terrain_id;
}

BodyId PhysicsWorld::add_stone(const model::Stone& stone, const Transform& site_T_stone,
                               Motion motion) {
  detail::ensure_ode_for_this_thread();
  ConvexHull hull;
  try {
    hull = compute_simplified_hull(stone.mesh.vertices, impl_->settings.stone_hull_level);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("PhysicsWorld::add_stone: stone '" + stone.id + "': " + e.what());
  }
  return impl_->add_convex(stone.id, hull, stone.mass_properties, site_T_stone, motion);
}

BodyId PhysicsWorld::add_convex(std::string name, const ConvexHull& hull,
                                const model::MassProperties& mass, const Transform& site_T_body,
                                Motion motion) {
  detail::ensure_ode_for_this_thread();
  return impl_->add_convex(std::move(name), hull, mass, site_T_body, motion);
}

BodyId PhysicsWorld::add_kinematic_convex(std::string name, std::span<const Vector3> vertices,
                                          const Transform& site_T_body) {
  detail::ensure_ode_for_this_thread();
  ConvexHull hull;
  try {
    hull = compute_convex_hull(vertices);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("PhysicsWorld::add_kinematic_convex: '" + name + "': " + e.what());
  }
  return impl_->add_convex(std::move(name), hull, {}, site_T_body, Motion::kKinematic);
}

BodyId PhysicsWorld::add_kinematic_box(std::string name, const Vector3& half_extents,
                                       const Transform& site_T_body) {
  detail::ensure_ode_for_this_thread();
  if (!(half_extents.array() > 0.0).all() || !half_extents.allFinite()) {
    throw std::invalid_argument("PhysicsWorld::add_kinematic_box: '" + name +
                                "' needs positive half extents");
  }
  return impl_->add_convex(std::move(name), make_box_hull(half_extents), {}, site_T_body,
                           Motion::kKinematic);
}

void PhysicsWorld::remove_body(BodyId body) {
  detail::ensure_ode_for_this_thread();
  impl_->remove(body);
}

bool PhysicsWorld::contains(BodyId body) const {
  return impl_->bodies.contains(body.value);
}

std::vector<BodyId> PhysicsWorld::bodies() const {
  std::vector<BodyId> out;
  out.reserve(impl_->bodies.size());
  for (const auto& [id, b] : impl_->bodies) out.push_back(b->id);
  return out;
}

std::size_t PhysicsWorld::body_count() const {
  return impl_->bodies.size();
}

Motion PhysicsWorld::motion(BodyId body) const {
  return impl_->get(body).motion;
}

const std::string& PhysicsWorld::name(BodyId body) const {
  return impl_->get(body).name;
}

void PhysicsWorld::set_state(BodyId id, const Transform& site_T_body,
                             const Vector3& linear_velocity_m_s,
                             const Vector3& angular_velocity_rad_s) {
  Impl::Body& b = impl_->get(id);
  if (b.body == nullptr) {
    throw std::invalid_argument("PhysicsWorld::set_state: body '" + b.name + "' is static");
  }
  const Transform site_T_com = site_T_body * b.body_T_user.inverse();
  impl_->set_body_pose(b, site_T_com);
  // Velocity given at the user frame origin; ODE wants it at the centre of mass.
  const Vector3 v_com =
      linear_velocity_m_s +
      angular_velocity_rad_s.cross(site_T_com.translation() - site_T_body.translation());
  dBodySetLinearVel(b.body, v_com.x(), v_com.y(), v_com.z());
  dBodySetAngularVel(b.body, angular_velocity_rad_s.x(), angular_velocity_rad_s.y(),
                     angular_velocity_rad_s.z());
  dBodyEnable(b.body);
  b.has_kinematic_target = false;
}

void PhysicsWorld::drive_kinematic(BodyId id, const Transform& site_T_body) {
  Impl::Body& b = impl_->get(id);
  if (b.motion != Motion::kKinematic) {
    throw std::invalid_argument("PhysicsWorld::drive_kinematic: body '" + b.name +
                                "' is not kinematic");
  }
  const double h = impl_->settings.time_step_s;
  const Transform current = impl_->body_pose(b);
  const Transform target = site_T_body * b.body_T_user.inverse();
  const Vector3 v = (target.translation() - current.translation()) / h;
  const Eigen::AngleAxisd delta(target.linear() * current.linear().transpose());
  const Vector3 w = delta.axis() * (delta.angle() / h);
  dBodySetLinearVel(b.body, v.x(), v.y(), v.z());
  dBodySetAngularVel(b.body, w.x(), w.y(), w.z());
  b.kinematic_target = target;
  b.has_kinematic_target = true;
}

void PhysicsWorld::step() {
  impl_->step();
}

void PhysicsWorld::advance(double duration_s) {
  if (!(duration_s > 0.0)) return;
  const auto n = std::max<long long>(1, std::llround(duration_s / impl_->settings.time_step_s));
  for (long long i = 0; i < n; ++i) impl_->step();
}

RestResult PhysicsWorld::run_until_rest(const RestCriteria& criteria) {
  const double h = impl_->settings.time_step_s;
  std::vector<BodyId> watched = criteria.bodies;
  if (watched.empty()) {
    for (const auto& [id, b] : impl_->bodies) {
      if (b->motion == Motion::kDynamic) watched.push_back(b->id);
    }
  }
  for (BodyId id : watched) (void)impl_->get(id);  // throws for unknown ids
  detail::RestMonitor monitor(criteria.linear_speed_m_s, criteria.angular_speed_rad_s,
                              criteria.window_s, h);
  monitor.reset(*this, watched);
  RestResult result;
  const double start = impl_->time;
  const auto max_steps = static_cast<std::size_t>(std::ceil(criteria.max_time_s / h - 1e-9));
  while (result.steps < max_steps) {
    impl_->step();
    ++result.steps;
    if (monitor.update(*this, watched)) {
      result.at_rest = true;
      result.rest_time_s = monitor.quiet_since_s();
      break;
    }
  }
  result.simulated_s = impl_->time - start;
  return result;
}

double PhysicsWorld::time_s() const {
  return impl_->time;
}
std::uint64_t PhysicsWorld::step_count() const {
  return impl_->steps;
}

Transform PhysicsWorld::pose(BodyId id) const {
  const Impl::Body& b = impl_->get(id);
  return impl_->body_pose(b) * b.body_T_user;
}

Vector3 PhysicsWorld::linear_velocity(BodyId id) const {
  const Impl::Body& b = impl_->get(id);
  if (b.body == nullptr) return Vector3::Zero();
  const Vector3 origin = pose(id).translation();
  dVector3 v;
  dBodyGetPointVel(b.body, origin.x(), origin.y(), origin.z(), v);
  return Vector3(v[0], v[1], v[2]);
}

Vector3 PhysicsWorld::angular_velocity(BodyId id) const {
  const Impl::Body& b = impl_->get(id);
  if (b.body == nullptr) return Vector3::Zero();
  const dReal* w = dBodyGetAngularVel(b.body);
  return Vector3(w[0], w[1], w[2]);
}

bool PhysicsWorld::is_sleeping(BodyId id) const {
  const Impl::Body& b = impl_->get(id);
  return b.motion == Motion::kDynamic && dBodyIsEnabled(b.body) == 0;
}

std::span<const ContactPoint> PhysicsWorld::contacts() const {
  return impl_->contacts;
}

std::vector<ContactPair> PhysicsWorld::contact_pairs(BodyId body) const {
  std::map<std::uint32_t, ContactPair> pairs;
  std::map<std::uint32_t, Vector3> plain_normals;
  for (const ContactPoint& c : impl_->contacts) {
    if (c.a != body && c.b != body) continue;
    const bool is_a = c.a == body;
    const BodyId other = is_a ? c.b : c.a;
    const Vector3 normal = is_a ? c.normal : Vector3(-c.normal);
    const Vector3 force = is_a ? c.force_on_a_N : Vector3(-c.force_on_a_N);
    ContactPair& p = pairs[other.value];
    p.body = body;
    p.other = other;
    ++p.points;
    p.normal += std::max(0.0, c.normal_force_N) * normal;
    plain_normals[other.value] += normal;
    p.normal_force_N += c.normal_force_N;
    p.force_N += force;
  }
  std::vector<ContactPair> out;
  for (auto& [id, p] : pairs) {
    if (p.normal.norm() < 1e-12) p.normal = plain_normals[id];
    if (p.normal.norm() > 0.0) p.normal.normalize();
    out.push_back(p);
  }
  return out;
}

std::string ode_configuration() {
  detail::ensure_ode_for_this_thread();
  return dGetConfiguration();
}

}  // namespace drystone::physics

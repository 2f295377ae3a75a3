#pragma once
/// @file settle.hpp
/// Physics validation of a candidate placement (paper 3.3 "Physics"): drop the candidate stone
/// into a world of terrain + the placed stones near it, simulate, and report whether it came to
/// rest, how far it moved and whether it disturbed placed stones.
///
/// Usage by the planner: build one SettleScene per planning step (hulls of the placed stones are
/// computed once there), then call validate() for each candidate, from any number of threads:
/// validate() is const and builds its own PhysicsWorld per call.
///
/// Units: SI. Poses: site_T_stone (canonical stone frame -> site).
/// Errors: bad input (degenerate stone hull, non-physical mass) throws std::invalid_argument
/// naming the stone; outcomes are reported in SettleResult::status, never thrown.

#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/convex_hull.hpp"
#include "drystone/physics/world.hpp"

#include <span>
#include <string>
#include <vector>

namespace drystone::physics {

/// A stone already in the wall, at its as-built pose. `stone` must outlive the call it is passed
/// to (SettleScene copies what it needs).
struct PlacedStone {
  const model::Stone* stone{nullptr};
  Transform site_T_stone{Transform::Identity()};
  /// Held where it is (a static body) in the settle validation, never measured for
  /// disturbance: for a stone whose measured pose the physics model cannot hold up (the planner's
  /// as-built reconciliation). check_stability ignores it (every stone is dynamic there).
  bool hold_fixed{false};
};

struct SettleParameters {
  /// Placed stones whose bounding sphere comes within this distance of the candidate's bounding
  /// sphere are simulated as dynamic bodies (their disturbance is measured), m.
  double dynamic_radius_m{1.0};
  /// Placed stones within a further ring of this width are fixed (static): they support the
  /// dynamic ones without letting the cut-out wall collapse at its edge, m.
  double static_margin_m{1.5};
  /// The candidate is released this far above its planned pose (along site z), m.
  double drop_height_m{0.0};
  /// Simulated time budget, s.
  double max_time_s{3.0};
  /// Rest test (windowed, see RestCriteria): mean speeds over the window.
  double rest_linear_speed_m_s{0.01};
  double rest_angular_speed_rad_s{0.02};
  double rest_window_s{0.3};
  /// Candidate movement from its planned pose beyond which it is rejected, m / rad.
  double max_candidate_translation_m{0.10};
  double max_candidate_rotation_rad{0.15};
  /// A placed stone moving more than this is "disturbed", m.
  double max_placed_translation_m{0.02};
  /// Stop as soon as the candidate exceeds 3x the movement limits or falls below the terrain
  /// (the verdict cannot change any more); saves most of the time on bad candidates.
  bool stop_early{true};
  /// World tuning; auto-disable is kept for placed stones, never for the candidate.
  WorldSettings world{};
};

enum class SettleStatus {
  kStable,           ///< came to rest within limits, no placed stone disturbed
  kDidNotSettle,     ///< still moving at max_time_s
  kMovedTooFar,      ///< came to rest (or stopped early) beyond the candidate movement limits
  kDisturbedPlaced,  ///< a placed stone moved more than max_placed_translation_m
  kFellOffTerrain,   ///< the candidate dropped below the terrain (e.g. off the heightfield edge)
};

const char* to_string(SettleStatus status);

struct SettleResult {
  SettleStatus status{SettleStatus::kDidNotSettle};
  bool came_to_rest{false};
  double time_to_rest_s{0.0};           ///< from release to the start of the quiet window
  double simulated_s{0.0};              ///< simulated time spent
  double candidate_translation_m{0.0};  ///< settled vs planned pose (not the lifted one)
  double candidate_rotation_rad{0.0};
  Transform settled_site_T_candidate{Transform::Identity()};
  double max_placed_translation_m{0.0};
  std::string most_disturbed_id;  ///< id of the placed stone that moved most (empty if none)
  std::size_t dynamic_neighbours{0};
  std::size_t static_neighbours{0};
};

/// Terrain + placed stones with precomputed hulls. Immutable after construction: share it freely
/// between threads.
class SettleScene {
 public:
  /// Copies the terrain and each placed stone's id, hull, mass properties and pose.
  /// DEMAND: every PlacedStone::stone is non-null. Throws std::invalid_argument (naming the
  /// stone) when a hull is degenerate.
  /// `hull_level`: collision hull detail of the placed stones (compute_simplified_hull).
  SettleScene(model::Heightfield terrain, std::span<const PlacedStone> placed, int hull_level = 3);

  /// Simulates one candidate (hull computed here at parameters.world.stone_hull_level).
  /// Thread-safe.
  SettleResult validate(const model::Stone& candidate, const Transform& site_T_candidate,
                        const SettleParameters& parameters = {}) const;
  /// Same with the candidate's hull precomputed (canonical frame), e.g. cached per stone.
  SettleResult validate(const model::Stone& candidate, const ConvexHull& candidate_hull,
                        const Transform& site_T_candidate,
                        const SettleParameters& parameters = {}) const;

  std::size_t placed_count() const { return placed_.size(); }

 private:
  struct Placed {
    std::string id;
    ConvexHull hull;
    model::MassProperties mass;
    Transform site_T_stone;
    bool hold_fixed{false};
    Vector3 center;  // bounding sphere, site frame
    double radius{0.0};
  };
  model::Heightfield terrain_;
  std::vector<Placed> placed_;
};

/// One-shot convenience: SettleScene(terrain, placed).validate(candidate, pose, parameters).
SettleResult validate_placement(const model::Heightfield& terrain,
                                std::span<const PlacedStone> placed, const model::Stone& candidate,
                                const Transform& site_T_candidate,
                                const SettleParameters& parameters = {});

}  // namespace drystone::physics

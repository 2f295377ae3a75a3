#pragma once
/// @file build_search.hpp
/// The virtual build of `drystone plan` (paper Fig. 11) as a search over partial walls.
///
/// The paper builds stone by stone: plan the next stone, place it, let it settle, repeat. That is
/// a greedy search, and it leaves holes that no later stone fills (docs/status.md, sessions
/// 16-21: the walls stop at 0.5-1.0 m with a third of the inventory left). A mason who sees the
/// hole coming takes another stone or puts this one elsewhere. search_build keeps `beam_width`
/// partial walls; each is extended by the planner's best placement and by up to
/// `branching` - 1 of its ranked alternatives (other stones, or the same stone elsewhere), each
/// settled in the whole wall in ODE; the children are ranked by how much of both target faces
/// they cover, band by band (the report's wall_height_m rule), and the best `beam_width` go on.
/// With beam_width 1 and branching 1 it is the paper's one-stone-at-a-time build.
///
/// Units SI, site frame. Deterministic: no clock (the caller passes one for the planning times),
/// no random numbers. Not thread-safe; the planner it calls runs its own worker threads.
#include "drystone/model/geometry.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/planner/build_outputs.hpp"
#include "drystone/planner/placement_planner.hpp"
#include "drystone/planner/wall_geometry.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace drystone::planner {

struct BuildSearchSettings {
  /// Partial walls kept at each depth (>= 1). 1: greedy.
  int beam_width{1};
  /// Placements tried per partial wall (>= 1): the planner's best, then its ranked alternatives
  /// whose stone differs or whose pose lies at least alternative_separation_m from those tried.
  int branching{1};
  double alternative_separation_m{0.3};
  /// Each placement settles in the whole wall (every stone dynamic) for at most this long, s.
  double settle_s{3.0};
  /// A stone that moves more than this when settled in the wall has left its place: it is taken
  /// out of the wall and of the inventory (and reported), m.
  double max_settle_in_wall_m{0.15};
  /// An alternative (not the planner's best, which passed its whole-wall check) is dropped when
  /// settling it moves a wall stone, or itself from its settled pose, more than this, m.
  double max_alternative_shift_m{0.02};
  /// Value of a partial wall: 10 per completed band (wall_height_m / band_height_m) plus, per
  /// band b from the bottom, decay^b times the covered share of each face capped at
  /// band_cover_cap (a band already over the report's 70 % gains nothing more).
  double band_value_decay{0.9};
  double band_cover_cap{0.75};
  /// The greedy build's wall (the planner's best at every step) is kept on beside the beam, one
  /// placement per step, when the values drop it, and competes for the result: the search never
  /// ends lower, or with fewer stones at the same height, than the greedy build. Without it
  /// (session 34) plan's 3 x 3 search placed 22 stones on paper-wall seed 3 where the greedy
  /// build placed 27, both at 0.75 m. It costs at most one plan per step.
  bool keep_greedy_wall{true};
  /// How the partial walls are measured for their value (the void lattice is not needed: coarse).
  MetricsSettings value_metrics{.void_grid_m = 0.25};
};

/// Throws InputError naming the field when a setting is out of range.
void validate(const BuildSearchSettings& settings);

/// A wall under construction: the stones in it, where they settled, what is left.
struct BuildState {
  std::vector<std::size_t> wall;              ///< stone indices, in placement order
  std::vector<model::Transform> site_T_wall;  ///< wall[k]'s settled pose (canonical -> site)
  std::vector<std::size_t> available;         ///< stones left to place
  std::vector<std::size_t> fallen;            ///< accepted by the planner, left their place
  std::vector<BuildRecord> records;           ///< one per placement made by the search
  bool greedy{false};  ///< every placement the planner's best (the start wall is greedy)
  std::string stop_reason;                    ///< the planner's status text when it ended
  std::string stop_detail;                    ///< the planner's reason and stage summary
  double value{0.0};          ///< see BuildSearchSettings (measured only when searching, else 0)
  double wall_height_m{0.0};  ///< of the value measurement
};

/// What one depth of the search did, for progress output.
struct BuildSearchProgress {
  std::size_t depth{0};  ///< stones in the best wall of the beam (continued wall included)
  std::size_t beam{0};   ///< partial walls kept
  std::size_t plans{0};  ///< planner calls at this depth
  std::size_t ended{0};  ///< partial walls that ended at this depth
  double best_value{0.0};
  double best_wall_height_m{0.0};
  const BuildState* best{nullptr};       ///< the best kept wall (null when none is left)
  const PlanResult* best_plan{nullptr};  ///< the plan its last stone came from (may be null)
};

struct BuildSearchResult {
  BuildState best;             ///< the chosen wall (ended; see its stop_reason)
  /// The greedy build's ended wall when it went on to its end (always with keep_greedy_wall, or
  /// when the search is greedy); empty stop_reason otherwise. It may be `best`.
  BuildState greedy;
  std::size_t plans{0};        ///< planner calls in all
  std::size_t placements{0};   ///< placements settled in all (children tried)
  std::size_t walls_ended{0};  ///< partial walls that ended
};

/// The inputs the search reads; all must outlive the call.
struct BuildSearchInputs {
  const PlacementPlanner& planner;
  const WallGeometry& wall;  ///< the planner's wall: a stone that settles outside it has fallen
  const std::vector<model::Stone>& stones;         ///< indexed like attributes
  const std::vector<StoneAttributes>& attributes;  ///< entries of wall stones may be empty
  const model::Heightfield& terrain;
  const model::WallSpec& wall_spec;
  const model::TargetWall& target;
  std::function<double()> seconds_now;                       ///< a clock for the planning times, s
  std::function<void(const BuildSearchProgress&)> progress;  ///< may be empty
};

/// Builds from `start` (its wall stones at their poses, its available stones to place) until
/// every partial wall has ended: its inventory used, or the planner found nothing. Returns the
/// ended wall with the greatest wall_height_m, then the most stones, then the greatest value.
/// Throws what the planner and physics throw for bad stones; InputError for bad settings.
BuildSearchResult search_build(const BuildSearchInputs& inputs, BuildState start,
                               const BuildSearchSettings& settings);

/// A placement's score terms as report.json names them (BuildRecord::score_terms).
std::vector<ScoreTerm> score_terms_of(const CandidateMetrics& metrics);

/// The value of a measured wall under `settings` (see BuildSearchSettings).
double wall_value(const WallMetrics& metrics, const BuildSearchSettings& settings);

}  // namespace drystone::planner

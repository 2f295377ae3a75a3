#include "drystone/planner/build_search.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/physics/convex_hull.hpp"
#include "drystone/physics/world.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <utility>

namespace drystone::planner {

void validate(const BuildSearchSettings& s) {
  auto fail = [](const char* field, double value, const char* rule) {
    throw InputError(fmt::format("build search setting {} = {}: {}", field, value, rule));
  };
  if (s.beam_width < 1) fail("beam_width", s.beam_width, "must be at least 1");
  if (s.branching < 1) fail("branching", s.branching, "must be at least 1");
  if (!(s.alternative_separation_m >= 0.0))
    fail("alternative_separation_m", s.alternative_separation_m, "must be >= 0");
  if (!(s.settle_s > 0.0)) fail("settle_s", s.settle_s, "must be > 0");
  if (!(s.max_settle_in_wall_m > 0.0))
    fail("max_settle_in_wall_m", s.max_settle_in_wall_m, "must be > 0");
  if (!(s.max_alternative_shift_m > 0.0))
    fail("max_alternative_shift_m", s.max_alternative_shift_m, "must be > 0");
  if (!(s.band_value_decay > 0.0 && s.band_value_decay <= 1.0))
    fail("band_value_decay", s.band_value_decay, "must be in (0, 1]");
  if (!(s.band_cover_cap > 0.0 && s.band_cover_cap <= 1.0))
    fail("band_cover_cap", s.band_cover_cap, "must be in (0, 1]");
}

std::vector<ScoreTerm> score_terms_of(const CandidateMetrics& m) {
  return {{"under_gap_m", m.under_gap_m},
          {"face_gap_m", m.face_gap_m},
          {"height_m", m.height_m},
          {"course_step_m", m.course_step_m},
          {"face_cover_m2", m.face_cover_m2},
          {"pair_depth_mismatch_m", m.pair_depth_mismatch_m},
          {"icp_fitness_m2", m.icp_fitness_m2}};
}

double wall_value(const WallMetrics& metrics, const BuildSearchSettings& settings) {
  // Completed bands first (they are what the report's height counts), then the cover of the
  // bands still open, lower bands worth more: a partial wall that closes a low joint beats one
  // that adds a tower.
  double value = 0.0;
  double weight = 1.0;
  for (const auto& b : metrics.bands) {
    for (int face = 0; face < 2; ++face) {
      if (b.samples[face] == 0) continue;
      const double share = double(b.covered[face]) / double(b.samples[face]);
      value += weight * std::min(share, settings.band_cover_cap);
    }
    weight *= settings.band_value_decay;
  }
  return value + 10.0 * metrics.wall_height_m / settings.value_metrics.band_height_m;
}

namespace {

std::vector<physics::PlacedStone> placed_of(const BuildState& state,
                                            const std::vector<model::Stone>& stones) {
  std::vector<physics::PlacedStone> placed;
  placed.reserve(state.wall.size());
  for (std::size_t k = 0; k < state.wall.size(); ++k)
    placed.push_back({&stones[state.wall[k]], state.site_T_wall[k]});
  return placed;
}

// The better ended wall: higher, then more stones, then more value.
bool better_ended(const BuildState& a, const BuildState& b) {
  if (a.wall_height_m != b.wall_height_m) return a.wall_height_m > b.wall_height_m;
  if (a.wall.size() != b.wall.size()) return a.wall.size() > b.wall.size();
  return a.value > b.value;
}

}  // namespace

BuildSearchResult search_build(const BuildSearchInputs& in, BuildState start,
                               const BuildSearchSettings& s) {
  validate(s);
  DRYSTONE_DEMAND(start.wall.size() == start.site_T_wall.size(), "one pose per wall stone");
  DRYSTONE_DEMAND(in.stones.size() == in.attributes.size(), "one attributes entry per stone");
  const bool searching = s.beam_width > 1 || s.branching > 1;
  // One collision hull per stone for every world the search builds (qhull once, not per world).
  const physics::WorldSettings world_settings;
  std::vector<std::optional<physics::ConvexHull>> hulls(in.stones.size());
  auto hull_of = [&](std::size_t i) -> const physics::ConvexHull& {
    if (!hulls[i])
      hulls[i] = physics::compute_simplified_hull(in.stones[i].mesh.vertices,
                                                  world_settings.stone_hull_level);
    return *hulls[i];
  };
  auto measure = [&](BuildState& state) {
    const auto placed = placed_of(state, in.stones);
    const WallMetrics m =
        measure_wall(in.wall_spec, in.target, in.terrain, placed, s.value_metrics);
    state.value = wall_value(m, s);
    state.wall_height_m = m.wall_height_m;
  };

  BuildSearchResult out;
  std::vector<BuildState> beam;
  start.greedy = true;
  beam.push_back(std::move(start));
  // Parallel to beam: kept for its value (branches fully), or only as the greedy wall (its best).
  std::vector<char> kept_for_value{1};
  std::vector<BuildState> ended;
  while (!beam.empty()) {
    std::vector<BuildState> children;
    std::vector<const PlanResult*> child_plan;  // parallel to children (into plans)
    std::vector<PlanResult> plans;
    plans.reserve(beam.size());
    std::size_t ended_now = 0, plans_now = 0;
    for (std::size_t w = 0; w < beam.size(); ++w) {
      BuildState& state = beam[w];
      const int branching = kept_for_value[w] ? s.branching : 1;
      if (state.available.empty()) {
        state.stop_reason = "inventory_used";
        if (searching) measure(state);
        ended.push_back(std::move(state));
        ++ended_now;
        continue;
      }
      const auto placed = placed_of(state, in.stones);
      const double started = in.seconds_now ? in.seconds_now() : 0.0;
      plans.push_back(in.planner.plan(in.attributes, state.available, placed));
      const PlanResult& result = plans.back();
      const double planning_s = (in.seconds_now ? in.seconds_now() : 0.0) - started;
      ++plans_now;
      if (result.status != PlanStatus::kPlaced) {
        state.stop_reason = to_string(result.status);
        state.stop_detail = result.reason + " [" + stage_summary(result) + "]";
        if (searching) measure(state);
        ended.push_back(std::move(state));
        ++ended_now;
        continue;
      }
      // The placements this wall tries: the best, then alternatives of other stones or places.
      std::vector<const Placement*> tried;
      for (const auto& p : result.ranked) {
        if (static_cast<int>(tried.size()) >= branching) break;
        const bool distinct = std::all_of(tried.begin(), tried.end(), [&](const Placement* t) {
          return t->stone_index != p.stone_index ||
                 (t->site_T_stone.translation() - p.site_T_stone.translation()).norm() >=
                     s.alternative_separation_m;
        });
        if (distinct) tried.push_back(&p);
      }
      // The wall in ODE, at rest where it settled; each try is settled in it and then undone.
      physics::PhysicsWorld world(world_settings);
      world.set_terrain(in.terrain);
      std::vector<physics::BodyId> bodies;
      for (std::size_t k = 0; k < state.wall.size(); ++k)
        bodies.push_back(world.add_convex(in.stones[state.wall[k]].id, hull_of(state.wall[k]),
                                          in.stones[state.wall[k]].mass_properties,
                                          state.site_T_wall[k], physics::Motion::kDynamic));
      auto restore = [&]() {
        for (std::size_t k = 0; k < bodies.size(); ++k)
          world.set_state(bodies[k], state.site_T_wall[k], model::Vector3::Zero(),
                          model::Vector3::Zero());
      };
      physics::RestCriteria rest;
      rest.max_time_s = s.settle_s;
      std::size_t kept = 0;
      std::optional<BuildState> fell_child;  // the best one fell: the greedy build's fallback
      bool greedy_child_kept = false;        // the best one stood and is a child
      for (std::size_t t = 0; t < tried.size(); ++t) {
        const Placement& p = *tried[t];
        const std::size_t stone = p.stone_index;
        ++out.placements;
        const physics::BodyId body =
            world.add_convex(in.stones[stone].id, hull_of(stone), in.stones[stone].mass_properties,
                             p.settled_site_T_stone, physics::Motion::kDynamic);
        world.run_until_rest(rest);
        const model::Transform rest_pose = world.pose(body);
        const double moved =
            (rest_pose.translation() - p.settled_site_T_stone.translation()).norm();
        double wall_shift = 0.0;
        std::vector<model::Transform> poses(bodies.size());
        for (std::size_t k = 0; k < bodies.size(); ++k) {
          poses[k] = world.pose(bodies[k]);
          wall_shift = std::max(
              wall_shift, (poses[k].translation() - state.site_T_wall[k].translation()).norm());
        }
        const bool fell = moved > s.max_settle_in_wall_m ||
                          in.wall.outside_distance(rest_pose.translation()) > 0.0;
        world.remove_body(body);
        restore();
        if (fell) {
          spdlog::debug("build search: {} left its place when settled in the wall ({:.2f} m)",
                        in.stones[stone].id, moved);
          if (t == 0) {
            // Taken out of the wall and the inventory; the wall settles without it. Used only
            // when no other try of this wall stands.
            BuildState child = state;
            child.available.erase(std::find(child.available.begin(), child.available.end(), stone));
            child.fallen.push_back(stone);
            child.greedy = state.greedy;
            world.run_until_rest(rest);
            for (std::size_t k = 0; k < bodies.size(); ++k)
              child.site_T_wall[k] = world.pose(bodies[k]);
            restore();
            fell_child = std::move(child);
          }
          continue;
        }
        // An alternative that moves the wall is dropped: the planner's whole-wall check ran on
        // its best only.
        if (t > 0 && (wall_shift > s.max_alternative_shift_m || moved > s.max_alternative_shift_m))
          continue;
        BuildState child = state;
        child.greedy = state.greedy && t == 0;
        greedy_child_kept = greedy_child_kept || child.greedy;
        child.site_T_wall = std::move(poses);
        child.wall.push_back(stone);
        child.site_T_wall.push_back(rest_pose);
        child.available.erase(std::find(child.available.begin(), child.available.end(), stone));
        BuildRecord record;
        record.stone_id = in.stones[stone].id;
        record.site_T_stone = p.site_T_stone;
        record.score = p.metrics.score;
        record.score_terms = score_terms_of(p.metrics);
        for (const auto& [name, count] : result.stage_counts)
          record.candidates.push_back({name, count});
        if (searching) record.candidates.push_back({"search_rank", t});
        record.planning_s = planning_s;
        child.records.push_back(std::move(record));
        if (searching) measure(child);
        children.push_back(std::move(child));
        child_plan.push_back(&result);
        ++kept;
      }
      // The greedy build goes on without its fallen stone even where alternatives stood.
      const bool greedy_fallback = fell_child && fell_child->greedy && !greedy_child_kept;
      if ((kept == 0 || (greedy_fallback && s.keep_greedy_wall)) && fell_child) {
        if (searching) measure(*fell_child);
        children.push_back(std::move(*fell_child));
        child_plan.push_back(nullptr);
      }
    }
    out.plans += plans_now;
    out.walls_ended += ended_now;
    // The best beam_width children go on, best value first (ties: the planner's order).
    std::vector<std::size_t> order(children.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    if (searching)
      std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
        return children[a].value > children[b].value;
      });
    std::vector<char> next_for_value(std::min(order.size(), std::size_t(s.beam_width)), 1);
    if (s.keep_greedy_wall) {
      // The greedy wall (at most one child), when its value did not keep it, goes on beside
      // the beam.
      const auto greedy = std::find_if(order.begin(), order.end(),
                                       [&](std::size_t i) { return children[i].greedy; });
      const auto rank = static_cast<std::size_t>(greedy - order.begin());
      if (greedy != order.end() && rank >= next_for_value.size()) {
        std::swap(*greedy, order[next_for_value.size()]);
        next_for_value.push_back(0);
      }
    }
    order.resize(next_for_value.size());
    std::vector<BuildState> next;
    for (auto i : order) next.push_back(std::move(children[i]));
    if (in.progress) {
      BuildSearchProgress progress;
      progress.beam = next.size();
      progress.plans = plans_now;
      progress.ended = ended_now;
      if (!next.empty()) {
        progress.best = &next.front();
        progress.best_plan = child_plan[order.front()];
        progress.depth = next.front().wall.size();
        progress.best_value = next.front().value;
        progress.best_wall_height_m = next.front().wall_height_m;
      }
      in.progress(progress);
    }
    beam = std::move(next);
    kept_for_value = std::move(next_for_value);
  }
  DRYSTONE_DEMAND(!ended.empty(), "every search ends with a wall");
  std::size_t best = 0;
  for (std::size_t i = 1; i < ended.size(); ++i)
    if (better_ended(ended[i], ended[best])) best = i;
  for (const BuildState& wall : ended)
    if (wall.greedy) out.greedy = wall;
  out.best = std::move(ended[best]);
  return out;
}

}  // namespace drystone::planner

// The virtual build's search (build_search.hpp): the value of a partial wall, the settings'
// refusals, and a small build greedy and searched on the 1 m test wall.
#include "drystone/planner/build_search.hpp"

#include "drystone/model/errors.hpp"
#include "drystone/model/stone_generator.hpp"
#include "planner_test_helpers.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <set>

namespace drystone::planner {
namespace {

// A measured wall with the given covered / samples per band (both faces alike) and height.
WallMetrics bands_of(std::initializer_list<std::pair<int, int>> bands, double height_m) {
  WallMetrics m;
  double bottom = 0.0;
  for (const auto& [covered, samples] : bands) {
    BandCoverage b;
    b.bottom_m = bottom;
    b.samples = {std::size_t(samples), std::size_t(samples)};
    b.covered = {std::size_t(covered), std::size_t(covered)};
    m.bands.push_back(b);
    bottom += 0.25;
  }
  m.wall_height_m = height_m;
  return m;
}

TEST(BuildSearch, AWallIsWorthItsCompletedBandsThenItsCappedCoverLowBandsFirst) {
  BuildSearchSettings s;
  s.band_value_decay = 0.5;
  s.band_cover_cap = 0.75;
  // 90 % in the first band counts as 75 %; 40 % in the second is halved by the decay.
  EXPECT_NEAR(wall_value(bands_of({{90, 100}, {40, 100}}, 0.0), s), 2 * 0.75 + 2 * 0.5 * 0.4,
              1e-12);
  // A completed band is worth 10 on top.
  EXPECT_NEAR(wall_value(bands_of({{90, 100}, {40, 100}}, 0.25), s),
              10.0 + 2 * 0.75 + 2 * 0.5 * 0.4, 1e-12);
  // The same cover is worth more in a lower band: a joint closed low beats a tower.
  EXPECT_GT(wall_value(bands_of({{50, 100}, {0, 100}}, 0.0), s),
            wall_value(bands_of({{0, 100}, {50, 100}}, 0.0), s));
  // Bands without samples count nothing.
  EXPECT_NEAR(wall_value(bands_of({{0, 0}}, 0.0), s), 0.0, 1e-12);
}

TEST(BuildSearch, BadSettingsAreRefusedNamingTheField) {
  auto refused = [](auto change, const std::string& field) {
    BuildSearchSettings s;
    change(s);
    try {
      validate(s);
      ADD_FAILURE() << field << " was accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  refused([](BuildSearchSettings& s) { s.beam_width = 0; }, "beam_width");
  refused([](BuildSearchSettings& s) { s.branching = -1; }, "branching");
  refused([](BuildSearchSettings& s) { s.settle_s = 0.0; }, "settle_s");
  refused([](BuildSearchSettings& s) { s.band_value_decay = 1.5; }, "band_value_decay");
  refused([](BuildSearchSettings& s) { s.band_cover_cap = 0.0; }, "band_cover_cap");
  refused([](BuildSearchSettings& s) { s.max_alternative_shift_m = -0.01; },
          "max_alternative_shift_m");
  EXPECT_NO_THROW(validate(BuildSearchSettings{}));
}

// Four 300-500 kg stones on the 1 m test wall, greedy and with a beam of 2 x 2.
struct SmallBuild {
  model::Heightfield terrain = testing::flat_terrain();
  model::WallSpec spec = testing::straight_wall();
  WallGeometry wall{spec, terrain};
  model::TargetWall target = model::build_target_wall(spec, terrain);
  std::vector<model::Stone> stones;
  std::vector<StoneAttributes> attributes;
  PlannerSettings settings;
  SmallBuild() {
    model::StoneGeneratorSettings generator;
    generator.count = 4;
    generator.mass_min_kg = 300;
    generator.mass_max_kg = 500;
    stones = model::generate_stones(generator);
    for (const auto& s : stones) attributes.push_back(compute_stone_attributes(s));
    settings.threads = 2;
  }
  SmallBuild(const SmallBuild&) = delete;
  SmallBuild& operator=(const SmallBuild&) = delete;
  BuildSearchResult build(const BuildSearchSettings& search,
                          std::vector<std::size_t>* depths = nullptr) const {
    const PlacementPlanner planner(wall, terrain, settings);
    double clock = 0.0;
    const BuildSearchInputs inputs{
        .planner = planner,
        .wall = wall,
        .stones = stones,
        .attributes = attributes,
        .terrain = terrain,
        .wall_spec = spec,
        .target = target,
        .seconds_now = [&clock] { return clock += 1.0; },  // a fake clock: 1 s per reading
        .progress =
            [depths](const BuildSearchProgress& p) {
              if (depths && p.best) depths->push_back(p.depth);
            },
    };
    BuildState start;
    for (std::size_t i = 0; i < stones.size(); ++i) start.available.push_back(i);
    return search_build(inputs, std::move(start), search);
  }
};

// Every stone once: in the wall, left or fallen; one record and one pose per wall stone.
void expect_consistent(const BuildState& wall, std::size_t stones) {
  std::multiset<std::size_t> all(wall.wall.begin(), wall.wall.end());
  all.insert(wall.available.begin(), wall.available.end());
  all.insert(wall.fallen.begin(), wall.fallen.end());
  EXPECT_EQ(all.size(), stones);
  EXPECT_EQ(std::set<std::size_t>(all.begin(), all.end()).size(), stones);
  EXPECT_EQ(wall.site_T_wall.size(), wall.wall.size());
  EXPECT_EQ(wall.records.size(), wall.wall.size());
  EXPECT_FALSE(wall.stop_reason.empty());
  for (const auto& record : wall.records) EXPECT_NEAR(record.planning_s, 1.0, 1e-12);
}

TEST(BuildSearch, AGreedyBuildAndABeamSearchBothEndWithConsistentWallsAndTheSearchLooksFurther) {
  const SmallBuild site;
  std::vector<std::size_t> greedy_depths, searched_depths;
  const auto greedy = site.build(BuildSearchSettings{}, &greedy_depths);
  expect_consistent(greedy.best, site.stones.size());
  ASSERT_GE(greedy.best.wall.size(), 3u)
      << greedy.best.stop_reason << " " << greedy.best.stop_detail;
  // Greedy: one plan per stone placed (and one for the step that ended it, if any), one try each.
  EXPECT_EQ(greedy.placements, greedy.plans - (greedy.best.available.empty() ? 0 : 1));
  EXPECT_EQ(greedy.walls_ended, 1u);
  for (const auto& record : greedy.best.records)
    for (const auto& stage : record.candidates) EXPECT_NE(stage.stage, "search_rank");
  // One progress report per stone, depth after depth.
  EXPECT_TRUE(std::is_sorted(greedy_depths.begin(), greedy_depths.end()));

  BuildSearchSettings beam;
  beam.beam_width = 2;
  beam.branching = 2;
  const auto searched = site.build(beam, &searched_depths);
  expect_consistent(searched.best, site.stones.size());
  EXPECT_GE(searched.best.wall.size(), 3u);
  EXPECT_GT(searched.plans, greedy.plans);
  EXPECT_GT(searched.placements, searched.plans);
  EXPECT_GE(searched.walls_ended, 2u);
  EXPECT_GT(searched.best.value, 0.0);
  // Each placement says which of its wall's tries it was.
  for (const auto& record : searched.best.records) {
    const auto rank = std::find_if(record.candidates.begin(), record.candidates.end(),
                                   [](const StageCount& c) { return c.stage == "search_rank"; });
    ASSERT_NE(rank, record.candidates.end());
    EXPECT_LT(rank->candidates, 2u);
  }
  // The greedy build's wall went on beside the beam, placement for placement the greedy
  // build's, and the search's wall is no lower and has no fewer stones at the same height.
  ASSERT_FALSE(searched.greedy.stop_reason.empty());
  EXPECT_TRUE(searched.greedy.greedy);
  ASSERT_EQ(searched.greedy.wall, greedy.best.wall);
  for (std::size_t k = 0; k < greedy.best.wall.size(); ++k)
    EXPECT_TRUE(searched.greedy.site_T_wall[k].isApprox(greedy.best.site_T_wall[k], 1e-9));
  EXPECT_GE(searched.best.wall_height_m, searched.greedy.wall_height_m);
  if (searched.best.wall_height_m == searched.greedy.wall_height_m) {
    EXPECT_GE(searched.best.wall.size(), searched.greedy.wall.size());
  }
  // Deterministic: the same search builds the same wall.
  const auto again = site.build(beam);
  ASSERT_EQ(again.best.wall, searched.best.wall);
  for (std::size_t k = 0; k < again.best.wall.size(); ++k)
    EXPECT_TRUE(again.best.site_T_wall[k].isApprox(searched.best.site_T_wall[k], 1e-9));
}

}  // namespace
}  // namespace drystone::planner

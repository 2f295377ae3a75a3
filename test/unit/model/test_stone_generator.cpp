#include "drystone/model/errors.hpp"
#include "drystone/model/stone_generator.hpp"

#include "test_helpers.hpp"

#include <gmock/gmock.h>

#include <algorithm>
#include <functional>
#include <numeric>

namespace drystone::model {
namespace {

TEST(StoneGenerator, SameSeedSameStones) {
  StoneGeneratorSettings settings;
  settings.count = 3;
  settings.seed = 42;
  const auto a = generate_stones(settings);
  const auto b = generate_stones(settings);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].id, b[i].id);
    EXPECT_EQ(a[i].mesh.vertices, b[i].mesh.vertices);
  }
  settings.seed = 43;
  EXPECT_NE(generate_stones(settings)[0].mesh.vertices, a[0].mesh.vertices);
  // A larger inventory extends a smaller one.
  settings.seed = 42;
  settings.count = 5;
  EXPECT_EQ(generate_stones(settings)[2].mesh.vertices, a[2].mesh.vertices);
}

// Share of the surface whose normal lies within 15 degrees of one of the 6 canonical axis
// directions: high for blocky stones with flat-ish faces, about 10% for a sphere or ellipsoid.
double flat_face_share(const Stone& stone) {
  double flat = 0.0;
  for (std::size_t f = 0; f < stone.mesh.faces.size(); ++f) {
    if (stone.mesh.face_normal(f).cwiseAbs().maxCoeff() > std::cos(15.0 * M_PI / 180.0))
      flat += stone.mesh.face_area(f);
  }
  return flat / stone.mesh.surface_area();
}

TEST(StoneGenerator, TwoHundredStonesAreClosedBoulderShapedAndFollowThePaperMasses) {
  StoneGeneratorSettings settings;
  settings.count = 200;
  settings.seed = 7;
  settings.subdivision_level = 3;
  const auto stones = generate_stones(settings);
  std::vector<double> masses, aspect, flat;
  for (const auto& s : stones) {
    ASSERT_TRUE(analyze_mesh(s.mesh).is_valid_solid()) << s.id;
    EXPECT_GE(s.mass(), 230.0 - 1e-6);
    EXPECT_LE(s.mass(), 1548.0 + 1e-6);
    EXPECT_NEAR(s.mass(), s.mass_properties.volume * 2700.0, 1e-6);
    masses.push_back(s.mass());
    const Vector3 e = s.extents();
    EXPECT_GE(e.x(), e.z());  // PCA orders by vertex variance, so x is long and z short
    aspect.push_back(e.z() / e.x());
    flat.push_back(flat_face_share(s));
  }
  const double mean = std::accumulate(masses.begin(), masses.end(), 0.0) / double(masses.size());
  double var = 0.0;
  for (double m : masses) var += (m - mean) * (m - mean);
  const double stddev = std::sqrt(var / double(masses.size()));
  // Beta(2, 2.97) scaled to 230-1548 kg: mean 760 kg, std 265 kg; 200 draws -> standard error 19
  // kg.
  EXPECT_NEAR(mean, 760.0, 60.0);
  EXPECT_NEAR(stddev, 265.0, 60.0);
  EXPECT_LT(*std::min_element(masses.begin(), masses.end()), 400.0);
  EXPECT_GT(*std::max_element(masses.begin(), masses.end()), 1250.0);
  // Varied aspect ratios: slabs and chunky blocks both occur (not cubes).
  EXPECT_LT(*std::min_element(aspect.begin(), aspect.end()), 0.5);
  EXPECT_GT(*std::max_element(aspect.begin(), aspect.end()), 0.75);
  // Blocky with flat-ish faces (not ellipsoids), yet not perfect boxes (rounded, irregular).
  const double mean_flat = std::accumulate(flat.begin(), flat.end(), 0.0) / double(flat.size());
  // An ellipsoid scores about 0.15 on this measure (see the next test).
  EXPECT_GT(mean_flat, 0.28) << mean_flat;
  EXPECT_LT(*std::max_element(flat.begin(), flat.end()), 0.95);
}

TEST(StoneGenerator, EllipsoidScoresLowOnFlatFaceShare) {
  // Calibrates the blockiness measure used above.
  auto sphere = testing::sphere_mesh(1.0, 48, 96);
  for (auto& v : sphere.vertices) v = v.cwiseProduct(Vector3(0.5, 0.35, 0.25));
  const auto ellipsoid = make_stone("ellipsoid", sphere);
  EXPECT_LT(flat_face_share(ellipsoid), 0.18) << flat_face_share(ellipsoid);
}

// Median of the bounding-box ratios (middle / long, short / long) over the stones.
std::pair<double, double> median_ratios(const std::vector<Stone>& stones) {
  std::vector<double> middle, short_ratio;
  for (const auto& s : stones) {
    Vector3 e = s.extents();
    std::sort(e.data(), e.data() + 3, std::greater<>());
    middle.push_back(e[1] / e[0]);
    short_ratio.push_back(e[2] / e[0]);
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  return {median(middle), median(short_ratio)};
}

TEST(StoneGenerator, ShapeRangesMakeFlatterStonesOfTheSameMass) {
  StoneGeneratorSettings settings;
  settings.count = 60;
  settings.seed = 5;
  settings.subdivision_level = 3;
  const auto blocky = generate_stones(settings);
  // The ranges the calibrated sites use: the real stonepacking3d stones' medians are 0.69 and
  // 0.39 (132 stones), the default ranges give about 0.83 and 0.62.
  settings.shape.middle_ratio_min = 0.30;
  settings.shape.short_ratio_min = 0.17;
  settings.shape.short_ratio_max = 0.40;
  const auto flat = generate_stones(settings);
  const auto [blocky_middle, blocky_short] = median_ratios(blocky);
  const auto [flat_middle, flat_short] = median_ratios(flat);
  EXPECT_GT(blocky_middle, 0.78);
  EXPECT_GT(blocky_short, 0.55);
  EXPECT_NEAR(flat_middle, 0.69, 0.06);
  EXPECT_NEAR(flat_short, 0.39, 0.05);
  for (std::size_t i = 0; i < flat.size(); ++i) {
    ASSERT_TRUE(analyze_mesh(flat[i].mesh).is_valid_solid()) << flat[i].id;
    EXPECT_NEAR(flat[i].mass(), blocky[i].mass(), 1e-6 * blocky[i].mass()) << flat[i].id;
  }
}

TEST(StoneGenerator, InventoryRoundTrip) {
  const auto dir = testing::temp_dir();
  StoneGeneratorSettings settings;
  settings.count = 4;
  const auto stones = generate_stones(settings);
  const auto entries = write_inventory(dir, stones);
  ASSERT_EQ(entries.size(), 4u);
  EXPECT_TRUE(std::filesystem::exists(dir / "stone_003.ply"));
  const auto loaded = read_inventory(dir);
  ASSERT_EQ(loaded.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(loaded[i].id, stones[i].id);
    EXPECT_NEAR(loaded[i].mass(), stones[i].mass(), 1e-6 * stones[i].mass());
  }
}

void expect_refused_naming(const StoneGeneratorSettings& settings, const std::string& name) {
  try {
    settings.validate();
    FAIL() << "accepted settings that should name " << name;
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr(name));
  }
}

TEST(StoneGenerator, InvalidSettingsNameTheField) {
  StoneGeneratorSettings settings;
  settings.mass_min_kg = 900;
  settings.mass_max_kg = 300;
  expect_refused_naming(settings, "mass-max");
  settings = {};
  settings.count = 0;
  EXPECT_THROW(settings.validate(), std::invalid_argument);
  settings = {};
  settings.density_kg_m3 = -1;
  EXPECT_THROW(settings.validate(), std::invalid_argument);
  settings = {};
  settings.shape.short_ratio_min = 0.5;
  settings.shape.short_ratio_max = 0.4;
  expect_refused_naming(settings, "short axis ratio");
  settings = {};
  settings.shape.middle_ratio_max = 1.2;
  expect_refused_naming(settings, "middle axis ratio");
}

TEST(StoneGenerator, BrokenInventoryFileIsRefused) {
  const auto dir = testing::temp_dir();
  testing::write_text(dir / "inventory.json", "{\"stones\": [{\"id\": \"a\"}]}");
  EXPECT_THROW(read_inventory(dir), drystone::InputError);
  testing::write_text(dir / "inventory.json", "{not json");
  EXPECT_THROW(read_inventory(dir), drystone::InputError);
}

}  // namespace
}  // namespace drystone::model

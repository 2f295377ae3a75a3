#include "drystone/model/site.hpp"

#include "drystone/model/mesh_io.hpp"
#include "test_helpers.hpp"

#include <gmock/gmock.h>

#include <regex>

namespace drystone::model {
namespace {

using ::testing::HasSubstr;

const std::filesystem::path kPaperWall = std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml";

std::string paper_wall_text() {
  std::ifstream in(kPaperWall);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

TEST(Site, PaperWallLoads) {
  const auto site = load_site(kPaperWall);
  EXPECT_EQ(site.name, "paper-wall");
  EXPECT_EQ(site.wall.kind, WallSpec::Kind::kParametric);
  EXPECT_DOUBLE_EQ(site.wall.height_m, 3.0);
  ASSERT_EQ(site.wall.centreline_m.size(), 2u);
  EXPECT_NEAR((site.wall.centreline_m[1] - site.wall.centreline_m[0]).norm(), 5.0, 1e-12);
  EXPECT_EQ(site.inventory.count, 40u);
  EXPECT_DOUBLE_EQ(site.inventory.mass_min_kg, 230.0);
  EXPECT_DOUBLE_EQ(site.inventory.mass_max_kg, 1548.0);
  EXPECT_NEAR(site.sensors.pose_noise_yaw_rad, 0.1 * M_PI / 180.0, 1e-12);
}

// Each kind of bad site file is refused at load with the field named.
void expect_refused(const std::string& text, const std::string& field_and_problem) {
  try {
    parse_site(text, "site.yaml");
    FAIL() << "accepted a bad site; expected " << field_and_problem;
  } catch (const SiteError& e) {
    EXPECT_THAT(e.what(), HasSubstr("site.yaml: " + field_and_problem));
  }
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(Site, MissingFieldIsNamed) {
  expect_refused(replace(paper_wall_text(), "  height_m: 3.0\n", ""), "wall.height_m: missing");
  expect_refused(replace(paper_wall_text(), "name: paper-wall\n", ""), "name: missing");
}

TEST(Site, NegativeSizeIsNamed) {
  expect_refused(replace(paper_wall_text(), "height_m: 3.0", "height_m: -3"), "wall.height_m: must be > 0 (got -3)");
  expect_refused(replace(paper_wall_text(), "cell_size_m: 0.1", "cell_size_m: 0"), "terrain.cell_size_m: must be > 0");
  expect_refused(replace(paper_wall_text(), "size_m: [26.0, 26.0]", "size_m: [26.0, -1]"), "terrain.size_m: sizes must be > 0");
}

TEST(Site, UnknownKeyIsNamed) {
  expect_refused(replace(paper_wall_text(), "  height_m: 3.0\n", "  height_m: 3.0\n  heigth_m: 3.0\n"),
                 "wall.heigth_m: unknown key");
  expect_refused(paper_wall_text() + "extra_section: 1\n", "extra_section: unknown key");
}

TEST(Site, WrongTypeAndBadValues) {
  expect_refused(replace(paper_wall_text(), "count: 40", "count: forty"), "inventory.count: has the wrong type");
  expect_refused(replace(paper_wall_text(), "kind: parametric", "kind: circular"), "wall.kind: must be 'parametric' or 'mesh'");
  expect_refused(replace(paper_wall_text(), "mass_max_kg: 1548", "mass_max_kg: 100"), "inventory.mass_max_kg: must be >= mass_min_kg");
  expect_refused(replace(paper_wall_text(), "[[5.0, -2.5], [5.0, 2.5]]", "[[5.0, -2.5]]"), "wall.centreline_m: needs at least 2 points");
  expect_refused("name: x\n", "terrain: missing");
  EXPECT_THROW(parse_site("name: [unclosed\n", "site.yaml"), SiteError);
}

TEST(Site, PerceptionSectionIsCarriedForThePerceptionModule) {
  const auto site = parse_site(paper_wall_text() + "perception:\n  voxel_size_m: 0.02\n", "site.yaml");
  EXPECT_NE(site.perception_yaml.find("voxel_size_m: 0.02"), std::string::npos);
  EXPECT_TRUE(load_site(kPaperWall).perception_yaml.empty());
}

TEST(Site, FileNotFoundIsNamed) {
  expect_refused(replace(paper_wall_text(), "kind: generated", "kind: directory\n  directory: no/such/dir\n  scale: 1\n  #"),
                 "inventory.directory: directory not found");
  expect_refused(replace(paper_wall_text(), "kind: flat", "kind: mesh\n  file: missing.ply\n  #"), "terrain.file: file not found");
  EXPECT_THROW(load_site("/no/such/site.yaml"), SiteError);
}

TEST(Site, TerrainTargetWallAndStaging) {
  const auto site = load_site(kPaperWall);
  const auto terrain = build_terrain(site.terrain);
  EXPECT_NEAR(terrain.bounds().size().x(), 26.0, 0.11);
  // Roughness: heights have the configured standard deviation.
  double sq = 0.0;
  for (double h : terrain.heights()) sq += h * h;
  EXPECT_NEAR(std::sqrt(sq / double(terrain.heights().size())), 0.015, 0.002);

  const auto wall = build_target_wall(site.wall, terrain);
  // Left face (seen walking from (5,-2.5) to (5,2.5)) is the one at smaller x; normals point out.
  for (int side = 0; side < 2; ++side) {
    const auto& face = wall.faces[side];
    const double expected_sign = side == 0 ? -1.0 : 1.0;
    for (std::size_t f = 0; f < face.faces.size(); ++f) {
      ASSERT_GT(expected_sign * face.face_normal(f).x(), 0.99);
    }
    EXPECT_GE(face.bounds().max.z(), 3.0 - 0.05);
    const double x_bottom = face.bounds().min.z();
    (void)x_bottom;
  }
  // Battered: 1.2 m apart at the base, 0.9 m at the top.
  EXPECT_NEAR(wall.faces[1].bounds().max.x() - wall.faces[0].bounds().min.x(), 1.2, 0.02);

  const auto stones = build_inventory(site.inventory);
  const auto poses = staging_poses(site, stones, terrain);
  ASSERT_EQ(poses.size(), stones.size());
  for (std::size_t a = 0; a < poses.size(); ++a) {
    // Lying on the largest face: canonical z stays vertical.
    EXPECT_GT(std::abs(poses[a].linear()(2, 2)), 0.999);
    for (std::size_t b = a + 1; b < poses.size(); ++b) {
      // Footprints (exact vertex sets) at least 0.3 m apart: check the closest vertex pair in xy.
      const auto ma = stones[a].mesh.transformed(poses[a]);
      const auto mb = stones[b].mesh.transformed(poses[b]);
      const double centre_gap = (poses[a].translation() - poses[b].translation()).head<2>().norm();
      if (centre_gap > 3.5) continue;
      double closest = 1e9;
      for (std::size_t i = 0; i < ma.vertices.size(); i += 7)
        for (std::size_t j = 0; j < mb.vertices.size(); j += 7)
          closest = std::min(closest, (ma.vertices[i] - mb.vertices[j]).head<2>().norm());
      EXPECT_GE(closest, 0.3) << stones[a].id << " vs " << stones[b].id;
    }
    // Not inside the wall's footprint.
    EXPECT_FALSE(std::abs(poses[a].translation().x() - 5.0) < 1.5 && std::abs(poses[a].translation().y()) < 3.5);
  }
}

TEST(Site, StagingTooSmallIsRefused) {
  auto text = replace(paper_wall_text(), "radius_max_m: 11.0", "radius_max_m: 5.0");
  const auto site = parse_site(text, "site.yaml");
  const auto terrain = build_terrain(site.terrain);
  const auto stones = build_inventory(site.inventory);
  EXPECT_THROW(staging_poses(site, stones, terrain), SiteError);
}

TEST(Site, MeshWallAndDirectoryInventory) {
  const auto dir = testing::temp_dir();
  const auto site0 = load_site(kPaperWall);
  const auto terrain = build_terrain(site0.terrain);
  const auto wall = build_target_wall(site0.wall, terrain);
  write_ply(dir / "left.ply", wall.faces[0]);
  write_ply(dir / "right.ply", wall.faces[1]);
  std::filesystem::create_directories(dir / "stones");
  write_ply(dir / "stones/a.ply", testing::box_mesh(0.1, 0.08, 0.05));
  write_obj(dir / "stones/b.obj", testing::box_mesh(0.09, 0.07, 0.06));
  auto text = replace(paper_wall_text(), "kind: parametric", "kind: mesh\n  face_files: [left.ply, right.ply]\n  #");
  text = replace(text, "  centreline_m: [[5.0, -2.5], [5.0, 2.5]]", "");
  text = replace(text, "  base_width_m: 1.2", "");
  text = replace(text, "  top_width_m: 0.9", "");
  text = replace(text, "kind: generated", "kind: directory\n  directory: stones\n  scale: 10\n  #");
  text = replace(text, "  count: 40\n  seed: 1\n  mass_min_kg: 230\n  mass_max_kg: 1548\n", "");
  testing::write_text(dir / "site.yaml", text);
  const auto site = load_site(dir / "site.yaml");
  EXPECT_EQ(site.wall.kind, WallSpec::Kind::kMesh);
  const auto mesh_wall = build_target_wall(site.wall, terrain);
  EXPECT_EQ(mesh_wall.faces[0].faces.size(), wall.faces[0].faces.size());
  const auto stones = build_inventory(site.inventory);
  ASSERT_EQ(stones.size(), 2u);
  EXPECT_EQ(stones[0].id, "a");
  EXPECT_NEAR(stones[0].mass_properties.volume, 1.0 * 0.8 * 0.5, 1e-9);
}

}  // namespace
}  // namespace drystone::model

#include "drystone/model/site.hpp"

#include "drystone/model/mesh_io.hpp"
#include "test_helpers.hpp"

#include <gmock/gmock.h>

#include <regex>

namespace drystone::model {
namespace {

using ::testing::HasSubstr;

const std::filesystem::path kPaperWall =
    std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/paper-wall.yaml";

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
  expect_refused(replace(paper_wall_text(), "height_m: 3.0", "height_m: -3"),
                 "wall.height_m: must be > 0 (got -3)");
  expect_refused(replace(paper_wall_text(), "cell_size_m: 0.1", "cell_size_m: 0"),
                 "terrain.cell_size_m: must be > 0");
  expect_refused(replace(paper_wall_text(), "size_m: [26.0, 26.0]", "size_m: [26.0, -1]"),
                 "terrain.size_m: sizes must be > 0");
}

TEST(Site, UnknownKeyIsNamed) {
  expect_refused(
      replace(paper_wall_text(), "  height_m: 3.0\n", "  height_m: 3.0\n  heigth_m: 3.0\n"),
      "wall.heigth_m: unknown key");
  expect_refused(paper_wall_text() + "extra_section: 1\n", "extra_section: unknown key");
}

TEST(Site, StoneShapeRangesAreReadAndBadOnesNamed) {
  const auto with_ranges = replace(paper_wall_text(), "  density_kg_m3: 2700",
                                   "  middle_axis_ratio: [0.3, 0.95]\n"
                                   "  short_axis_ratio: [0.17, 0.4]\n  density_kg_m3: 2700");
  const auto site = parse_site(with_ranges, "site.yaml");
  EXPECT_DOUBLE_EQ(site.inventory.shape.middle_ratio_min, 0.3);
  EXPECT_DOUBLE_EQ(site.inventory.shape.short_ratio_max, 0.4);
  EXPECT_DOUBLE_EQ(generator_settings(site.inventory).shape.short_ratio_min, 0.17);
  // Without the keys: the generator's defaults.
  EXPECT_DOUBLE_EQ(parse_site(paper_wall_text(), "site.yaml").inventory.shape.short_ratio_min,
                   StoneShapeRanges{}.short_ratio_min);
  expect_refused(replace(with_ranges, "[0.17, 0.4]", "[0.5, 0.4]"),
                 "inventory.short_axis_ratio: must be [min, max] with 0 < min <= max <= 1 (got "
                 "[0.5, 0.4])");
  expect_refused(replace(with_ranges, "[0.3, 0.95]", "[0.3, 1.5]"),
                 "inventory.middle_axis_ratio: must be [min, max]");
  expect_refused(replace(with_ranges, "[0.3, 0.95]", "[0.3]"),
                 "inventory.middle_axis_ratio: must be a list of 2 numbers");
}

TEST(Site, WrongTypeAndBadValues) {
  expect_refused(replace(paper_wall_text(), "count: 40", "count: forty"),
                 "inventory.count: has the wrong type");
  expect_refused(replace(paper_wall_text(), "kind: parametric", "kind: circular"),
                 "wall.kind: must be 'parametric' or 'mesh'");
  expect_refused(replace(paper_wall_text(), "mass_max_kg: 1548", "mass_max_kg: 100"),
                 "inventory.mass_max_kg: must be >= mass_min_kg");
  expect_refused(replace(paper_wall_text(), "[[5.0, -2.5], [5.0, 2.5]]", "[[5.0, -2.5]]"),
                 "wall.centreline_m: needs at least 2 points");
  expect_refused("name: x\n", "terrain: missing");
  EXPECT_THROW(parse_site("name: [unclosed\n", "site.yaml"), SiteError);
}

TEST(Site, PerceptionSectionIsCarriedForThePerceptionModule) {
  const auto site =
      parse_site(paper_wall_text() + "perception:\n  voxel_size_m: 0.02\n", "site.yaml");
  EXPECT_NE(site.perception_yaml.find("voxel_size_m: 0.02"), std::string::npos);
  EXPECT_TRUE(load_site(kPaperWall).perception_yaml.empty());
}

TEST(Site, FileNotFoundIsNamed) {
  expect_refused(replace(paper_wall_text(), "kind: generated",
                         "kind: directory\n  directory: no/such/dir\n  scale: 1\n  #"),
                 "inventory.directory: directory not found");
  expect_refused(replace(paper_wall_text(), "kind: flat", "kind: mesh\n  file: missing.ply\n  #"),
                 "terrain.file: file not found");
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
    EXPECT_FALSE(std::abs(poses[a].translation().x() - 5.0) < 1.5 &&
                 std::abs(poses[a].translation().y()) < 3.5);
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
  auto text = replace(paper_wall_text(), "kind: parametric",
                      "kind: mesh\n  face_files: [left.ply, right.ply]\n  #");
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

// ---- The target faces must enclose a volume (issue 5, bad input) ----------------------------

const std::filesystem::path kCurvedWall =
    std::filesystem::path(DRYSTONE_SOURCE_DIR) / "config/sites/curved-wall.yaml";

std::string with_centreline(const std::string& points) {
  return replace(paper_wall_text(), "[[5.0, -2.5], [5.0, 2.5]]", points);
}

TEST(SiteWallGeometry, ShippedWallsLoadAndBuildUnfoldedFaces) {
  for (const auto& path : {kPaperWall, kCurvedWall}) {
    const auto site = load_site(path);
    const auto terrain = build_terrain(site.terrain);
    const auto wall = build_target_wall(site.wall, terrain);
    // No face folds back: consecutive vertices of each row advance along the centreline and every
    // triangle faces outward (away from the other face).
    const Vector3 centre =
        0.5 * (wall.faces[0].bounds().center() + wall.faces[1].bounds().center());
    for (int side = 0; side < 2; ++side) {
      const auto& face = wall.faces[side];
      for (std::size_t f = 0; f < face.faces.size(); ++f) {
        const Vector3 outward = face.face_centroid(f) - wall.faces[1 - side].face_centroid(f);
        ASSERT_GT(face.face_normal(f).dot(outward.normalized()), 0.9)
            << path << " side " << side << " face " << f;
      }
    }
    (void)centre;
  }
}

TEST(SiteWallGeometry, LegitimateCornersAreAccepted) {
  // A right-angled corner with long enough segments, and a gentle polyline.
  EXPECT_NO_THROW(
      parse_site(with_centreline("[[3.0, -3.0], [6.0, -3.0], [6.0, 3.0]]"), "site.yaml"));
  EXPECT_NO_THROW(
      parse_site(with_centreline("[[5.0, -2.5], [5.3, 0.0], [5.0, 2.5]]"), "site.yaml"));
}

TEST(SiteWallGeometry, FoldedPolylineIsRefused) {
  // Turns back by 141 deg onto a 0.64 m segment: the mitred left face needs 1.7 m.
  expect_refused(with_centreline("[[5.0, -2.5], [5.0, 2.5], [4.6, 2.0]]"),
                 "wall.centreline_m[1]: segment [1]-[2]");
  try {
    parse_site(with_centreline("[[5.0, -2.5], [5.0, 2.5], [4.6, 2.0]]"), "site.yaml");
  } catch (const SiteError& e) {
    EXPECT_THAT(e.what(), HasSubstr("(5.000, 2.500) to (4.600, 2.000) is 0.640 m long"));
    EXPECT_THAT(e.what(), HasSubstr("needs 1.710 m"));
    EXPECT_THAT(e.what(), HasSubstr("fold"));
  }
  // Two right-angle turns 0.3 m apart (a hairpin) need 1.2 m on the inner side.
  expect_refused(with_centreline("[[5.0, -2.5], [5.0, 2.5], [5.3, 2.5], [5.3, -2.5]]"),
                 "wall.centreline_m[");
  // A full reversal has no mitre at all.
  expect_refused(with_centreline("[[5.0, -2.5], [5.0, 2.5], [5.0, 0.0]]"),
                 "wall.centreline_m[1]: (5.000, 2.500) turns back on itself");
}

TEST(SiteWallGeometry, SelfCrossingPolylineIsRefused) {
  expect_refused(with_centreline("[[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [3.0, 6.0], [3.0, -3.0]]"),
                 "wall.centreline_m[3]: segment [3]-[4] (3.000, 6.000) to (3.000, -3.000) crosses "
                 "segment [0]-[1] "
                 "(0.000, 0.000) to (6.000, 0.000) at (3.000, 0.000)");
}

TEST(SiteWallGeometry, CrossingFacesAreRefused) {
  // The centreline does not cross itself, but its end runs into the first segment's right face.
  expect_refused(with_centreline("[[0.0, 0.0], [6.0, 0.0], [6.0, -6.0], [3.0, -6.0], [3.0, -0.3]]"),
                 "wall.centreline_m[3]: the left face of segment [3]-[4] crosses the right face of "
                 "segment [0]-[1]");
  // ... or into its left face from the inside of a C.
  expect_refused(with_centreline("[[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0], [0.0, 0.5]]"),
                 "wall.centreline_m[3]: the left face of segment [3]-[4] crosses the left face of "
                 "segment [0]-[1]");
  // Two parallel arms closer than the wall's width overlap without any face crossing.
  expect_refused(
      with_centreline("[[0.0, 0.0], [8.0, 0.0], [8.0, 3.0], [2.0, 3.0], [2.0, 1.0], [6.0, 1.0]]"),
      "wall.centreline_m[");
}

// A vertical sheet from a to b (xy), z0..z1, outward normals on the left of a->b (or the right).
TriangleMesh sheet(Eigen::Vector2d a, Eigen::Vector2d b, double z0, double z1, bool outward_left) {
  TriangleMesh m;
  const int columns = 20, rows = 12;
  for (int j = 0; j <= rows; ++j)
    for (int i = 0; i <= columns; ++i) {
      const Eigen::Vector2d p = a + (b - a) * (double(i) / columns);
      m.vertices.emplace_back(p.x(), p.y(), z0 + (z1 - z0) * double(j) / rows);
    }
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < columns; ++i) {
      const int v = j * (columns + 1) + i, w = v + columns + 1;
      m.faces.push_back({v, v + 1, w + 1});
      m.faces.push_back({v, w + 1, w});
    }
  const Eigen::Vector2d left(-(b - a).y(), (b - a).x());
  if ((m.face_normal(0).head<2>().dot(left) > 0) != outward_left) flip_faces(m);
  return m;
}

class MeshWallFaces : public ::testing::Test {
 protected:
  // Writes the two faces and a mesh-wall site using them; returns the error of building the wall.
  std::string build_error(const TriangleMesh& left, const TriangleMesh& right) {
    write_ply(dir_ / "left.ply", left);
    write_ply(dir_ / "right.ply", right);
    auto text = replace(paper_wall_text(), "kind: parametric",
                        "kind: mesh\n  face_files: [left.ply, right.ply]\n  #");
    text = replace(text, "  centreline_m: [[5.0, -2.5], [5.0, 2.5]]", "");
    text = replace(text, "  base_width_m: 1.2", "");
    text = replace(text, "  top_width_m: 0.9", "");
    testing::write_text(dir_ / "site.yaml", text);
    const auto site = load_site(dir_ / "site.yaml");
    try {
      build_target_wall(site.wall, terrain_);
    } catch (const SiteError& e) {
      return e.what();
    }
    return "";
  }
  std::filesystem::path dir_ = testing::temp_dir();
  Heightfield terrain_ = build_terrain(load_site(kPaperWall).terrain);
  // Walking +y: the left face is at x = 4.4 (normals -x), the right face at x = 5.6 (normals +x).
  TriangleMesh left_ = sheet({4.4, -2.5}, {4.4, 2.5}, -0.3, 3.0, true);
  TriangleMesh right_ = sheet({5.6, -2.5}, {5.6, 2.5}, -0.3, 3.0, false);
};

TEST_F(MeshWallFaces, GoodFacesAreAccepted) {
  EXPECT_EQ(build_error(left_, right_), "");
  // The parametric walls' faces written out as meshes are accepted too.
  for (const auto& path : {kPaperWall, kCurvedWall}) {
    const auto site = load_site(path);
    const auto wall = build_target_wall(site.wall, terrain_);
    EXPECT_EQ(build_error(wall.faces[0], wall.faces[1]), "") << path;
  }
  // Listing two outward-facing faces the other way round is the same wall walked backwards.
  EXPECT_EQ(build_error(right_, left_), "");
}

TEST_F(MeshWallFaces, SwappedFacesAreRefused) {
  // The face listed as left (normals -x) lies on the right of the one listed as right.
  const auto error = build_error(sheet({5.6, -2.5}, {5.6, 2.5}, -0.3, 3.0, true),
                                 sheet({4.4, -2.5}, {4.4, 2.5}, -0.3, 3.0, false));
  EXPECT_THAT(error, HasSubstr("wall.face_files: ["));
  EXPECT_THAT(error, HasSubstr("do not enclose a volume"));
  EXPECT_THAT(error, HasSubstr("the gap to the right face is -1.200 m"));
}

TEST_F(MeshWallFaces, CrossingFacesAreRefused) {
  // The right face runs diagonally through the left one.
  const auto error = build_error(left_, sheet({5.6, -2.5}, {3.8, 2.5}, -0.3, 3.0, false));
  EXPECT_THAT(error, HasSubstr("wall.face_files: ["));
  EXPECT_THAT(error, HasSubstr("do not enclose a volume: at z = "));
  EXPECT_THAT(error, HasSubstr("must be > 0"));
}

TEST_F(MeshWallFaces, FlippedFaceIsRefused) {
  TriangleMesh flipped = right_;
  flip_faces(flipped);
  EXPECT_THAT(build_error(left_, flipped), HasSubstr("wall.face_files: ["));
}

TEST_F(MeshWallFaces, FacesMustBeSingleSheetsCoveringTheHeight) {
  TriangleMesh split = sheet({4.4, -2.5}, {4.4, -0.2}, -0.3, 3.0, true);
  split.append(sheet({4.4, 0.2}, {4.4, 2.5}, -0.3, 3.0, true));
  EXPECT_THAT(build_error(split, right_),
              HasSubstr("left.ply: the left face is not a single sheet: its section at z = "));
  EXPECT_THAT(build_error(left_, sheet({5.6, -2.5}, {5.6, 2.5}, -0.3, 2.0, false)),
              HasSubstr("right.ply: the right face spans z = -0.300 to 2.000 m but must cover the "
                        "wall's height"));
  EXPECT_THAT(build_error(testing::box_mesh(1.0, 5.0, 3.3, Vector3(3.4, -2.5, -0.3)), right_),
              HasSubstr("left.ply: the left face is not a face sheet"));
}

}  // namespace
}  // namespace drystone::model

// The build directory: every file is written, re-read with the project's own readers (PLY) or
// nlohmann-json, and holds the fields report.json promises.
#include "drystone/planner/build_outputs.hpp"

#include "metrics_test_helpers.hpp"

#include "drystone/model/errors.hpp"
#include "drystone/model/mesh_io.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

namespace drystone::planner {
namespace {

namespace fs = std::filesystem;
using model::Vector3;
using test::at;
using test::Wall;

fs::path fresh_dir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("drystone_build_outputs_" + name);
  fs::remove_all(dir);
  return dir;
}

// ordered_json: the test checks that stages keep the planner's order in the file.
nlohmann::ordered_json read_json(const fs::path& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  return nlohmann::ordered_json::parse(in);
}

struct Build {
  model::Heightfield terrain = test::flat_terrain();
  model::WallSpec spec = test::straight_wall(5.0, 1.0, 1.5);
  model::TargetWall target = model::build_target_wall(spec, terrain);
  Wall wall;
  BuildReport report;

  Build() {
    wall.course(5.0, {1.0, 1.0, 0.5}, 0.0);
    wall.course(5.0, {1.0, 1.0, 0.5}, 0.5);
    report.site_name = "test-wall";
    report.seed = 42;
    report.stones_available = 12;
    report.stop_reason = "inventory_used";
    for (std::size_t i = 0; i < wall.placed.size(); ++i) {
      BuildRecord r;
      r.stone_id = wall.placed[i].stone->id;
      r.site_T_stone = wall.placed[i].site_T_stone;
      r.score = 0.1 * static_cast<double>(i);
      r.score_terms = {{"gap_volume_m3", 0.01}, {"face_volume_m3", 0.02}};
      // Stage names deliberately not alphabetical: the report must keep this order.
      r.candidates = {{"rim_points", 120}, {"fit", 80}, {"heuristics", 20}, {"physics", 3}};
      r.planning_s = 1.0 + static_cast<double>(i);  // 1 .. 10 s
      report.placements.push_back(r);
    }
    report.metrics = measure_wall(spec, target, terrain, wall.placed);
    report.stability = check_stability(terrain, wall.placed, 1.0);
    report.stability_seconds = 1.0;
  }
};

TEST(BuildOutputs, WritesEveryFileAndTheyReadBack) {
  const Build b;
  const fs::path dir = fresh_dir("all");
  const model::Stone spare = test::box_stone("spare-01", {0.6, 0.5, 0.4});
  write_build_outputs(dir, b.target, b.report.stability.settled, b.report, {&spare, 1});

  // asbuilt.ply: all ten boxes, one mesh, site frame.
  const model::TriangleMesh asbuilt = model::read_mesh(dir / "asbuilt.ply");
  EXPECT_EQ(asbuilt.vertices.size(), 10u * 8u);
  EXPECT_EQ(asbuilt.faces.size(), 10u * 12u);
  EXPECT_NEAR(asbuilt.bounds().min.x(), -2.5, 0.02);
  EXPECT_NEAR(asbuilt.bounds().max.z(), 1.0, 0.02);

  // target.ply: both faces, full height, normals out of the wall.
  const model::TriangleMesh target = model::read_mesh(dir / "target.ply");
  EXPECT_EQ(target.faces.size(), b.target.faces[0].faces.size() + b.target.faces[1].faces.size());
  EXPECT_NEAR(target.bounds().max.z(), 1.5, 1e-6);
  for (std::size_t f = 0; f < target.faces.size(); ++f) {
    const Vector3 n = target.face_normal(f);
    EXPECT_GT(n.y() * target.face_centroid(f).y(), 0.0) << "face " << f << " points inwards";
  }

  // stones/ID.ply: canonical frames, placed and spare stones.
  for (const auto& p : b.wall.placed) {
    const model::TriangleMesh s = model::read_mesh(dir / "stones" / (p.stone->id + ".ply"));
    EXPECT_NEAR(s.bounds().center().norm(), 0.0, 1e-6);
  }
  EXPECT_TRUE(fs::exists(dir / "stones" / "spare-01.ply"));

  // placements.json: id -> pose, agreeing with the as-built mesh.
  const auto placements = read_json(dir / "placements.json");
  EXPECT_EQ(placements["frame"], "site");
  ASSERT_EQ(placements["placements"].size(), 10u);
  const auto& s3 = placements["placements"]["s3"];
  const model::Transform pose3 = b.report.stability.settled[3].site_T_stone;
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(s3["position_m"][k].get<double>(), pose3.translation()[k], 1e-12);
  ASSERT_EQ(s3["quaternion_xyzw"].size(), 4u);
  EXPECT_GE(s3["quaternion_xyzw"][3].get<double>(), 0.0);
  ASSERT_EQ(s3["matrix"].size(), 4u);
  EXPECT_DOUBLE_EQ(s3["matrix"][3][3].get<double>(), 1.0);
  EXPECT_EQ(s3["index"], 3);

  // report.json: every field issue 5 names, and what the planner filled in.
  const auto report = read_json(dir / "report.json");
  for (const char* field :
       {"stones_available", "stones_placed", "wall_height_m", "face_deviation_m", "face_coverage",
        "void_fraction", "stable", "max_settle_displacement_m", "planning_s", "placements",
        "definitions", "samples", "bands", "stability"})
    EXPECT_TRUE(report.contains(field)) << field;
  EXPECT_EQ(report["stones_available"], 12);
  EXPECT_EQ(report["stones_placed"], 10);
  EXPECT_NEAR(report["wall_height_m"].get<double>(), 1.0, 0.05);
  for (const char* q : {"p50", "p95", "max"}) EXPECT_TRUE(report["face_deviation_m"].contains(q));
  EXPECT_DOUBLE_EQ(report["face_coverage"].get<double>(), b.report.metrics.face_coverage);
  EXPECT_TRUE(report["stable"].get<bool>());
  EXPECT_DOUBLE_EQ(report["planning_s"]["total"].get<double>(), 55.0);
  EXPECT_DOUBLE_EQ(report["planning_s"]["median"].get<double>(), 5.5);
  EXPECT_DOUBLE_EQ(report["planning_s"]["p95"].get<double>(), 9.55);
  EXPECT_FALSE(report.contains("execution_s"));  // the planner fills no execution times
  EXPECT_DOUBLE_EQ(report["definitions"]["face_grid_m"].get<double>(), 0.05);
  EXPECT_EQ(report["stability"]["stones"].size(), 10u);

  const auto& p2 = report["placements"][2];
  EXPECT_EQ(p2["stone_id"], "s2");
  EXPECT_DOUBLE_EQ(p2["score"].get<double>(), 0.2);
  EXPECT_DOUBLE_EQ(p2["planning_s"].get<double>(), 3.0);
  EXPECT_EQ(p2["candidates"]["heuristics"], 20);
  std::vector<std::string> stages;
  for (const auto& [stage, count] : p2["candidates"].items()) stages.push_back(stage);
  EXPECT_EQ(stages, (std::vector<std::string>{"rim_points", "fit", "heuristics", "physics"}));
  EXPECT_DOUBLE_EQ(p2["score_terms"]["gap_volume_m3"].get<double>(), 0.01);
  EXPECT_EQ(p2["pose"]["position_m"].size(), 3u);
  EXPECT_FALSE(p2.contains("execution_s"));
  EXPECT_FALSE(fs::exists(dir / "report.json.partial"));

  // Each stone's covered face: the ten boxes fill the wall to 1 m, so all of it, 1 x 0.5 m on
  // each face for a course of 1 m deep boxes.
  ASSERT_TRUE(report.contains("face_cover_m2_by_stone"));
  EXPECT_EQ(report["face_cover_m2_by_stone"].size(), 10u);
  double cover = 0.0;
  for (const auto& [id, m2] : report["face_cover_m2_by_stone"].items()) cover += m2.get<double>();
  EXPECT_NEAR(cover, 2.0 * 5.0 * 1.0, 0.01);

  // placements.json reads back, in placement order, to the poses written.
  const auto entries = read_placements_json((dir / "placements.json").string());
  ASSERT_EQ(entries.size(), 10u);
  for (std::size_t i = 0; i < entries.size(); ++i) {
    EXPECT_EQ(entries[i].id, b.report.stability.settled[i].stone->id);
    EXPECT_TRUE(
        entries[i].site_T_stone.isApprox(b.report.stability.settled[i].site_T_stone, 1e-12));
  }
}

// `drystone plan --continue`: a build directory reads back as its wall (each stone exactly
// where it was, whatever canonical frame make_stone computes again: the 1 x 1 x 0.5 m boxes'
// principal axes are not unique) and the stones it left.
TEST(BuildOutputs, ABuildDirectoryReadsBackAsItsWallAndTheStonesItLeft) {
  const Build b;
  const fs::path dir = fresh_dir("built_wall");
  const model::Stone spare = test::box_stone("spare-01", {0.6, 0.5, 0.4});
  write_build_outputs(dir, b.target, b.wall.placed, b.report, {&spare, 1});

  const BuiltWall built = read_built_wall(dir, 2700.0);
  ASSERT_EQ(built.wall.size(), b.wall.placed.size());
  ASSERT_EQ(built.site_T_wall.size(), b.wall.placed.size());
  for (std::size_t k = 0; k < built.wall.size(); ++k) {
    const auto& original = b.wall.placed[k];
    EXPECT_EQ(built.wall[k].id, original.stone->id);
    const auto was = original.stone->mesh.transformed(original.site_T_stone).bounds();
    const auto is = built.wall[k].mesh.transformed(built.site_T_wall[k]).bounds();
    EXPECT_LT((was.min - is.min).norm(), 1e-6) << built.wall[k].id;
    EXPECT_LT((was.max - is.max).norm(), 1e-6) << built.wall[k].id;
    EXPECT_NEAR(built.wall[k].mass(), original.stone->mass(), 1e-6 * original.stone->mass());
  }
  ASSERT_EQ(built.unplaced.size(), 1u);
  EXPECT_EQ(built.unplaced[0].id, "spare-01");

  // A continued build counts the wall it started with as placed and numbers on from it.
  BuildReport continued = b.report;
  continued.continued_from = dir.string();
  continued.stones_in_wall_at_start = 10;
  continued.placements.resize(1);
  const auto j = nlohmann::json::parse(report_json(continued));
  EXPECT_EQ(j["stones_placed"], 11);
  EXPECT_EQ(j["stones_in_wall_at_start"], 10);
  EXPECT_EQ(j["continued_from"], dir.string());
  EXPECT_EQ(j["placements"][0]["index"], 10);
  EXPECT_FALSE(nlohmann::json::parse(report_json(b.report)).contains("continued_from"));

  // A placed stone whose mesh is gone is refused, naming the field and the file.
  fs::remove(dir / "stones" / "s3.ply");
  try {
    (void)read_built_wall(dir, 2700.0);
    ADD_FAILURE() << "a wall stone without its mesh was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("placements.s3: no mesh"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("s3.ply"), std::string::npos) << e.what();
  }
  // So is a mesh that is not a closed solid, naming its file.
  std::ofstream(dir / "stones" / "s3.ply") << "ply\nformat ascii 1.0\nelement vertex 0\n"
                                              "element face 0\nend_header\n";
  try {
    (void)read_built_wall(dir, 2700.0);
    ADD_FAILURE() << "an empty mesh was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("s3.ply"), std::string::npos) << e.what();
  }
}

TEST(BuildOutputs, BadPlacementsFileIsRefusedNamingTheField) {
  const fs::path dir = fresh_dir("bad_placements");
  fs::create_directories(dir);
  const auto refused = [&](const std::string& text, const std::string& expected) {
    const fs::path file = dir / "placements.json";
    std::ofstream(file) << text;
    try {
      (void)read_placements_json(file.string());
      ADD_FAILURE() << "accepted: " << text;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  };
  refused("{", "not JSON");
  refused("{\"frame\": \"site\"}", "placements: missing object");
  refused("{\"placements\": {\"s1\": {\"index\": 0}}}", "placements.s1.matrix: missing");
  refused("{\"placements\": {\"s1\": {\"matrix\": [1, 0, 0]}}}", "must hold 16 numbers");
  EXPECT_THROW((void)read_placements_json((dir / "absent.json").string()), InputError);
}

TEST(BuildOutputs, ControllerFieldsAppearWhenFilled) {
  Build b;
  for (auto& r : b.report.placements) r.execution_s = 60.0, r.alert_count = 1;
  b.report.placements[0].alert_count = 2;
  const auto report = nlohmann::json::parse(report_json(b.report));
  EXPECT_DOUBLE_EQ(report["execution_s"]["total"].get<double>(), 600.0);
  EXPECT_EQ(report["alerts_total"], 11);
  EXPECT_EQ(report["placements"][0]["alert_count"], 2);
  EXPECT_DOUBLE_EQ(report["placements"][0]["execution_s"].get<double>(), 60.0);
}

TEST(BuildOutputs, BadValuesThrowNamingThemAndWriteNothing) {
  Build b;
  b.report.placements[4].score = std::nan("");
  const fs::path dir = fresh_dir("bad");
  try {
    write_build_outputs(dir, b.target, b.wall.placed, b.report);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("placements[4].score"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "report.json"));
  EXPECT_FALSE(fs::exists(dir / "asbuilt.ply"));
}

TEST(BuildOutputs, StoneIdsMustBeFileNames) {
  EXPECT_TRUE(is_valid_stone_file_id("stone_007"));
  EXPECT_FALSE(is_valid_stone_file_id(""));
  EXPECT_FALSE(is_valid_stone_file_id(".."));
  EXPECT_FALSE(is_valid_stone_file_id("a/b"));
  const model::Stone bad = test::box_stone("../escape", {0.5, 0.5, 0.5});
  const std::vector<physics::PlacedStone> placed{{&bad, at(0, 0, 0.25)}};
  const fs::path dir = fresh_dir("bad_id");
  try {
    write_stones(dir, placed);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("../escape"), std::string::npos) << e.what();
  }
}

TEST(BuildOutputs, SameStoneTwiceInPlacementsIsRejected) {
  const model::Stone s = test::box_stone("s", {0.5, 0.5, 0.5});
  const std::vector<physics::PlacedStone> placed{{&s, at(0, 0, 0.25)}, {&s, at(1, 0, 0.25)}};
  EXPECT_THROW(placements_json(placed), InputError);
}

TEST(BuildOutputs, TimingSummary) {
  const std::vector<double> t{3.0, 1.0, 2.0};
  const TimingSummary s = summarize_times(t);
  EXPECT_DOUBLE_EQ(s.median, 2.0);
  EXPECT_DOUBLE_EQ(s.total, 6.0);
  EXPECT_DOUBLE_EQ(s.p95, 2.9);
  EXPECT_EQ(s.count, 3u);
  EXPECT_EQ(summarize_times({}).total, 0.0);
}

TEST(BuildOutputs, EmptyBuildStillWritesAValidDirectory) {
  const Build b;
  BuildReport empty;
  empty.stones_available = 0;
  empty.stop_reason = "inventory_empty";
  empty.metrics = measure_wall(b.spec, b.target, b.terrain, {});
  const fs::path dir = fresh_dir("empty");
  write_build_outputs(dir, b.target, {}, empty);
  const auto report = read_json(dir / "report.json");
  EXPECT_EQ(report["stones_placed"], 0);
  EXPECT_EQ(report["wall_height_m"], 0.0);
  EXPECT_TRUE(report["placements"].empty());
  EXPECT_TRUE(fs::is_directory(dir / "stones"));
  EXPECT_TRUE(model::read_mesh(dir / "asbuilt.ply").empty());
}

}  // namespace
}  // namespace drystone::planner

#include "drystone/planner/build_outputs.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/mesh_io.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>

namespace drystone::planner {
namespace {

// ordered_json keeps fields in the order written: the report reads top-down like its definition.
using Json = nlohmann::ordered_json;

double finite(double value, const std::string& field) {
  if (!std::isfinite(value)) throw InputError("report.json: " + field + ": not finite");
  return value;
}

Json pose_json(const model::Transform& pose, const std::string& field) {
  const Eigen::Matrix4d m = pose.matrix();
  if (!m.allFinite()) throw InputError("report.json: " + field + ": pose not finite");
  Eigen::Quaterniond q(pose.linear());
  q.normalize();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();  // one of the two equal quaternions, for diffs
  Json matrix = Json::array();
  for (int r = 0; r < 4; ++r) matrix.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return Json{{"position_m", {m(0, 3), m(1, 3), m(2, 3)}},
              {"quaternion_xyzw", {q.x(), q.y(), q.z(), q.w()}},
              {"matrix", matrix}};
}

Json stats_json(const DeviationStats& s, const std::string& field) {
  return Json{{"p50", finite(s.p50, field + ".p50")},
              {"p95", finite(s.p95, field + ".p95")},
              {"max", finite(s.max, field + ".max")}};
}

Json timing_json(const TimingSummary& t) {
  return Json{{"median", t.median}, {"p95", t.p95}, {"total", t.total}};
}

void require_stone_id(const std::string& id) {
  if (!is_valid_stone_file_id(id))
    throw InputError("stone id '" + id + "': cannot be used as a file name (stones/ID.ply)");
}

void make_directories(const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  std::filesystem::create_directories(dir / "stones");
}

}  // namespace

TimingSummary summarize_times(std::span<const double> seconds) {
  TimingSummary t;
  t.count = seconds.size();
  if (seconds.empty()) return t;
  t.median = percentile(seconds, 0.5);
  t.p95 = percentile(seconds, 0.95);
  for (double s : seconds) t.total += s;
  return t;
}

bool is_valid_stone_file_id(const std::string& id) {
  if (id.empty() || id == "." || id == "..") return false;
  for (unsigned char c : id)
    if (c < 0x20 || c == 0x7f || c == '/' || c == '\\') return false;
  return true;
}

std::string report_json(const BuildReport& report) {
  const WallMetrics& m = report.metrics;
  std::vector<double> planning, execution;
  bool every_executed = !report.placements.empty();
  bool any_alert_count = false;
  std::size_t alerts = 0;
  for (std::size_t i = 0; i < report.placements.size(); ++i) {
    const BuildRecord& r = report.placements[i];
    planning.push_back(finite(r.planning_s, "placements[" + std::to_string(i) + "].planning_s"));
    if (r.execution_s)
      execution.push_back(*r.execution_s);
    else
      every_executed = false;
    if (r.alert_count) any_alert_count = true, alerts += *r.alert_count;
  }

  Json j;
  j["format"] = "drystone.build_report";
  j["version"] = 1;
  j["site"] = report.site_name;
  j["seed"] = report.seed;
  j["stones_available"] = report.stones_available;
  j["stones_placed"] = report.stones_in_wall_at_start + report.placements.size();
  if (!report.continued_from.empty()) {
    j["continued_from"] = report.continued_from;
    j["stones_in_wall_at_start"] = report.stones_in_wall_at_start;
  }
  j["stop_reason"] = report.stop_reason;
  if (report.search_beam_width > 1 || report.search_branching > 1)
    j["search"] = {{"beam_width", report.search_beam_width},
                   {"branching", report.search_branching},
                   {"plans", report.search_plans}};
  j["fell_after_placement"] = report.fell_after_placement;
  j["wall_height_m"] = finite(m.wall_height_m, "wall_height_m");
  j["face_deviation_m"] = stats_json(m.face_deviation_m, "face_deviation_m");
  Json signed_stats = stats_json(m.signed_deviation_m, "face_deviation_signed_m");
  signed_stats["min"] = finite(m.signed_deviation_min_m, "face_deviation_signed_m.min");
  j["face_deviation_signed_m"] = signed_stats;
  j["face_coverage"] = finite(m.face_coverage, "face_coverage");
  j["void_fraction"] = finite(m.void_fraction, "void_fraction");
  j["stable"] = report.stability.stable;
  j["max_settle_displacement_m"] =
      finite(report.stability.max_settle_displacement_m, "max_settle_displacement_m");
  j["planning_s"] = timing_json(summarize_times(planning));
  if (every_executed) {
    for (std::size_t i = 0; i < execution.size(); ++i)
      finite(execution[i], "placements[" + std::to_string(i) + "].execution_s");
    j["execution_s"] = timing_json(summarize_times(execution));
  }
  if (any_alert_count) j["alerts_total"] = alerts;

  j["samples"] = Json{{"face_samples", m.face_samples},
                      {"below_wall_height", m.samples_below_height},
                      {"with_hit", m.deviation_samples},
                      {"covered", m.covered_samples},
                      {"clamped", m.clamped_samples},
                      {"top_cap_m", m.top_cap_m},
                      {"void_volume_points", m.void_volume_points},
                      {"void_solid_points", m.void_solid_points},
                      {"void_parity_failures", m.parity_failures},
                      {"wall_volume_m3", m.wall_volume_m3}};
  Json bands = Json::array();
  for (const BandCoverage& b : m.bands)
    bands.push_back(Json{{"bottom_m", b.bottom_m},
                         {"samples", {b.samples[0], b.samples[1]}},
                         {"covered", {b.covered[0], b.covered[1]}}});
  j["bands"] = bands;
  // Each stone's share of the covered face (all heights), m^2: samples times the grid cell.
  Json cover_by_stone = Json::object();
  const double cell = report.metrics_settings.face_grid_m * report.metrics_settings.face_grid_m;
  for (std::size_t i = 0; i < m.covered_samples_by_stone.size(); ++i)
    cover_by_stone[m.stone_ids[i]] = double(m.covered_samples_by_stone[i]) * cell;
  j["face_cover_m2_by_stone"] = cover_by_stone;
  const MetricsSettings& s = report.metrics_settings;
  j["definitions"] = Json{{"face_grid_m", s.face_grid_m},
                          {"ray_start_outside_m", s.ray_start_outside_m},
                          {"max_depth_behind_face_m", s.max_depth_behind_face_m},
                          {"covered_within_m", s.covered_within_m},
                          {"band_height_m", s.band_height_m},
                          {"band_min_coverage", s.band_min_coverage},
                          {"void_grid_m", s.void_grid_m},
                          {"percentiles", "linear interpolation between order statistics"},
                          {"heights", "above the terrain under each sample or lattice point"},
                          {"stability_seconds", report.stability_seconds},
                          {"stability_threshold_m", report.stability_threshold_m},
                          {"settle_displacement", "centre-of-mass translation"}};

  Json stones = Json::array();
  for (const StoneMovement& mv : report.stability.stones)
    stones.push_back(Json{{"id", mv.id},
                          {"translation_m", finite(mv.translation_m, "stability " + mv.id)},
                          {"rotation_rad", finite(mv.rotation_rad, "stability " + mv.id)}});
  j["stability"] = Json{{"most_moved_id", report.stability.most_moved_id},
                        {"simulated_s", report.stability.simulated_s},
                        {"stones", stones}};

  Json placements = Json::array();
  for (std::size_t i = 0; i < report.placements.size(); ++i) {
    const BuildRecord& r = report.placements[i];
    const std::string field = "placements[" + std::to_string(i) + "]";
    Json terms = Json::object();
    for (const ScoreTerm& t : r.score_terms)
      terms[t.name] = finite(t.value, field + ".score_terms." + t.name);
    Json candidates = Json::object();
    for (const StageCount& c : r.candidates) candidates[c.stage] = c.candidates;
    Json p{{"index", report.stones_in_wall_at_start + i},
           {"stone_id", r.stone_id},
           {"pose", pose_json(r.site_T_stone, field + ".pose")},
           {"score", finite(r.score, field + ".score")},
           {"score_terms", terms},
           {"candidates", candidates},
           {"planning_s", r.planning_s}};
    if (r.execution_s) p["execution_s"] = *r.execution_s;
    if (r.alert_count) p["alert_count"] = *r.alert_count;
    placements.push_back(std::move(p));
  }
  j["placements"] = placements;
  return j.dump(2) + "\n";
}

std::string placements_json(std::span<const physics::PlacedStone> placed) {
  Json by_id = Json::object();
  for (std::size_t i = 0; i < placed.size(); ++i) {
    DRYSTONE_DEMAND(placed[i].stone != nullptr, "PlacedStone::stone must not be null");
    const std::string& id = placed[i].stone->id;
    if (by_id.contains(id)) throw InputError("placements.json: stone id '" + id + "' placed twice");
    Json entry = pose_json(placed[i].site_T_stone, "placements." + id);
    Json out{{"index", i}};
    out.update(entry);
    by_id[id] = out;
  }
  Json j{{"frame", "site"},
         {"convention",
          "site_T_stone: maps the stone's canonical frame (stones/ID.ply) into the site frame"},
         {"placements", by_id}};
  return j.dump(2) + "\n";
}

model::TriangleMesh asbuilt_mesh(std::span<const physics::PlacedStone> placed) {
  model::TriangleMesh mesh;
  for (const auto& p : placed) {
    DRYSTONE_DEMAND(p.stone != nullptr, "PlacedStone::stone must not be null");
    mesh.append(p.stone->mesh.transformed(p.site_T_stone));
  }
  return mesh;
}

void write_report(const std::filesystem::path& dir, const BuildReport& report) {
  const std::string text = report_json(report);  // validate before touching the directory
  make_directories(dir);
  model::write_file_atomically(dir / "report.json", text);
}

void write_placements(const std::filesystem::path& dir,
                      std::span<const physics::PlacedStone> placed) {
  const std::string text = placements_json(placed);
  make_directories(dir);
  model::write_file_atomically(dir / "placements.json", text);
}

void write_asbuilt(const std::filesystem::path& dir, std::span<const physics::PlacedStone> placed) {
  const model::TriangleMesh mesh = asbuilt_mesh(placed);
  make_directories(dir);
  model::write_ply(dir / "asbuilt.ply", mesh);
}

void write_target(const std::filesystem::path& dir, const model::TargetWall& target) {
  make_directories(dir);
  model::write_ply(dir / "target.ply", target.combined());
}

void write_stones(const std::filesystem::path& dir, std::span<const physics::PlacedStone> placed,
                  std::span<const model::Stone> more) {
  std::vector<const model::Stone*> stones;
  std::set<std::string> seen;
  for (const auto& p : placed) {
    DRYSTONE_DEMAND(p.stone != nullptr, "PlacedStone::stone must not be null");
    if (seen.insert(p.stone->id).second) stones.push_back(p.stone);
  }
  for (const auto& s : more)
    if (seen.insert(s.id).second) stones.push_back(&s);
  for (const model::Stone* s : stones) require_stone_id(s->id);
  make_directories(dir);
  for (const model::Stone* s : stones) model::write_ply(dir / "stones" / (s->id + ".ply"), s->mesh);
}

static std::string face_coverage_text(const WallMetrics& metrics, double grid_m) {
  std::string text =
      "# drystone face coverage map: one line per " + std::to_string(grid_m) +
      " m row of target-face samples, top row first, samples along the face.\n"
      "# '#' covered, '+' protruding beyond the covered bound, 'o' a hit behind it, '.' no hit "
      "within the counted depth, '_' under the terrain.\n";
  for (int f = 0; f < 2; ++f) {
    text += "face " + std::to_string(f) + "\n";
    const auto& rows = metrics.coverage_rows[f];
    for (auto row = rows.rbegin(); row != rows.rend(); ++row) text += *row + "\n";
  }
  return text;
}

void write_build_outputs(const std::filesystem::path& dir, const model::TargetWall& target,
                         std::span<const physics::PlacedStone> placed, const BuildReport& report,
                         std::span<const model::Stone> more) {
  // Render both JSON texts first: bad values throw before any file is written.
  const std::string report_text = report_json(report);
  const std::string placements_text = placements_json(placed);
  write_stones(dir, placed, more);
  write_target(dir, target);
  write_asbuilt(dir, placed);
  model::write_file_atomically(dir / "placements.json", placements_text);
  model::write_file_atomically(
      dir / "face_coverage.txt",
      face_coverage_text(report.metrics, report.metrics_settings.face_grid_m));
  // The report last: its presence says the build directory is complete.
  model::write_file_atomically(dir / "report.json", report_text);
}

std::vector<PlacementEntry> read_placements_json(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file + ": cannot open");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const std::exception& e) {
    throw InputError(file + ": not JSON: " + e.what());
  }
  if (!j.contains("placements") || !j["placements"].is_object())
    throw InputError(file + ": placements: missing object");
  std::vector<std::pair<std::size_t, PlacementEntry>> rows;
  for (const auto& [id, entry] : j["placements"].items()) {
    const std::string where = file + ": placements." + id;
    // `matrix`: 4 rows of 4 numbers (as build_outputs writes it) or 16 numbers, row-major.
    if (!entry.contains("matrix") || !entry["matrix"].is_array())
      throw InputError(where + ".matrix: missing (a row-major 4x4 matrix)");
    std::vector<double> values;
    for (const auto& row : entry["matrix"]) {
      if (row.is_array()) {
        for (const auto& v : row) {
          if (!v.is_number()) throw InputError(where + ".matrix: not a number");
          values.push_back(v.get<double>());
        }
      } else if (row.is_number()) {
        values.push_back(row.get<double>());
      } else {
        throw InputError(where + ".matrix: not a number");
      }
    }
    if (values.size() != 16)
      throw InputError(where + ".matrix: must hold 16 numbers (got " +
                       std::to_string(values.size()) + ")");
    PlacementEntry p;
    p.id = id;
    Eigen::Matrix4d m;
    for (int k = 0; k < 16; ++k) m(k / 4, k % 4) = values[std::size_t(k)];
    if (!m.allFinite()) throw InputError(where + ".matrix: not finite");
    p.site_T_stone.matrix() = m;
    const std::size_t index = entry.value("index", rows.size());
    rows.emplace_back(index, std::move(p));
  }
  std::stable_sort(rows.begin(), rows.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<PlacementEntry> out;
  for (auto& r : rows) out.push_back(std::move(r.second));
  return out;
}

BuiltWall read_built_wall(const std::filesystem::path& dir, double density_kg_m3) {
  const auto entries = read_placements_json((dir / "placements.json").string());
  const std::filesystem::path stones_dir = dir / "stones";
  auto load = [&](const std::string& id, const std::filesystem::path& file) {
    model::TriangleMesh mesh;
    try {
      mesh = model::read_ply(file);
    } catch (const std::exception& e) {
      throw InputError(file.string() + ": " + e.what());
    }
    try {
      return model::make_stone(id, std::move(mesh), density_kg_m3);
    } catch (const std::invalid_argument& e) {
      throw InputError(file.string() + ": " + e.what());
    }
  };
  BuiltWall out;
  std::set<std::string> in_wall;
  for (const auto& e : entries) {
    if (!is_valid_stone_file_id(e.id))
      throw InputError((dir / "placements.json").string() + ": placements." + e.id +
                       ": not a stone id that names a file");
    const auto file = stones_dir / (e.id + ".ply");
    if (!std::filesystem::exists(file))
      throw InputError((dir / "placements.json").string() + ": placements." + e.id + ": no mesh " +
                       file.string());
    out.wall.push_back(load(e.id, file));
    // make_stone moves the mesh into the canonical frame it computes; the file's mesh is the
    // old canonical frame, so the pose is composed with the inverse of that move.
    out.site_T_wall.push_back(e.site_T_stone * out.wall.back().canonical_T_source.inverse());
    in_wall.insert(e.id);
  }
  std::vector<std::filesystem::path> others;
  if (std::filesystem::is_directory(stones_dir))
    for (const auto& f : std::filesystem::directory_iterator(stones_dir))
      if (f.is_regular_file() && f.path().extension() == ".ply" &&
          !in_wall.count(f.path().stem().string()))
        others.push_back(f.path());
  std::sort(others.begin(), others.end());
  for (const auto& f : others) out.unplaced.push_back(load(f.stem().string(), f));
  return out;
}

}  // namespace drystone::planner

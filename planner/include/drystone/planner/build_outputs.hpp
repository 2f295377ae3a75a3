#pragma once
/// @file build_outputs.hpp
/// What a wall build (`drystone plan`, later `drystone simulate`) leaves in its directory DIR, so
/// that anyone can recompute its figures (see wall_metrics.hpp for the definitions):
///
/// - `asbuilt.ply`: every placed stone's mesh at its as-built pose, site frame, one mesh.
/// - `target.ply`: the two target face surfaces (normals out of the wall, full target height).
/// - `stones/ID.ply`: each stone's mesh in its canonical frame.
/// - `placements.json`: stone id -> as-built pose `site_T_stone` (maps stones/ID.ply into the
///   site): `position_m` [x, y, z], `quaternion_xyzw` (w >= 0) and the row-major 4x4 `matrix`.
/// - `face_coverage.txt`: a character map of each target face (WallMetrics::coverage_rows), to
///   see at a glance where a face is open.
/// - `report.json`: the BuildReport: summary figures, the metric definitions used, per-stone
///   settle movements and one entry per placement (see report_json for the fields).
///
/// Meshes are binary little-endian PLY; JSON is UTF-8, 2-space indented. Every file is written
/// atomically (temporary file + rename, model::write_file_atomically / model::write_ply), and DIR
/// and DIR/stones are created when missing. Units SI, poses in the site frame.
///
/// Errors: a stone id that cannot be a file name (empty, ".", "..", containing '/', '\\' or a
/// control character) or a non-finite value where the report needs a number throws InputError
/// naming it; an unwritable DIR throws std::runtime_error / std::filesystem::filesystem_error
/// naming the path. Thread-safety: reentrant; the writers only read their arguments.

#include "drystone/model/geometry.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/physics/settle.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace drystone::planner {

/// How many candidates survived one stage of the planner's pipeline (e.g. "fit", "heuristics",
/// "icp", "physics"). Stage names are the planner's; the report keeps their order.
struct StageCount {
  std::string stage;
  std::size_t candidates{0};
};

/// One named component of a placement's score (e.g. "gap_volume_m3"), as the planner defines it.
struct ScoreTerm {
  std::string name;
  double value{0.0};
};

/// One placement, filled by the planner (and, for execution, by the controller).
struct BuildRecord {
  std::string stone_id;
  /// The pose the planner chose (canonical stone frame -> site); the as-built pose after
  /// settling is in placements.json.
  model::Transform site_T_stone{model::Transform::Identity()};
  double score{0.0};                       ///< the planner's score of the chosen candidate
  std::vector<ScoreTerm> score_terms;      ///< optional breakdown of `score`
  std::vector<StageCount> candidates;      ///< candidates left after each stage, in order
  double planning_s{0.0};                  ///< measured by the caller (the planner reads no clock)
  std::optional<double> execution_s;       ///< controller: time to pick and place the stone
  std::optional<std::size_t> alert_count;  ///< controller: operator alerts raised for it
};

/// The whole build: what report.json holds. `stones_placed` is `stones_in_wall_at_start +
/// placements.size()`.
struct BuildReport {
  std::string site_name;
  std::uint64_t seed{0};
  std::size_t stones_available{0};
  /// A build continued from an earlier one's directory (`drystone plan --continue DIR`): DIR,
  /// and how many stones its wall held (they count as placed; `placements` lists only the
  /// stones placed since). Empty / 0 for a build from the ground.
  std::string continued_from;
  std::size_t stones_in_wall_at_start{0};
  std::string stop_reason;  ///< e.g. "inventory_used", "no_candidate" (the planner's status text)
  std::vector<BuildRecord> placements;
  /// Stones that the planner's validation accepted but that left their place when settled in
  /// the whole wall (moved more than the limit or out of the target volume): taken out of the
  /// wall and the inventory, listed here, never counted as placed.
  std::vector<std::string> fell_after_placement;
  /// The virtual build's search (build_search.hpp): partial walls kept, placements tried for
  /// each, planner calls in all. report.json has a `search` object only when it searched
  /// (beam width or branching over 1).
  int search_beam_width{1};
  int search_branching{1};
  std::size_t search_plans{0};
  WallMetrics metrics;               ///< measure_wall on the final as-built wall
  MetricsSettings metrics_settings;  ///< the settings `metrics` was measured with
  StabilityResult stability;         ///< check_stability on the final wall
  double stability_seconds{5.0};     ///< what `stability` was simulated for
  double stability_threshold_m{0.02};
};

/// Median, 95th percentile (wall_metrics.hpp's percentile) and sum of durations, s.
struct TimingSummary {
  double median{0.0};
  double p95{0.0};
  double total{0.0};
  std::size_t count{0};
};
TimingSummary summarize_times(std::span<const double> seconds);

/// report.json's text. Top-level fields: format ("drystone.build_report"), version (1), site,
/// seed, stones_available, stones_placed, stop_reason, search {beam_width, branching, plans}
/// (only when it searched), fell_after_placement [ids], wall_height_m,
/// face_deviation_m {p50, p95, max}, face_deviation_signed_m {p50, p95, max, min}, face_coverage,
/// void_fraction, stable, max_settle_displacement_m, planning_s {median, p95, total}, execution_s
/// {median, p95, total} (only when every placement has one), alerts_total (only when any placement
/// has a count), samples {counts of WallMetrics}, bands [{bottom_m, samples [2], covered [2]}],
/// face_cover_m2_by_stone {id: covered samples hitting it, all heights, times the grid cell},
/// definitions {the MetricsSettings, stability_seconds, stability_threshold_m}, stability
/// {most_moved_id, simulated_s, stones [{id, translation_m, rotation_rad}]}, placements [{index,
/// stone_id, pose {position_m, quaternion_xyzw, matrix}, score, score_terms {name: value},
/// candidates {stage: count} (in stage order), planning_s, execution_s?, alert_count?}].
std::string report_json(const BuildReport& report);

/// placements.json's text: {"frame": "site", "convention": ..., "placements": {ID: {index,
/// position_m, quaternion_xyzw, matrix}}} in placement order.
std::string placements_json(std::span<const physics::PlacedStone> placed);

/// A build directory read back: write_build_outputs' placements.json and stones/ID.ply.
struct BuiltWall {
  std::vector<model::Stone> wall;             ///< the placed stones, in placement order
  std::vector<model::Transform> site_T_wall;  ///< wall[k]'s canonical frame -> site
  std::vector<model::Stone> unplaced;         ///< the other stones/*.ply, sorted by id
};

/// Reads the wall of a build directory and the stones it left, each mesh made a stone again
/// (model::make_stone, at `density_kg_m3`). The poses are corrected for the canonical frame
/// make_stone recomputes, so that every wall stone lies exactly where the directory says.
/// Throws InputError naming the file and what is wrong: no placements.json or a malformed one
/// (read_placements_json), a placed stone without stones/ID.ply, a mesh that cannot be read or
/// is not a closed solid.
BuiltWall read_built_wall(const std::filesystem::path& dir, double density_kg_m3);

/// One entry of placements.json, as read back.
struct PlacementEntry {
  std::string id;
  model::Transform site_T_stone{model::Transform::Identity()};
};

/// Reads placements.json (as placements_json writes it; `matrix` may also be 16 numbers),
/// in placement order (by `index`, else file order). Throws InputError naming the file, the
/// field and what is wrong.
std::vector<PlacementEntry> read_placements_json(const std::string& file);

/// Every placed stone's mesh at its pose, site frame, appended into one mesh (placement order).
model::TriangleMesh asbuilt_mesh(std::span<const physics::PlacedStone> placed);

/// Whether `id` can name a file stones/ID.ply (see the file comment).
bool is_valid_stone_file_id(const std::string& id);

void write_report(const std::filesystem::path& dir, const BuildReport& report);
void write_placements(const std::filesystem::path& dir,
                      std::span<const physics::PlacedStone> placed);
void write_asbuilt(const std::filesystem::path& dir, std::span<const physics::PlacedStone> placed);
void write_target(const std::filesystem::path& dir, const model::TargetWall& target);
/// stones/ID.ply for every placed stone and every stone of `more` (e.g. the unplaced inventory,
/// so that a designer can continue the build); an id that appears twice is written once.
void write_stones(const std::filesystem::path& dir, std::span<const physics::PlacedStone> placed,
                  std::span<const model::Stone> more = {});

/// All of the above into `dir`. `placed` are the as-built stones (e.g. StabilityResult::settled
/// or the planner's as-built model); `more` as in write_stones. DEMAND: placed stones non-null.
void write_build_outputs(const std::filesystem::path& dir, const model::TargetWall& target,
                         std::span<const physics::PlacedStone> placed, const BuildReport& report,
                         std::span<const model::Stone> more = {});

}  // namespace drystone::planner

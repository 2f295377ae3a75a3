#pragma once
/// @file wall_metrics.hpp
/// How well a built wall matches its target (issue 5, item 8), and whether it stands.
///
/// The figures are defined so that anyone can recompute them from a build directory
/// (`target.ply`, `asbuilt.ply`, the terrain of the site file):
///
/// - **Face samples.** Each target face mesh is cut by horizontal planes at z = (k + 1/2) *
///   `face_grid_m` (k integer, site frame); each section polyline is sampled every `face_grid_m` of
///   arc length, starting half a spacing from one end (closed sections: from an arbitrary but
///   deterministic point). A sample's inward normal is the negated outward normal of the face
///   triangle it lies on. A sample's *height* is its z minus the terrain height under it; samples
///   below the terrain (height < 0) are dropped.
/// - **Deviation.** From each sample a ray starts `ray_start_outside_m` outside the face and runs
///   along the inward normal against the placed stones' meshes only. The deviation is
///   `ray_start_outside_m - hit distance`: the signed distance from the face to the first stone
///   surface hit, positive where the stone protrudes beyond the face. A hit counts only when it
///   lies no deeper than `max_depth_behind_face_m` behind the face. A ray that starts inside a
///   stone (first surface hit is an exit) has protruded by at least `ray_start_outside_m`: its
///   deviation is clamped to that (counted in `clamped_samples`).
/// - **Covered.** A sample with a counting hit and |deviation| <= `covered_within_m`.
/// - **wall_height_m.** Heights are split into bands [j b, (j+1) b), b = `band_height_m`, measured
///   from the terrain. The wall height is J b for the largest J such that, on each face
///   separately, every band j < J holds samples and at least `band_min_coverage` of them are
///   covered. It is capped at the target's height: for a parametric WallSpec its `height_m`, and
///   in any case the lower of the two faces' tops (largest sample height + half a grid spacing),
///   so a few samples over a dip in rough terrain cannot lift it over the target.
/// - **face_deviation_m.** Percentiles (linear interpolation between order statistics, as numpy's
///   default) and maximum of |deviation| over the samples below wall_height_m with a counting hit.
/// - **face_coverage.** Covered samples / samples below wall_height_m (both faces pooled).
/// - **void_fraction.** Points of the regular lattice ((i, j, k) + 1/2) * `void_grid_m` (site
///   frame) that are between the faces and whose height above the terrain under them is in
///   [0, wall_height_m) form the wall volume; void_fraction = 1 - (points inside a stone) / (wall
///   volume points). *Between the faces*: two horizontal rays from the point, along and against
///   the horizontal inward normal of the nearest face sample, both leave through a target face
///   (hit face normal along the ray), one through each face; works for any face meshes. Points
///   more than 5 m horizontally from every face sample are outside (walls are thinner than that).
///   *Inside a stone*: ray parity, per stone, along one nearly vertical ray per lattice column
///   (slightly tilted so that it never runs inside a vertical stone face); a column whose
///   crossing count for a stone is odd after three tilts is left out for that stone
///   (`parity_failures`).
/// - When wall_height_m is 0 there are no samples below it: face_coverage = 0, deviations = 0 and
///   void_fraction = 1 (nothing built is all void); the sample counts say so.
///
/// Units SI, site frame. Thread-safety: the functions are reentrant (each call builds its own
/// ray casters and physics world); inputs are only read. Deterministic: same input, same output.

#include "drystone/model/mesh.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/settle.hpp"
#include "drystone/physics/world.hpp"

#include <array>
#include <cstddef>
#include <span>
#include <string>
#include <vector>

namespace drystone::planner {

/// The constants of the definitions above; the defaults are issue 5's.
struct MetricsSettings {
  double face_grid_m{0.05};             ///< face sample spacing (height and arc length)
  double ray_start_outside_m{0.3};      ///< deviation rays start this far outside the face
  double max_depth_behind_face_m{0.5};  ///< deeper hits do not count
  double covered_within_m{0.10};        ///< |deviation| bound of a covered sample
  double band_height_m{0.25};           ///< height band for wall_height_m
  double band_min_coverage{0.70};       ///< covered share every band below the height needs
  double void_grid_m{0.05};             ///< lattice spacing of the void estimate
};

/// A point of a target face with its inward unit normal (towards the other face), site frame.
struct FaceSample {
  model::Vector3 point{model::Vector3::Zero()};
  model::Vector3 inward{model::Vector3::Zero()};
};

/// Samples one face mesh on the grid described above (no terrain involved: every sample, from
/// the face's bottom to its top). The mesh is welded first, so triangle soups work.
/// Throws InputError when `spacing_m` is not positive or the face mesh has no faces.
std::vector<FaceSample> sample_target_face(const model::TriangleMesh& face, double spacing_m);

struct DeviationStats {
  double p50{0.0};  ///< m
  double p95{0.0};  ///< m
  double max{0.0};  ///< m
};

/// Coverage of one height band on each face (faces indexed as in TargetWall).
struct BandCoverage {
  double bottom_m{0.0};  ///< band is [bottom_m, bottom_m + band_height_m) above the terrain
  std::array<std::size_t, 2> samples{0, 0};
  std::array<std::size_t, 2> covered{0, 0};
};

struct WallMetrics {
  double wall_height_m{0.0};        ///< above the terrain, a multiple of band_height_m (or the cap)
  DeviationStats face_deviation_m;  ///< of |deviation|
  /// Signed deviation (positive = protruding) over the same samples, to tell bulges from gaps.
  DeviationStats signed_deviation_m;  ///< p50, p95 and max of the signed value
  double signed_deviation_min_m{0.0};
  double face_coverage{0.0};  ///< [0, 1]
  double void_fraction{1.0};  ///< [0, 1]
  double top_cap_m{0.0};      ///< the cap on wall_height_m (see above)

  std::size_t face_samples{0};          ///< above the terrain, both faces
  std::size_t samples_below_height{0};  ///< of those, below wall_height_m
  std::size_t deviation_samples{0};     ///< of those, with a hit <= max depth behind the face
  std::size_t covered_samples{0};       ///< of those, covered
  std::size_t clamped_samples{0};       ///< rays that started inside a stone (all heights)
  std::vector<BandCoverage> bands;      ///< every band up to the top cap, from the terrain up
  /// Covered samples (all heights, both faces) by the stone the ray hit, in `placed` order:
  /// how much face each stone gives (compare with its bound, face_capacity.hpp).
  std::vector<std::size_t> covered_samples_by_stone;
  std::vector<std::string> stone_ids;  ///< the placed stones' ids, in `placed` order

  std::size_t void_volume_points{0};  ///< lattice points between the faces below the height
  std::size_t void_solid_points{0};   ///< of those, inside a stone
  std::size_t parity_failures{0};     ///< (column, stone) pairs left out, see above
  double wall_volume_m3{0.0};         ///< void_volume_points * void_grid_m^3

  /// Coverage map of each face, one string per face_grid_m row of samples, lowest row first,
  /// samples in the order sample_target_face gives them (along the face): '#' covered, '+'
  /// protruding more than covered_within_m, 'o' a hit deeper than covered_within_m, '.' no
  /// counted hit, '_' under the terrain. For a quick look at where a face is open.
  std::array<std::vector<std::string>, 2> coverage_rows;
};

/// Measures a wall against its target. `target` holds the two target face meshes (normals out
/// of the wall, as model::build_target_wall makes them); `spec` is the wall they were built from
/// (only its kind and, for parametric walls, height_m are used: the height cap).
/// `placed` are the stones at their as-built poses (meshes in canonical frames, closed,
/// outward). Cost is dominated by the void lattice: about 2 rays per lattice point plus one per
/// (column, stone) pair.
/// Throws InputError when a target face is empty or a settings value is not positive.
/// DEMAND: every PlacedStone::stone is non-null.
WallMetrics measure_wall(const model::WallSpec& spec, const model::TargetWall& target,
                         const model::Heightfield& terrain,
                         std::span<const physics::PlacedStone> placed,
                         const MetricsSettings& settings = {});

/// Movement of one stone during the stability simulation.
struct StoneMovement {
  std::string id;
  double translation_m{0.0};  ///< of its centre of mass
  double rotation_rad{0.0};
  /// Of its centre of mass over the last `late_window_s` of the run (check_stability), m; 0
  /// without a late window. A stone that still moves there has not come to rest.
  double late_translation_m{0.0};
};

struct StabilityResult {
  bool stable{true};                      ///< max_settle_displacement_m <= threshold
  double max_settle_displacement_m{0.0};  ///< largest centre-of-mass movement, m
  std::string most_moved_id;              ///< empty when nothing was placed
  double simulated_s{0.0};
  std::vector<StoneMovement> stones;  ///< same order as `placed`
  /// The same stones at their poses after the simulation (same order): the as-built model.
  std::vector<physics::PlacedStone> settled;
};

/// Simulates the whole wall: terrain plus every placed stone as a dynamic body
/// (physics::PhysicsWorld with `world` settings) for `seconds`, then reports each stone's
/// centre-of-mass movement and rotation; stable means no stone moved more than `threshold_m`.
/// Deterministic. Throws std::invalid_argument (from physics) for a stone without physical mass
/// properties; DEMAND: every PlacedStone::stone is non-null, seconds >= 0, threshold_m >= 0.
/// `hold_fixed_static`: stones with PlacedStone::hold_fixed are static bodies (they do not
/// move; the others settle against them); otherwise every stone is dynamic.
/// `late_window_s` (clamped to `seconds`): each stone's StoneMovement::late_translation_m is
/// measured over the run's last this many seconds; 0: not measured.
StabilityResult check_stability(const model::Heightfield& terrain,
                                std::span<const physics::PlacedStone> placed, double seconds = 5.0,
                                double threshold_m = 0.02, const physics::WorldSettings& world = {},
                                bool hold_fixed_static = false, double late_window_s = 0.0);

/// Percentile q in [0, 1] of `values` by linear interpolation between order statistics
/// (numpy's default); 0 for an empty span. The span is copied, not reordered.
double percentile(std::span<const double> values, double q);

}  // namespace drystone::planner

#pragma once
/// @file face_capacity.hpp
/// How much target face an inventory can cover at best, and so how high a wall it can build
/// by the report's definitions (wall_metrics.hpp). A designer's check before a build ("will
/// these stones reach 2 m?") and a yardstick for the planner (how much of each placed stone's
/// best face it used).
///
/// - **A stone's face patch in direction d** (unit, stone frame): the area, projected on the
///   plane normal to d, of the stone's surface points that a ray coming in along -d meets first
///   and that lie within `slab_m` of the stone's outermost point along d. A face sample counts
///   as covered when its ray meets a stone within covered_within_m behind the face, and the
///   planner lets a stone stand at most max_protrusion_m proud of it; so whatever pose the
///   stone takes, the face samples it covers lie in its patch for slab_m = covered_within_m +
///   max_protrusion_m, in the direction of the face's outward normal (the face taken as a plane
///   across the stone: the 3 degree batter and a curved wall's bend are not counted). The patch
///   is measured on a square grid of rays, `grid_m` apart.
/// - **Single-face bound**: the largest patch over directions d in which the stone's extent
///   fits the wall (at most the widest wall width + 2 max_protrusion_m).
/// - **Through bound**: the two faces' patches of a stone across the wall, in directions whose
///   extent E can reach both faces' covered bands. With its near end a behind face 0 (a >= -
///   max_protrusion_m) and the wall W wide, the near face is covered to a depth of covered_within
///   - a and the far face to covered_within + a + E - W: the two slabs add up to 2
///   covered_within + E - W, each at most slab_m. The bound takes the narrowest width the wall
///   has (but at least E - 2 max_protrusion_m, so that neither end stands out too far) and the
///   best split of the two slabs (1 cm steps).
/// - **A stone's bound** is the larger of the two. The search runs over `directions` points of
///   a Fibonacci sphere and refines the best few by local rotations down to about
///   `refine_min_deg`; so it is an upper bound up to that resolution and the grid's.
/// - **The inventory's bound** is the sum of its stones' bounds. A wall of height H needs at
///   least band_min_coverage of the face samples below H covered on both faces (each band must
///   reach it), so an inventory whose bound is below band_min_coverage * (face area below H)
///   cannot build H: `height_bound_m()` is the greatest band top it can still reach. It is a
///   necessary condition, not a promise: patches of neighbouring stones cannot all face the
///   wall, and the pairing of face stones across the wall is not counted.
///
/// Units SI; stone frames are their canonical frames, walls the site frame. Thread-safety:
/// reentrant; inputs are only read. Deterministic.

#include "drystone/model/mesh.hpp"
#include "drystone/model/site.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"

#include <functional>
#include <limits>
#include <span>
#include <string>
#include <vector>

namespace drystone::planner {

struct FaceCapacitySettings {
  double grid_m{0.02};             ///< ray spacing of a patch
  int directions{300};             ///< coarse search directions over the sphere
  double refine_start_deg{6.0};    ///< first local rotation step around the best directions
  double refine_min_deg{1.0};      ///< the refinement stops below this step
  int refined_directions{3};       ///< how many of the best coarse directions are refined
  double covered_within_m{0.10};   ///< as MetricsSettings::covered_within_m
  double max_protrusion_m{0.04};   ///< as PlannerSettings::max_protrusion_m
  double band_height_m{0.25};      ///< as MetricsSettings::band_height_m
  double band_min_coverage{0.70};  ///< as MetricsSettings::band_min_coverage
  double face_grid_m{0.05};        ///< face sample spacing, as MetricsSettings::face_grid_m
  int threads{1};                  ///< stones measured in parallel
  /// Heights above this are left out (a parametric wall's height_m: the metrics cap there).
  double top_m{std::numeric_limits<double>::infinity()};
  /// Throws InputError naming the field when a value is out of range.
  void validate() const;
  double slab_m() const { return covered_within_m + max_protrusion_m; }
};

/// The patch of one stone in one direction.
struct FacePatch {
  double area_m2{0.0};
  double extent_m{0.0};                               ///< the stone's extent along the direction
  model::Vector3 direction{model::Vector3::UnitZ()};  ///< stone frame, unit
};

/// Patch of `mesh` (closed, outward) in direction `direction` (normalised here) for the slab.
FacePatch face_patch(const model::TriangleMesh& mesh, const model::Vector3& direction,
                     double slab_m, double grid_m);

struct StoneCapacity {
  std::string id;
  double volume_m3{0.0};
  FacePatch single;            ///< best single-face patch (area 0 when no direction fits)
  FacePatch through_near;      ///< best through direction's near face (area 0 when none)
  double through_far_m2{0.0};  ///< the opposite patch of the same direction
  double bound_m2() const;     ///< max(single, through near + far)
  bool through() const { return through_near.area_m2 + through_far_m2 > single.area_m2; }
};

/// The wall's face area, volume and widths between the faces, by height band from the terrain
/// up (band j = [j b, (j+1) b), b = band_height_m).
struct WallFaceArea {
  double band_height_m{0.25};
  std::vector<double> band_area_m2;      ///< both faces
  std::vector<double> band_volume_m3;    ///< face 0's samples times the width there
  std::vector<double> band_width_min_m;  ///< widths measured from face 0's samples in the band
  std::vector<double> band_width_max_m;
};

/// Samples both target faces as the wall metrics do; widths by rays from face 0 to face 1.
/// Throws InputError when a face is empty or no ray from face 0 reaches face 1.
WallFaceArea wall_face_area(const model::TargetWall& target, const model::Heightfield& terrain,
                            const FaceCapacitySettings& settings);

/// The bound of one stone in a wall whose widths lie in [width_min_m, width_max_m].
StoneCapacity stone_capacity(const model::Stone& stone, double width_min_m, double width_max_m,
                             const FaceCapacitySettings& settings);

/// The bound for a wall up to one height: the stones' bounds with the widths below it.
struct HeightCapacity {
  double height_m{0.0};
  double width_min_m{0.0};
  double width_max_m{0.0};
  double face_area_m2{0.0};     ///< both faces, below height_m
  double cover_needed_m2{0.0};  ///< band_min_coverage * face_area_m2
  double bound_m2{0.0};         ///< sum of the stones' bounds
  double wall_volume_m3{0.0};   ///< between the faces, below height_m
  std::vector<StoneCapacity> stones;
  bool reachable() const { return bound_m2 >= cover_needed_m2; }
};

struct InventoryCapacity {
  WallFaceArea wall;
  std::vector<HeightCapacity> heights;  ///< one per band top, from the lowest
  double volume_m3{0.0};                ///< sum of the stones' volumes
  /// Greatest band top up to which every height's bound covers its need (0 if the first
  /// band's does not): the wall height the inventory cannot exceed.
  double height_bound_m() const;
  /// Greatest band top at which the stones' volume could fill the wall to a void fraction of
  /// at most `void_fraction` (a yardstick for the void target, not a height limit).
  double height_at_void(double void_fraction) const;
};

/// `progress(done, n)` (may be empty) is called once as each search job (a stone's single-face
/// or through search for one width range) is finished, under a lock, from any of the worker
/// threads. Results are cached by the width range (to the millimetre), so heights whose widths
/// agree cost nothing, and the single-face search, which depends on the widest width only, runs
/// once per stone and widest width.
InventoryCapacity inventory_capacity(
    std::span<const model::Stone> stones, const model::TargetWall& target,
    const model::Heightfield& terrain, const FaceCapacitySettings& settings,
    const std::function<void(std::size_t, std::size_t)>& progress = {});

}  // namespace drystone::planner

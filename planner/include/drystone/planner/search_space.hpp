#pragma once
/// @file search_space.hpp
/// The planner's search space (paper 3.3 "Search space"): the region bounded by the target faces
/// and, below, by the terrain plus the upper surface of the as-built wall. The upper surface is
/// found by casting rays down from above onto the placed stones' meshes and the terrain (the
/// paper's "simulated LiDAR" step), which yields one continuous 2.5D surface. The rim path is
/// where that surface meets each target face; keypoints are rim points where the supporting
/// body changes (between two stones, stone to ground) and the wall ends; the candidate positions
/// are the low rim samples near keypoints.
///
/// Frames: site. Units: m. Deterministic. Not thread-safe while building; const queries are.

#include "drystone/model/stone.hpp"
#include "drystone/model/terrain.hpp"
#include "drystone/physics/settle.hpp"
#include "drystone/planner/stone_attributes.hpp"
#include "drystone/planner/wall_geometry.hpp"

#include <vector>

namespace drystone::planner {

inline constexpr int kTerrainSupport = -1;

/// The upper surface over the wall footprint (plus a margin), on a regular grid.
class SurfaceMap {
 public:
  /// `placed` poses and meshes give the as-built wall; support ids index into `placed`.
  SurfaceMap(const WallGeometry& wall, const model::Heightfield& terrain,
             std::span<const physics::PlacedStone> placed, double cell_m, double margin_m);

  double height_at(double x, double y) const;  ///< bilinear
  int support_at(double x, double y) const;    ///< nearest cell: kTerrainSupport or placed index
  model::Vector3 normal_at(double x, double y) const;  ///< upward unit normal
  bool contains(double x, double y) const;
  double cell() const { return cell_; }
  Eigen::Vector2d origin() const { return origin_; }
  int columns() const { return columns_; }
  int rows() const { return rows_; }
  double height(int i, int j) const { return heights_[std::size_t(j) * columns_ + i]; }

  /// Grey-scale morphological closing (dilation then erosion with a square of half-width
  /// `radius_m`): fills valleys narrower than about 2 x radius_m (a joint between two stones that
  /// no stone can go down into) and leaves wider ones and straight steps as they are. Support ids
  /// are kept, so the keypoints of a filled joint stay where the joint is.
  SurfaceMap closed(double radius_m) const;

 private:
  Eigen::Vector2d origin_{0, 0};
  double cell_{0.05};
  int columns_{0}, rows_{0};
  std::vector<double> heights_;
  std::vector<int> support_;
};

struct RimPoint {
  int side{0};
  double u{0.0};
  model::Vector3 position{model::Vector3::Zero()};
  model::Vector3 tangent{model::Vector3::UnitX()};     ///< unit, along +u, with the local slope
  model::Vector3 face_normal{model::Vector3::Zero()};  ///< outward target face normal here
  int support{kTerrainSupport};
  bool keypoint{false};
};

struct SearchSpaceSettings {
  double surface_cell_m{0.05};
  double rim_step_m{0.05};           ///< even sampling of the rim path
  double keypoint_window_m{0.45};    ///< candidates lie within this arc distance of a keypoint
  double low_band_m{0.25};           ///< and no higher than the band base plus this
  /// The band base: this quantile of the rim heights, both faces (0: the lowest rim point, as in
  /// the paper). Above 0 one hole that no stone fills no longer holds the band (and the height
  /// term of the score) down while the rest of the wall rises; the holes below the band's top
  /// stay candidates. Not in the paper; 0 by default.
  double band_base_quantile{0.0};
  double candidate_spacing_m{0.15};  ///< thinning of the candidates along each face
  double tangent_window_m{0.2};      ///< half window for the rim tangent's slope fit
  double max_tangent_slope_rad{30.0 * M_PI / 180.0};
  double descriptor_sample_m{0.04};  ///< spacing of the boundary samples FPFH is computed on
  /// The rim path and candidates are taken on the upper surface closed with this radius
  /// (SurfaceMap::closed): a course whose joints are too narrow for any stone counts as full, and
  /// the next course starts on top of it, over its joints. 0 disables.
  double gap_closing_radius_m{0.15};
  /// The rim height at a face point is the highest surface within this distance behind the face;
  /// within this distance of a wall end, also the highest rim point between it and this
  /// distance from the end (a stone stopping a few cm short of the end leaves no low place).
  double rim_depth_m{0.15};
};

struct SearchSpace {
  std::vector<RimPoint> rim;            ///< both faces, ordered by side then u
  std::vector<std::size_t> candidates;  ///< indices into rim
  std::vector<Fpfh> candidate_descriptors;
  /// Boundary samples of the search space (upper surface inside the wall with normals pointing
  /// down, out of the search space; target faces above the rim with outward normals): the
  /// "negative geometry" the stones are matched against, and the ICP target.
  std::vector<model::Vector3> boundary_points;
  std::vector<model::Vector3> boundary_normals;
  double lowest_rim_z{0.0};
  double band_base_z{0.0};  ///< SearchSpaceSettings::band_base_quantile of the rim heights
};

/// Builds rim, keypoints, candidates and their FPFH descriptors (radius from the attributes).
SearchSpace build_search_space(const WallGeometry& wall, const SurfaceMap& surface,
                               const SearchSpaceSettings& settings, double fpfh_radius_m);

}  // namespace drystone::planner

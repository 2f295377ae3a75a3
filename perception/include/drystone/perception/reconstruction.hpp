#pragma once
/// @file reconstruction.hpp
/// In-grapple reconstruction (paper 3.2, "Reconstruction"): while the grapple spins the held stone
/// in front of the LiDARs, each scan is moved into the grapple frame, the grapple's own points are
/// removed using its known geometry, the accumulated cloud is downsampled and cleaned of outliers,
/// normals are estimated and oriented outwards (away from the centroid), and PCL's Poisson surface
/// reconstruction produces a watertight surface. The surface is then cleaned
/// (model::clean_stone_mesh: weld, degenerate faces, disjoint remnants, orientation) and trimmed to
/// the support of the points: vertices farther than trim_distance_m from every measured point (e.g.
/// Poisson's extrapolation where nothing was seen) are pulled back towards the centroid, which
/// keeps the surface closed. With ReconstructionParams::project_onto_grapple (off by default),
/// vertices inside the grapple geometry are instead moved onto the face of the solid they are in
/// (the stone touched the jaws there), and vertices within the self filter's margin of it are left
/// as they are (no return can lie there). Boundary loops of at most max_hole_edges edges left by
/// the cleaning or the trim (collapsed marching-cubes slivers) are filled (mesh_repair.hpp); if the
/// surface is still open, Poisson is rerun at each of poisson_retry_depths in turn. Larger holes
/// are never filled: a result that is not a closed, consistently oriented single solid is reported
/// as kNotClosed (with the open mesh for inspection), never returned as a stone.
///
/// Frames: scans in the site frame, site_T_grapple per scan; outputs in the grapple frame except
/// the Stone, which is canonical (grapple_T_stone maps it back). Thread-safe (pure function).

#include "drystone/model/point_cloud.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/perception/params.hpp"
#include "drystone/perception/self_filter.hpp"

#include <optional>
#include <span>
#include <string>

namespace drystone::perception {

enum class ReconstructionStatus {
  kOk,
  kEmptyInput,     ///< no scans or no finite point near the grapple
  kTooFewPoints,   ///< fewer than min_points after filtering (stone not in view?)
  kPoissonFailed,  ///< Poisson produced no surface
  kNotClosed,      ///< the cleaned surface is not a closed single solid (mesh still returned)
};
const char* to_string(ReconstructionStatus status);

/// One scan of the held stone: LiDAR returns in the site frame and the grapple's pose at that time.
struct GrappleScan {
  model::PointCloud points_site;
  model::Transform site_T_grapple{model::Transform::Identity()};
};

struct ReconstructionResult {
  ReconstructionStatus status{ReconstructionStatus::kEmptyInput};
  model::PointCloud points_grapple;  ///< the filtered cloud the surface was fitted to
  model::TriangleMesh mesh_grapple;  ///< cleaned surface, grapple frame
  model::MeshReport report;
  std::optional<model::Stone> stone;  ///< kOk only: canonical mesh + mass properties
  model::Transform grapple_T_stone{model::Transform::Identity()};  ///< kOk only
  std::size_t input_points{0};
  std::size_t dropped_non_finite{0};
  std::size_t dropped_outside_roi{0};
  std::size_t dropped_self{0};
  double trimmed_vertex_fraction{0.0};  ///< share of vertices pulled back to the support
  /// Vertices of the Poisson surface found inside the grapple geometry (put onto its faces when
  /// ReconstructionParams::project_onto_grapple, else trimmed), and the deepest of them (m).
  /// With project_onto_grapple_inset_m, inside the geometry grown by it, the depth to its faces.
  std::size_t vertices_inside_grapple{0};
  double deepest_inside_grapple_m{0.0};
  int poisson_depth_used{0};            ///< octree depth of the returned surface (0: none)
  std::size_t holes_filled{0};          ///< small boundary loops closed by fill_small_holes
  std::size_t largest_hole_edges{0};    ///< the longest boundary loop seen (filled or not)
  std::string message;
};

/// Reconstructs the held stone. `grapple_geometry`: the grapple's jaws/body as polytopes in the
/// grapple frame. `stone_id` names the resulting inventory stone.
ReconstructionResult reconstruct_held_stone(std::span<const GrappleScan> scans,
                                            std::span<const ConvexPolytope> grapple_geometry,
                                            const std::string& stone_id,
                                            const ReconstructionParams& params = {});

/// The same from an already accumulated cloud in the grapple frame (e.g. a PCD file).
ReconstructionResult reconstruct_from_cloud(const model::PointCloud& cloud_grapple,
                                            std::span<const ConvexPolytope> grapple_geometry,
                                            const std::string& stone_id,
                                            const ReconstructionParams& params = {});

}  // namespace drystone::perception

#pragma once
/// @file refinement.hpp
/// ICP pose refinement of a known stone (paper 3.2, "ICP refinement" and 3.4's last paragraph):
/// points are sampled on the stone's mesh; the scene is cropped around the prior, the local ground
/// plane is removed (RANSAC), points on already refined stones are removed, the rest is clustered
/// and clusters far from the prior are dropped; then the scene points are registered to the model
/// surface by point-to-plane ICP in coarse-to-fine stages. Registering scene -> model (not model
/// -> scene) is deliberate: every observed point lies on the model, while most model points (the
/// hidden underside, faces occluded by the wall) have no observation.
///
/// With an unknown orientation (the stone was overturned) ICP starts from the 24 rotations of the
/// cube group applied to the canonical axes (optionally x several yaws), all coarse, the best few
/// to the end; the highest fitness wins and a distinct runner-up within ambiguity_margin makes the
/// result kAmbiguous.
///
/// Frames: site for the scene map (prior site_T_stone), grapple for the in-grapple cloud (prior
/// grapple_T_stone); poses map the stone's canonical frame into that frame. Thread-safe (pure).
/// Bad input (empty/NaN clouds, stone not in view) gives kNotFound with a message, never a throw.

#include "drystone/model/point_cloud.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/perception/params.hpp"

#include <span>
#include <string>

namespace drystone::perception {

enum class RefinementStatus {
  kConverged,  ///< fitness >= min_fitness and no competing pose
  kAmbiguous,  ///< converged, but a distinct pose fits almost as well (pose is the best one)
  kNotFound,   ///< too few scene points near the prior, or no pose fits (see message)
};
const char* to_string(RefinementStatus status);

enum class OrientationPrior {
  kKnown,    ///< single ICP from the prior
  kUnknown,  ///< multi-start over orientations, translation from the prior / observed points
};

/// A stone whose pose is already refined: its points are removed from the scene before ICP.
struct KnownStonePose {
  const model::Stone* stone{nullptr};  ///< not owned; must outlive the call
  model::Transform frame_T_stone{model::Transform::Identity()};
};

struct RefinementResult {
  RefinementStatus status{RefinementStatus::kNotFound};
  model::Transform pose{model::Transform::Identity()};  ///< frame_T_stone (the prior if not found)
  double fitness{0.0};  ///< share of scene points within inlier_distance_m of the model, [0, 1]
  double rmse_m{0.0};   ///< RMS point-to-model distance of those inliers
  double runner_up_fitness{0.0};  ///< best distinct alternative (multi-start), else 0
  /// That alternative's pose (meaningful when runner_up_fitness > 0): a caller with other
  /// evidence (the rays, the side asked to be down) can settle a kAmbiguous result.
  model::Transform runner_up_pose{model::Transform::Identity()};
  /// Known orientation: the fitness of the prior itself on the same scene points (before ICP),
  /// so that a caller can tell a fit that explains the points better from one that only moved.
  double prior_fitness{0.0};
  std::size_t scene_points{0};    ///< points left after cropping, ground and cluster filtering
  std::size_t starts{0};          ///< ICP starts tried
  /// Known orientation with degenerate_min_eigenvalue > 0: pose directions the observed surface
  /// did not constrain, left at the prior (0..6).
  int degenerate_directions{0};
  std::string message;
  bool ok() const { return status != RefinementStatus::kNotFound; }
};

/// Refines a stone placed in the scene map (site frame; terrain or wall).
RefinementResult refine_in_map(const model::Stone& stone,
                               const model::Transform& prior_site_T_stone,
                               const model::PointCloud& map_site,
                               std::span<const KnownStonePose> refined_stones,
                               OrientationPrior orientation, const RefinementParams& params = {});

/// Refines a held stone in the accumulated grapple cloud (grapple frame; no ground removal).
RefinementResult refine_in_cloud(const model::Stone& stone, const model::Transform& prior_T_stone,
                                 const model::PointCloud& cloud, OrientationPrior orientation,
                                 const RefinementParams& params = {});

/// The 24 proper rotations mapping the coordinate axes onto themselves (the cube's rotation group).
std::span<const model::Matrix3> cube_rotations();

}  // namespace drystone::perception

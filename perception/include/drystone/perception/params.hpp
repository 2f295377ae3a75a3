#pragma once
/// @file params.hpp
/// Every tunable of the perception module, with documented defaults that work on the paper-wall
/// site with two VLP-16s (1 cm range noise). Units: SI (m, rad); names carry the unit.
///
/// The site file may carry a `perception:` section with the same names (degrees where a key ends
/// in `_deg`); parse_perception_params() reads it strictly: an unknown key, a wrong type or an
/// out-of-range value throws drystone::InputError naming the file and the dotted field.
/// Every struct is a plain value; validate() DEMANDs nothing, it returns an error text or "".

#include "drystone/model/geometry.hpp"

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace drystone::perception {

inline constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

/// Scene map (SceneMap): scan accumulation in the site frame with scan-to-map registration.
struct MapParams {
  double voxel_size_m{0.05};  ///< map resolution; each voxel stores the mean of its points
  double min_range_m{1.5};    ///< returns closer than this to the scan origin are dropped (cabin)
  double max_range_m{40.0};   ///< returns farther than this are dropped (sparse, noisy)
  double self_filter_margin_m{0.05};  ///< inflation of the self geometry (arm, grapple, held stone)
  bool register_scans{true};          ///< false: trust the prior pose (pure accumulation)
  double registration_voxel_m{0.07};  ///< scan and map are downsampled to this for ICP
  double registration_max_correspondence_m{0.15};  ///< first ICP stage; the second uses 1/3 of it
  int registration_max_iterations{15};             ///< per stage (Gauss-Newton steps)
  int normal_neighbours{12};                       ///< k for the point-to-plane normals
  double registration_crop_margin_m{1.0};          ///< map cropped to the scan's box + this
  /// 1-sigma prior on each scan's correction step (relative to the previous correction): what the
  /// machine's pose estimate is trusted to between two scans. Keeps unobserved directions (flat
  /// ground: x, y, yaw) at the prior instead of letting ICP slide.
  double prior_translation_sigma_m{0.02};
  double prior_rotation_sigma_rad{0.2 * kDegToRad};
  /// Re-anchor the map after each registration so that the mean correction is zero: the map frame
  /// becomes the average of the (unbiased) pose priors instead of the first scan's pose.
  bool anchor_to_prior_mean{true};
  double max_correction_translation_m{0.30};  ///< per-scan ICP step beyond this -> rejected
  double max_correction_rotation_rad{3.0 * kDegToRad};
  double inlier_distance_m{0.04};     ///< point-to-plane distance that counts as overlap
  double min_overlap_fraction{0.10};  ///< below this the registration is rejected (prior kept)
  std::size_t min_scan_points{100};   ///< fewer usable returns -> status kTooFewPoints
};

/// Stone detection on the scene map: local ground planes, Euclidean clusters, association.
struct DetectionParams {
  double tile_size_m{2.0};         ///< ground planes are fitted per square tile in site xy
  double ground_distance_m{0.05};  ///< RANSAC inlier distance; points below plane + this are ground
  double ground_max_tilt_rad{30.0 * kDegToRad};  ///< tile planes steeper than this are not ground
  int ransac_iterations{300};
  std::size_t min_tile_points{40};   ///< tiles with fewer points borrow a neighbour's plane
  double max_tile_step_m{0.12};      ///< a tile plane this far above its neighbours' is a stone top
  double max_below_fraction{0.05};   ///< a plane with more points this far below it is not ground
  double cluster_tolerance_m{0.15};  ///< Euclidean clustering distance (stones are >= 0.3 m apart)
  std::size_t min_cluster_points{25};
  std::size_t max_cluster_points{500000};
  double min_object_height_m{0.12};        ///< clusters lower than this above ground are clutter
  double max_object_extent_m{3.0};         ///< clusters larger than this are not one loose stone
  double association_max_distance_m{1.0};  ///< gate between a detection and an inventory prior
  double association_size_weight{0.5};     ///< cost = xy distance + weight * |extent difference|
  model::Aabb region{};  ///< site-frame region to search; empty (the default) = the whole map
};

/// In-grapple reconstruction (Poisson) of a held stone.
struct ReconstructionParams {
  model::Vector3 roi_center_grapple_m{model::Vector3::Zero()};  ///< where the stone is held
  double roi_radius_m{1.2};           ///< points farther from the ROI centre are not the stone
  double self_filter_margin_m{0.03};  ///< inflation of the grapple geometry
  double voxel_size_m{0.008};         ///< accumulated cloud is downsampled to this
  int outlier_neighbours{16};         ///< statistical outlier removal
  double outlier_stddev{2.5};
  int normal_neighbours{24};
  int poisson_depth{7};              ///< octree depth (7: ~1 cm cells on a 1 m stone)
  float poisson_point_weight{4.0f};  ///< screening weight (PCL setPointWeight)
  float poisson_samples_per_node{2.0f};
  /// Mesh vertices farther than this from every point are pulled back towards the centroid. At
  /// 0.03 m the trim dents sparse patches by up to 4 cm (6 stones spun on the simulated HEAP,
  /// test_unit_sim_spin: largest deviation 1.9-4.2 cm with project_onto_grapple; 1.9-2.8 cm at
  /// 0.06 m), but at 0.06 m a 40-stone run's reconstructions came out larger than their stones
  /// (first 14: -0.7 to +1.9 %; at 0.03 m the whole run: -2.9 to +0.8 %), so 0.03 m stays the
  /// default until a run shows which builds more.
  double trim_distance_m{0.03};
  /// Within this of the grapple geometry (not inside it) a vertex is trimmed only beyond
  /// trim_distance_m + this: the jaws hid the stone's surface there. Trimmed as elsewhere, every
  /// reconstruction came out smaller than its stone (12-stone simulate: -0.1 to -6.3 %, the
  /// smallest stone the most); spared entirely, one came out +5.7 %. 0: the same trim everywhere.
  double trim_keep_near_grapple_m{0.05};
  /// A vertex inside the grapple geometry (the jaws pressed against the stone there, and the
  /// self filter left no returns within self_filter_margin_m of them) is moved towards the
  /// centroid onto the face of the solid it is in, where the stone touched it, instead of being
  /// trimmed by its distance to the pad's rim; a vertex within self_filter_margin_m of it is not
  /// trimmed (no return can lie there). false: both trimmed like any other vertex. Off by default:
  /// it removes the dents (largest deviation 7.2 -> 4.2 cm on 6 spun stones) but overstates the
  /// volume where a curved stone only touched the jaw (40-stone simulate with trim 0.06 m: up to
  /// +3.7 %, 6-stone up to +5.6 %), and its 40-stone run placed 12 stones (17 without).
  bool project_onto_grapple{false};
  /// With project_onto_grapple: the vertices are moved this far past the solid's face towards
  /// the centroid (onto the face of the solid grown by this), and those within this of the solid
  /// are moved too. A curved stone touched the jaw only where it pressed on it; around that the
  /// surface under the pad lies behind the face, inside the self filter's margin. 0: onto the
  /// face itself. In [0, self_filter_margin_m].
  double project_onto_grapple_inset_m{0.0};
  /// Boundary loops of at most this many edges left in the cleaned/trimmed surface are filled
  /// (fill_small_holes); larger holes are never filled and make the result kNotClosed. 0: off.
  std::size_t max_hole_edges{16};
  /// Octree depths tried, in order, when the surface at poisson_depth is still not closed after
  /// hole filling (each in [4, 11]); empty: no retry.
  std::vector<int> poisson_retry_depths{8};
  std::size_t min_points{400};   ///< fewer filtered points -> kTooFewPoints
  double density_kg_m3{2700.0};  ///< for the inventory stone's mass properties
};

/// ICP refinement of a known stone's pose in the scene map or in the grapple cloud.
struct RefinementParams {
  std::size_t model_samples{2500};     ///< points sampled on the stone mesh (area-uniform, seeded)
  double prior_error_margin_m{0.35};   ///< scene crop = stone radius + this around the prior
  double ground_search_margin_m{1.0};  ///< the local ground plane is fitted within radius + this
  double ground_distance_m{0.04};      ///< points below ground plane + this are removed
  double ground_max_tilt_rad{30.0 * kDegToRad};
  int ransac_iterations{300};
  double refined_stone_margin_m{0.04};  ///< points this close to already refined stones are removed
  double cluster_tolerance_m{0.10};
  std::size_t min_cluster_points{10};
  double max_cluster_distance_m{
      0.25};  ///< clusters with no point within radius + this of the prior go
  std::vector<double> correspondence_schedule_m{0.30, 0.12, 0.05};  ///< ICP stages, coarse to fine
  int max_iterations_per_stage{25};
  double inlier_distance_m{0.025};  ///< fitness = fraction of scene points this close to the model
  double min_fitness{0.80};  ///< best fitness below this -> kNotFound (measured: docs/status.md)
  std::size_t min_scene_points{40};  ///< fewer scene points near the prior -> kNotFound
  double ambiguity_margin{0.03};  ///< a distinct pose within this fitness of the best -> kAmbiguous
  double ambiguity_rotation_rad{10.0 * kDegToRad};  ///< poses closer than this are not distinct
  double ambiguity_translation_m{0.05};
  /// Known orientation only: after ICP, the move from the prior is kept only along the pose
  /// directions the observed surface constrains (eigenvalue of the mean point-to-plane
  /// information matrix, rotations scaled by the stone's radius, at least this; see
  /// refinement.cpp); along the others the prior stands. A one-sided view of a flat face leaves
  /// its in-plane slide and the turn about its normal free, and ICP drifted along them (simulate,
  /// in-grapple: up to 11 deg from the truth where the prior was 2 deg off). 0: off.
  double degenerate_min_eigenvalue{0.0};
  int multistart_yaw_steps{1};     ///< multi-start: 24 cube rotations x this many yaws about site z
  std::size_t multistart_keep{3};  ///< starts refined to the end after the coarse stage
  std::uint64_t seed{1};
};

struct PerceptionParams {
  MapParams map;
  DetectionParams detection;
  ReconstructionParams reconstruction;
  RefinementParams refinement;
};

/// Checks ranges; returns "" when valid, else "<field>: <what> (got <value>)".
std::string validate(const PerceptionParams& params);

/// Reads the optional top-level `perception:` section of a YAML document (other top-level keys are
/// ignored; the site loader owns them). Missing keys keep their defaults. Throws InputError naming
/// `name` and the dotted field for unknown keys, wrong types and invalid values.
PerceptionParams parse_perception_params(const std::string& yaml_text,
                                         const std::filesystem::path& name);
/// Same on top of `base` (only the keys present change it), for a caller that applies only the
/// sections named in `applied_sections` (e.g. {"reconstruction"}): any other section present is
/// an InputError naming it, never a value silently ignored. Empty `applied_sections`: all.
PerceptionParams parse_perception_params(const std::string& yaml_text,
                                         const std::filesystem::path& name, PerceptionParams base,
                                         const std::vector<std::string>& applied_sections,
                                         const std::string& applied_by);
/// Same, from a file; throws InputError naming the file when it cannot be read.
PerceptionParams load_perception_params(const std::filesystem::path& path);

}  // namespace drystone::perception

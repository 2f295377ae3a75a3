#pragma once
/// @file site.hpp
/// The site file (YAML): terrain, target wall, machine base pose, stone inventory, where stones lie
/// at the start, sensor noise and seeds. Loaded once at start-up and validated strictly: a missing
/// or unknown key, a wrong type, a non-positive size or a missing file throws SiteError naming the
/// file and the dotted field path (e.g. `paper-wall.yaml: wall.height_m: must be > 0 (got -3)`).
///
/// Frame: the site frame is ENU (x east, y north, z up), metres. Angles in the file are degrees
/// (fields end in `_deg`) and converted to radians on load.

#include "drystone/model/errors.hpp"
#include "drystone/model/geometry.hpp"
#include "drystone/model/stone.hpp"
#include "drystone/model/stone_generator.hpp"
#include "drystone/model/terrain.hpp"

#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

namespace drystone::model {

class SiteError : public InputError {
 public:
  using InputError::InputError;
};

struct TerrainSpec {
  enum class Kind { kFlat, kMesh };
  Kind kind{Kind::kFlat};
  Eigen::Vector2d center_m{0.0, 0.0};
  Eigen::Vector2d size_m{24.0, 24.0};
  double cell_size_m{0.1};
  double roughness_m{0.02};            ///< standard deviation of the heights (flat kind)
  double roughness_wavelength_m{2.0};  ///< dominant wavelength (flat kind)
  std::uint64_t seed{7};
  std::filesystem::path mesh_file;  ///< mesh kind: surface mesh, rasterised to the heightfield
};

struct WallSpec {
  enum class Kind { kParametric, kMesh };
  Kind kind{Kind::kParametric};
  /// Parametric: centreline polyline in the site xy plane (>= 2 points), the wall's height above
  /// the terrain and its width at base and top (the faces are battered linearly between them).
  std::vector<Eigen::Vector2d> centreline_m;
  double height_m{3.0};
  double base_width_m{1.3};
  double top_width_m{1.1};
  /// Mesh kind: the two outer face surfaces (any user mesh), normals pointing out of the wall.
  std::filesystem::path face_mesh_files[2];
};

struct MachineSpec {
  Vector3 base_position_m{Vector3::Zero()};
  double base_yaw_rad{0.0};
  Transform site_T_base() const;
};

struct InventorySpec {
  enum class Kind { kGenerated, kDirectory };
  Kind kind{Kind::kGenerated};
  std::size_t count{40};
  std::uint64_t seed{1};
  double mass_min_kg{230.0};
  double mass_max_kg{1548.0};
  double density_kg_m3{kGneissDensity_kg_m3};
  StoneShapeRanges shape{};         ///< generated kind: keys middle_axis_ratio, short_axis_ratio
  std::filesystem::path directory;  ///< directory kind: every .ply/.obj in it, sorted by name
  double scale{1.0};                ///< directory kind: uniform scale applied to each mesh
};

/// Where stones lie at the start: an annular sector around the machine base, stones loosely
/// spaced (at least min_spacing_m between footprints), as in the paper's Fig. 3.
struct StagingSpec {
  double radius_min_m{4.0};
  double radius_max_m{10.0};
  double angle_min_rad{60.0 * M_PI / 180.0};  ///< from the base x axis, counter-clockwise
  double angle_max_rad{300.0 * M_PI / 180.0};
  double min_spacing_m{0.4};
  std::uint64_t seed{3};
};

struct SensorSpec {
  double lidar_range_noise_m{0.01};    ///< 1-sigma range noise of each VLP-16 return
  double pose_noise_position_m{0.01};  ///< 1-sigma noise of the fused cabin position
  double pose_noise_yaw_rad{0.002};    ///< 1-sigma noise of the fused cabin yaw
  std::uint64_t seed{11};
};

struct SiteSpec {
  std::string name;
  std::filesystem::path source;  ///< the file it was loaded from
  TerrainSpec terrain;
  WallSpec wall;
  MachineSpec machine;
  InventorySpec inventory;
  StagingSpec staging;
  SensorSpec sensors;
  /// The optional `perception:` section as YAML text, validated strictly by the perception
  /// module (perception::parse_perception_params) at start-up; empty when absent. The model
  /// layer does not know perception's parameters, so it only carries the section.
  std::string perception_yaml;
  /// The optional `planner:` section as YAML text, validated strictly by the planner module
  /// (planner::apply_planner_yaml) at start-up; empty when absent.
  std::string planner_yaml;
};

/// Loads and validates a site file; relative paths inside it resolve against its directory.
SiteSpec load_site(const std::filesystem::path& path);
/// Same, from YAML text (`name` is used in messages and as the base directory's stand-in).
SiteSpec parse_site(const std::string& yaml_text, const std::filesystem::path& name);

/// Builds the terrain heightfield of a site.
Heightfield build_terrain(const TerrainSpec& spec);

/// Builds or loads the inventory of a site (generated: deterministic for its seed).
std::vector<Stone> build_inventory(const InventorySpec& spec);

/// The generator settings of a generated inventory (count, seed, masses, density, shape).
StoneGeneratorSettings generator_settings(const InventorySpec& spec);

/// The two target face surfaces as open meshes, normals pointing out of the wall, from
/// `bottom_z` (below the terrain) to the wall's top. faces[0] is the left face (seen walking the
/// centreline from its first point), faces[1] the right face.
struct TargetWall {
  TriangleMesh faces[2];
  TriangleMesh combined() const;
};
TargetWall build_target_wall(const WallSpec& spec, const Heightfield& terrain);

/// Initial resting poses (site_T_stone) of the stones in the staging area: each lies on its
/// largest face (canonical z up, flipped at random), random yaw, on the terrain, footprints at
/// least min_spacing_m apart. Throws SiteError when the staging area cannot hold them all.
std::vector<Transform> staging_poses(const SiteSpec& site, const std::vector<Stone>& stones,
                                     const Heightfield& terrain);

}  // namespace drystone::model

#pragma once
/// @file scenes.hpp
/// TEST SUPPORT ONLY: scenes with ground truth for the perception measurements: the paper-wall
/// site's staging area with its stones, a partly built wall, a stone held in the grapple; and the
/// scan sequences a cabin slew or a grapple spin produce, with noisy pose priors.

#include "drystone/model/raycast.hpp"
#include "drystone/model/site.hpp"
#include "drystone/perception/reconstruction.hpp"
#include "drystone/perception/self_filter.hpp"
#include "drystone/perception/testing/lidar_scanner.hpp"

#include <filesystem>
#include <vector>

namespace drystone::perception::testing {

struct Scene {
  model::SiteSpec site;
  model::Heightfield terrain;
  std::vector<model::Stone> stones;
  std::vector<model::Transform> poses;  ///< site_T_stone (ground truth)
  model::RayCaster caster;
  model::GeometryId terrain_id{model::kNoGeometry};
  std::vector<model::GeometryId> stone_ids;
  /// Terrain plus every stone at its pose, site frame.
  model::TriangleMesh ground_truth_mesh() const;
};

/// The site's staging area: `count` generated stones (inventory and staging seeds = `seed`).
Scene staging_scene(const std::filesystem::path& site_file, std::uint64_t seed, std::size_t count);

/// A partly built wall on the site's centreline: a first course of stones side by side (long axis
/// along the wall, `gap_m` apart) and a second course dropped onto it, offset by half a stone.
/// `wall_first_course` / `wall_second_course` hold the indices into stones.
struct WallScene : Scene {
  std::vector<std::size_t> first_course, second_course;
};
WallScene wall_scene(const std::filesystem::path& site_file, std::uint64_t seed, double gap_m = 0.03);

struct PoseNoise {
  double position_sigma_m{0.01};
  double yaw_sigma_rad{0.1 * M_PI / 180.0};
  double drift_position_m_per_scan{0.0};  ///< random-walk step of a drifting bias
  double drift_yaw_rad_per_scan{0.0};
};

struct SlewScan {
  model::PointCloud points_site;  ///< both sensors, transformed with the noisy prior pose
  model::Vector3 origin_site{model::Vector3::Zero()};  ///< prior position of the rig
  model::Transform prior_site_T_base{model::Transform::Identity()};
  model::Transform true_site_T_base{model::Transform::Identity()};
};

/// Scans while the cabin slews from `slew_from` to `slew_to` in `steps` scans (both sensors each).
std::vector<SlewScan> slew_scans(const Scene& scene, const CabinRig& rig, const LidarPattern& pattern, double slew_from,
                                 double slew_to, int steps, const PoseNoise& noise, std::uint64_t seed);

/// A stone held in the grapple: the jaws clamp it along grapple y, the grapple frame's origin is
/// the stone's centroid height between the jaw centres, z up the rotator axis.
struct HeldStone {
  model::Stone stone;
  model::Transform grapple_T_stone{model::Transform::Identity()};
  std::vector<model::OrientedBox> grapple_boxes;  ///< jaws and body, grapple frame
  std::vector<ConvexPolytope> grapple_geometry() const;
};
HeldStone hold_stone(model::Stone stone);

/// How the grapple shows the stone to the LiDARs: revolutions of the rotator at several tilts
/// (roll about the grapple x axis), with the height dithered between scans to fill the rings.
struct SpinPlan {
  model::Vector3 position_base{4.5, 0.0, 2.3};  ///< grapple origin, machine base frame
  int steps_per_revolution{48};
  std::vector<double> tilts_rad{35.0 * M_PI / 180.0, -35.0 * M_PI / 180.0, 0.0};
  double dither_m{0.16};
};
std::vector<GrappleScan> spin_scans(const HeldStone& held, const CabinRig& rig, const LidarPattern& pattern,
                                    const SpinPlan& plan, std::uint64_t seed);

/// A closed box mesh (12 triangles, outward).
model::TriangleMesh box_mesh(const model::OrientedBox& box);

}  // namespace drystone::perception::testing

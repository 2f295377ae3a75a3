#pragma once
/// @file visibility.hpp
/// Free-space evidence for a stone at a believed pose: what the LiDAR rays of a scan say about
/// whether the stone is there. A fit that finds too few points at a wall stone's estimate cannot
/// tell a stone covered by the stones laid on it from one that rolled away; the rays can. A ray
/// that ends on the believed surface confirms the stone, one that ends well beyond it went
/// through where the stone should be (so it is not there), and one that ends before reaching it
/// (an occluder in front, or a miss) says nothing.
///
/// Frames: the returns, the ray origins and the pose are all in one frame (the site frame in the
/// controller). Units: metres. Thread-safe (pure: each call builds its own ray caster).

#include "drystone/model/geometry.hpp"
#include "drystone/model/point_cloud.hpp"
#include "drystone/model/stone.hpp"

#include <cstddef>
#include <span>

namespace drystone::perception {

/// The returns of a cloud from `first_point` up to the next RayOrigin's first_point (or the end)
/// were cast from `origin` (one VLP-16 packet: one sensor pose). Sorted by first_point. A
/// non-finite origin marks returns whose origin is unknown: they are ignored.
struct RayOrigin {
  std::size_t first_point{0};
  model::Vector3 origin{model::Vector3::Zero()};
};

struct ViewEvidenceParams {
  /// A return within this distance (along its ray) of where the ray meets the believed surface
  /// confirms it; one farther beyond went through. Covers the estimate's error (~2 cm) and the
  /// range noise.
  double surface_margin_m{0.05};
  /// Fewer rays that reached the believed stone (confirming + through) than this: no verdict.
  std::size_t min_rays{30};
  /// Share of the rays that reached the believed stone and went through it, at or above which
  /// the stone is taken not to be there.
  double contradicted_share{0.6};
};

enum class ViewVerdict {
  kUnseen,        ///< too few rays reached the believed stone (occluded, or out of the scan)
  kSeen,          ///< the rays that reached it mostly end on its surface
  kContradicted,  ///< most of the rays that reached it went through it: it is not there
};
const char* to_string(ViewVerdict verdict);

struct ViewEvidence {
  std::size_t rays_near{0};        ///< rays whose segment passes within the stone's bounding sphere
  std::size_t rays_on_surface{0};  ///< ... that end on the believed surface (within the margin)
  std::size_t rays_through{0};     ///< ... that end more than the margin beyond it
  std::size_t rays_short{0};       ///< ... that end before reaching it, or miss it
  ViewVerdict verdict{ViewVerdict::kUnseen};
  /// rays_through / (rays_through + rays_on_surface), 0 when none reached the stone.
  double through_share() const;
};

/// Classifies every return whose ray (origin -> return) passes near the stone placed at
/// `frame_T_stone` (canonical frame -> cloud frame). Returns before origins.front().first_point
/// have no origin and are ignored; an origin past the cloud's end is a programmer error.
ViewEvidence view_evidence(const model::Stone& stone, const model::Transform& frame_T_stone,
                           const model::PointCloud& returns, std::span<const RayOrigin> origins,
                           const ViewEvidenceParams& params = {});

}  // namespace drystone::perception

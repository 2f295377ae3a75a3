// In-grapple reconstruction: accumulate, filter, normals, Poisson, clean, trim.
#include "drystone/perception/reconstruction.hpp"

#include "drystone/model/pcl_bridge.hpp"
#include "drystone/perception/mesh_repair.hpp"

#include <algorithm>

#include <pcl/PolygonMesh.h>
#include <pcl/conversions.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/surface/poisson.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace drystone::perception {

const char* to_string(ReconstructionStatus status) {
  switch (status) {
    case ReconstructionStatus::kOk:
      return "ok";
    case ReconstructionStatus::kEmptyInput:
      return "empty_input";
    case ReconstructionStatus::kTooFewPoints:
      return "too_few_points";
    case ReconstructionStatus::kPoissonFailed:
      return "poisson_failed";
    case ReconstructionStatus::kNotClosed:
      return "not_closed";
  }
  return "unknown";
}

namespace {

using Xyz = pcl::PointCloud<pcl::PointXYZ>;

model::TriangleMesh to_mesh(const pcl::PolygonMesh& polygons) {
  Xyz vertices;
  pcl::fromPCLPointCloud2(polygons.cloud, vertices);
  model::TriangleMesh mesh;
  mesh.vertices.reserve(vertices.size());
  for (const auto& v : vertices) mesh.vertices.emplace_back(v.x, v.y, v.z);
  for (const auto& poly : polygons.polygons) {
    // Fan-triangulate (Poisson with output_polygons = false gives triangles already).
    for (std::size_t k = 1; k + 1 < poly.vertices.size(); ++k)
      mesh.faces.push_back({static_cast<std::int32_t>(poly.vertices[0]),
                            static_cast<std::int32_t>(poly.vertices[k]),
                            static_cast<std::int32_t>(poly.vertices[k + 1])});
  }
  return mesh;
}

struct Surface {
  model::TriangleMesh mesh;
  model::MeshReport report;
  bool poisson_closed{false};  ///< the cleaned Poisson output (before trimming) had no boundary
  double trimmed_fraction{0.0};
  std::size_t inside_grapple{0};  ///< vertices found inside the grapple geometry
  double deepest_inside_grapple_m{0.0};
  std::size_t holes_filled{0};
  std::size_t largest_hole_edges{0};
};

// Whether v lies inside any of the solids grown by grown_by_m; if so, and `move`, v is moved
// towards the centroid c until it leaves the grown solid it is in (a few passes: the jaws and the
// housing overlap). Towards c, not onto the nearest face: a vertex deep in a 12 cm jaw is nearer
// its back face than the inner face the stone pressed against. `depth` is how far inside (to the
// nearest face of the grown solid).
bool move_out_of_grapple(model::Vector3& v, std::span<const ConvexPolytope> solids,
                         const model::Vector3& c, bool move, double grown_by_m, double& depth) {
  bool inside = false;
  for (int pass = 0; pass < 4; ++pass) {
    bool moved = false;
    for (const auto& solid : solids) {
      if (solid.planes.empty() || !solid.contains(v, grown_by_m)) continue;
      // Inside the grown solid, every plane value n.v + d - grown_by_m <= 0; the largest is
      // the nearest face.
      double nearest = -1e300;
      for (const auto& plane : solid.planes)
        nearest = std::max(nearest, plane.head<3>().dot(v) + plane[3] - grown_by_m);
      if (!inside) depth = -nearest;
      inside = true;
      if (!move) return true;
      const model::Vector3 towards = c - v;
      const double length = towards.norm();
      if (length <= 1e-9) return true;
      const model::Vector3 u = towards / length;
      // The ray leaves the solid through the first plane it crosses outwards.
      double exit = length;
      for (const auto& plane : solid.planes) {
        const double rate = plane.head<3>().dot(u);
        if (rate <= 1e-12) continue;
        exit = std::min(exit, -(plane.head<3>().dot(v) + plane[3] - grown_by_m) / rate);
      }
      v += u * std::min(length, exit + 1e-4);
      moved = true;
    }
    if (!moved) break;
  }
  return inside;
}

// Fills boundary loops of at most max_edges edges and cleans again (fill_small_holes leaves
// larger ones alone, so a real gap stays a gap).
model::MeshReport fill_and_clean(model::TriangleMesh& mesh, const model::MeshReport& report,
                                 std::size_t max_edges, Surface& s) {
  if (report.boundary_edges == 0 || max_edges == 0) return report;
  const HoleFillReport fill = fill_small_holes(mesh, max_edges);
  s.holes_filled += fill.filled;
  s.largest_hole_edges = std::max(s.largest_hole_edges, fill.largest_loop_edges);
  if (fill.filled == 0) return report;
  return model::clean_stone_mesh(mesh);
}

// One Poisson surface at `depth`: weld the marching-cubes slivers, clean, fill small holes, trim
// to the support of the points, clean and fill again.
Surface surface_at_depth(const pcl::PointCloud<pcl::PointNormal>::Ptr& oriented,
                         const pcl::KdTreeFLANN<pcl::PointXYZ>& tree, const Eigen::Vector3d& c,
                         const model::Aabb& bounds, int depth, const ReconstructionParams& p,
                         std::span<const ConvexPolytope> grapple_geometry) {
  Surface s;
  pcl::Poisson<pcl::PointNormal> poisson;
  poisson.setDepth(depth);
  poisson.setPointWeight(p.poisson_point_weight);
  poisson.setSamplesPerNode(p.poisson_samples_per_node);
  poisson.setManifold(true);
  poisson.setOutputPolygons(false);
  poisson.setInputCloud(oriented);
  pcl::PolygonMesh polygons;
  poisson.reconstruct(polygons);
  s.mesh = to_mesh(polygons);
  if (s.mesh.empty()) return s;
  // Marching cubes leaves slivers whose vertices nearly coincide; dropping them as degenerate
  // would open holes, merging their vertices first collapses them cleanly.
  const double cell = bounds.size().maxCoeff() / double(1 << depth);
  model::weld_vertices(s.mesh, 0.05 * cell);
  auto report = model::clean_stone_mesh(s.mesh);
  report = fill_and_clean(s.mesh, report, p.max_hole_edges, s);
  s.poisson_closed = report.closed();

  // Trim to the support: Poisson extrapolates where nothing was measured (behind the jaws, the
  // unseen underside). Vertices farther than trim_distance_m from every point are moved towards
  // the centroid by the excess: moving instead of deleting keeps the surface closed, and moving
  // radially (not onto the nearest point) keeps neighbouring vertices apart, so no face collapses.
  pcl::Indices k(1);
  std::vector<float> d2(1);
  std::size_t trimmed = 0;
  for (auto& v : s.mesh.vertices) {
    // Inside the jaws (or the housing): the stone cannot be there, and it touched the solid
    // where it was held. The self filter dropped every return within self_filter_margin_m of the
    // jaws, so the nearest returns lie at the rim of the pad patch and the radial trim would press
    // a dent in under each pad; the solid's face, reached towards the centroid, is the better
    // estimate (a flat face held against a jaw comes out flat on it).
    double depth = 0.0;
    const bool inside =
        move_out_of_grapple(v, grapple_geometry, c, p.project_onto_grapple,
                            p.project_onto_grapple ? p.project_onto_grapple_inset_m : 0.0, depth);
    if (inside) {
      ++s.inside_grapple;
      s.deepest_inside_grapple_m = std::max(s.deepest_inside_grapple_m, depth);
      if (p.project_onto_grapple) continue;
    }
    const pcl::PointXYZ q(float(v.x()), float(v.y()), float(v.z()));
    if (tree.nearestKSearch(q, 1, k, d2) < 1) continue;
    const double d = std::sqrt(double(d2[0]));
    if (d <= p.trim_distance_m) continue;
    // Within the self filter's margin of the jaws no return can support the surface (the filter
    // dropped them all): there the surface is left as Poisson has it, outside the jaws.
    if (p.project_onto_grapple &&
        std::any_of(grapple_geometry.begin(), grapple_geometry.end(),
                    [&](const ConvexPolytope& g) { return g.contains(v, p.self_filter_margin_m); }))
      continue;
    // Near the jaws (not in them) the surface was hidden, not absent: there the trim lets it lie
    // trim_keep_near_grapple_m farther out (pulled in under the pads, every reconstruction came
    // out smaller than its stone; spared entirely, Poisson's bulge made one +5.7 %).
    const bool near_jaws =
        p.trim_keep_near_grapple_m > 0.0 &&
        std::any_of(
            grapple_geometry.begin(), grapple_geometry.end(),
            [&](const ConvexPolytope& g) { return g.contains(v, p.trim_keep_near_grapple_m); }) &&
        std::none_of(grapple_geometry.begin(), grapple_geometry.end(),
                     [&](const ConvexPolytope& g) { return g.contains(v, 0.0); });
    const double allowed = p.trim_distance_m + (near_jaws ? p.trim_keep_near_grapple_m : 0.0);
    if (d <= allowed) continue;
    const Eigen::Vector3d radial = v - c;
    const double length = radial.norm();
    if (length <= 0.0) continue;
    v = c + radial * (std::max(0.2 * length, length - (d - allowed)) / length);
    ++trimmed;
  }
  s.trimmed_fraction =
      s.mesh.vertices.empty() ? 0.0 : double(trimmed) / double(s.mesh.vertices.size());
  model::weld_vertices(s.mesh, 1e-4);
  report = model::clean_stone_mesh(s.mesh);
  s.report = fill_and_clean(s.mesh, report, p.max_hole_edges, s);
  return s;
}

}  // namespace

ReconstructionResult reconstruct_from_cloud(const model::PointCloud& cloud_grapple,
                                            std::span<const ConvexPolytope> grapple_geometry,
                                            const std::string& stone_id,
                                            const ReconstructionParams& p) {
  ReconstructionResult r;
  r.input_points = cloud_grapple.size();
  model::PointCloud cloud = cloud_grapple;
  r.dropped_non_finite = drop_non_finite(cloud);
  {
    auto& pts = cloud.points();
    const auto before = pts.size();
    const double r2 = p.roi_radius_m * p.roi_radius_m;
    pts.erase(std::remove_if(pts.begin(), pts.end(),
                             [&](const model::CloudPoint& q) {
                               return (q.as_vector() - p.roi_center_grapple_m).squaredNorm() > r2;
                             }),
              pts.end());
    r.dropped_outside_roi = before - pts.size();
  }
  r.dropped_self = remove_points_inside(cloud, grapple_geometry, p.self_filter_margin_m);
  if (cloud.empty()) {
    r.status = ReconstructionStatus::kEmptyInput;
    r.message = "reconstruction: no stone points near the grapple (" +
                std::to_string(r.input_points) + " in, " + std::to_string(r.dropped_non_finite) +
                " NaN/Inf, " + std::to_string(r.dropped_outside_roi) + " outside the " +
                std::to_string(p.roi_radius_m) + " m region, " + std::to_string(r.dropped_self) +
                " on the grapple); is a stone held and in view of the LiDARs?";
    return r;
  }

  // Even density first: Poisson weights samples, and overlapping passes would dominate otherwise.
  auto raw = model::to_pcl(cloud);
  auto down = pcl::make_shared<Xyz>();
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  grid.setLeafSize(float(p.voxel_size_m), float(p.voxel_size_m), float(p.voxel_size_m));
  grid.filter(*down);
  auto clean = pcl::make_shared<Xyz>();
  if (down->size() > std::size_t(p.outlier_neighbours) + 1) {
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
    sor.setInputCloud(down);
    sor.setMeanK(p.outlier_neighbours);
    sor.setStddevMulThresh(p.outlier_stddev);
    sor.filter(*clean);
  } else {
    *clean = *down;
  }
  r.points_grapple = model::from_pcl(*clean);
  if (clean->size() < p.min_points) {
    r.status = ReconstructionStatus::kTooFewPoints;
    r.message = "reconstruction: only " + std::to_string(clean->size()) +
                " stone points after filtering (need " + std::to_string(p.min_points) +
                "); scan the stone longer or closer to the LiDARs";
    return r;
  }

  // Normals, oriented away from the centroid (stones are compact, nearly star-shaped about it).
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(clean);
  ne.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  ne.setKSearch(p.normal_neighbours);
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  const Eigen::Vector3f centroid = r.points_grapple.centroid().cast<float>();
  auto oriented = pcl::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  oriented->reserve(clean->size());
  for (std::size_t i = 0; i < clean->size(); ++i) {
    Eigen::Vector3f n = normals[i].getNormalVector3fMap();
    if (!n.allFinite() || n.squaredNorm() < 0.5f) continue;
    const Eigen::Vector3f q = (*clean)[i].getVector3fMap();
    if (n.dot(q - centroid) < 0.f) n = -n;
    pcl::PointNormal pn;
    pn.getVector3fMap() = q;
    pn.getNormalVector3fMap() = n;
    oriented->push_back(pn);
  }

  // Poisson at the configured depth; if the surface is still not closed after cleaning, trimming
  // and small-hole filling, the retry depths in turn. The first closed solid wins; otherwise the
  // last attempt is returned as kNotClosed (never as a stone).
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(clean);
  std::vector<int> depths{p.poisson_depth};
  depths.insert(depths.end(), p.poisson_retry_depths.begin(), p.poisson_retry_depths.end());
  std::string attempts;
  bool any_surface = false;
  for (const int depth : depths) {
    auto attempt = surface_at_depth(oriented, tree, centroid.cast<double>(),
                                    r.points_grapple.bounds(), depth, p, grapple_geometry);
    if (!attempts.empty()) attempts += "; ";
    attempts += "depth " + std::to_string(depth) + ": ";
    if (attempt.mesh.empty()) {
      attempts += "no surface";
      continue;
    }
    any_surface = true;
    r.poisson_depth_used = depth;
    r.mesh_grapple = std::move(attempt.mesh);
    r.report = attempt.report;
    r.trimmed_vertex_fraction = attempt.trimmed_fraction;
    r.vertices_inside_grapple = attempt.inside_grapple;
    r.deepest_inside_grapple_m = attempt.deepest_inside_grapple_m;
    r.holes_filled = attempt.holes_filled;
    r.largest_hole_edges = attempt.largest_hole_edges;
    if (r.report.is_valid_solid()) {
      attempts += "closed";
      break;
    }
    attempts +=
        std::string(attempt.poisson_closed ? "open after trimming (" : "Poisson output open (") +
        std::to_string(r.report.boundary_edges) + " boundary edges, largest hole " +
        std::to_string(attempt.largest_hole_edges) + " edges, " +
        std::to_string(r.report.non_manifold_edges) + " non-manifold edges, " +
        std::to_string(r.report.components) + " components)";
  }
  if (!any_surface) {
    r.status = ReconstructionStatus::kPoissonFailed;
    r.message = "reconstruction: Poisson produced no surface from " +
                std::to_string(oriented->size()) + " points (" + attempts + ")";
    return r;
  }
  if (!r.report.is_valid_solid()) {
    r.status = ReconstructionStatus::kNotClosed;
    r.message = "reconstruction: the surface is not a closed solid after filling holes of up to " +
                std::to_string(p.max_hole_edges) + " edges (" + attempts +
                "); not added to the inventory";
    return r;
  }
  try {
    model::Stone stone = model::make_stone(stone_id, r.mesh_grapple, p.density_kg_m3);
    r.grapple_T_stone = stone.canonical_T_source.inverse();
    r.stone = std::move(stone);
  } catch (const std::invalid_argument& e) {
    r.status = ReconstructionStatus::kNotClosed;
    r.message = std::string("reconstruction: the surface is not a valid stone: ") + e.what();
    return r;
  }
  r.status = ReconstructionStatus::kOk;
  r.message = "reconstruction: closed mesh, " + std::to_string(r.mesh_grapple.faces.size()) +
              " faces, " + std::to_string(r.stone->mass_properties.volume) + " m3, " +
              std::to_string(r.stone->mass()) + " kg from " + std::to_string(clean->size()) +
              " points (" + std::to_string(int(100.0 * r.trimmed_vertex_fraction)) +
              "% of vertices trimmed to the support, " + std::to_string(r.vertices_inside_grapple) +
              (p.project_onto_grapple ? " put onto the grapple's faces" : " inside the grapple") +
              ", Poisson depth " + std::to_string(r.poisson_depth_used) + ", " +
              std::to_string(r.holes_filled) + " small holes filled)";
  return r;
}

ReconstructionResult reconstruct_held_stone(std::span<const GrappleScan> scans,
                                            std::span<const ConvexPolytope> grapple_geometry,
                                            const std::string& stone_id,
                                            const ReconstructionParams& p) {
  model::PointCloud accumulated;
  std::size_t total = 0;
  for (const auto& s : scans) total += s.points_site.size();
  accumulated.reserve(total);
  for (const auto& s : scans) {
    if (!s.site_T_grapple.matrix().allFinite()) continue;  // a bad pose sample: skip the scan
    accumulated.append(s.points_site.transformed(s.site_T_grapple.inverse()));
  }
  auto r = reconstruct_from_cloud(accumulated, grapple_geometry, stone_id, p);
  r.input_points = total;
  return r;
}

}  // namespace drystone::perception

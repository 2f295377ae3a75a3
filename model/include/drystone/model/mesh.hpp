#pragma once
/// @file mesh.hpp
/// Indexed triangle meshes (vertices in metres, in whatever frame the owner states) and the checks
/// a stone mesh must pass: closed, manifold, consistently oriented, no degenerate faces, one
/// component. Faces are counter-clockwise seen from outside (outward normals).

#include "drystone/model/geometry.hpp"

#include <array>
#include <cstdint>
#include <vector>

namespace drystone::model {

using Face = std::array<std::int32_t, 3>;

struct TriangleMesh {
  std::vector<Vector3> vertices;
  std::vector<Face> faces;

  bool empty() const { return faces.empty(); }
  Vector3 face_normal(std::size_t face) const;  ///< unit normal (zero for a degenerate face)
  double face_area(std::size_t face) const;
  Vector3 face_centroid(std::size_t face) const;
  double surface_area() const;
  Aabb bounds() const { return bounding_box(vertices); }

  /// Applies a rigid transform to every vertex in place.
  void transform(const Transform& transform);
  TriangleMesh transformed(const Transform& transform) const;
  /// Uniform scale about the origin.
  void scale(double factor);
  /// Appends another mesh (its indices shifted).
  void append(const TriangleMesh& other);
};

/// Closed box centred at the origin with the given half extents (m), outward faces, 12 triangles.
TriangleMesh box_mesh(const Vector3& half_extents);

/// Topology and quality of a mesh, as reported by `drystone stones info` and required of stones.
struct MeshReport {
  std::size_t vertex_count{0};
  std::size_t face_count{0};
  std::size_t degenerate_faces{0};  ///< zero area (below 1e-12 m^2) or repeated vertex index
  std::size_t boundary_edges{0};    ///< edges used by exactly one face
  std::size_t non_manifold_edges{0};  ///< edges used by more than two faces
  std::size_t inconsistent_edges{0};  ///< shared edges traversed in the same direction by both faces
  std::size_t components{0};          ///< face-connected components
  bool closed() const { return boundary_edges == 0 && non_manifold_edges == 0 && face_count > 0; }
  bool manifold() const { return non_manifold_edges == 0; }
  bool consistently_oriented() const { return inconsistent_edges == 0; }
  /// Closed, manifold, oriented, no degenerate faces and a single component.
  bool is_valid_solid() const {
    return closed() && consistently_oriented() && degenerate_faces == 0 && components == 1;
  }
};

MeshReport analyze_mesh(const TriangleMesh& mesh);

/// Merges vertices closer than `tolerance` (m) and reindexes faces. Needed for meshes stored as
/// triangle soup (e.g. STL-like PLY exports) before topology checks make sense.
void weld_vertices(TriangleMesh& mesh, double tolerance = 1e-9);

/// Removes faces with a repeated index or an area below `min_area` (m^2). Returns how many.
std::size_t remove_degenerate_faces(TriangleMesh& mesh, double min_area = 1e-12);

/// Removes vertices no face uses, compacting indices.
void remove_unreferenced_vertices(TriangleMesh& mesh);

/// Splits into face-connected components (sharing a vertex counts as connected).
std::vector<TriangleMesh> split_components(const TriangleMesh& mesh);

/// Keeps only the component with the largest surface area (the paper's removal of "disjoint
/// remnants"). Returns how many components were dropped.
std::size_t keep_largest_component(TriangleMesh& mesh);

/// Signed volume enclosed by a closed mesh (positive for outward-facing triangles), m^3.
double signed_volume(const TriangleMesh& mesh);

/// Flips every face (reverses orientation).
void flip_faces(TriangleMesh& mesh);

/// Cleans a mesh the way stones are cleaned after reconstruction: weld, drop degenerate faces,
/// keep the largest component, drop unused vertices, and flip to outward orientation if the
/// enclosed volume is negative.
MeshReport clean_stone_mesh(TriangleMesh& mesh);

}  // namespace drystone::model

#pragma once
/// @file mesh_repair.hpp
/// Small-hole filling for reconstructed surfaces. PCL's Poisson (marching cubes) output, once its
/// slivers are welded and it is trimmed to the support of the points, occasionally keeps a few
/// tiny holes (a handful of boundary edges where a sliver collapsed). fill_small_holes() closes
/// every boundary loop of at most `max_loop_edges` edges and leaves larger ones open, so a
/// surface with a real gap (an unseen side) is never silently closed: the caller still sees its
/// boundary edges and reports it as not closed.
///
/// Filling: a loop of 3 edges gets one triangle; a longer loop gets a new vertex at the mean of
/// its vertices and a fan of triangles from it (new edges all end at the new vertex, so no edge
/// of the mesh is ever used a third time). The new faces are oriented consistently with the faces
/// around the loop (each boundary edge is used in the opposite direction by its new face).
/// A loop through a vertex where several boundary loops meet is split into simple loops first.
///
/// Units: the mesh's (m). Pure function of its input; thread-safe. Never throws; a mesh with
/// non-manifold edges is processed along its manifold boundary loops only.

#include "drystone/model/mesh.hpp"

#include <cstddef>

namespace drystone::perception {

struct HoleFillReport {
  std::size_t loops{0};       ///< boundary loops found
  std::size_t filled{0};      ///< loops closed
  std::size_t left_open{0};   ///< loops longer than max_loop_edges (left as they are)
  std::size_t unresolved{0};  ///< open boundary chains that do not form a loop (left as they are)
  std::size_t largest_loop_edges{0};  ///< the longest loop found (filled or not)
  std::size_t faces_added{0};
  std::size_t vertices_added{0};
};

/// Closes, in place, every boundary loop of the mesh with at most `max_loop_edges` edges
/// (0 fills nothing). Faces are indices into mesh.vertices, as in model::TriangleMesh.
HoleFillReport fill_small_holes(model::TriangleMesh& mesh, std::size_t max_loop_edges);

}  // namespace drystone::perception

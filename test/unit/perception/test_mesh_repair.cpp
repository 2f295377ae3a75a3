// fill_small_holes: small boundary loops are closed consistently, large ones stay open.
#include "drystone/model/mesh.hpp"
#include "drystone/perception/mesh_repair.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace drystone::perception {
namespace {

// Removes the faces whose centroid has the largest x (a box's +x side: 2 triangles).
model::TriangleMesh without_side(model::TriangleMesh mesh, int triangles) {
  for (int k = 0; k < triangles; ++k) {
    std::size_t best = 0;
    for (std::size_t f = 1; f < mesh.faces.size(); ++f)
      if (mesh.face_centroid(f).x() > mesh.face_centroid(best).x()) best = f;
    mesh.faces.erase(mesh.faces.begin() + static_cast<std::ptrdiff_t>(best));
  }
  return mesh;
}

// A UV sphere (radius 1, `rings` x `segments`), outward, without the faces above `cut_z`.
model::TriangleMesh sphere(int rings, int segments, double cut_z = 2.0) {
  model::TriangleMesh m;
  m.vertices.emplace_back(0, 0, 1);
  for (int i = 1; i < rings; ++i) {
    const double theta = M_PI * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2.0 * M_PI * j / segments;
      m.vertices.emplace_back(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                              std::cos(theta));
    }
  }
  m.vertices.emplace_back(0, 0, -1);
  const auto south = static_cast<std::int32_t>(m.vertices.size() - 1);
  auto at = [&](int ring, int seg) {
    return static_cast<std::int32_t>(1 + (ring - 1) * segments + (seg % segments));
  };
  for (int j = 0; j < segments; ++j) m.faces.push_back({0, at(1, j), at(1, j + 1)});
  for (int i = 1; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      m.faces.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.faces.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  for (int j = 0; j < segments; ++j)
    m.faces.push_back({at(rings - 1, j), south, at(rings - 1, j + 1)});
  std::vector<model::Face> kept;
  for (std::size_t f = 0; f < m.faces.size(); ++f)
    if (m.face_centroid(f).z() < cut_z) kept.push_back(m.faces[f]);
  m.faces = kept;
  return m;
}

TEST(MeshRepair, ClosedMeshIsLeftAlone) {
  auto box = model::box_mesh({0.5, 0.3, 0.2});
  const auto before = box.faces.size();
  const auto r = fill_small_holes(box, 16);
  EXPECT_EQ(r.loops, 0u);
  EXPECT_EQ(r.faces_added, 0u);
  EXPECT_EQ(box.faces.size(), before);
}

TEST(MeshRepair, BoxWithASideRemovedIsClosedWithTheRightVolume) {
  const auto full = model::box_mesh({0.5, 0.3, 0.2});
  auto open = without_side(full, 2);
  ASSERT_EQ(model::analyze_mesh(open).boundary_edges, 4u);
  const auto r = fill_small_holes(open, 16);
  EXPECT_EQ(r.loops, 1u);
  EXPECT_EQ(r.filled, 1u);
  EXPECT_EQ(r.largest_loop_edges, 4u);
  EXPECT_EQ(r.vertices_added, 1u);
  const auto report = model::analyze_mesh(open);
  EXPECT_TRUE(report.is_valid_solid());
  // The fan lies in the removed (planar) side, so the volume is the box's and positive (outward).
  EXPECT_NEAR(model::signed_volume(open), 1.0 * 0.6 * 0.4, 1e-9);
}

TEST(MeshRepair, SingleTriangleHoleGetsOneTriangle) {
  auto open = without_side(model::box_mesh({0.5, 0.3, 0.2}), 1);
  const auto r = fill_small_holes(open, 16);
  EXPECT_EQ(r.filled, 1u);
  EXPECT_EQ(r.faces_added, 1u);
  EXPECT_EQ(r.vertices_added, 0u);
  EXPECT_TRUE(model::analyze_mesh(open).is_valid_solid());
  EXPECT_NEAR(model::signed_volume(open), 0.24, 1e-9);
}

TEST(MeshRepair, TwoSeparateSmallHolesAreBothFilled) {
  auto s = sphere(12, 16);
  // Drop two faces far apart (one near each pole).
  s.faces.erase(s.faces.begin() + 20);
  s.faces.erase(s.faces.end() - 3);
  ASSERT_FALSE(model::analyze_mesh(s).closed());
  const auto r = fill_small_holes(s, 8);
  EXPECT_EQ(r.filled, 2u);
  EXPECT_TRUE(model::analyze_mesh(s).is_valid_solid());
  EXPECT_GT(model::signed_volume(s), 0.0);
}

TEST(MeshRepair, LargeHoleStaysOpen) {
  // The cap above z = 0.6 removed: a 32-edge loop, far above the limit.
  auto s = sphere(16, 32, 0.6);
  const auto before = model::analyze_mesh(s);
  ASSERT_EQ(before.boundary_edges, 32u);
  const auto faces = s.faces.size();
  const auto r = fill_small_holes(s, 16);
  EXPECT_EQ(r.loops, 1u);
  EXPECT_EQ(r.filled, 0u);
  EXPECT_EQ(r.left_open, 1u);
  EXPECT_EQ(r.largest_loop_edges, 32u);
  EXPECT_EQ(s.faces.size(), faces);
  EXPECT_FALSE(model::analyze_mesh(s).closed());
  // With a limit of 0 nothing is filled either.
  auto box = without_side(model::box_mesh({0.5, 0.3, 0.2}), 2);
  EXPECT_EQ(fill_small_holes(box, 0).filled, 0u);
  EXPECT_FALSE(model::analyze_mesh(box).closed());
}

TEST(MeshRepair, LoopsTouchingAtAVertexAreSplitAndFilled) {
  // Two triangles of a box corner removed that share only one vertex: the boundary passes twice
  // through that vertex; both simple loops get filled without a non-manifold edge.
  auto s = sphere(12, 16);
  // Faces 40 and 57 of ring 2/3 share vertex at(3, ...) only: find two faces sharing exactly one
  // vertex instead of hard-coding indices.
  std::size_t a = 40, b = 0;
  for (std::size_t f = 0; f < s.faces.size() && b == 0; ++f) {
    if (f == a) continue;
    int shared = 0;
    for (auto u : s.faces[a])
      for (auto v : s.faces[f]) shared += u == v;
    if (shared == 1) b = f;
  }
  ASSERT_NE(b, 0u);
  const auto fa = s.faces[a], fb = s.faces[b];
  std::erase_if(s.faces, [&](const model::Face& f) { return f == fa || f == fb; });
  const auto r = fill_small_holes(s, 8);
  EXPECT_EQ(r.filled, 2u);
  const auto report = model::analyze_mesh(s);
  EXPECT_TRUE(report.closed());
  EXPECT_EQ(report.non_manifold_edges, 0u);
  EXPECT_TRUE(report.consistently_oriented());
}

TEST(MeshRepair, BadIndicesAreIgnoredNotACrash) {
  model::TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.faces = {{0, 1, 2}, {0, 1, 7}, {-1, 0, 1}, {1, 1, 2}};
  const auto r = fill_small_holes(m, 8);
  // The one valid triangle is a 3-edge loop: it gets its back face.
  EXPECT_EQ(r.filled, 1u);
  model::TriangleMesh empty;
  EXPECT_EQ(fill_small_holes(empty, 8).loops, 0u);
}

}  // namespace
}  // namespace drystone::perception

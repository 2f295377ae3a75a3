#include "drystone/model/mesh.hpp"

#include "test_helpers.hpp"

namespace drystone::model {
namespace {

using testing::box_mesh;

TEST(MeshChecks, BoxIsAValidSolid) {
  const auto report = analyze_mesh(box_mesh(1, 2, 3));
  EXPECT_TRUE(report.is_valid_solid());
  EXPECT_EQ(report.components, 1u);
}

TEST(MeshChecks, OpenMeshHasBoundaryEdges) {
  auto mesh = box_mesh(1, 1, 1);
  mesh.faces.pop_back();
  const auto report = analyze_mesh(mesh);
  EXPECT_FALSE(report.closed());
  EXPECT_EQ(report.boundary_edges, 3u);
}

TEST(MeshChecks, FlippedFaceIsInconsistent) {
  auto mesh = box_mesh(1, 1, 1);
  std::swap(mesh.faces[3][1], mesh.faces[3][2]);
  const auto report = analyze_mesh(mesh);
  EXPECT_TRUE(report.closed());
  EXPECT_FALSE(report.consistently_oriented());
}

TEST(MeshChecks, NonManifoldEdgeDetected) {
  auto mesh = box_mesh(1, 1, 1);
  mesh.vertices.push_back({0.5, -1.0, 0.5});
  mesh.faces.push_back({0, 1, static_cast<std::int32_t>(mesh.vertices.size() - 1)});
  EXPECT_FALSE(analyze_mesh(mesh).manifold());
}

TEST(MeshChecks, DegenerateFacesCountedAndRemoved) {
  auto mesh = box_mesh(1, 1, 1);
  mesh.faces.push_back({0, 0, 1});
  mesh.vertices.push_back({0.5, 0, 0});
  mesh.faces.push_back({0, 1, static_cast<std::int32_t>(mesh.vertices.size() - 1)});  // collinear
  EXPECT_EQ(analyze_mesh(mesh).degenerate_faces, 2u);
  EXPECT_EQ(remove_degenerate_faces(mesh), 2u);
  EXPECT_EQ(analyze_mesh(mesh).degenerate_faces, 0u);
}

TEST(MeshChecks, KeepsLargestComponent) {
  auto mesh = box_mesh(1, 1, 1);
  mesh.append(box_mesh(0.1, 0.1, 0.1, Vector3(5, 5, 5)));
  mesh.append(box_mesh(0.2, 0.2, 0.2, Vector3(-5, 5, 5)));
  EXPECT_EQ(analyze_mesh(mesh).components, 3u);
  EXPECT_EQ(keep_largest_component(mesh), 2u);
  EXPECT_EQ(mesh.vertices.size(), 8u);
  EXPECT_NEAR(signed_volume(mesh), 1.0, 1e-12);
}

TEST(MeshChecks, WeldJoinsTriangleSoup) {
  const auto box = box_mesh(1, 1, 1);
  TriangleMesh soup;
  for (const auto& f : box.faces) {
    const auto base = static_cast<std::int32_t>(soup.vertices.size());
    for (auto v : f) soup.vertices.push_back(box.vertices[v]);
    soup.faces.push_back({base, base + 1, base + 2});
  }
  EXPECT_FALSE(analyze_mesh(soup).closed());
  weld_vertices(soup, 1e-9);
  EXPECT_EQ(soup.vertices.size(), 8u);
  EXPECT_TRUE(analyze_mesh(soup).is_valid_solid());
}

TEST(MeshChecks, CleanFlipsInsideOutMesh) {
  auto mesh = box_mesh(2, 1, 1);
  flip_faces(mesh);
  EXPECT_LT(signed_volume(mesh), 0.0);
  EXPECT_TRUE(clean_stone_mesh(mesh).is_valid_solid());
  EXPECT_NEAR(signed_volume(mesh), 2.0, 1e-12);
}

}  // namespace
}  // namespace drystone::model

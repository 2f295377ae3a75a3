#include "drystone/model/stone.hpp"

#include "test_helpers.hpp"

namespace drystone::model {
namespace {

using testing::box_mesh;
using testing::sphere_mesh;
using testing::tetrahedron_mesh;

void expect_relative(double actual, double expected, double relative, const char* what) {
  EXPECT_NEAR(actual, expected, std::abs(expected) * relative) << what;
}

TEST(MassProperties, BoxMatchesClosedForm) {
  const double a = 1.2, b = 0.8, c = 0.5, rho = 2700;
  const auto p = compute_mass_properties(box_mesh(a, b, c, Vector3(3, -1, 2)), rho);
  const double m = rho * a * b * c;
  expect_relative(p.volume, a * b * c, 1e-12, "volume");
  expect_relative(p.mass, m, 1e-12, "mass");
  EXPECT_TRUE(p.center_of_mass.isApprox(Vector3(3 + a / 2, -1 + b / 2, 2 + c / 2), 1e-12));
  expect_relative(p.inertia(0, 0), m / 12 * (b * b + c * c), 1e-9, "Ixx");
  expect_relative(p.inertia(1, 1), m / 12 * (a * a + c * c), 1e-9, "Iyy");
  expect_relative(p.inertia(2, 2), m / 12 * (a * a + b * b), 1e-9, "Izz");
  EXPECT_NEAR(p.inertia(0, 1), 0.0, 1e-9 * m);
}

TEST(MassProperties, TetrahedronMatchesClosedForm) {
  const auto p = compute_mass_properties(tetrahedron_mesh(), 1.0);
  expect_relative(p.volume, 1.0 / 6.0, 1e-12, "volume");
  EXPECT_TRUE(p.center_of_mass.isApprox(Vector3::Constant(0.25), 1e-12));
  expect_relative(p.inertia(0, 0), 1.0 / 80.0, 1e-9, "Ixx");
  expect_relative(p.inertia(1, 1), 1.0 / 80.0, 1e-9, "Iyy");
  expect_relative(p.inertia(0, 1), 1.0 / 480.0, 1e-9, "Ixy");
  expect_relative(p.inertia(1, 2), 1.0 / 480.0, 1e-9, "Iyz");
}

TEST(MassProperties, SphereMeshWithinHalfPercent) {
  const double r = 0.6, rho = 2700;
  const auto p = compute_mass_properties(sphere_mesh(r, 64, 128), rho);
  const double volume = 4.0 / 3.0 * M_PI * r * r * r;
  expect_relative(p.volume, volume, 0.005, "volume");
  for (int k = 0; k < 3; ++k) expect_relative(p.inertia(k, k), 0.4 * rho * volume * r * r, 0.005, "inertia");
  EXPECT_LT(p.center_of_mass.norm(), 1e-9);
}

TEST(MassProperties, PcaFrameOfElongatedBox) {
  // A 4 x 1 x 0.5 box, turned and moved: its canonical frame puts the long axis on x.
  auto mesh = box_mesh(4.0, 1.0, 0.5);
  const Transform pose = make_transform(Vector3(10, 5, 1), 0.3, -0.7, 1.9);
  mesh.transform(pose);
  const Stone stone = make_stone("elongated", mesh);
  const Vector3 extents = stone.extents();
  EXPECT_NEAR(extents.x(), 4.0, 1e-9);
  EXPECT_NEAR(extents.y(), 1.0, 1e-9);
  EXPECT_NEAR(extents.z(), 0.5, 1e-9);
  EXPECT_LT(stone.mass_properties.center_of_mass.norm(), 1e-9);
  // The recorded transform maps the source mesh onto the canonical one.
  const auto mapped = mesh.transformed(stone.canonical_T_source);
  EXPECT_NEAR(mapped.bounds().size().x(), 4.0, 1e-9);
  EXPECT_NEAR(stone.canonical_T_source.linear().determinant(), 1.0, 1e-12);
}

TEST(MassProperties, MakeStoneRefusesOpenMesh) {
  auto mesh = box_mesh(1, 1, 1);
  mesh.faces.resize(10);
  EXPECT_THROW(make_stone("open", mesh), std::invalid_argument);
}

}  // namespace
}  // namespace drystone::model

#include "drystone/model/stone.hpp"

#include "drystone/model/assert.hpp"

#include <Eigen/Eigenvalues>

#include <stdexcept>

namespace drystone::model {
namespace {

// Eberly's subexpressions for the polynomial integrals over one triangle's projection.
struct Subexpressions {
  double f1, f2, f3, g0, g1, g2;
};

Subexpressions subexpressions(double w0, double w1, double w2) {
  const double temp0 = w0 + w1;
  const double f1 = temp0 + w2;
  const double temp1 = w0 * w0;
  const double temp2 = temp1 + w1 * temp0;
  const double f2 = temp2 + w2 * f1;
  const double f3 = w0 * temp1 + w1 * temp2 + w2 * f2;
  return {f1, f2, f3, f2 + w0 * (f1 + w0), f2 + w1 * (f1 + w1), f2 + w2 * (f1 + w2)};
}

}  // namespace

MassProperties compute_mass_properties(const TriangleMesh& mesh, double density) {
  // Integrals of 1, x, y, z, x^2, y^2, z^2, xy, yz, zx over the solid via the divergence theorem;
  // exact for a closed polyhedron.
  double integral[10] = {};
  for (const auto& face : mesh.faces) {
    const Vector3& p0 = mesh.vertices[face[0]];
    const Vector3& p1 = mesh.vertices[face[1]];
    const Vector3& p2 = mesh.vertices[face[2]];
    const Vector3 d = (p1 - p0).cross(p2 - p0);
    const auto sx = subexpressions(p0.x(), p1.x(), p2.x());
    const auto sy = subexpressions(p0.y(), p1.y(), p2.y());
    const auto sz = subexpressions(p0.z(), p1.z(), p2.z());
    integral[0] += d.x() * sx.f1;
    integral[1] += d.x() * sx.f2;
    integral[2] += d.y() * sy.f2;
    integral[3] += d.z() * sz.f2;
    integral[4] += d.x() * sx.f3;
    integral[5] += d.y() * sy.f3;
    integral[6] += d.z() * sz.f3;
    integral[7] += d.x() * (p0.y() * sx.g0 + p1.y() * sx.g1 + p2.y() * sx.g2);
    integral[8] += d.y() * (p0.z() * sy.g0 + p1.z() * sy.g1 + p2.z() * sy.g2);
    integral[9] += d.z() * (p0.x() * sz.g0 + p1.x() * sz.g1 + p2.x() * sz.g2);
  }
  constexpr double kMultiplier[10] = {1.0 / 6,  1.0 / 24, 1.0 / 24,  1.0 / 24,  1.0 / 60,
                                      1.0 / 60, 1.0 / 60, 1.0 / 120, 1.0 / 120, 1.0 / 120};
  for (int i = 0; i < 10; ++i) integral[i] *= kMultiplier[i];

  MassProperties props;
  props.volume = integral[0];
  DRYSTONE_DEMAND(props.volume > 0.0, "mass properties need a closed, outward-oriented mesh");
  props.mass = density * props.volume;
  const Vector3 c(integral[1] / props.volume, integral[2] / props.volume, integral[3] / props.volume);
  props.center_of_mass = c;
  const double v = props.volume;
  Matrix3 inertia;
  inertia(0, 0) = integral[5] + integral[6] - v * (c.y() * c.y() + c.z() * c.z());
  inertia(1, 1) = integral[4] + integral[6] - v * (c.z() * c.z() + c.x() * c.x());
  inertia(2, 2) = integral[4] + integral[5] - v * (c.x() * c.x() + c.y() * c.y());
  inertia(0, 1) = inertia(1, 0) = -(integral[7] - v * c.x() * c.y());
  inertia(1, 2) = inertia(2, 1) = -(integral[8] - v * c.y() * c.z());
  inertia(0, 2) = inertia(2, 0) = -(integral[9] - v * c.z() * c.x());
  props.inertia = density * inertia;
  return props;
}

Matrix3 principal_axes_pca(std::span<const Vector3> points, const Vector3& center) {
  Matrix3 covariance = Matrix3::Zero();
  for (const auto& p : points) covariance += (p - center) * (p - center).transpose();
  Eigen::SelfAdjointEigenSolver<Matrix3> solver(covariance);
  Matrix3 axes;
  axes.col(0) = solver.eigenvectors().col(2);
  axes.col(1) = solver.eigenvectors().col(1);
  // PCA leaves each axis' sign free. Fix it so that the points' third moment along x and y is
  // non-negative: the same stone always gets the same canonical frame.
  for (int k = 0; k < 2; ++k) {
    double third_moment = 0.0;
    for (const auto& p : points) {
      const double s = (p - center).dot(axes.col(k));
      third_moment += s * s * s;
    }
    if (third_moment < 0.0) axes.col(k) = -axes.col(k);
  }
  axes.col(2) = axes.col(0).cross(axes.col(1));
  return axes;
}

Stone make_stone(std::string id, TriangleMesh mesh, double density) {
  if (!(density > 0.0)) throw std::invalid_argument("stone '" + id + "': density must be > 0");
  const MeshReport report = clean_stone_mesh(mesh);
  if (!report.closed() || !report.consistently_oriented() || report.degenerate_faces != 0) {
    throw std::invalid_argument(
        "stone '" + id + "': mesh is not a closed, consistently oriented solid after cleaning (" +
        std::to_string(report.boundary_edges) + " boundary edges, " +
        std::to_string(report.non_manifold_edges) + " non-manifold edges, " +
        std::to_string(report.inconsistent_edges) + " inconsistent edges)");
  }
  if (!(signed_volume(mesh) > 0.0)) {
    throw std::invalid_argument("stone '" + id + "': mesh encloses no volume");
  }
  const MassProperties source_props = compute_mass_properties(mesh, density);
  const Matrix3 axes = principal_axes_pca(mesh.vertices, source_props.center_of_mass);

  Stone stone;
  stone.id = std::move(id);
  stone.density_kg_m3 = density;
  stone.canonical_T_source.linear() = axes.transpose();
  stone.canonical_T_source.translation() = -(axes.transpose() * source_props.center_of_mass);
  mesh.transform(stone.canonical_T_source);
  stone.mesh = std::move(mesh);
  stone.mass_properties = compute_mass_properties(stone.mesh, density);
  return stone;
}

}  // namespace drystone::model

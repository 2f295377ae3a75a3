#pragma once
// Small closed solids with known properties, shared by the model tests.
#include "drystone/model/mesh.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

namespace drystone::model::testing {

/// Axis-aligned box [0,a]x[0,b]x[0,c] shifted by `origin`, outward faces.
inline TriangleMesh box_mesh(double a, double b, double c, Vector3 origin = Vector3::Zero()) {
  TriangleMesh m = model::box_mesh(Vector3(a, b, c) / 2);
  Transform shift = Transform::Identity();
  shift.translation() = origin + Vector3(a, b, c) / 2;
  m.transform(shift);
  return m;
}

inline TriangleMesh tetrahedron_mesh() {
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.faces = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}

/// UV sphere of radius r with `rings` latitude bands.
inline TriangleMesh sphere_mesh(double r, int rings, int segments) {
  TriangleMesh m;
  m.vertices.push_back({0, 0, r});
  for (int i = 1; i < rings; ++i) {
    const double theta = M_PI * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2 * M_PI * j / segments;
      m.vertices.push_back({r * std::sin(theta) * std::cos(phi),
                            r * std::sin(theta) * std::sin(phi), r * std::cos(theta)});
    }
  }
  m.vertices.push_back({0, 0, -r});
  const int south = static_cast<int>(m.vertices.size()) - 1;
  auto ring = [&](int i, int j) { return 1 + (i - 1) * segments + (j % segments); };
  for (int j = 0; j < segments; ++j) m.faces.push_back({0, ring(1, j), ring(1, j + 1)});
  for (int i = 1; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      m.faces.push_back({ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)});
      m.faces.push_back({ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)});
    }
  for (int j = 0; j < segments; ++j)
    m.faces.push_back({south, ring(rings - 1, j + 1), ring(rings - 1, j)});
  if (signed_volume(m) < 0) flip_faces(m);
  return m;
}

/// A fresh temporary directory per test.
inline std::filesystem::path temp_dir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto dir = std::filesystem::temp_directory_path() / "drystone-tests" /
             (std::string(info->test_suite_name()) + "." + info->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

inline void write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

}  // namespace drystone::model::testing

#include "drystone/model/mesh_io.hpp"

#include "test_helpers.hpp"

#include <gmock/gmock.h>

namespace drystone::model {
namespace {

using ::testing::HasSubstr;
using testing::box_mesh;
using testing::temp_dir;
using testing::write_text;

void expect_same_mesh(const TriangleMesh& a, const TriangleMesh& b, double tol) {
  ASSERT_EQ(a.vertices.size(), b.vertices.size());
  ASSERT_EQ(a.faces.size(), b.faces.size());
  for (std::size_t i = 0; i < a.vertices.size(); ++i) EXPECT_TRUE(a.vertices[i].isApprox(b.vertices[i], tol)) << i;
  EXPECT_EQ(a.faces, b.faces);
}

TEST(MeshIo, PlyBinaryRoundTripIsExact) {
  const auto dir = temp_dir();
  const auto mesh = box_mesh(1.5, 0.7, 0.3, Vector3(0.1, -2.0, 3.0));
  write_ply(dir / "box.ply", mesh, PlyFormat::kBinaryLittleEndian);
  expect_same_mesh(read_mesh(dir / "box.ply"), mesh, 0.0);
  EXPECT_FALSE(std::filesystem::exists(dir / "box.ply.partial"));
}

TEST(MeshIo, PlyAsciiRoundTrip) {
  const auto dir = temp_dir();
  const auto mesh = box_mesh(1.0, 2.0, 3.0, Vector3(1.0 / 3.0, 0.0, 0.0));
  write_ply(dir / "box.ply", mesh, PlyFormat::kAscii);
  expect_same_mesh(read_ply(dir / "box.ply"), mesh, 1e-15);
}

TEST(MeshIo, ObjRoundTrip) {
  const auto dir = temp_dir();
  const auto mesh = box_mesh(1.0, 2.0, 3.0);
  write_obj(dir / "box.obj", mesh);
  expect_same_mesh(read_mesh(dir / "box.obj"), mesh, 1e-15);
}

TEST(MeshIo, ReadsFloatPlyWithExtraPropertiesAndQuads) {
  const std::string text =
      "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
      "property uchar red\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n"
      "0 0 0 255\n1 0 0 255\n1 1 0 255\n0 1 0 255\n4 0 1 2 3\n";
  const auto mesh = parse_ply(text, "quad.ply");
  ASSERT_EQ(mesh.faces.size(), 2u);  // quad split into a fan
  EXPECT_EQ(mesh.faces[1], (Face{0, 2, 3}));
}

TEST(MeshIo, ReadsBigEndianPly) {
  std::string text = "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  auto put_float = [&](float f) {
    std::uint32_t u;
    std::memcpy(&u, &f, 4);
    for (int s = 24; s >= 0; s -= 8) text.push_back(static_cast<char>((u >> s) & 0xff));
  };
  auto put_int = [&](std::int32_t v) {
    for (int s = 24; s >= 0; s -= 8) text.push_back(static_cast<char>((static_cast<std::uint32_t>(v) >> s) & 0xff));
  };
  for (float f : {0.f, 0.f, 0.f, 2.f, 0.f, 0.f, 0.f, 3.f, 0.f}) put_float(f);
  text.push_back(3);
  put_int(0);
  put_int(1);
  put_int(2);
  const auto mesh = parse_ply(text, "be.ply");
  EXPECT_DOUBLE_EQ(mesh.vertices[1].x(), 2.0);
  EXPECT_DOUBLE_EQ(mesh.vertices[2].y(), 3.0);
}

// ---- malformed files: each is refused with a message naming the file and the problem --------

std::string valid_ascii_header(int vertices, int faces) {
  return "ply\nformat ascii 1.0\nelement vertex " + std::to_string(vertices) +
         "\nproperty double x\nproperty double y\nproperty double z\nelement face " + std::to_string(faces) +
         "\nproperty list uchar int vertex_indices\nend_header\n";
}

void expect_rejected(const std::string& bytes, const std::string& message_part) {
  try {
    parse_ply(bytes, "bad.ply");
    FAIL() << "accepted a malformed PLY; expected: " << message_part;
  } catch (const MeshFileError& e) {
    EXPECT_THAT(e.what(), HasSubstr("bad.ply"));
    EXPECT_THAT(e.what(), HasSubstr(message_part));
  }
}

TEST(MeshIo, RejectsTruncatedAsciiPly) {
  expect_rejected(valid_ascii_header(3, 1) + "0 0 0\n1 0 0\n", "unexpected end of file");
}

TEST(MeshIo, RejectsTruncatedBinaryPly) {
  const auto dir = temp_dir();
  write_ply(dir / "box.ply", box_mesh(1, 1, 1));
  std::ifstream in(dir / "box.ply", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  for (std::size_t cut : {bytes.size() - 1, bytes.size() - 13, bytes.size() / 2}) {
    expect_rejected(bytes.substr(0, cut), "truncated");
  }
}

TEST(MeshIo, RejectsMissingEndHeader) { expect_rejected("ply\nformat ascii 1.0\nelement vertex 1\n", "end_header"); }

TEST(MeshIo, RejectsBadIndex) {
  expect_rejected(valid_ascii_header(3, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "vertex index 7 outside [0, 3)");
  expect_rejected(valid_ascii_header(3, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "vertex index -1");
}

TEST(MeshIo, RejectsNanCoordinates) {
  expect_rejected(valid_ascii_header(3, 1) + "0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", "");
  try {
    parse_ply(valid_ascii_header(3, 1) + "0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", "bad.ply");
  } catch (const MeshFileError& e) {
    // from_chars accepts "nan"; the finite check must name the vertex.
    EXPECT_THAT(e.what(), HasSubstr("vertex 1 has a NaN"));
  }
}

TEST(MeshIo, RejectsWrongCounts) {
  // Declares 2 vertices but has 3 lines before the faces: the third vertex line is read as a face.
  expect_rejected(valid_ascii_header(2, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "");
  // Too many values on a line.
  expect_rejected(valid_ascii_header(3, 1) + "0 0 0 9\n1 0 0\n0 1 0\n3 0 1 2\n", "extra values");
  // A binary vertex count far larger than the data.
  expect_rejected("ply\nformat binary_little_endian 1.0\nelement vertex 99999999\nproperty float x\n"
                  "property float y\nproperty float z\nend_header\nabc",
                  "exceeds the data");
}

TEST(MeshIo, RejectsNonPlyAndUnknownFormat) {
  expect_rejected("solid stl\n", "not a PLY file");
  expect_rejected("ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format");
}

TEST(MeshIo, ObjRejectsBadFaceAndNan) {
  EXPECT_THROW(parse_obj("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "bad.obj"), MeshFileError);
  EXPECT_THROW(parse_obj("v 0 nan 0\n", "bad.obj"), MeshFileError);
  EXPECT_THROW(parse_obj("v 0 0\n", "bad.obj"), MeshFileError);
  try {
    parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "bad.obj");
    FAIL();
  } catch (const MeshFileError& e) {
    EXPECT_THAT(e.what(), HasSubstr("bad.obj: line 4"));
  }
  // Negative (relative) indices and v/vt/vn syntax are valid OBJ.
  const auto mesh = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf -3//1 -2//1 -1//1\n", "ok.obj");
  EXPECT_EQ(mesh.faces[0], (Face{0, 1, 2}));
}

TEST(MeshIo, MissingFileAndUnknownExtension) {
  EXPECT_THROW(read_mesh("/nonexistent/stone.ply"), MeshFileError);
  const auto dir = temp_dir();
  write_text(dir / "stone.stl", "solid");
  EXPECT_THROW(read_mesh(dir / "stone.stl"), MeshFileError);
}

TEST(MeshIo, FuzzedBytesNeverCrash) {
  // Deterministic mutation of a valid binary PLY: every outcome is a mesh or a MeshFileError.
  const auto dir = temp_dir();
  write_ply(dir / "box.ply", box_mesh(1, 2, 3));
  std::ifstream in(dir / "box.ply", std::ios::binary);
  const std::string original((std::istreambuf_iterator<char>(in)), {});
  std::mt19937 rng(1234);
  int rejected = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::string bytes = original;
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits; ++e) bytes[rng() % bytes.size()] = static_cast<char>(rng());
    if (trial % 3 == 0) bytes.resize(rng() % bytes.size());
    try {
      const auto mesh = parse_ply(bytes, "fuzz.ply");
      for (const auto& f : mesh.faces)
        for (auto v : f) ASSERT_TRUE(v >= 0 && static_cast<std::size_t>(v) < mesh.vertices.size());
    } catch (const MeshFileError&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 100);
}

}  // namespace
}  // namespace drystone::model

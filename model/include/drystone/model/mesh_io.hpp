#pragma once
/// @file mesh_io.hpp
/// Reading and writing triangle meshes as PLY (ASCII, binary little/big endian) and OBJ.
///
/// Readers are strict: a truncated file, a wrong element count, an index out of range, a NaN or
/// infinite coordinate, or an unsupported property type throws MeshFileError naming the file and,
/// where it applies, the line or element. They never read past the data and never crash on
/// malformed input. Polygons with more than three vertices are triangulated as fans.
///
/// Writers write to `path + ".partial"` and rename on success, so a failed write never leaves a
/// half-written mesh behind.

#include "drystone/model/errors.hpp"
#include "drystone/model/mesh.hpp"

#include <filesystem>
#include <stdexcept>
#include <string>

namespace drystone::model {

class MeshFileError : public InputError {
 public:
  MeshFileError(const std::filesystem::path& file, const std::string& what)
      : InputError(file.string() + ": " + what), file_(file) {}
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
};

enum class PlyFormat { kAscii, kBinaryLittleEndian };

TriangleMesh read_ply(const std::filesystem::path& path);
TriangleMesh read_obj(const std::filesystem::path& path);
/// Dispatches on the extension (.ply or .obj, case-insensitive); anything else throws.
TriangleMesh read_mesh(const std::filesystem::path& path);

void write_ply(const std::filesystem::path& path, const TriangleMesh& mesh,
               PlyFormat format = PlyFormat::kBinaryLittleEndian);
void write_obj(const std::filesystem::path& path, const TriangleMesh& mesh);
/// Dispatches on the extension (.ply binary, .obj).
void write_mesh(const std::filesystem::path& path, const TriangleMesh& mesh);

/// Parses PLY or OBJ text/bytes held in memory (used by the file readers and by fuzzing).
/// `name` is only used in error messages.
TriangleMesh parse_ply(std::string_view bytes, const std::filesystem::path& name);
TriangleMesh parse_obj(std::string_view text, const std::filesystem::path& name);

/// Writes `contents` to `path` atomically (temporary file, then rename); throws std::runtime_error
/// naming the path on failure. Shared by every writer of result files.
void write_file_atomically(const std::filesystem::path& path, std::string_view contents);

}  // namespace drystone::model

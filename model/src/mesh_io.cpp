// Mesh readers and writers. Written here rather than taken from PCL because the model layer must
// not depend on PCL, and because we want strict validation with precise error messages (PCL's PLY
// reader accepts truncated files and reports little); no small PLY/OBJ library is packaged in
// Debian 12.
#include "drystone/model/mesh_io.hpp"

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <vector>

namespace drystone::model {
namespace {

std::string read_whole_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MeshFileError(path, "cannot open file for reading");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw MeshFileError(path, "read error");
  return std::move(buffer).str();
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::vector<std::string_view> split_whitespace(std::string_view line) {
  std::vector<std::string_view> tokens;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
  return tokens;
}

std::optional<double> parse_double(std::string_view token) {
  double value = 0.0;
  const auto* end = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(token.data(), end, value);
  if (ec != std::errc() || ptr != end) return std::nullopt;
  return value;
}

std::optional<long long> parse_integer(std::string_view token) {
  long long value = 0;
  const auto* end = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(token.data(), end, value);
  if (ec != std::errc() || ptr != end) return std::nullopt;
  return value;
}

// ---- PLY ---------------------------------------------------------------------------------------

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::optional<PlyType> ply_type(std::string_view name) {
  if (name == "char" || name == "int8") return PlyType::kInt8;
  if (name == "uchar" || name == "uint8") return PlyType::kUint8;
  if (name == "short" || name == "int16") return PlyType::kInt16;
  if (name == "ushort" || name == "uint16") return PlyType::kUint16;
  if (name == "int" || name == "int32") return PlyType::kInt32;
  if (name == "uint" || name == "uint32") return PlyType::kUint32;
  if (name == "float" || name == "float32") return PlyType::kFloat32;
  if (name == "double" || name == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

std::size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

struct PlyProperty {
  std::string name;
  PlyType type{PlyType::kFloat32};
  bool is_list{false};
  PlyType count_type{PlyType::kUint8};
};

struct PlyElement {
  std::string name;
  std::size_t count{0};
  std::vector<PlyProperty> properties;
};

enum class PlyEncoding { kAscii, kLittle, kBig };

// Reads values sequentially from either the ASCII token stream or the binary payload, with bounds
// checks on every read so a truncated file is an error, never an overrun.
class PlyReader {
 public:
  PlyReader(std::string_view body, PlyEncoding encoding, const std::filesystem::path& name)
      : body_(body), encoding_(encoding), name_(name) {}

  double read(PlyType type, const std::string& what) {
    if (encoding_ == PlyEncoding::kAscii) return read_ascii(what);
    const std::size_t size = ply_size(type);
    if (offset_ + size > body_.size()) {
      throw MeshFileError(name_, "truncated binary data while reading " + what);
    }
    unsigned char raw[8];
    std::memcpy(raw, body_.data() + offset_, size);
    offset_ += size;
    const bool swap = (encoding_ == PlyEncoding::kBig) == (std::endian::native == std::endian::little);
    if (swap) std::reverse(raw, raw + size);
    switch (type) {
      case PlyType::kInt8: return static_cast<double>(static_cast<std::int8_t>(raw[0]));
      case PlyType::kUint8: return static_cast<double>(raw[0]);
      case PlyType::kInt16: { std::int16_t v; std::memcpy(&v, raw, 2); return v; }
      case PlyType::kUint16: { std::uint16_t v; std::memcpy(&v, raw, 2); return v; }
      case PlyType::kInt32: { std::int32_t v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kUint32: { std::uint32_t v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kFloat32: { float v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kFloat64: { double v; std::memcpy(&v, raw, 8); return v; }
    }
    return 0.0;
  }

  // ASCII PLY: one element per line. Callers mark line ends so a short line is reported.
  void begin_ascii_line(const std::string& what) {
    if (encoding_ != PlyEncoding::kAscii) return;
    while (true) {
      if (offset_ >= body_.size()) throw MeshFileError(name_, "unexpected end of file reading " + what);
      const auto end = body_.find('\n', offset_);
      const auto line = body_.substr(offset_, end == std::string_view::npos ? body_.npos : end - offset_);
      offset_ = end == std::string_view::npos ? body_.size() : end + 1;
      ++line_number_;
      tokens_ = split_whitespace(line);
      token_ = 0;
      if (!tokens_.empty()) return;  // skip blank lines
    }
  }
  void end_ascii_line(const std::string& what) {
    if (encoding_ == PlyEncoding::kAscii && token_ != tokens_.size()) {
      throw MeshFileError(name_, "line " + std::to_string(header_lines_ + line_number_) +
                                     ": extra values on the line of " + what);
    }
  }
  void set_header_lines(std::size_t n) { header_lines_ = n; }

 private:
  double read_ascii(const std::string& what) {
    if (token_ >= tokens_.size()) {
      throw MeshFileError(name_, "line " + std::to_string(header_lines_ + line_number_) +
                                     ": too few values for " + what);
    }
    const auto token = tokens_[token_++];
    auto value = parse_double(token);
    if (!value) {
      throw MeshFileError(name_, "line " + std::to_string(header_lines_ + line_number_) +
                                     ": '" + std::string(token) + "' is not a number (" + what + ")");
    }
    return *value;
  }

  std::string_view body_;
  PlyEncoding encoding_;
  const std::filesystem::path& name_;
  std::size_t offset_{0};
  std::vector<std::string_view> tokens_;
  std::size_t token_{0};
  std::size_t line_number_{0};
  std::size_t header_lines_{0};
};

void check_finite(const Vector3& p, std::size_t index, const std::filesystem::path& name) {
  if (!p.allFinite()) {
    throw MeshFileError(name, "vertex " + std::to_string(index) + " has a NaN or infinite coordinate");
  }
}

void check_indices(const TriangleMesh& mesh, const std::filesystem::path& name) {
  const auto n = static_cast<long long>(mesh.vertices.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (auto v : mesh.faces[f]) {
      if (v < 0 || v >= n) {
        throw MeshFileError(name, "face " + std::to_string(f) + " has vertex index " +
                                      std::to_string(v) + " outside [0, " + std::to_string(n) + ")");
      }
    }
  }
}

}  // namespace

TriangleMesh parse_ply(std::string_view bytes, const std::filesystem::path& name) {
  // Header: lines up to and including "end_header".
  std::size_t offset = 0;
  std::size_t line_number = 0;
  auto next_line = [&]() -> std::optional<std::string_view> {
    if (offset >= bytes.size()) return std::nullopt;
    auto end = bytes.find('\n', offset);
    if (end == std::string_view::npos) end = bytes.size();
    auto line = bytes.substr(offset, end - offset);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    offset = std::min(end + 1, bytes.size());
    ++line_number;
    return line;
  };
  auto fail = [&](const std::string& what) -> MeshFileError {
    return MeshFileError(name, "line " + std::to_string(line_number) + ": " + what);
  };

  const auto magic = next_line();
  if (!magic || *magic != "ply") throw MeshFileError(name, "not a PLY file (first line is not 'ply')");
  std::optional<PlyEncoding> encoding;
  std::vector<PlyElement> elements;
  bool header_done = false;
  while (auto line = next_line()) {
    const auto tokens = split_whitespace(*line);
    if (tokens.empty()) continue;
    const auto keyword = tokens[0];
    if (keyword == "end_header") {
      header_done = true;
      break;
    } else if (keyword == "comment" || keyword == "obj_info") {
      continue;
    } else if (keyword == "format") {
      if (tokens.size() != 3) throw fail("malformed format line");
      if (tokens[1] == "ascii") encoding = PlyEncoding::kAscii;
      else if (tokens[1] == "binary_little_endian") encoding = PlyEncoding::kLittle;
      else if (tokens[1] == "binary_big_endian") encoding = PlyEncoding::kBig;
      else throw fail("unknown format '" + std::string(tokens[1]) + "'");
    } else if (keyword == "element") {
      if (tokens.size() != 3) throw fail("malformed element line");
      const auto count = parse_integer(tokens[2]);
      if (!count || *count < 0) throw fail("bad element count '" + std::string(tokens[2]) + "'");
      elements.push_back({std::string(tokens[1]), static_cast<std::size_t>(*count), {}});
    } else if (keyword == "property") {
      if (elements.empty()) throw fail("property before any element");
      PlyProperty property;
      if (tokens.size() == 5 && tokens[1] == "list") {
        const auto count_type = ply_type(tokens[2]);
        const auto item_type = ply_type(tokens[3]);
        if (!count_type || !item_type) throw fail("unknown list property type");
        if (*count_type == PlyType::kFloat32 || *count_type == PlyType::kFloat64)
          throw fail("list count type must be an integer type");
        property = {std::string(tokens[4]), *item_type, true, *count_type};
      } else if (tokens.size() == 3) {
        const auto type = ply_type(tokens[1]);
        if (!type) throw fail("unknown property type '" + std::string(tokens[1]) + "'");
        property = {std::string(tokens[2]), *type, false, PlyType::kUint8};
      } else {
        throw fail("malformed property line");
      }
      elements.back().properties.push_back(property);
    } else {
      throw fail("unknown header keyword '" + std::string(keyword) + "'");
    }
  }
  if (!header_done) throw MeshFileError(name, "header has no end_header (truncated file?)");
  if (!encoding) throw MeshFileError(name, "header has no format line");

  const PlyElement* vertex_element = nullptr;
  const PlyElement* face_element = nullptr;
  for (const auto& e : elements) {
    if (e.name == "vertex") vertex_element = &e;
    if (e.name == "face") face_element = &e;
  }
  if (!vertex_element) throw MeshFileError(name, "no 'vertex' element");
  int xyz[3] = {-1, -1, -1};
  for (std::size_t p = 0; p < vertex_element->properties.size(); ++p) {
    const auto& prop = vertex_element->properties[p];
    for (int axis = 0; axis < 3; ++axis) {
      if (prop.name == std::string(1, static_cast<char>('x' + axis)) && !prop.is_list) xyz[axis] = static_cast<int>(p);
    }
  }
  if (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0) throw MeshFileError(name, "vertex element lacks x, y or z");
  if (face_element) {
    const bool has_indices = std::any_of(face_element->properties.begin(), face_element->properties.end(), [](const auto& p) {
      return p.is_list && (p.name == "vertex_indices" || p.name == "vertex_index");
    });
    if (!has_indices) throw MeshFileError(name, "face element lacks a vertex_indices list");
  }
  // Guard absurd counts before reserving memory: every binary vertex needs >= 1 byte.
  const std::size_t body_size = bytes.size() - offset;
  if (*encoding != PlyEncoding::kAscii && vertex_element->count > body_size) {
    throw MeshFileError(name, "vertex count " + std::to_string(vertex_element->count) +
                                  " exceeds the data in the file (truncated file or wrong count)");
  }

  PlyReader reader(bytes.substr(offset), *encoding, name);
  reader.set_header_lines(line_number);
  TriangleMesh mesh;
  for (const auto& element : elements) {
    const bool is_vertex = &element == vertex_element;
    const bool is_face = &element == face_element;
    if (is_vertex) mesh.vertices.reserve(std::min<std::size_t>(element.count, 1u << 24));
    for (std::size_t i = 0; i < element.count; ++i) {
      const std::string what = element.name + " " + std::to_string(i);
      reader.begin_ascii_line(what);
      Vector3 p = Vector3::Zero();
      for (std::size_t k = 0; k < element.properties.size(); ++k) {
        const auto& prop = element.properties[k];
        if (prop.is_list) {
          const double count_value = reader.read(prop.count_type, what + " list count");
          if (count_value < 0 || count_value > 1e6) throw MeshFileError(name, what + ": bad list length");
          const auto count = static_cast<std::size_t>(count_value);
          std::vector<std::int64_t> indices;
          indices.reserve(count);
          for (std::size_t c = 0; c < count; ++c) {
            const double v = reader.read(prop.type, what + " index");
            if (v != std::floor(v)) throw MeshFileError(name, what + ": non-integer vertex index");
            indices.push_back(static_cast<std::int64_t>(v));
          }
          if (is_face && (prop.name == "vertex_indices" || prop.name == "vertex_index")) {
            if (count < 3) throw MeshFileError(name, what + " has " + std::to_string(count) + " vertices (need >= 3)");
            for (std::size_t c = 1; c + 1 < count; ++c) {
              for (auto idx : {indices[0], indices[c], indices[c + 1]}) {
                if (idx < 0 || idx >= static_cast<std::int64_t>(vertex_element->count)) {
                  throw MeshFileError(name, what + " has vertex index " + std::to_string(idx) +
                                                " outside [0, " + std::to_string(vertex_element->count) + ")");
                }
              }
              mesh.faces.push_back({static_cast<std::int32_t>(indices[0]), static_cast<std::int32_t>(indices[c]),
                                    static_cast<std::int32_t>(indices[c + 1])});
            }
          }
        } else {
          const double v = reader.read(prop.type, what + " property " + prop.name);
          if (is_vertex) {
            for (int axis = 0; axis < 3; ++axis)
              if (static_cast<int>(k) == xyz[axis]) p[axis] = v;
          }
        }
      }
      reader.end_ascii_line(what);
      if (is_vertex) {
        check_finite(p, i, name);
        mesh.vertices.push_back(p);
      }
    }
  }
  check_indices(mesh, name);
  return mesh;
}

TriangleMesh parse_obj(std::string_view text, const std::filesystem::path& name) {
  TriangleMesh mesh;
  std::size_t offset = 0;
  std::size_t line_number = 0;
  while (offset < text.size()) {
    auto end = text.find('\n', offset);
    if (end == std::string_view::npos) end = text.size();
    const auto line = text.substr(offset, end - offset);
    offset = end + 1;
    ++line_number;
    auto fail = [&](const std::string& what) {
      return MeshFileError(name, "line " + std::to_string(line_number) + ": " + what);
    };
    const auto tokens = split_whitespace(line);
    if (tokens.empty() || tokens[0][0] == '#') continue;
    if (tokens[0] == "v") {
      if (tokens.size() < 4) throw fail("vertex needs 3 coordinates");
      Vector3 p;
      for (int axis = 0; axis < 3; ++axis) {
        auto value = parse_double(tokens[1 + axis]);
        if (!value) throw fail("'" + std::string(tokens[1 + axis]) + "' is not a number");
        p[axis] = *value;
      }
      if (!p.allFinite()) throw fail("vertex has a NaN or infinite coordinate");
      mesh.vertices.push_back(p);
    } else if (tokens[0] == "f") {
      if (tokens.size() < 4) throw fail("face needs at least 3 vertices");
      std::vector<std::int32_t> indices;
      for (std::size_t k = 1; k < tokens.size(); ++k) {
        const auto slash = tokens[k].find('/');
        const auto index_text = tokens[k].substr(0, slash);
        auto value = parse_integer(index_text);
        if (!value || *value == 0) throw fail("bad face index '" + std::string(tokens[k]) + "'");
        // OBJ indices are 1-based; negative ones count back from the latest vertex.
        const long long resolved = *value > 0 ? *value - 1 : static_cast<long long>(mesh.vertices.size()) + *value;
        if (resolved < 0 || resolved >= static_cast<long long>(mesh.vertices.size())) {
          throw fail("face index " + std::to_string(*value) + " refers to a vertex not yet defined (" +
                     std::to_string(mesh.vertices.size()) + " so far)");
        }
        indices.push_back(static_cast<std::int32_t>(resolved));
      }
      for (std::size_t c = 1; c + 1 < indices.size(); ++c) mesh.faces.push_back({indices[0], indices[c], indices[c + 1]});
    }
    // vn, vt, o, g, s, usemtl, mtllib and other statements carry no geometry we use.
  }
  if (mesh.vertices.empty()) throw MeshFileError(name, "no vertices");
  return mesh;
}

TriangleMesh read_ply(const std::filesystem::path& path) { return parse_ply(read_whole_file(path), path); }
TriangleMesh read_obj(const std::filesystem::path& path) { return parse_obj(read_whole_file(path), path); }

TriangleMesh read_mesh(const std::filesystem::path& path) {
  const auto ext = lower(path.extension().string());
  if (ext == ".ply") return read_ply(path);
  if (ext == ".obj") return read_obj(path);
  throw MeshFileError(path, "unsupported mesh extension '" + ext + "' (expected .ply or .obj)");
}

void write_file_atomically(const std::filesystem::path& path, std::string_view contents) {
  auto temporary = path;
  temporary += ".partial";
  {
    std::ofstream out(temporary, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.flush();
    if (!out) {
      std::error_code ignored;
      std::filesystem::remove(temporary, ignored);
      throw std::runtime_error(path.string() + ": write failed");
    }
  }
  std::error_code ec;
  std::filesystem::rename(temporary, path, ec);
  if (ec) {
    std::filesystem::remove(temporary, ec);
    throw std::runtime_error(path.string() + ": cannot rename temporary file into place");
  }
}

void write_ply(const std::filesystem::path& path, const TriangleMesh& mesh, PlyFormat format) {
  std::ostringstream out;
  out << "ply\nformat " << (format == PlyFormat::kAscii ? "ascii" : "binary_little_endian")
      << " 1.0\ncomment written by drystone\nelement vertex " << mesh.vertices.size()
      << "\nproperty double x\nproperty double y\nproperty double z\nelement face " << mesh.faces.size()
      << "\nproperty list uchar int vertex_indices\nend_header\n";
  if (format == PlyFormat::kAscii) {
    out.precision(17);
    for (const auto& v : mesh.vertices) out << v.x() << ' ' << v.y() << ' ' << v.z() << '\n';
    for (const auto& f : mesh.faces) out << "3 " << f[0] << ' ' << f[1] << ' ' << f[2] << '\n';
  } else {
    static_assert(std::endian::native == std::endian::little, "binary PLY writer assumes a little-endian host");
    for (const auto& v : mesh.vertices) {
      const double xyz[3] = {v.x(), v.y(), v.z()};
      out.write(reinterpret_cast<const char*>(xyz), sizeof xyz);
    }
    for (const auto& f : mesh.faces) {
      const unsigned char three = 3;
      out.write(reinterpret_cast<const char*>(&three), 1);
      out.write(reinterpret_cast<const char*>(f.data()), 3 * sizeof(std::int32_t));
    }
  }
  write_file_atomically(path, out.str());
}

void write_obj(const std::filesystem::path& path, const TriangleMesh& mesh) {
  std::ostringstream out;
  out.precision(17);
  out << "# written by drystone\n";
  for (const auto& v : mesh.vertices) out << "v " << v.x() << ' ' << v.y() << ' ' << v.z() << '\n';
  for (const auto& f : mesh.faces) out << "f " << f[0] + 1 << ' ' << f[1] + 1 << ' ' << f[2] + 1 << '\n';
  write_file_atomically(path, out.str());
}

void write_mesh(const std::filesystem::path& path, const TriangleMesh& mesh) {
  const auto ext = lower(path.extension().string());
  if (ext == ".ply") return write_ply(path, mesh);
  if (ext == ".obj") return write_obj(path, mesh);
  throw MeshFileError(path, "unsupported mesh extension '" + ext + "' (expected .ply or .obj)");
}

}  // namespace drystone::model

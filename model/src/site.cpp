#include "drystone/model/site.hpp"

#include "drystone/model/mesh_io.hpp"
#include "drystone/model/stone_generator.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <optional>
#include <random>
#include <set>
#include <sstream>

namespace drystone::model {
namespace {

// A YAML mapping reader that remembers which keys were read, so that unknown keys (typos) are
// refused instead of silently ignored.
class StrictMap {
 public:
  StrictMap(YAML::Node node, std::string path, const std::string& file)
      : node_(std::move(node)), path_(std::move(path)), file_(file) {
    if (!node_.IsMap()) fail(path_.empty() ? "top level" : path_, "must be a mapping");
  }

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw SiteError(file_ + ": " + field + ": " + what);
  }
  std::string field(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  bool has(const std::string& key) const { return node_[key].IsDefined() && !node_[key].IsNull(); }

  YAML::Node raw(const std::string& key) {
    read_.insert(key);
    return node_[key];
  }
  StrictMap map(const std::string& key) {
    if (!has(key)) fail(field(key), "missing");
    return StrictMap(raw(key), field(key), file_);
  }
  std::optional<StrictMap> optional_map(const std::string& key) {
    if (!has(key)) {
      read_.insert(key);
      return std::nullopt;
    }
    return map(key);
  }

  template <typename T>
  T get(const std::string& key) {
    if (!has(key)) fail(field(key), "missing");
    return convert<T>(key);
  }
  template <typename T>
  T get_or(const std::string& key, T fallback) {
    if (!has(key)) {
      read_.insert(key);
      return fallback;
    }
    return convert<T>(key);
  }
  double positive(const std::string& key, std::optional<double> fallback = std::nullopt) {
    const double v = fallback ? get_or<double>(key, *fallback) : get<double>(key);
    if (!(v > 0.0)) fail(field(key), "must be > 0 (got " + format(v) + ")");
    return v;
  }
  double non_negative(const std::string& key, double fallback) {
    const double v = get_or<double>(key, fallback);
    if (!(v >= 0.0)) fail(field(key), "must be >= 0 (got " + format(v) + ")");
    return v;
  }
  Eigen::Vector2d vec2(const std::string& key, std::optional<Eigen::Vector2d> fallback = std::nullopt) {
    if (!has(key)) {
      if (fallback) {
        read_.insert(key);
        return *fallback;
      }
      fail(field(key), "missing");
    }
    const auto v = get<std::vector<double>>(key);
    if (v.size() != 2) fail(field(key), "must be a list of 2 numbers (got " + std::to_string(v.size()) + ")");
    return {v[0], v[1]};
  }
  Vector3 vec3(const std::string& key, Vector3 fallback) {
    if (!has(key)) {
      read_.insert(key);
      return fallback;
    }
    const auto v = get<std::vector<double>>(key);
    if (v.size() != 3) fail(field(key), "must be a list of 3 numbers (got " + std::to_string(v.size()) + ")");
    return {v[0], v[1], v[2]};
  }

  /// Refuses keys that were never read.
  void finish() const {
    for (const auto& item : node_) {
      const auto key = item.first.as<std::string>();
      if (!read_.count(key)) fail(field(key), "unknown key (misspelt?)");
    }
  }

 private:
  static std::string format(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  }
  template <typename T>
  T convert(const std::string& key) {
    read_.insert(key);
    try {
      T value = node_[key].as<T>();
      if constexpr (std::is_floating_point_v<T>) {
        if (!std::isfinite(value)) fail(field(key), "must be a finite number");
      }
      if constexpr (std::is_same_v<T, std::vector<double>>) {
        for (double x : value)
          if (!std::isfinite(x)) fail(field(key), "must contain finite numbers");
      }
      return value;
    } catch (const YAML::Exception&) {
      std::ostringstream text;
      text << node_[key];
      fail(field(key), "has the wrong type (got '" + text.str() + "')");
    }
  }

  YAML::Node node_;
  std::string path_;
  const std::string& file_;
  std::set<std::string> read_;
};

std::filesystem::path resolve(const std::filesystem::path& base_dir, const std::string& value) {
  std::filesystem::path p(value);
  return p.is_absolute() ? p : base_dir / p;
}

void require_file(StrictMap& map, const std::string& key, const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) map.fail(map.field(key), "file not found: " + path.string());
}

double deg(double degrees) { return degrees * M_PI / 180.0; }

}  // namespace

Transform MachineSpec::site_T_base() const {
  return make_transform(base_position_m, 0.0, 0.0, base_yaw_rad);
}

SiteSpec parse_site(const std::string& yaml_text, const std::filesystem::path& name) {
  const std::string file = name.string();
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw SiteError(file + ": not valid YAML: " + e.what());
  }
  if (!root || root.IsNull()) throw SiteError(file + ": empty site file");
  const auto base_dir = name.has_parent_path() ? name.parent_path() : std::filesystem::path(".");
  StrictMap top(root, "", file);
  SiteSpec site;
  site.source = name;
  site.name = top.get<std::string>("name");

  {  // terrain
    auto t = top.map("terrain");
    const auto kind = t.get<std::string>("kind");
    auto& spec = site.terrain;
    spec.center_m = t.vec2("center_m", Eigen::Vector2d(0, 0));
    spec.size_m = t.vec2("size_m", Eigen::Vector2d(24, 24));
    if (!(spec.size_m.minCoeff() > 0)) t.fail(t.field("size_m"), "sizes must be > 0");
    spec.cell_size_m = t.positive("cell_size_m", 0.1);
    if (kind == "flat") {
      spec.kind = TerrainSpec::Kind::kFlat;
      spec.roughness_m = t.non_negative("roughness_m", 0.02);
      spec.roughness_wavelength_m = t.positive("roughness_wavelength_m", 2.0);
      spec.seed = t.get_or<std::uint64_t>("seed", 7);
    } else if (kind == "mesh") {
      spec.kind = TerrainSpec::Kind::kMesh;
      spec.mesh_file = resolve(base_dir, t.get<std::string>("file"));
      require_file(t, "file", spec.mesh_file);
    } else {
      t.fail(t.field("kind"), "must be 'flat' or 'mesh' (got '" + kind + "')");
    }
    t.finish();
  }
  {  // wall
    auto w = top.map("wall");
    const auto kind = w.get<std::string>("kind");
    auto& spec = site.wall;
    if (kind == "parametric") {
      spec.kind = WallSpec::Kind::kParametric;
      const auto points = w.get<std::vector<std::vector<double>>>("centreline_m");
      if (points.size() < 2) w.fail(w.field("centreline_m"), "needs at least 2 points");
      for (std::size_t i = 0; i < points.size(); ++i) {
        if (points[i].size() != 2 || !std::isfinite(points[i][0]) || !std::isfinite(points[i][1]))
          w.fail(w.field("centreline_m") + "[" + std::to_string(i) + "]", "must be [x, y]");
        spec.centreline_m.emplace_back(points[i][0], points[i][1]);
        if (i > 0 && (spec.centreline_m[i] - spec.centreline_m[i - 1]).norm() < 1e-3)
          w.fail(w.field("centreline_m") + "[" + std::to_string(i) + "]", "repeats the previous point");
      }
      spec.height_m = w.positive("height_m");
      spec.base_width_m = w.positive("base_width_m");
      spec.top_width_m = w.positive("top_width_m");
    } else if (kind == "mesh") {
      spec.kind = WallSpec::Kind::kMesh;
      spec.height_m = w.positive("height_m");
      const auto files = w.get<std::vector<std::string>>("face_files");
      if (files.size() != 2) w.fail(w.field("face_files"), "must list exactly 2 face meshes");
      for (int i = 0; i < 2; ++i) {
        spec.face_mesh_files[i] = resolve(base_dir, files[i]);
        require_file(w, "face_files", spec.face_mesh_files[i]);
      }
    } else {
      w.fail(w.field("kind"), "must be 'parametric' or 'mesh' (got '" + kind + "')");
    }
    w.finish();
  }
  {  // machine
    auto m = top.map("machine");
    site.machine.base_position_m = m.vec3("base_position_m", Vector3::Zero());
    site.machine.base_yaw_rad = deg(m.get_or<double>("base_yaw_deg", 0.0));
    m.finish();
  }
  {  // inventory
    auto i = top.map("inventory");
    const auto kind = i.get<std::string>("kind");
    auto& spec = site.inventory;
    spec.density_kg_m3 = i.positive("density_kg_m3", kGneissDensity_kg_m3);
    if (kind == "generated") {
      spec.kind = InventorySpec::Kind::kGenerated;
      const auto count = i.get<long long>("count");
      if (count < 1) i.fail(i.field("count"), "must be >= 1 (got " + std::to_string(count) + ")");
      spec.count = static_cast<std::size_t>(count);
      spec.seed = i.get_or<std::uint64_t>("seed", 1);
      spec.mass_min_kg = i.positive("mass_min_kg", 230.0);
      spec.mass_max_kg = i.positive("mass_max_kg", 1548.0);
      if (spec.mass_max_kg < spec.mass_min_kg) i.fail(i.field("mass_max_kg"), "must be >= mass_min_kg");
    } else if (kind == "directory") {
      spec.kind = InventorySpec::Kind::kDirectory;
      spec.directory = resolve(base_dir, i.get<std::string>("directory"));
      if (!std::filesystem::is_directory(spec.directory))
        i.fail(i.field("directory"), "directory not found: " + spec.directory.string());
      spec.scale = i.positive("scale", 1.0);
      const auto count = i.get_or<long long>("count", 0);
      if (count < 0) i.fail(i.field("count"), "must be >= 0 (0 = all meshes)");
      spec.count = static_cast<std::size_t>(count);
    } else {
      i.fail(i.field("kind"), "must be 'generated' or 'directory' (got '" + kind + "')");
    }
    i.finish();
  }
  if (auto s = top.optional_map("staging")) {
    auto& spec = site.staging;
    spec.radius_min_m = s->non_negative("radius_min_m", spec.radius_min_m);
    spec.radius_max_m = s->positive("radius_max_m", spec.radius_max_m);
    if (spec.radius_max_m <= spec.radius_min_m) s->fail(s->field("radius_max_m"), "must be > radius_min_m");
    spec.angle_min_rad = deg(s->get_or<double>("angle_min_deg", 60.0));
    spec.angle_max_rad = deg(s->get_or<double>("angle_max_deg", 300.0));
    if (spec.angle_max_rad <= spec.angle_min_rad) s->fail(s->field("angle_max_deg"), "must be > angle_min_deg");
    spec.min_spacing_m = s->non_negative("min_spacing_m", spec.min_spacing_m);
    spec.seed = s->get_or<std::uint64_t>("seed", spec.seed);
    s->finish();
  }
  if (auto s = top.optional_map("sensors")) {
    auto& spec = site.sensors;
    spec.lidar_range_noise_m = s->non_negative("lidar_range_noise_m", spec.lidar_range_noise_m);
    spec.pose_noise_position_m = s->non_negative("pose_noise_position_m", spec.pose_noise_position_m);
    spec.pose_noise_yaw_rad = deg(s->non_negative("pose_noise_yaw_deg", spec.pose_noise_yaw_rad * 180.0 / M_PI));
    spec.seed = s->get_or<std::uint64_t>("seed", spec.seed);
    s->finish();
  }
  if (top.has("perception")) {
    YAML::Emitter out;
    YAML::Node section;
    section["perception"] = top.raw("perception");
    out << section;
    site.perception_yaml = out.c_str();
  } else {
    top.raw("perception");  // marks the optional key as known
  }
  top.finish();
  return site;
}

SiteSpec load_site(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw SiteError(path.string() + ": cannot open site file");
  std::stringstream text;
  text << in.rdbuf();
  return parse_site(text.str(), path);
}

Heightfield build_terrain(const TerrainSpec& spec) {
  if (spec.kind == TerrainSpec::Kind::kFlat) {
    return Heightfield::rough_plane(spec.center_m, spec.size_m, spec.cell_size_m, spec.roughness_m,
                                    spec.roughness_wavelength_m, spec.seed);
  }
  // Mesh terrain: rasterise the highest surface under each grid sample by vertical ray casting.
  const TriangleMesh mesh = read_mesh(spec.mesh_file);
  const auto columns = static_cast<std::size_t>(std::ceil(spec.size_m.x() / spec.cell_size_m)) + 1;
  const auto rows = static_cast<std::size_t>(std::ceil(spec.size_m.y() / spec.cell_size_m)) + 1;
  const Eigen::Vector2d origin = spec.center_m - 0.5 * spec.size_m;
  std::vector<double> heights(columns * rows, std::numeric_limits<double>::quiet_NaN());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const Vector3& a = mesh.vertices[mesh.faces[f][0]];
    const Vector3& b = mesh.vertices[mesh.faces[f][1]];
    const Vector3& c = mesh.vertices[mesh.faces[f][2]];
    const double lo_x = std::min({a.x(), b.x(), c.x()}), hi_x = std::max({a.x(), b.x(), c.x()});
    const double lo_y = std::min({a.y(), b.y(), c.y()}), hi_y = std::max({a.y(), b.y(), c.y()});
    const auto i0 = static_cast<long>(std::ceil((lo_x - origin.x()) / spec.cell_size_m));
    const auto i1 = static_cast<long>(std::floor((hi_x - origin.x()) / spec.cell_size_m));
    const auto j0 = static_cast<long>(std::ceil((lo_y - origin.y()) / spec.cell_size_m));
    const auto j1 = static_cast<long>(std::floor((hi_y - origin.y()) / spec.cell_size_m));
    const double det = (b.x() - a.x()) * (c.y() - a.y()) - (c.x() - a.x()) * (b.y() - a.y());
    if (std::abs(det) < 1e-15) continue;
    for (long j = std::max(j0, 0L); j <= std::min(j1, long(rows) - 1); ++j) {
      for (long i = std::max(i0, 0L); i <= std::min(i1, long(columns) - 1); ++i) {
        const double x = origin.x() + spec.cell_size_m * double(i), y = origin.y() + spec.cell_size_m * double(j);
        const double u = ((b.x() - x) * (c.y() - y) - (c.x() - x) * (b.y() - y)) / det;
        const double v = ((c.x() - x) * (a.y() - y) - (a.x() - x) * (c.y() - y)) / det;
        const double w = 1.0 - u - v;
        if (u < -1e-12 || v < -1e-12 || w < -1e-12) continue;
        const double z = u * a.z() + v * b.z() + w * c.z();
        auto& h = heights[std::size_t(j) * columns + std::size_t(i)];
        if (std::isnan(h) || z > h) h = z;
      }
    }
  }
  const auto uncovered = std::count_if(heights.begin(), heights.end(), [](double h) { return std::isnan(h); });
  if (uncovered > 0) {
    throw SiteError(spec.mesh_file.string() + ": terrain mesh does not cover the terrain area (" +
                    std::to_string(uncovered) + " of " + std::to_string(heights.size()) + " grid samples uncovered)");
  }
  return Heightfield(origin, spec.cell_size_m, columns, rows, std::move(heights));
}

std::vector<Stone> build_inventory(const InventorySpec& spec) {
  if (spec.kind == InventorySpec::Kind::kGenerated) {
    StoneGeneratorSettings settings;
    settings.count = spec.count;
    settings.seed = spec.seed;
    settings.mass_min_kg = spec.mass_min_kg;
    settings.mass_max_kg = spec.mass_max_kg;
    settings.density_kg_m3 = spec.density_kg_m3;
    return generate_stones(settings);
  }
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(spec.directory)) {
    auto ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (entry.is_regular_file() && (ext == ".ply" || ext == ".obj")) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  if (spec.count > 0 && files.size() > spec.count) files.resize(spec.count);
  if (files.empty()) throw SiteError(spec.directory.string() + ": no .ply or .obj meshes in the inventory directory");
  std::vector<Stone> stones;
  for (const auto& file : files) {
    auto mesh = read_mesh(file);
    mesh.scale(spec.scale);
    try {
      stones.push_back(make_stone(file.stem().string(), std::move(mesh), spec.density_kg_m3));
    } catch (const std::invalid_argument& e) {
      throw SiteError(file.string() + ": " + e.what());
    }
  }
  return stones;
}

TriangleMesh TargetWall::combined() const {
  TriangleMesh mesh = faces[0];
  mesh.append(faces[1]);
  return mesh;
}

TargetWall build_target_wall(const WallSpec& spec, const Heightfield& terrain) {
  TargetWall wall;
  if (spec.kind == WallSpec::Kind::kMesh) {
    for (int i = 0; i < 2; ++i) wall.faces[i] = read_mesh(spec.face_mesh_files[i]);
    return wall;
  }
  // Base height: the terrain at the centreline's mid-length point; faces reach 0.3 m below it so
  // that they cut through rough terrain everywhere.
  const auto& line = spec.centreline_m;
  const Eigen::Vector2d middle = 0.5 * (line.front() + line.back());
  const double base_z = terrain.height_at(middle.x(), middle.y());
  const double bottom_z = base_z - 0.3;
  const double top_z = base_z + spec.height_m;
  const double step = 0.25;
  // Sample the centreline every `step` metres, with a mitred normal at interior vertices.
  std::vector<Eigen::Vector2d> points, normals;
  for (std::size_t s = 0; s + 1 < line.size(); ++s) {
    const Eigen::Vector2d d = line[s + 1] - line[s];
    const double length = d.norm();
    const auto pieces = std::max<int>(1, int(std::ceil(length / step)));
    const Eigen::Vector2d left(-d.y() / length, d.x() / length);
    for (int k = (s == 0 ? 0 : 1); k <= pieces; ++k) {
      points.push_back(line[s] + d * (double(k) / pieces));
      Eigen::Vector2d n = left;
      if (k == pieces && s + 2 < line.size()) {
        const Eigen::Vector2d d2 = (line[s + 2] - line[s + 1]).normalized();
        const Eigen::Vector2d left2(-d2.y(), d2.x());
        const Eigen::Vector2d miter = (left + left2).normalized();
        n = miter / std::max(0.2, miter.dot(left));
      }
      normals.push_back(n);
    }
  }
  const auto levels = std::max<int>(2, int(std::ceil((top_z - bottom_z) / step)) + 1);
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;
    TriangleMesh& face = wall.faces[side];
    for (int level = 0; level < levels; ++level) {
      const double z = bottom_z + (top_z - bottom_z) * double(level) / (levels - 1);
      const double t = std::clamp((z - base_z) / spec.height_m, 0.0, 1.0);
      const double half_width = 0.5 * (spec.base_width_m + (spec.top_width_m - spec.base_width_m) * t);
      for (std::size_t k = 0; k < points.size(); ++k) {
        const Eigen::Vector2d p = points[k] + sign * half_width * normals[k];
        face.vertices.emplace_back(p.x(), p.y(), z);
      }
    }
    const auto n = static_cast<std::int32_t>(points.size());
    for (int level = 0; level + 1 < levels; ++level) {
      for (std::int32_t k = 0; k + 1 < n; ++k) {
        const std::int32_t a = level * n + k, b = a + 1, c = a + n, d = c + 1;
        // Left face: outward = +left normal; the winding (a, b, d) faces that way for a
        // centreline running along +x with left = +y... verified below and flipped if not.
        face.faces.push_back({a, c, d});
        face.faces.push_back({a, d, b});
      }
    }
    const Vector3 normal = face.face_normal(0);
    const Eigen::Vector2d outward = sign * normals[0];
    if (normal.head<2>().dot(outward) < 0.0) flip_faces(face);
  }
  return wall;
}

std::vector<Transform> staging_poses(const SiteSpec& site, const std::vector<Stone>& stones,
                                     const Heightfield& terrain) {
  const auto& staging = site.staging;
  const Transform site_T_base = site.machine.site_T_base();
  std::mt19937_64 rng(staging.seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  // Footprint radius of each stone lying on its largest face: the farthest vertex in canonical xy.
  std::vector<double> radius(stones.size(), 0.0);
  double largest = 0.0;
  for (std::size_t s = 0; s < stones.size(); ++s) {
    for (const auto& v : stones[s].mesh.vertices) radius[s] = std::max(radius[s], v.head<2>().norm());
    largest = std::max(largest, radius[s]);
  }
  struct Placed {
    Eigen::Vector2d xy;
    double radius;
  };
  std::vector<Placed> placed;
  std::vector<Transform> poses;
  double row_radius = staging.radius_min_m + largest;
  double angle = staging.angle_min_rad;
  double previous_radius = 0.0;
  for (std::size_t s = 0; s < stones.size(); ++s) {
    const double r = radius[s];
    Eigen::Vector2d xy_base;
    // Walk along arcs (rows) of the annular sector, moving out a row when the sector is full.
    while (true) {
      if (row_radius + largest > staging.radius_max_m) {
        throw SiteError(site.source.string() + ": staging: the area (radius " + std::to_string(staging.radius_min_m) +
                        "-" + std::to_string(staging.radius_max_m) + " m) cannot hold all " +
                        std::to_string(stones.size()) + " stones with " + std::to_string(staging.min_spacing_m) +
                        " m spacing (placed " + std::to_string(s) + ")");
      }
      const double gap = staging.min_spacing_m + 0.25 * unit(rng);
      const double chord = previous_radius > 0.0 ? previous_radius + r + gap : r;
      const double step = 2.0 * std::asin(std::min(1.0, chord / (2.0 * row_radius)));
      const double candidate = angle + step;
      if (candidate > staging.angle_max_rad) {
        row_radius += 2.0 * largest + staging.min_spacing_m;
        angle = staging.angle_min_rad;
        previous_radius = 0.0;
        continue;
      }
      const double radial_jitter = (largest - r) * (2.0 * unit(rng) - 1.0) * 0.8;
      xy_base = (row_radius + radial_jitter) * Eigen::Vector2d(std::cos(candidate), std::sin(candidate));
      angle = candidate;
      const Eigen::Vector2d xy_site = (site_T_base * Vector3(xy_base.x(), xy_base.y(), 0.0)).head<2>();
      const bool clear = std::all_of(placed.begin(), placed.end(), [&](const Placed& p) {
        return (p.xy - xy_site).norm() >= p.radius + r + staging.min_spacing_m;
      });
      if (!clear) continue;
      placed.push_back({xy_site, r});
      previous_radius = r;
      break;
    }
    const double yaw = 2.0 * M_PI * unit(rng);
    const bool flip = unit(rng) < 0.5;
    Transform pose = Transform::Identity();
    pose.linear() = (Eigen::AngleAxisd(yaw, Vector3::UnitZ()) *
                     Eigen::AngleAxisd(flip ? M_PI : 0.0, Vector3::UnitX())).toRotationMatrix();
    const Vector3 xy_site = site_T_base * Vector3(xy_base.x(), xy_base.y(), 0.0);
    pose.translation() = Vector3(xy_site.x(), xy_site.y(), 0.0);
    // Lift so that no vertex is below the terrain, plus 5 mm: physics settles it from there.
    double lift = -std::numeric_limits<double>::infinity();
    for (const auto& v : stones[s].mesh.vertices) {
      const Vector3 w = pose * v;
      lift = std::max(lift, terrain.height_at(w.x(), w.y()) - w.z());
    }
    pose.translation().z() = lift + 0.005;
    poses.push_back(pose);
  }
  return poses;
}

}  // namespace drystone::model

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
#include <unordered_map>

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
  std::string field(const std::string& key) const {
    return path_.empty() ? key : path_ + "." + key;
  }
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
  Eigen::Vector2d vec2(const std::string& key,
                       std::optional<Eigen::Vector2d> fallback = std::nullopt) {
    if (!has(key)) {
      if (fallback) {
        read_.insert(key);
        return *fallback;
      }
      fail(field(key), "missing");
    }
    const auto v = get<std::vector<double>>(key);
    if (v.size() != 2)
      fail(field(key), "must be a list of 2 numbers (got " + std::to_string(v.size()) + ")");
    return {v[0], v[1]};
  }
  /// [min, max] with 0 < min <= max <= 1.
  Eigen::Vector2d unit_range(const std::string& key, Eigen::Vector2d fallback) {
    const auto range = vec2(key, fallback);
    if (!(range[0] > 0.0 && range[0] <= range[1] && range[1] <= 1.0))
      fail(field(key), "must be [min, max] with 0 < min <= max <= 1 (got [" + format(range[0]) +
                           ", " + format(range[1]) + "])");
    return range;
  }
  Vector3 vec3(const std::string& key, Vector3 fallback) {
    if (!has(key)) {
      read_.insert(key);
      return fallback;
    }
    const auto v = get<std::vector<double>>(key);
    if (v.size() != 3)
      fail(field(key), "must be a list of 3 numbers (got " + std::to_string(v.size()) + ")");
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

double deg(double degrees) {
  return degrees * M_PI / 180.0;
}

// ---- Geometry checks of the target wall -------------------------------------------------------

std::string fmt(double v, int precision = 3) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << (std::abs(v) < 0.5 * std::pow(10.0, -precision) ? 0.0 : v);
  return s.str();
}
std::string fmt(const Eigen::Vector2d& p) {
  return "(" + fmt(p.x()) + ", " + fmt(p.y()) + ")";
}

double cross2(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}
Eigen::Vector2d rot90(const Eigen::Vector2d& v) {
  return {-v.y(), v.x()};
}

// Whether the closed segments [a0, a1] and [b0, b1] share a point (touching counts); `at` gets one.
bool segments_meet(const Eigen::Vector2d& a0, const Eigen::Vector2d& a1, const Eigen::Vector2d& b0,
                   const Eigen::Vector2d& b1, Eigen::Vector2d& at) {
  const Eigen::Vector2d r = a1 - a0, q = b1 - b0, w = b0 - a0;
  const double denom = cross2(r, q);
  const double scale = std::max({r.norm(), q.norm(), 1e-12});
  const double eps = 1e-9;
  if (std::abs(denom) > eps * scale * scale) {
    const double t = cross2(w, q) / denom, u = cross2(w, r) / denom;
    if (t < -eps || t > 1 + eps || u < -eps || u > 1 + eps) return false;
    at = a0 + std::clamp(t, 0.0, 1.0) * r;
    return true;
  }
  // Parallel: they meet only if collinear and overlapping.
  if (std::abs(cross2(w, r)) > eps * scale * scale) return false;
  const double rr = std::max(r.squaredNorm(), 1e-24);
  const double t0 = w.dot(r) / rr, t1 = (b1 - a0).dot(r) / rr;
  const double lo = std::max(0.0, std::min(t0, t1)), hi = std::min(1.0, std::max(t0, t1));
  if (lo > hi + eps) return false;
  at = a0 + std::clamp(lo, 0.0, 1.0) * r;
  return true;
}

double distance_to_segment(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                           const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  const double t = std::clamp((p - a).dot(d) / std::max(d.squaredNorm(), 1e-24), 0.0, 1.0);
  return (p - (a + t * d)).norm();
}

struct CentrelineProblem {
  std::size_t index;  // the centreline point named in the message
  std::string what;
};

// Mitre vectors of a polyline: the offset by h * mitre[v] lies on the offset lines (at distance h)
// of both segments meeting at vertex v. Ends use their segment's normal.
std::vector<Eigen::Vector2d> mitre_vectors(const std::vector<Eigen::Vector2d>& line) {
  std::vector<Eigen::Vector2d> left(line.size() - 1), mitre(line.size());
  for (std::size_t s = 0; s + 1 < line.size(); ++s)
    left[s] = rot90((line[s + 1] - line[s]).normalized());
  mitre.front() = left.front();
  mitre.back() = left.back();
  for (std::size_t v = 1; v + 1 < line.size(); ++v) {
    const Eigen::Vector2d &a = left[v - 1], &b = left[v];
    mitre[v] = (a + b) / std::max(1.0 + a.dot(b), 1e-12);
  }
  return mitre;
}

// Checks that the mitred offset faces of a parametric wall (at the wider of its half widths) are
// simple, do not fold at sharp turns, and do not cross each other or enter the wall elsewhere.
std::optional<CentrelineProblem> centreline_problem(const WallSpec& spec) {
  const auto& line = spec.centreline_m;
  const std::size_t n = line.size();
  if (n < 2) return CentrelineProblem{0, "needs at least 2 points"};
  for (std::size_t i = 1; i < n; ++i)
    if ((line[i] - line[i - 1]).norm() < 1e-3)
      return CentrelineProblem{i, "repeats the previous point " + fmt(line[i])};
  const double h = 0.5 * std::max(spec.base_width_m, spec.top_width_m);
  const std::string half = "half the base width (" + fmt(h) + " m)";
  const auto seg_name = [&](std::size_t s) {
    return "segment [" + std::to_string(s) + "]-[" + std::to_string(s + 1) + "] " + fmt(line[s]) +
           " to " + fmt(line[s + 1]);
  };

  // 1. Turns: a reversal has no mitre; otherwise keep tan(turn / 2), signed (+ = left turn).
  std::vector<double> tan_half(n, 0.0), turn_deg(n, 0.0);
  for (std::size_t v = 1; v + 1 < n; ++v) {
    const Eigen::Vector2d a = line[v] - line[v - 1], b = line[v + 1] - line[v];
    const double phi = std::atan2(cross2(a, b), a.dot(b));
    turn_deg[v] = phi * 180.0 / M_PI;
    if (std::abs(phi) > M_PI - 1e-6)
      return CentrelineProblem{
          v, fmt(line[v]) + " turns back on itself (turn of 180 deg): the offset faces fold"};
    tan_half[v] = std::tan(0.5 * phi);
  }
  // 2. Each segment must be long enough for the mitres at both its ends on the inner side of the
  //    turns (there the offset face is shortened by h * tan(turn / 2) at each end).
  for (std::size_t s = 0; s + 1 < n; ++s) {
    const double length = (line[s + 1] - line[s]).norm();
    const double left_need = h * (tan_half[s] + tan_half[s + 1]);
    const double right_need = -left_need;
    const double need = std::max(left_need, right_need);
    if (length - need < 1e-3) {
      const std::size_t v = std::abs(tan_half[s]) > std::abs(tan_half[s + 1]) ? s : s + 1;
      return CentrelineProblem{
          v, seg_name(s) + " is " + fmt(length) + " m long, but with the turns of " +
                 fmt(turn_deg[s], 1) + " deg at [" + std::to_string(s) + "] and " +
                 fmt(turn_deg[s + 1], 1) + " deg at [" + std::to_string(s + 1) + "] the mitred " +
                 (left_need > right_need ? "left" : "right") + " face at " + half + " needs " +
                 fmt(need) + " m: the offset faces overshoot the segment and fold"};
    }
  }
  // 3. The centreline must not cross itself.
  Eigen::Vector2d at;
  for (std::size_t j = 2; j + 1 < n; ++j)
    for (std::size_t i = 0; i + 1 < j; ++i)
      if (segments_meet(line[j], line[j + 1], line[i], line[i + 1], at))
        return CentrelineProblem{j, seg_name(j) + " crosses " + seg_name(i) + " at " + fmt(at) +
                                        ": the polyline crosses itself"};
  // 4. The offset faces must not cross each other or themselves.
  const auto mitre = mitre_vectors(line);
  std::vector<Eigen::Vector2d> face[2];
  for (int side = 0; side < 2; ++side)
    for (std::size_t v = 0; v < n; ++v)
      face[side].push_back(line[v] + (side == 0 ? h : -h) * mitre[v]);
  const char* names[2] = {"left", "right"};
  for (int a = 0; a < 2; ++a) {
    for (int b = a; b < 2; ++b) {
      for (std::size_t j = 0; j + 1 < n; ++j) {
        for (std::size_t i = 0; i + 1 < n; ++i) {
          if (a == b && i + 1 >= j)
            continue;  // same face: only non-adjacent segments, each pair once
          if (segments_meet(face[a][j], face[a][j + 1], face[b][i], face[b][i + 1], at))
            return CentrelineProblem{
                std::max(i, j),
                std::string("the ") + names[a] + " face of segment [" + std::to_string(j) + "]-[" +
                    std::to_string(j + 1) + "] crosses the " + names[b] + " face of segment [" +
                    std::to_string(i) + "]-[" + std::to_string(i + 1) + "] at " + fmt(at) +
                    " (faces offset by " + half + "): the wall overlaps itself"};
        }
      }
    }
  }
  // 5. No point of a face may lie inside the wall (closer than h to the centreline) elsewhere.
  for (int side = 0; side < 2; ++side) {
    for (std::size_t s = 0; s + 1 < n; ++s) {
      const Eigen::Vector2d a = face[side][s], b = face[side][s + 1];
      const auto samples = std::max<int>(1, int(std::ceil((b - a).norm() / 0.05)));
      for (int k = 0; k <= samples; ++k) {
        const Eigen::Vector2d p = a + (b - a) * (double(k) / samples);
        for (std::size_t t = 0; t + 1 < n; ++t) {
          const double d = distance_to_segment(p, line[t], line[t + 1]);
          if (d < h - 1e-4)
            return CentrelineProblem{s, std::string("the ") + names[side] + " face of segment [" +
                                            std::to_string(s) + "]-[" + std::to_string(s + 1) +
                                            "] at " + fmt(p) + " lies " + fmt(d) + " m from " +
                                            seg_name(t) + ", inside the wall (" + half +
                                            "): the wall overlaps itself"};
        }
      }
    }
  }
  return std::nullopt;
}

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
          w.fail(w.field("centreline_m") + "[" + std::to_string(i) + "]",
                 "repeats the previous point");
      }
      spec.height_m = w.positive("height_m");
      spec.base_width_m = w.positive("base_width_m");
      spec.top_width_m = w.positive("top_width_m");
      if (const auto problem = centreline_problem(spec))
        w.fail(w.field("centreline_m") + "[" + std::to_string(problem->index) + "]", problem->what);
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
      if (spec.mass_max_kg < spec.mass_min_kg)
        i.fail(i.field("mass_max_kg"), "must be >= mass_min_kg");
      // The box the stones are cut from (stone_generator.hpp): half-extent ratios to the long axis.
      auto ratio_range = [&](const char* key, double& lo, double& hi) {
        const auto range = i.unit_range(key, Eigen::Vector2d(lo, hi));
        lo = range[0];
        hi = range[1];
      };
      ratio_range("middle_axis_ratio", spec.shape.middle_ratio_min, spec.shape.middle_ratio_max);
      ratio_range("short_axis_ratio", spec.shape.short_ratio_min, spec.shape.short_ratio_max);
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
    if (spec.radius_max_m <= spec.radius_min_m)
      s->fail(s->field("radius_max_m"), "must be > radius_min_m");
    spec.angle_min_rad = deg(s->get_or<double>("angle_min_deg", 60.0));
    spec.angle_max_rad = deg(s->get_or<double>("angle_max_deg", 300.0));
    if (spec.angle_max_rad <= spec.angle_min_rad)
      s->fail(s->field("angle_max_deg"), "must be > angle_min_deg");
    spec.min_spacing_m = s->non_negative("min_spacing_m", spec.min_spacing_m);
    spec.seed = s->get_or<std::uint64_t>("seed", spec.seed);
    s->finish();
  }
  if (auto s = top.optional_map("sensors")) {
    auto& spec = site.sensors;
    spec.lidar_range_noise_m = s->non_negative("lidar_range_noise_m", spec.lidar_range_noise_m);
    spec.pose_noise_position_m =
        s->non_negative("pose_noise_position_m", spec.pose_noise_position_m);
    spec.pose_noise_yaw_rad =
        deg(s->non_negative("pose_noise_yaw_deg", spec.pose_noise_yaw_rad * 180.0 / M_PI));
    spec.seed = s->get_or<std::uint64_t>("seed", spec.seed);
    s->finish();
  }
  // Sections other modules own are carried as YAML text and validated by them at start-up.
  auto carry_section = [&top](const char* key, std::string& text) {
    if (!top.has(key)) {
      top.raw(key);  // marks the optional key as known
      return;
    }
    YAML::Emitter out;
    YAML::Node section;
    section[key] = top.raw(key);
    out << section;
    text = out.c_str();
  };
  carry_section("perception", site.perception_yaml);
  carry_section("planner", site.planner_yaml);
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
        const double x = origin.x() + spec.cell_size_m * double(i),
                     y = origin.y() + spec.cell_size_m * double(j);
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
  const auto uncovered =
      std::count_if(heights.begin(), heights.end(), [](double h) { return std::isnan(h); });
  if (uncovered > 0) {
    throw SiteError(spec.mesh_file.string() + ": terrain mesh does not cover the terrain area (" +
                    std::to_string(uncovered) + " of " + std::to_string(heights.size()) +
                    " grid samples uncovered)");
  }
  return Heightfield(origin, spec.cell_size_m, columns, rows, std::move(heights));
}

StoneGeneratorSettings generator_settings(const InventorySpec& spec) {
  StoneGeneratorSettings settings;
  settings.count = spec.count;
  settings.seed = spec.seed;
  settings.mass_min_kg = spec.mass_min_kg;
  settings.mass_max_kg = spec.mass_max_kg;
  settings.density_kg_m3 = spec.density_kg_m3;
  settings.shape = spec.shape;
  return settings;
}

std::vector<Stone> build_inventory(const InventorySpec& spec) {
  if (spec.kind == InventorySpec::Kind::kGenerated)
    return generate_stones(generator_settings(spec));
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(spec.directory)) {
    auto ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    if (entry.is_regular_file() && (ext == ".ply" || ext == ".obj")) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  if (spec.count > 0 && files.size() > spec.count) files.resize(spec.count);
  if (files.empty())
    throw SiteError(spec.directory.string() +
                    ": no .ply or .obj meshes in the inventory directory");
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

namespace {

// One horizontal section of a face mesh: an open polyline in xy, oriented so that the walker
// (going along the wall) has the face's outward normals on the left for the left face and on the
// right for the right face.
struct Section {
  std::vector<Eigen::Vector2d> points;
};

// Sections a welded face mesh at height z; throws (via `fail`) unless the section is one open chain
// with consistently oriented normals.
template <typename Fail>
Section section_at(const TriangleMesh& mesh, double z, int side, const Fail& fail) {
  std::unordered_map<std::uint64_t, int> node_of_edge;
  std::vector<Eigen::Vector2d> node_point;
  struct Link {
    int from, to;  // oriented along the walking direction (by the triangle's normal)
  };
  std::vector<Link> links;
  const auto node = [&](std::int32_t a, std::int32_t b) {
    const auto lo = std::uint64_t(std::min(a, b)), hi = std::uint64_t(std::max(a, b));
    const auto [it, inserted] = node_of_edge.emplace((lo << 32) | hi, int(node_point.size()));
    if (inserted) {
      const Vector3 &p = mesh.vertices[std::size_t(a)], &q = mesh.vertices[std::size_t(b)];
      const double t = (z - p.z()) / (q.z() - p.z());
      node_point.push_back((p + t * (q - p)).head<2>());
    }
    return it->second;
  };
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& face = mesh.faces[f];
    int crossing[2], count = 0;
    for (int e = 0; e < 3; ++e) {
      const std::int32_t a = face[std::size_t(e)], b = face[std::size_t((e + 1) % 3)];
      const bool above_a = mesh.vertices[std::size_t(a)].z() >= z,
                 above_b = mesh.vertices[std::size_t(b)].z() >= z;
      if (above_a != above_b && count < 2) crossing[count++] = node(a, b);
    }
    if (count != 2) continue;
    const Vector3 normal = mesh.face_normal(f);
    Eigen::Vector2d along(normal.y(), -normal.x());  // normal on the left of `along`
    if (side == 1) along = -along;
    const Eigen::Vector2d d =
        node_point[std::size_t(crossing[1])] - node_point[std::size_t(crossing[0])];
    links.push_back(d.dot(along) >= 0.0 ? Link{crossing[0], crossing[1]}
                                        : Link{crossing[1], crossing[0]});
  }
  const auto nodes = node_point.size();
  if (links.empty()) fail("does not reach z = " + fmt(z) + " m (no section there)");
  std::vector<std::vector<std::size_t>> at_node(nodes);
  for (std::size_t l = 0; l < links.size(); ++l) {
    for (int end : {links[l].from, links[l].to}) {
      at_node[std::size_t(end)].push_back(l);
      if (at_node[std::size_t(end)].size() > 2)
        fail("is not a single sheet: its section at z = " + fmt(z) + " m branches at " +
             fmt(node_point[std::size_t(end)]) + " (non-manifold edge)");
    }
  }
  // Connected pieces, and the chain's ends.
  std::vector<int> piece(nodes, -1);
  int pieces = 0;
  for (std::size_t start = 0; start < nodes; ++start) {
    if (piece[start] >= 0) continue;
    std::vector<std::size_t> stack{start};
    piece[start] = pieces;
    while (!stack.empty()) {
      const auto v = stack.back();
      stack.pop_back();
      for (auto l : at_node[v]) {
        for (int w : {links[l].from, links[l].to}) {
          if (piece[std::size_t(w)] < 0) {
            piece[std::size_t(w)] = pieces;
            stack.push_back(std::size_t(w));
          }
        }
      }
    }
    ++pieces;
  }
  if (pieces > 1)
    fail("is not a single sheet: its section at z = " + fmt(z) + " m has " +
         std::to_string(pieces) + " separate pieces");
  std::size_t first = nodes;
  for (std::size_t v = 0; v < nodes && first == nodes; ++v)
    if (at_node[v].size() == 1) first = v;
  if (first == nodes)
    fail("is not a face sheet: its section at z = " + fmt(z) + " m is a closed loop around " +
         fmt(node_point[0]));
  // Walk the chain from one end, counting links walked forwards and backwards.
  Section section;
  std::vector<bool> used(links.size(), false);
  std::size_t v = first, forwards = 0, backwards = 0;
  section.points.push_back(node_point[v]);
  while (true) {
    std::size_t next_link = links.size();
    for (auto l : at_node[v])
      if (!used[l]) next_link = l;
    if (next_link == links.size()) break;
    used[next_link] = true;
    const auto& link = links[next_link];
    const bool forward = std::size_t(link.from) == v;
    const std::size_t w = std::size_t(forward ? link.to : link.from);
    if ((node_point[w] - node_point[v]).norm() > 1e-9) (forward ? forwards : backwards)++;
    v = w;
    section.points.push_back(node_point[v]);
  }
  if (forwards > 0 && backwards > 0)
    fail("is not consistently oriented: its normals flip along its section at z = " + fmt(z) +
         " m");
  if (backwards > 0) std::reverse(section.points.begin(), section.points.end());
  return section;
}

double section_length(const Section& s) {
  double length = 0.0;
  for (std::size_t i = 1; i < s.points.size(); ++i)
    length += (s.points[i] - s.points[i - 1]).norm();
  return length;
}

// The point at arc length `u` along a section and the unit walking direction there.
std::pair<Eigen::Vector2d, Eigen::Vector2d> section_point(const Section& s, double u) {
  for (std::size_t i = 1; i < s.points.size(); ++i) {
    const Eigen::Vector2d d = s.points[i] - s.points[i - 1];
    const double length = d.norm();
    if (length < 1e-12) continue;
    if (u <= length || i + 1 == s.points.size())
      return {s.points[i - 1] + d * std::min(u / length, 1.0), d / length};
    u -= length;
  }
  return {s.points.front(), Eigen::Vector2d::UnitX()};
}

// Signed distance along `direction` from p to the nearest crossing of the other section, and the
// other section's walking direction there; nullopt when the line misses it.
std::optional<std::pair<double, Eigen::Vector2d>> gap_along(const Eigen::Vector2d& p,
                                                            const Eigen::Vector2d& direction,
                                                            const Section& other) {
  std::optional<std::pair<double, Eigen::Vector2d>> best;
  for (std::size_t i = 1; i < other.points.size(); ++i) {
    const Eigen::Vector2d a = other.points[i - 1], d = other.points[i] - a;
    const double denom = cross2(direction, d);
    if (std::abs(denom) < 1e-12 * std::max(d.norm(), 1e-12)) continue;
    const Eigen::Vector2d w = a - p;
    const double lambda = cross2(w, d) / denom, t = cross2(w, direction) / denom;
    if (t < -1e-9 || t > 1 + 1e-9) continue;
    if (!best || std::abs(lambda) < std::abs(best->first))
      best = std::make_pair(lambda, d.normalized());
  }
  return best;
}

// A mesh wall's two faces must enclose a volume: each is a single sheet spanning the wall's height,
// and at every sampled height and position the left face (its outward normals define the walking
// direction) lies on the left of the right face with a positive gap, the right face's normals
// pointing away from it, and vice versa.
void check_mesh_faces(const WallSpec& spec, const TriangleMesh (&faces)[2],
                      const Heightfield& terrain) {
  const char* names[2] = {"left", "right"};
  const std::string pair =
      spec.face_mesh_files[0].string() + ", " + spec.face_mesh_files[1].string();
  const auto fail_pair = [&](const std::string& what) {
    throw SiteError("wall.face_files: [" + pair + "] do not enclose a volume: " + what);
  };
  Aabb box;
  for (int side = 0; side < 2; ++side) {
    if (faces[side].faces.empty())
      throw SiteError("wall.face_files: " + spec.face_mesh_files[side].string() + ": the " +
                      names[side] + " face mesh has no triangles");
    box.extend(faces[side].bounds());
  }
  const Eigen::Vector2d middle = 0.5 * (box.min + box.max).head<2>();
  const double base_z = terrain.height_at(middle.x(), middle.y());
  const double top_z = base_z + spec.height_m;
  const double tolerance = 0.05;
  Section sections[2];
  const int levels = std::max(4, int(std::ceil(spec.height_m / 0.25)));
  std::vector<TriangleMesh> welded(2);
  for (int side = 0; side < 2; ++side) {
    const auto fail = [&](const std::string& what) {
      throw SiteError("wall.face_files: " + spec.face_mesh_files[side].string() + ": the " +
                      names[side] + " face " + what);
    };
    const auto bounds = faces[side].bounds();
    if (bounds.min.z() > base_z + tolerance || bounds.max.z() < top_z - tolerance)
      fail("spans z = " + fmt(bounds.min.z()) + " to " + fmt(bounds.max.z()) +
           " m but must cover the wall's height, z = " + fmt(base_z) + " (the terrain at " +
           fmt(middle) + ") to " + fmt(top_z) + " m (height_m " + fmt(spec.height_m) + ")");
    welded[std::size_t(side)] = faces[side];
    weld_vertices(welded[std::size_t(side)], 1e-7);
  }
  for (int level = 0; level < levels; ++level) {
    const double z = base_z + spec.height_m * (level + 0.5) / levels;
    for (int side = 0; side < 2; ++side) {
      sections[side] = section_at(welded[std::size_t(side)], z, side, [&](const std::string& what) {
        throw SiteError("wall.face_files: " + spec.face_mesh_files[side].string() + ": the " +
                        names[side] + " face " + what);
      });
    }
    for (int side = 0; side < 2; ++side) {
      const Section& here = sections[side];
      const Section& there = sections[1 - side];
      const double length = section_length(here);
      if (length < 1e-6)
        fail_pair("the " + std::string(names[side]) + " face's section at z = " + fmt(z) +
                  " m has no length");
      const int samples = std::max(8, int(std::ceil(length / 0.25)));
      for (int k = 0; k < samples; ++k) {
        const double u = length * (k + 0.5) / samples;
        const auto [p, t] = section_point(here, u);
        // Towards the other face: right of the walker from the left face, left from the right face.
        const Eigen::Vector2d inward = side == 0 ? Eigen::Vector2d(-rot90(t)) : rot90(t);
        const std::string where = "at z = " + fmt(z) + " m, " + fmt(u) + " m along the " +
                                  names[side] + " face " + fmt(p);
        const auto hit = gap_along(p, inward, there);
        if (!hit) fail_pair(where + " there is no " + names[1 - side] + " face opposite");
        const double gap = hit->first;
        if (gap <= 1e-3)
          fail_pair(where + " the gap to the " + names[1 - side] + " face is " + fmt(gap) +
                    " m (must be > 0): the " + names[0] + " face must lie on the left of the " +
                    names[1] + " face (faces swapped or crossing?)");
        // The other face's outward normal must point away from this face.
        const Eigen::Vector2d other_outward =
            side == 0 ? Eigen::Vector2d(-rot90(hit->second)) : rot90(hit->second);
        if (other_outward.dot(inward) <= 0.0)
          fail_pair(where + " the " + names[1 - side] + " face (gap " + fmt(gap) +
                    " m) has its normals pointing towards the " + names[side] +
                    " face (flipped, or faces swapped?)");
      }
    }
  }
}

}  // namespace

TargetWall build_target_wall(const WallSpec& spec, const Heightfield& terrain) {
  TargetWall wall;
  if (spec.kind == WallSpec::Kind::kMesh) {
    for (int i = 0; i < 2; ++i) wall.faces[i] = read_mesh(spec.face_mesh_files[i]);
    check_mesh_faces(spec, wall.faces, terrain);
    return wall;
  }
  if (const auto problem = centreline_problem(spec))
    throw SiteError("wall.centreline_m[" + std::to_string(problem->index) + "]: " + problem->what);
  // Base height: the terrain at the centreline's mid-length point; faces reach 0.3 m below it so
  // that they cut through rough terrain everywhere.
  const auto& line = spec.centreline_m;
  const Eigen::Vector2d middle = 0.5 * (line.front() + line.back());
  const double base_z = terrain.height_at(middle.x(), middle.y());
  const double bottom_z = base_z - 0.3;
  const double top_z = base_z + spec.height_m;
  const double step = 0.25;
  // Each face is its mitred offset polyline (corners where the offset lines of adjacent segments
  // meet), each offset segment sampled in as many pieces as its centreline segment (about `step`).
  const auto mitre = mitre_vectors(line);
  std::vector<int> pieces(line.size() - 1);
  std::int32_t n = 1;
  for (std::size_t s = 0; s + 1 < line.size(); ++s) {
    pieces[s] = std::max<int>(1, int(std::ceil((line[s + 1] - line[s]).norm() / step)));
    n += pieces[s];
  }
  const auto levels = std::max<int>(2, int(std::ceil((top_z - bottom_z) / step)) + 1);
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;
    TriangleMesh& face = wall.faces[side];
    for (int level = 0; level < levels; ++level) {
      const double z = bottom_z + (top_z - bottom_z) * double(level) / (levels - 1);
      const double t = std::clamp((z - base_z) / spec.height_m, 0.0, 1.0);
      const double half_width =
          0.5 * (spec.base_width_m + (spec.top_width_m - spec.base_width_m) * t);
      for (std::size_t s = 0; s + 1 < line.size(); ++s) {
        const Eigen::Vector2d a = line[s] + sign * half_width * mitre[s];
        const Eigen::Vector2d b = line[s + 1] + sign * half_width * mitre[s + 1];
        for (int k = (s == 0 ? 0 : 1); k <= pieces[s]; ++k) {
          const Eigen::Vector2d p = a + (b - a) * (double(k) / pieces[s]);
          face.vertices.emplace_back(p.x(), p.y(), z);
        }
      }
    }
    for (int level = 0; level + 1 < levels; ++level) {
      for (std::int32_t k = 0; k + 1 < n; ++k) {
        const std::int32_t a = level * n + k, b = a + 1, c = a + n, d = c + 1;
        face.faces.push_back({a, c, d});
        face.faces.push_back({a, d, b});
      }
    }
    // The winding (a, c, d) faces one way or the other depending on the side: flip to outward.
    const Vector3 normal = face.face_normal(0);
    const Eigen::Vector2d outward = sign * rot90((line[1] - line[0]).normalized());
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
    for (const auto& v : stones[s].mesh.vertices)
      radius[s] = std::max(radius[s], v.head<2>().norm());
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
        throw SiteError(site.source.string() + ": staging: the area (radius " +
                        std::to_string(staging.radius_min_m) + "-" +
                        std::to_string(staging.radius_max_m) + " m) cannot hold all " +
                        std::to_string(stones.size()) + " stones with " +
                        std::to_string(staging.min_spacing_m) + " m spacing (placed " +
                        std::to_string(s) + ")");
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
      xy_base =
          (row_radius + radial_jitter) * Eigen::Vector2d(std::cos(candidate), std::sin(candidate));
      angle = candidate;
      const Eigen::Vector2d xy_site =
          (site_T_base * Vector3(xy_base.x(), xy_base.y(), 0.0)).head<2>();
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
                     Eigen::AngleAxisd(flip ? M_PI : 0.0, Vector3::UnitX()))
                        .toRotationMatrix();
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

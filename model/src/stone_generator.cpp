#include "drystone/model/stone_generator.hpp"

#include "drystone/model/errors.hpp"
#include "drystone/model/mesh_io.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <stdexcept>

namespace drystone::model {
namespace {

// SplitMix64: decorrelates per-stone seeds derived from (seed, index).
std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t index) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ull * (index + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

TriangleMesh icosphere(int level) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  TriangleMesh mesh;
  mesh.vertices = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                   {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (auto& v : mesh.vertices) v.normalize();
  mesh.faces = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<std::int32_t, std::int32_t>, std::int32_t> midpoint;
    auto mid = [&](std::int32_t a, std::int32_t b) {
      const auto key = std::minmax(a, b);
      auto it = midpoint.find(key);
      if (it != midpoint.end()) return it->second;
      const auto index = static_cast<std::int32_t>(mesh.vertices.size());
      mesh.vertices.push_back((mesh.vertices[a] + mesh.vertices[b]).normalized());
      midpoint.emplace(key, index);
      return index;
    };
    std::vector<Face> faces;
    faces.reserve(mesh.faces.size() * 4);
    for (const auto& f : mesh.faces) {
      const auto ab = mid(f[0], f[1]), bc = mid(f[1], f[2]), ca = mid(f[2], f[0]);
      faces.push_back({f[0], ab, ca});
      faces.push_back({f[1], bc, ab});
      faces.push_back({f[2], ca, bc});
      faces.push_back({ab, bc, ca});
    }
    mesh.faces = std::move(faces);
  }
  return mesh;
}

Vector3 random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Vector3 v;
  do {
    v = Vector3(normal(rng), normal(rng), normal(rng));
  } while (v.norm() < 1e-9);
  return v.normalized();
}

double beta_sample(std::mt19937_64& rng, double a, double b) {
  std::gamma_distribution<double> ga(a, 1.0), gb(b, 1.0);
  const double x = ga(rng), y = gb(rng);
  return x / (x + y);
}

}  // namespace

void StoneShapeRanges::validate() const {
  auto check = [](const char* name, double lo, double hi) {
    if (!(lo > 0.0 && lo <= hi && hi <= 1.0))
      throw std::invalid_argument(std::string(name) + " must satisfy 0 < min <= max <= 1 (got [" +
                                  std::to_string(lo) + ", " + std::to_string(hi) + "])");
  };
  check("middle axis ratio", middle_ratio_min, middle_ratio_max);
  check("short axis ratio", short_ratio_min, short_ratio_max);
}

void StoneGeneratorSettings::validate() const {
  shape.validate();
  if (count == 0) throw std::invalid_argument("count must be at least 1");
  if (!(mass_min_kg > 0.0))
    throw std::invalid_argument("mass-min must be > 0 kg (got " + std::to_string(mass_min_kg) +
                                ")");
  if (!(mass_max_kg >= mass_min_kg))
    throw std::invalid_argument("mass-max (" + std::to_string(mass_max_kg) +
                                " kg) must be >= mass-min (" + std::to_string(mass_min_kg) +
                                " kg)");
  if (!(density_kg_m3 > 0.0))
    throw std::invalid_argument("density must be > 0 kg/m3 (got " + std::to_string(density_kg_m3) +
                                ")");
  if (subdivision_level < 1 || subdivision_level > 6)
    throw std::invalid_argument("subdivision level must be in [1, 6] (got " +
                                std::to_string(subdivision_level) + ")");
}

Stone generate_stone(std::string id, double mass_kg, std::uint64_t seed, double density, int level,
                     const StoneShapeRanges& shape) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  auto uniform = [&](double lo, double hi) { return lo + (hi - lo) * unit(rng); };

  // Box of random aspect ratio: quarry blocks range from cubic to slab-like.
  // The short ratio is drawn first: the stones generated before the ranges were settings drew
  // them as constructor arguments, which GCC evaluates right to left, and stay the same stones.
  const double short_ratio = uniform(shape.short_ratio_min, shape.short_ratio_max);
  const double middle = uniform(shape.middle_ratio_min, shape.middle_ratio_max);
  const Vector3 half(1.0, middle, short_ratio);
  struct Plane {
    Vector3 normal;
    double offset;
  };
  std::vector<Plane> planes;
  // Six box faces, each tilted up to ~14 degrees and pulled in a little: flat-ish, not parallel.
  for (int axis = 0; axis < 3; ++axis) {
    for (double sign : {-1.0, 1.0}) {
      Vector3 n = Vector3::Zero();
      n[axis] = sign;
      n = (n + 0.25 * uniform(0.0, 1.0) * random_unit(rng)).normalized();
      const double support = half.cwiseProduct(n.cwiseAbs()).sum();
      planes.push_back({n, support * uniform(0.88, 1.0)});
    }
  }
  // Corner cuts: planes at random directions cutting the ellipsoid-ish corners off.
  const int cuts = 3 + static_cast<int>(unit(rng) * 6.0);
  for (int c = 0; c < cuts; ++c) {
    const Vector3 n = random_unit(rng);
    const double ellipsoid_support = half.cwiseProduct(n).norm();
    planes.push_back({n, ellipsoid_support * uniform(0.9, 1.08)});
  }
  // p-norm smooth minimum: p around 12 gives edges rounded over ~10% of the size, p around 28
  // sharper arrises.
  const double p = uniform(12.0, 28.0);
  // Surface noise: a few random low-frequency spherical waves.
  struct Wave {
    Vector3 direction;
    double frequency, phase, amplitude;
  };
  std::vector<Wave> waves;
  for (int w = 0; w < 8; ++w) {
    waves.push_back(
        {random_unit(rng), uniform(2.0, 7.0), uniform(0.0, 2.0 * M_PI), uniform(0.004, 0.014)});
  }

  TriangleMesh mesh = icosphere(level);
  for (auto& v : mesh.vertices) {
    const Vector3 d = v;  // unit direction
    double sum = 0.0;
    for (const auto& plane : planes) {
      const double s = plane.normal.dot(d) / plane.offset;
      if (s > 0.0) sum += std::pow(s, p);
    }
    double radius = std::pow(sum, -1.0 / p);
    double noise = 0.0;
    for (const auto& wave : waves)
      noise += wave.amplitude * std::sin(wave.frequency * wave.direction.dot(d) + wave.phase);
    radius *= 1.0 + noise;
    v = radius * d;
  }
  // Scale to the exact mass.
  const double target_volume = mass_kg / density;
  const double volume = signed_volume(mesh);
  mesh.scale(std::cbrt(target_volume / volume));
  return make_stone(std::move(id), std::move(mesh), density);
}

Stone generate_stone_at(const StoneGeneratorSettings& settings, std::size_t index) {
  const std::uint64_t stone_seed = mix_seed(settings.seed, index);
  std::mt19937_64 mass_rng(mix_seed(stone_seed, 0xA55));
  // Beta(2, 2.97): mean fraction 0.402 -> 760 kg for 230-1548 kg, unimodal, bounded.
  const double mass = settings.mass_min_kg + (settings.mass_max_kg - settings.mass_min_kg) *
                                                 beta_sample(mass_rng, 2.0, 2.97);
  char id[64];
  std::snprintf(id, sizeof id, "%s%03zu", settings.id_prefix.c_str(), index);
  return generate_stone(id, mass, stone_seed, settings.density_kg_m3, settings.subdivision_level,
                        settings.shape);
}

std::vector<Stone> generate_stones(const StoneGeneratorSettings& settings) {
  settings.validate();
  std::vector<Stone> stones;
  stones.reserve(settings.count);
  for (std::size_t i = 0; i < settings.count; ++i) stones.push_back(generate_stone_at(settings, i));
  return stones;
}

std::vector<InventoryEntry> write_inventory(const std::filesystem::path& directory,
                                            const std::vector<Stone>& stones) {
  std::filesystem::create_directories(directory);
  std::vector<InventoryEntry> entries;
  nlohmann::json doc;
  doc["format"] = "drystone-inventory";
  doc["version"] = 1;
  doc["frame"] = "canonical (centroid at origin, principal axes along x, y, z)";
  doc["stones"] = nlohmann::json::array();
  for (const auto& stone : stones) {
    InventoryEntry entry{stone.id,        stone.id + ".ply",
                         stone.mass(),    stone.mass_properties.volume,
                         stone.extents(), stone.density_kg_m3};
    write_ply(directory / entry.file, stone.mesh);
    doc["stones"].push_back(
        {{"id", entry.id},
         {"file", entry.file.string()},
         {"mass_kg", entry.mass_kg},
         {"volume_m3", entry.volume_m3},
         {"density_kg_m3", entry.density_kg_m3},
         {"extents_m", {entry.extents_m.x(), entry.extents_m.y(), entry.extents_m.z()}}});
    entries.push_back(entry);
  }
  write_file_atomically(directory / "inventory.json", doc.dump(2) + "\n");
  return entries;
}

std::vector<Stone> read_inventory(const std::filesystem::path& directory) {
  const auto path = directory / "inventory.json";
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open inventory");
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw InputError(path.string() + ": not valid JSON: " + e.what());
  }
  if (!doc.contains("stones") || !doc["stones"].is_array())
    throw InputError(path.string() + ": field 'stones' missing or not a list");
  std::vector<Stone> stones;
  std::size_t index = 0;
  for (const auto& row : doc["stones"]) {
    const std::string where = path.string() + ": stones[" + std::to_string(index++) + "]";
    if (!row.is_object() || !row.contains("id") || !row["id"].is_string())
      throw InputError(where + ": field 'id' missing or not a string");
    if (!row.contains("file") || !row["file"].is_string())
      throw InputError(where + ": field 'file' missing or not a string");
    const double density = row.value("density_kg_m3", kGneissDensity_kg_m3);
    if (!(density > 0.0)) throw InputError(where + ": field 'density_kg_m3' must be > 0");
    auto mesh = read_mesh(directory / row["file"].get<std::string>());
    try {
      stones.push_back(make_stone(row["id"].get<std::string>(), std::move(mesh), density));
    } catch (const std::invalid_argument& e) {
      throw InputError(where + ": " + e.what());
    }
  }
  return stones;
}

}  // namespace drystone::model

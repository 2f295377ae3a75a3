#include "drystone/planner/wall_metrics.hpp"

#include "drystone/model/assert.hpp"
#include "drystone/model/errors.hpp"
#include "drystone/model/raycast.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <string>
#include <unordered_map>
#include <utility>

namespace drystone::planner {
namespace {

using model::Aabb;
using model::Vector3;

// ---- face sampling ---------------------------------------------------------------------------

// One piece of a plane section: it crosses two edges of one triangle. Edge keys identify the
// crossing points shared with the neighbouring triangles, which is how pieces chain up.
struct SectionPiece {
  std::uint64_t key[2];
  Vector3 point[2];
  std::int32_t face;
};

std::uint64_t edge_key(std::int32_t a, std::int32_t b) {
  if (a > b) std::swap(a, b);
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(a)) << 32) |
         static_cast<std::uint32_t>(b);
}

std::vector<SectionPiece> section_pieces(const model::TriangleMesh& mesh, double z) {
  std::vector<SectionPiece> pieces;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& tri = mesh.faces[f];
    // A vertex on the plane counts as above: every triangle then has 0 or 2 crossing edges.
    bool above[3];
    for (int k = 0; k < 3; ++k) above[k] = mesh.vertices[tri[k]].z() >= z;
    if (above[0] == above[1] && above[1] == above[2]) continue;
    SectionPiece piece{};
    piece.face = static_cast<std::int32_t>(f);
    int found = 0;
    for (int k = 0; k < 3 && found < 2; ++k) {
      const int a = tri[k], b = tri[(k + 1) % 3];
      if (above[k] == above[(k + 1) % 3]) continue;
      const Vector3& va = mesh.vertices[a];
      const Vector3& vb = mesh.vertices[b];
      const double t = (z - va.z()) / (vb.z() - va.z());
      piece.key[found] = edge_key(a, b);
      piece.point[found] = va + t * (vb - va);
      ++found;
    }
    pieces.push_back(piece);
  }
  return pieces;
}

struct Polyline {
  std::vector<Vector3> points;
  std::vector<std::int32_t> faces;  // faces[i]: triangle of the piece points[i] -> points[i + 1]
};

// Chains section pieces into polylines: open ones from their ends first (lowest piece index
// first, for determinism), then closed loops.
std::vector<Polyline> chain_pieces(const std::vector<SectionPiece>& pieces) {
  std::unordered_map<std::uint64_t, std::vector<std::size_t>> by_key;
  for (std::size_t i = 0; i < pieces.size(); ++i)
    for (int e = 0; e < 2; ++e) by_key[pieces[i].key[e]].push_back(i);
  std::vector<bool> used(pieces.size(), false);
  std::vector<Polyline> lines;
  auto walk = [&](std::size_t start, int start_end) {
    Polyline line;
    std::size_t current = start;
    int entry = start_end;
    line.points.push_back(pieces[current].point[entry]);
    while (true) {
      used[current] = true;
      const int exit = 1 - entry;
      line.points.push_back(pieces[current].point[exit]);
      line.faces.push_back(pieces[current].face);
      const std::uint64_t key = pieces[current].key[exit];
      std::size_t next = pieces.size();
      for (std::size_t candidate : by_key[key])
        if (!used[candidate]) {
          next = candidate;
          break;
        }
      if (next == pieces.size()) break;
      entry = pieces[next].key[0] == key ? 0 : 1;
      current = next;
    }
    lines.push_back(std::move(line));
  };
  for (std::size_t i = 0; i < pieces.size(); ++i) {
    if (used[i]) continue;
    for (int e = 0; e < 2; ++e) {
      if (!used[i] && by_key[pieces[i].key[e]].size() == 1) walk(i, e);
    }
  }
  for (std::size_t i = 0; i < pieces.size(); ++i)
    if (!used[i]) walk(i, 0);
  return lines;
}

void sample_polyline(const Polyline& line, const model::TriangleMesh& mesh, double spacing,
                     std::vector<FaceSample>& out) {
  double next = 0.5 * spacing;  // arc length of the next sample
  double start = 0.0;           // arc length at the current piece's first point
  for (std::size_t i = 0; i + 1 < line.points.size(); ++i) {
    const Vector3 a = line.points[i], b = line.points[i + 1];
    const double length = (b - a).norm();
    if (length > 0.0) {
      const Vector3 inward = -mesh.face_normal(static_cast<std::size_t>(line.faces[i]));
      while (next <= start + length) {
        const double t = (next - start) / length;
        if (inward.squaredNorm() > 0.0) out.push_back({a + t * (b - a), inward});
        next += spacing;
      }
    }
    start += length;
  }
}

// ---- small helpers ---------------------------------------------------------------------------

void require_positive(double value, const char* name) {
  if (!(value > 0.0) || !std::isfinite(value))
    throw InputError(std::string("MetricsSettings.") + name + ": must be > 0 (got " +
                     std::to_string(value) + ")");
}

DeviationStats stats_of(std::vector<double> values) {
  DeviationStats s;
  if (values.empty()) return s;
  s.p50 = percentile(values, 0.50);
  s.p95 = percentile(values, 0.95);
  s.max = *std::max_element(values.begin(), values.end());
  return s;
}

// Nearest face sample in the horizontal plane, on a bucket grid: the between-the-faces test only
// needs a direction across the wall, and the nearest sample's inward normal gives it.
class SampleGrid {
 public:
  SampleGrid(const std::vector<FaceSample>& samples, double cell) : samples_(samples), cell_(cell) {
    for (std::size_t i = 0; i < samples.size(); ++i) {
      const auto [ix, iy] = cell_of(samples[i].point.x(), samples[i].point.y());
      min_ix_ = std::min(min_ix_, ix), max_ix_ = std::max(max_ix_, ix);
      min_iy_ = std::min(min_iy_, iy), max_iy_ = std::max(max_iy_, iy);
      buckets_[key(ix, iy)].push_back(i);
    }
  }

  /// Index of the nearest sample within `max_distance` (horizontally), or samples.size().
  std::size_t nearest(double x, double y, double max_distance) const {
    const auto [cx, cy] = cell_of(x, y);
    const std::int64_t max_ring =
        std::min<std::int64_t>(static_cast<std::int64_t>(std::ceil(max_distance / cell_)) + 1,
                               std::max({std::abs(cx - min_ix_), std::abs(cx - max_ix_),
                                         std::abs(cy - min_iy_), std::abs(cy - max_iy_)}));
    double best = max_distance;
    std::size_t best_index = samples_.size();
    const auto visit = [&](std::int64_t ix, std::int64_t iy) {
      const auto it = buckets_.find(key(ix, iy));
      if (it == buckets_.end()) return;
      for (std::size_t i : it->second) {
        const double d = std::hypot(samples_[i].point.x() - x, samples_[i].point.y() - y);
        if (d < best) best = d, best_index = i;
      }
    };
    for (std::int64_t ring = 0; ring <= max_ring; ++ring) {
      // Every sample in this ring or beyond lies at least (ring - 1) cells away.
      if (best < (static_cast<double>(ring) - 1.0) * cell_) break;
      if (ring == 0) {
        visit(cx, cy);
        continue;
      }
      for (std::int64_t ix = cx - ring; ix <= cx + ring; ++ix)
        visit(ix, cy - ring), visit(ix, cy + ring);
      for (std::int64_t iy = cy - ring + 1; iy < cy + ring; ++iy)
        visit(cx - ring, iy), visit(cx + ring, iy);
    }
    return best_index;
  }

 private:
  std::pair<std::int64_t, std::int64_t> cell_of(double x, double y) const {
    return {static_cast<std::int64_t>(std::floor(x / cell_)),
            static_cast<std::int64_t>(std::floor(y / cell_))};
  }
  static std::uint64_t key(std::int64_t ix, std::int64_t iy) {
    return (static_cast<std::uint64_t>(ix) << 32) ^ static_cast<std::uint32_t>(iy);
  }
  const std::vector<FaceSample>& samples_;
  double cell_;
  std::int64_t min_ix_{std::numeric_limits<std::int64_t>::max()};
  std::int64_t max_ix_{std::numeric_limits<std::int64_t>::min()};
  std::int64_t min_iy_{std::numeric_limits<std::int64_t>::max()};
  std::int64_t max_iy_{std::numeric_limits<std::int64_t>::min()};
  std::unordered_map<std::uint64_t, std::vector<std::size_t>> buckets_;
};

// Lattice index of the first and one-past-last cell centre (k + 1/2) * s inside [lo, hi).
std::pair<std::int64_t, std::int64_t> centre_range(double lo, double hi, double s) {
  const auto first = static_cast<std::int64_t>(std::ceil(lo / s - 0.5));
  const auto end = static_cast<std::int64_t>(std::ceil(hi / s - 0.5));
  return {first, std::max(first, end)};
}

// Nearly vertical parity rays: tilted so that they never run inside a vertical stone face or
// through a column of coincident box edges; three tilts in case one grazes a vertex.
constexpr double kParityTilts[3][2] = {{3.1e-4, 7.3e-4}, {-6.7e-4, 2.9e-4}, {1.3e-4, -8.9e-4}};
constexpr double kCrossingEpsilon_m = 1e-5;  // crossings closer than this are one (shared edge)
constexpr int kMaxCrossings = 256;
// Lattice columns farther than this (horizontally) from every face sample are outside the wall:
// bounds the nearest-sample search for lattice columns far from a diagonal or curved wall.
constexpr double kMaxAcrossSearch_m = 5.0;

}  // namespace

double percentile(std::span<const double> values, double q) {
  if (values.empty()) return 0.0;
  std::vector<double> sorted(values.begin(), values.end());
  std::sort(sorted.begin(), sorted.end());
  const double position = std::clamp(q, 0.0, 1.0) * static_cast<double>(sorted.size() - 1);
  const auto below = static_cast<std::size_t>(std::floor(position));
  const std::size_t above = std::min(below + 1, sorted.size() - 1);
  const double t = position - static_cast<double>(below);
  return sorted[below] + t * (sorted[above] - sorted[below]);
}

std::vector<FaceSample> sample_target_face(const model::TriangleMesh& face, double spacing_m) {
  if (!(spacing_m > 0.0) || !std::isfinite(spacing_m))
    throw InputError("sample_target_face: spacing must be > 0 (got " + std::to_string(spacing_m) +
                     ")");
  if (face.empty()) throw InputError("sample_target_face: the target face mesh has no faces");
  model::TriangleMesh mesh = face;
  model::weld_vertices(mesh, 1e-7);
  const Aabb bounds = mesh.bounds();
  std::vector<FaceSample> samples;
  const auto [first, end] = centre_range(bounds.min.z(), bounds.max.z(), spacing_m);
  for (std::int64_t k = first; k < end; ++k) {
    const double z = (static_cast<double>(k) + 0.5) * spacing_m;
    for (const Polyline& line : chain_pieces(section_pieces(mesh, z)))
      sample_polyline(line, mesh, spacing_m, samples);
  }
  return samples;
}

WallMetrics measure_wall(const model::WallSpec& spec, const model::TargetWall& target,
                         const model::Heightfield& terrain,
                         std::span<const physics::PlacedStone> placed,
                         const MetricsSettings& settings) {
  require_positive(settings.face_grid_m, "face_grid_m");
  require_positive(settings.ray_start_outside_m, "ray_start_outside_m");
  require_positive(settings.max_depth_behind_face_m, "max_depth_behind_face_m");
  require_positive(settings.covered_within_m, "covered_within_m");
  require_positive(settings.band_height_m, "band_height_m");
  require_positive(settings.band_min_coverage, "band_min_coverage");
  require_positive(settings.void_grid_m, "void_grid_m");
  for (int f = 0; f < 2; ++f)
    if (target.faces[f].empty())
      throw InputError("measure_wall: target face " + std::to_string(f) + " has no faces");

  model::RayCaster stones;
  std::vector<Aabb> stone_bounds;
  for (const auto& p : placed) {
    DRYSTONE_DEMAND(p.stone != nullptr, "PlacedStone::stone must not be null");
    stones.add_mesh(p.stone->mesh, p.site_T_stone);
    stone_bounds.push_back(p.stone->mesh.transformed(p.site_T_stone).bounds());
  }
  stones.commit();

  WallMetrics m;
  m.covered_samples_by_stone.assign(placed.size(), 0);
  for (const auto& p : placed) m.stone_ids.push_back(p.stone->id);

  // ---- face samples: deviation, coverage, heights -------------------------------------------
  struct Measured {
    double height;
    bool counted;  // hit no deeper than the limit behind the face
    double deviation;
  };
  std::array<std::vector<FaceSample>, 2> samples;
  std::array<std::vector<Measured>, 2> measured;
  std::array<double, 2> face_top{0.0, 0.0};
  const double max_distance = settings.ray_start_outside_m + settings.max_depth_behind_face_m;
  for (int f = 0; f < 2; ++f) {
    double row_z = -1e300;
    for (const FaceSample& s : sample_target_face(target.faces[f], settings.face_grid_m)) {
      if (std::abs(s.point.z() - row_z) > 0.25 * settings.face_grid_m) {
        row_z = s.point.z();
        m.coverage_rows[f].emplace_back();
      }
      std::string& row = m.coverage_rows[f].back();
      const double height = s.point.z() - terrain.height_at(s.point.x(), s.point.y());
      if (height < 0.0) {  // under the ground: not part of the wall's faces
        row.push_back('_');
        continue;
      }
      Measured out{height, false, 0.0};
      if (!placed.empty()) {
        model::Ray ray;
        ray.origin = s.point - settings.ray_start_outside_m * s.inward;
        ray.direction = s.inward;
        // No distance limit here: the exit of a stone the ray starts in may lie far behind.
        const model::RayHit hit = stones.cast(ray);
        if (hit.hit() && hit.normal.dot(s.inward) > 0.0) {
          // The first surface is an exit: the ray started inside a stone.
          out.counted = true;
          out.deviation = settings.ray_start_outside_m;
          ++m.clamped_samples;
        } else if (hit.hit() && hit.distance <= max_distance) {
          out.counted = true;
          out.deviation = settings.ray_start_outside_m - hit.distance;
        }
        if (out.counted && std::abs(out.deviation) <= settings.covered_within_m)
          ++m.covered_samples_by_stone[static_cast<std::size_t>(hit.geometry)];
      }
      row.push_back(!out.counted                                           ? '.'
                    : std::abs(out.deviation) <= settings.covered_within_m ? '#'
                    : out.deviation > 0.0                                  ? '+'
                                                                           : 'o');
      face_top[f] = std::max(face_top[f], height);
      samples[f].push_back(s);
      measured[f].push_back(out);
    }
  }
  m.face_samples = measured[0].size() + measured[1].size();
  const auto is_covered = [&](const Measured& s) {
    return s.counted && std::abs(s.deviation) <= settings.covered_within_m;
  };

  // Bands from the terrain up to the lower face top.
  // The cap keeps the few samples over dips in rough terrain from lifting the height over the
  // target: a parametric wall's height is its own, a mesh wall's the lower face top.
  m.top_cap_m = (measured[0].empty() || measured[1].empty())
                    ? 0.0
                    : std::min(face_top[0], face_top[1]) + 0.5 * settings.face_grid_m;
  if (spec.kind == model::WallSpec::Kind::kParametric)
    m.top_cap_m = std::min(m.top_cap_m, spec.height_m);
  const auto band_count =
      static_cast<std::size_t>(std::ceil(m.top_cap_m / settings.band_height_m - 1e-9));
  m.bands.resize(band_count);
  for (std::size_t j = 0; j < band_count; ++j)
    m.bands[j].bottom_m = static_cast<double>(j) * settings.band_height_m;
  for (int f = 0; f < 2; ++f) {
    for (const Measured& s : measured[f]) {
      const auto j = static_cast<std::size_t>(std::floor(s.height / settings.band_height_m));
      if (j >= band_count) continue;
      ++m.bands[j].samples[f];
      if (is_covered(s)) ++m.bands[j].covered[f];
    }
  }
  std::size_t full_bands = 0;
  for (const BandCoverage& band : m.bands) {
    bool ok = true;
    for (int f = 0; f < 2; ++f) {
      // The 1e-9 keeps an exact 70 % (70 of 100) from failing on 0.7's binary rounding.
      ok = ok && band.samples[f] > 0 &&
           static_cast<double>(band.covered[f]) >=
               settings.band_min_coverage * static_cast<double>(band.samples[f]) - 1e-9;
    }
    if (!ok) break;
    ++full_bands;
  }
  m.wall_height_m = std::min(static_cast<double>(full_bands) * settings.band_height_m, m.top_cap_m);

  std::vector<double> absolute, signed_values;
  for (int f = 0; f < 2; ++f) {
    for (const Measured& s : measured[f]) {
      if (s.height >= m.wall_height_m) continue;
      ++m.samples_below_height;
      if (!s.counted) continue;
      ++m.deviation_samples;
      if (is_covered(s)) ++m.covered_samples;
      absolute.push_back(std::abs(s.deviation));
      signed_values.push_back(s.deviation);
    }
  }
  m.face_deviation_m = stats_of(absolute);
  m.signed_deviation_m = stats_of(signed_values);
  m.signed_deviation_min_m =
      signed_values.empty() ? 0.0 : *std::min_element(signed_values.begin(), signed_values.end());
  m.face_coverage = m.samples_below_height == 0 ? 0.0
                                                : static_cast<double>(m.covered_samples) /
                                                      static_cast<double>(m.samples_below_height);

  if (m.wall_height_m <= 0.0) {
    m.void_fraction = 1.0;
    return m;
  }

  // ---- void lattice -------------------------------------------------------------------------
  model::RayCaster faces;
  for (int f = 0; f < 2; ++f) faces.add_mesh(target.faces[f]);
  faces.commit();
  std::vector<FaceSample> all_samples = samples[0];
  all_samples.insert(all_samples.end(), samples[1].begin(), samples[1].end());
  const SampleGrid grid(all_samples, 0.5);

  const double s = settings.void_grid_m;
  Aabb bounds = target.faces[0].bounds();
  bounds.extend(target.faces[1].bounds());
  const auto [ix0, ix1] = centre_range(bounds.min.x(), bounds.max.x(), s);
  const auto [iy0, iy1] = centre_range(bounds.min.y(), bounds.max.y(), s);
  const auto nx = static_cast<std::size_t>(ix1 - ix0);
  const auto ny = static_cast<std::size_t>(iy1 - iy0);

  struct Column {
    double x, y;
    std::int64_t k0{0};     // lattice index of the first point
    std::size_t count{0};   // points from the terrain up to the wall height
    std::size_t offset{0};  // into the flag arrays
  };
  std::vector<Column> columns(nx * ny);
  std::size_t total_points = 0;
  for (std::size_t j = 0; j < ny; ++j) {
    for (std::size_t i = 0; i < nx; ++i) {
      Column& c = columns[j * nx + i];
      c.x = (static_cast<double>(ix0 + static_cast<std::int64_t>(i)) + 0.5) * s;
      c.y = (static_cast<double>(iy0 + static_cast<std::int64_t>(j)) + 0.5) * s;
      const double ground = terrain.height_at(c.x, c.y);
      const auto [k0, k1] = centre_range(ground, ground + m.wall_height_m, s);
      c.k0 = k0;
      c.count = static_cast<std::size_t>(k1 - k0);
      c.offset = total_points;
      total_points += c.count;
    }
  }
  std::vector<std::uint8_t> between(total_points, 0), solid(total_points, 0);

  for (const Column& c : columns) {
    if (c.count == 0) continue;
    const std::size_t nearest = grid.nearest(c.x, c.y, kMaxAcrossSearch_m);
    if (nearest == all_samples.size()) continue;  // far from both faces: outside the wall
    const FaceSample& near = all_samples[nearest];
    Vector3 across(near.inward.x(), near.inward.y(), 0.0);
    across = across.squaredNorm() > 1e-12 ? across.normalized() : near.inward;
    for (std::size_t k = 0; k < c.count; ++k) {
      model::Ray ray;
      ray.origin =
          Vector3(c.x, c.y, (static_cast<double>(c.k0 + static_cast<std::int64_t>(k)) + 0.5) * s);
      ray.direction = across;
      const model::RayHit forward = faces.cast(ray);
      if (!forward.hit() || forward.normal.dot(across) <= 0.0) continue;
      ray.direction = -across;
      const model::RayHit backward = faces.cast(ray);
      if (!backward.hit() || backward.normal.dot(-across) <= 0.0) continue;
      if (forward.geometry == backward.geometry) continue;
      between[c.offset + k] = 1;
    }
  }

  // Per-stone parity with only that stone enabled: touching stones share surfaces, and a single
  // ray through all of them would merge their coincident crossings and break the parity.
  for (std::size_t g = 0; g < placed.size(); ++g)
    stones.set_enabled(static_cast<model::GeometryId>(g), false);
  std::vector<double> crossings;
  for (std::size_t g = 0; g < placed.size(); ++g) {
    const auto id = static_cast<model::GeometryId>(g);
    if (g > 0) stones.set_enabled(id - 1, false);
    stones.set_enabled(id, true);
    stones.commit();
    const Aabb& b = stone_bounds[g];
    const double drift = 1e-3 * (b.max.z() - b.min.z() + 0.2);  // tilt times ray length, bound
    const auto [gx0, gx1] = centre_range(b.min.x() - drift, b.max.x() + drift, s);
    const auto [gy0, gy1] = centre_range(b.min.y() - drift, b.max.y() + drift, s);
    for (std::int64_t iy = std::max(gy0, iy0); iy < std::min(gy1, iy1); ++iy) {
      for (std::int64_t ix = std::max(gx0, ix0); ix < std::min(gx1, ix1); ++ix) {
        const Column& c =
            columns[static_cast<std::size_t>(iy - iy0) * nx + static_cast<std::size_t>(ix - ix0)];
        if (c.count == 0) continue;
        const double z_first = (static_cast<double>(c.k0) + 0.5) * s;
        const double z_last = z_first + static_cast<double>(c.count - 1) * s;
        if (b.max.z() < z_first || b.min.z() > z_last) continue;
        bool parity_ok = false;
        for (const auto& tilt : kParityTilts) {
          model::Ray ray;
          ray.origin = Vector3(c.x, c.y, b.min.z() - 0.1);
          ray.direction = Vector3(tilt[0], tilt[1], 1.0).normalized();
          crossings.clear();
          while (static_cast<int>(crossings.size()) < kMaxCrossings) {
            const model::RayHit hit = stones.cast(ray);
            if (!hit.hit()) break;
            crossings.push_back(hit.point.z());
            ray.min_distance = hit.distance + kCrossingEpsilon_m;
          }
          if (crossings.size() % 2 == 0 && static_cast<int>(crossings.size()) < kMaxCrossings) {
            parity_ok = true;
            break;
          }
        }
        if (!parity_ok) {
          ++m.parity_failures;
          continue;
        }
        for (std::size_t pair = 0; pair + 1 < crossings.size(); pair += 2) {
          const double lo = crossings[pair], hi = crossings[pair + 1];
          for (std::size_t k = 0; k < c.count; ++k) {
            const double z = z_first + static_cast<double>(k) * s;
            if (z >= lo && z <= hi) solid[c.offset + k] = 1;
          }
        }
      }
    }
  }

  for (std::size_t i = 0; i < total_points; ++i) {
    if (!between[i]) continue;
    ++m.void_volume_points;
    if (solid[i]) ++m.void_solid_points;
  }
  m.wall_volume_m3 = static_cast<double>(m.void_volume_points) * s * s * s;
  m.void_fraction = m.void_volume_points == 0 ? 1.0
                                              : 1.0 - static_cast<double>(m.void_solid_points) /
                                                          static_cast<double>(m.void_volume_points);
  return m;
}

StabilityResult check_stability(const model::Heightfield& terrain,
                                std::span<const physics::PlacedStone> placed, double seconds,
                                double threshold_m, const physics::WorldSettings& world_settings,
                                bool hold_fixed_static, double late_window_s) {
  DRYSTONE_DEMAND(seconds >= 0.0 && std::isfinite(seconds), "stability time must be >= 0");
  DRYSTONE_DEMAND(threshold_m >= 0.0, "stability threshold must be >= 0");
  DRYSTONE_DEMAND(late_window_s >= 0.0 && std::isfinite(late_window_s),
                  "the late window must be >= 0");
  StabilityResult result;
  physics::PhysicsWorld world(world_settings);
  world.set_terrain(terrain);
  std::vector<physics::BodyId> bodies;
  bodies.reserve(placed.size());
  for (const auto& p : placed) {
    DRYSTONE_DEMAND(p.stone != nullptr, "PlacedStone::stone must not be null");
    bodies.push_back(world.add_stone(
        *p.stone, p.site_T_stone,
        hold_fixed_static && p.hold_fixed ? physics::Motion::kStatic : physics::Motion::kDynamic));
  }
  // The run in two parts when the late movement is asked for: a stone that crept under the
  // threshold over the whole run may still be tipping at its end.
  const double late_s = std::min(late_window_s, seconds);
  std::vector<model::Transform> before_late;
  if (!placed.empty()) {
    if (seconds - late_s > 0.0) world.advance(seconds - late_s);
    if (late_s > 0.0) {
      for (const auto body : bodies) before_late.push_back(world.pose(body));
      world.advance(late_s);
    }
  }
  result.simulated_s = world.time_s();
  for (std::size_t i = 0; i < placed.size(); ++i) {
    const physics::PlacedStone& before = placed[i];
    const model::Transform after = world.pose(bodies[i]);
    const Vector3& com = before.stone->mass_properties.center_of_mass;
    StoneMovement move;
    move.id = before.stone->id;
    move.translation_m = (after * com - before.site_T_stone * com).norm();
    move.rotation_rad = model::rotation_angle_between(before.site_T_stone, after);
    if (!before_late.empty()) move.late_translation_m = (after * com - before_late[i] * com).norm();
    if (result.most_moved_id.empty() || move.translation_m > result.max_settle_displacement_m) {
      result.max_settle_displacement_m = move.translation_m;
      result.most_moved_id = move.id;
    }
    result.stones.push_back(std::move(move));
    result.settled.push_back({before.stone, after});
  }
  result.stable = result.max_settle_displacement_m <= threshold_m;
  return result;
}

}  // namespace drystone::planner

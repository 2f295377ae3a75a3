#include "drystone/planner/face_capacity.hpp"

#include "parallel.hpp"
#include "sphere_directions.hpp"

#include "drystone/model/errors.hpp"
#include "drystone/model/raycast.hpp"
#include "drystone/planner/wall_metrics.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <numeric>
#include <string>
#include <tuple>

namespace drystone::planner {
namespace {

using model::Vector3;

void require(bool ok, const std::string& field, double value, const char* what) {
  if (!ok)
    throw InputError("face capacity setting '" + field + "' = " + std::to_string(value) +
                     ": must be " + what);
}

// Two unit vectors completing `d` to a right-handed orthonormal frame.
std::pair<Vector3, Vector3> basis_of(const Vector3& d) {
  const Vector3 helper = std::abs(d.x()) < 0.9 ? Vector3::UnitX() : Vector3::UnitY();
  const Vector3 u = d.cross(helper).normalized();
  return {u, d.cross(u)};
}

// The stone's extent along d: max - min of the vertices' projections.
double extent_along(const model::TriangleMesh& mesh, const Vector3& d) {
  double low = 1e300, high = -1e300;
  for (const Vector3& v : mesh.vertices) {
    const double s = v.dot(d);
    low = std::min(low, s);
    high = std::max(high, s);
  }
  return high - low;
}

// The first-hit depths below the outermost point along d, of a square grid of rays coming in
// along -d, up to max_depth (deeper hits are dropped), sorted: the patch for any slab up to
// max_depth is a count. On a caster that already holds the mesh (one caster per stone: the BVH
// is built once for the hundreds of directions).
struct DepthProfile {
  std::vector<double> depths;  // ascending
  double cell_m2{0.0};
  double area(double slab_m) const {
    if (slab_m < 0.0) return 0.0;
    const auto n = std::upper_bound(depths.begin(), depths.end(), slab_m) - depths.begin();
    return static_cast<double>(n) * cell_m2;
  }
};

DepthProfile depth_profile(const model::RayCaster& caster, const model::TriangleMesh& mesh,
                           const Vector3& d, double max_depth, double grid_m) {
  const auto [u, v] = basis_of(d);
  double u_low = 1e300, u_high = -1e300, v_low = 1e300, v_high = -1e300, top = -1e300;
  for (const Vector3& p : mesh.vertices) {
    u_low = std::min(u_low, p.dot(u));
    u_high = std::max(u_high, p.dot(u));
    v_low = std::min(v_low, p.dot(v));
    v_high = std::max(v_high, p.dot(v));
    top = std::max(top, p.dot(d));
  }
  // Rays start a little outside the outermost point, so the first surface they meet is the
  // stone's outside.
  constexpr double kStandOff = 0.05;
  const auto cells_u = static_cast<int>(std::ceil((u_high - u_low) / grid_m));
  const auto cells_v = static_cast<int>(std::ceil((v_high - v_low) / grid_m));
  const double u0 = 0.5 * (u_low + u_high) - 0.5 * grid_m * (cells_u - 1);
  const double v0 = 0.5 * (v_low + v_high) - 0.5 * grid_m * (cells_v - 1);
  DepthProfile profile;
  profile.cell_m2 = grid_m * grid_m;
  model::Ray ray;
  ray.direction = -d;
  ray.max_distance = kStandOff + max_depth;
  for (int i = 0; i < cells_u; ++i) {
    for (int j = 0; j < cells_v; ++j) {
      ray.origin = (u0 + grid_m * i) * u + (v0 + grid_m * j) * v + (top + kStandOff) * d;
      const model::RayHit hit = caster.cast(ray);
      if (hit.hit()) profile.depths.push_back(std::max(0.0, hit.distance - kStandOff));
    }
  }
  std::sort(profile.depths.begin(), profile.depths.end());
  return profile;
}

// The best split of the two faces' slabs for a through stone of extent `extent` (see the
// header): near slab + far slab = 2 covered_within + extent - width, each at most
// covered_within + max_protrusion, the width as narrow as the wall allows.
std::pair<double, double> through_split(const DepthProfile& near, const DepthProfile& far,
                                        double extent, double width_min,
                                        const FaceCapacitySettings& s) {
  const double width = std::max(width_min, extent - 2.0 * s.max_protrusion_m);
  const double total = std::min(2.0 * s.slab_m(), 2.0 * s.covered_within_m + extent - width);
  std::pair<double, double> best{0.0, 0.0};
  if (total <= 0.0) return best;
  constexpr int kSplits = 14;  // 1 cm steps of the default 0.14 m slab
  for (int k = 0; k <= kSplits; ++k) {
    const double near_slab = std::min(s.slab_m(), total * k / kSplits);
    const double far_slab = std::min(s.slab_m(), total - near_slab);
    const double a = near.area(near_slab), b = far.area(far_slab);
    if (a + b > best.first + best.second) best = {a, b};
  }
  return best;
}

// Local search around a direction: rotations by +-step about the two axes normal to it and
// their diagonals; the step halves when nothing improves. Returns the best direction found.
template <typename Objective>
Vector3 refine(Vector3 d, double value, const Objective& objective, double start_rad,
               double min_rad) {
  for (double step = start_rad; step >= min_rad;) {
    const auto [a, b] = basis_of(d);
    Vector3 best = d;
    double best_value = value;
    for (int i = -1; i <= 1; ++i) {
      for (int j = -1; j <= 1; ++j) {
        if (i == 0 && j == 0) continue;
        const Vector3 axis = (double(i) * a + double(j) * b).normalized();
        const Vector3 candidate = (Eigen::AngleAxisd(step, axis) * d).normalized();
        const double candidate_value = objective(candidate);
        if (candidate_value > best_value) {
          best_value = candidate_value;
          best = candidate;
        }
      }
    }
    if (best_value > value) {
      d = best;
      value = best_value;
    } else {
      step *= 0.5;
    }
  }
  return d;
}

// Runs the coarse search, then refines the best few, for one objective; returns the best
// direction and its value (0 and +z when no direction scores).
template <typename Objective>
std::pair<Vector3, double> search(const Objective& objective, const FaceCapacitySettings& s) {
  const auto directions = detail::fibonacci_sphere(static_cast<std::size_t>(s.directions));
  std::vector<double> values(directions.size());
  for (std::size_t i = 0; i < directions.size(); ++i) values[i] = objective(directions[i]);
  std::vector<std::size_t> order(directions.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return values[a] > values[b]; });
  Vector3 best = Vector3::UnitZ();
  double best_value = 0.0;
  const double to_rad = M_PI / 180.0;
  const auto refined =
      std::min<std::size_t>(static_cast<std::size_t>(s.refined_directions), order.size());
  for (std::size_t k = 0; k < refined; ++k) {
    const std::size_t i = order[k];
    if (values[i] <= 0.0) break;
    const Vector3 d = refine(directions[i], values[i], objective, s.refine_start_deg * to_rad,
                             s.refine_min_deg * to_rad);
    const double value = objective(d);
    if (value > best_value) {
      best_value = value;
      best = d;
    }
  }
  return {best, best_value};
}

}  // namespace

void FaceCapacitySettings::validate() const {
  require(grid_m > 0.0 && grid_m <= 0.2, "grid_m", grid_m, "in (0, 0.2] m");
  require(directions >= 6, "directions", directions, "at least 6");
  require(refine_start_deg > 0.0 && refine_start_deg <= 45.0, "refine_start_deg", refine_start_deg,
          "in (0, 45] deg");
  require(refine_min_deg > 0.0 && refine_min_deg <= refine_start_deg, "refine_min_deg",
          refine_min_deg, "in (0, refine_start_deg]");
  require(refined_directions >= 1, "refined_directions", refined_directions, "at least 1");
  require(covered_within_m > 0.0, "covered_within_m", covered_within_m, "positive");
  require(max_protrusion_m >= 0.0, "max_protrusion_m", max_protrusion_m, "non-negative");
  require(band_height_m > 0.0, "band_height_m", band_height_m, "positive");
  require(band_min_coverage > 0.0 && band_min_coverage <= 1.0, "band_min_coverage",
          band_min_coverage, "in (0, 1]");
  require(face_grid_m > 0.0, "face_grid_m", face_grid_m, "positive");
  require(threads >= 1, "threads", threads, "at least 1");
  require(top_m > 0.0, "top_m", top_m, "positive");
}

FacePatch face_patch(const model::TriangleMesh& mesh, const Vector3& direction, double slab_m,
                     double grid_m) {
  model::RayCaster caster;
  caster.add_mesh(mesh);
  caster.commit();
  FacePatch patch;
  patch.direction = direction.normalized();
  patch.area_m2 = depth_profile(caster, mesh, patch.direction, slab_m, grid_m).area(slab_m);
  patch.extent_m = extent_along(mesh, patch.direction);
  return patch;
}

double StoneCapacity::bound_m2() const {
  return std::max(single.area_m2, through_near.area_m2 + through_far_m2);
}

namespace {

// The two halves of a stone's bound. The single-face one depends only on the widest width, so
// inventory_capacity computes it once per stone, not once per height.
struct StoneSearch {
  const model::TriangleMesh& mesh;
  const FaceCapacitySettings& s;
  model::RayCaster caster;

  StoneSearch(const model::TriangleMesh& m, const FaceCapacitySettings& settings)
      : mesh(m), s(settings) {
    caster.add_mesh(mesh);
    caster.commit();
  }
  DepthProfile profile(const Vector3& d) const {
    return depth_profile(caster, mesh, d, s.slab_m(), s.grid_m);
  }

  FacePatch single(double width_max_m) const {
    const double longest_fit = width_max_m + 2.0 * s.max_protrusion_m;
    const auto value = [&](const Vector3& d) {
      return extent_along(mesh, d) <= longest_fit ? profile(d).area(s.slab_m()) : 0.0;
    };
    const auto [direction, area] = search(value, s);
    return {area, extent_along(mesh, direction), direction};
  }

  // The best through direction's near patch (the larger side) and the far patch's area.
  std::pair<FacePatch, double> through(double width_min_m, double width_max_m) const {
    const double longest_fit = width_max_m + 2.0 * s.max_protrusion_m;
    const double shortest_through = width_min_m - 2.0 * s.covered_within_m;
    const auto value = [&](const Vector3& d) {
      const double e = extent_along(mesh, d);
      if (e < shortest_through || e > longest_fit) return 0.0;
      const auto [near, far] = through_split(profile(d), profile(-d), e, width_min_m, s);
      return near + far;
    };
    const auto [direction, total] = search(value, s);
    if (total <= 0.0) return {FacePatch{}, 0.0};
    // Report the split that gives the value, the larger side as the near face.
    const double e = extent_along(mesh, direction);
    auto [near_area, far_area] =
        through_split(profile(direction), profile(-direction), e, width_min_m, s);
    Vector3 near = direction;
    if (far_area > near_area) {
      near = -near;
      std::swap(near_area, far_area);
    }
    return {FacePatch{near_area, e, near}, far_area};
  }
};

}  // namespace

StoneCapacity stone_capacity(const model::Stone& stone, double width_min_m, double width_max_m,
                             const FaceCapacitySettings& s) {
  s.validate();
  const StoneSearch search_of(stone.mesh, s);
  StoneCapacity out;
  out.id = stone.id;
  out.volume_m3 = stone.mass_properties.volume;
  out.single = search_of.single(width_max_m);
  std::tie(out.through_near, out.through_far_m2) = search_of.through(width_min_m, width_max_m);
  return out;
}

WallFaceArea wall_face_area(const model::TargetWall& target, const model::Heightfield& terrain,
                            const FaceCapacitySettings& s) {
  s.validate();
  WallFaceArea out;
  out.band_height_m = s.band_height_m;
  model::RayCaster far_face;
  far_face.add_mesh(target.faces[1]);
  far_face.commit();
  const double cell = s.face_grid_m * s.face_grid_m;
  const auto band_of = [&](double height) {
    const auto j = static_cast<std::size_t>(std::floor(height / s.band_height_m));
    if (out.band_area_m2.size() <= j) {
      out.band_area_m2.resize(j + 1, 0.0);
      out.band_volume_m3.resize(j + 1, 0.0);
      out.band_width_min_m.resize(j + 1, 1e300);
      out.band_width_max_m.resize(j + 1, 0.0);
    }
    return j;
  };
  bool any_width = false;
  for (int f = 0; f < 2; ++f) {
    for (const FaceSample& sample : sample_target_face(target.faces[f], s.face_grid_m)) {
      const double height =
          sample.point.z() - terrain.height_at(sample.point.x(), sample.point.y());
      if (height < 0.0) continue;
      const std::size_t j = band_of(height);
      out.band_area_m2[j] += cell;
      if (f != 0) continue;
      model::Ray ray;
      ray.origin = sample.point;
      ray.direction = sample.inward;
      ray.max_distance = 10.0;
      const model::RayHit hit = far_face.cast(ray);
      if (!hit.hit()) continue;
      any_width = true;
      out.band_width_min_m[j] = std::min(out.band_width_min_m[j], hit.distance);
      out.band_width_max_m[j] = std::max(out.band_width_max_m[j], hit.distance);
      out.band_volume_m3[j] += cell * hit.distance;
    }
  }
  if (!any_width)
    throw InputError("target wall: no ray from face 0 along its inward normal reaches face 1");
  // A band face 0 has no width sample in (a top sliver) takes its neighbour's widths.
  for (std::size_t j = 0; j < out.band_width_max_m.size(); ++j) {
    if (out.band_width_max_m[j] > 0.0) continue;
    const std::size_t k = j > 0 ? j - 1 : j + 1;
    out.band_width_min_m[j] = out.band_width_min_m[std::min(k, out.band_width_min_m.size() - 1)];
    out.band_width_max_m[j] = out.band_width_max_m[std::min(k, out.band_width_max_m.size() - 1)];
  }
  return out;
}

double InventoryCapacity::height_bound_m() const {
  double height = 0.0;
  for (const HeightCapacity& h : heights) {
    if (!h.reachable()) break;
    height = h.height_m;
  }
  return height;
}

double InventoryCapacity::height_at_void(double void_fraction) const {
  double height = 0.0;
  for (const HeightCapacity& h : heights) {
    if (volume_m3 < (1.0 - void_fraction) * h.wall_volume_m3) break;
    height = h.height_m;
  }
  return height;
}

InventoryCapacity inventory_capacity(
    std::span<const model::Stone> stones, const model::TargetWall& target,
    const model::Heightfield& terrain, const FaceCapacitySettings& s,
    const std::function<void(std::size_t, std::size_t)>& progress) {
  s.validate();
  InventoryCapacity out;
  out.wall = wall_face_area(target, terrain, s);
  for (const model::Stone& stone : stones) out.volume_m3 += stone.mass_properties.volume;

  // Width ranges below each band top; the stones' bounds are computed once per distinct range.
  std::size_t band_count = out.wall.band_area_m2.size();
  while (band_count > 1 && double(band_count) * s.band_height_m > s.top_m + 1e-9) --band_count;
  std::vector<std::pair<long, long>> keys(band_count);
  double width_min = 1e300, width_max = 0.0;
  for (std::size_t j = 0; j < band_count; ++j) {
    width_min = std::min(width_min, out.wall.band_width_min_m[j]);
    width_max = std::max(width_max, out.wall.band_width_max_m[j]);
    keys[j] = {std::lround(width_min * 1000.0), std::lround(width_max * 1000.0)};
  }
  std::vector<std::pair<long, long>> distinct = keys;
  std::sort(distinct.begin(), distinct.end());
  distinct.erase(std::unique(distinct.begin(), distinct.end()), distinct.end());
  // The single-face search depends on the widest width only: once per stone and widest width.
  std::vector<long> widest;
  for (const auto& key : distinct) widest.push_back(key.second);
  std::sort(widest.begin(), widest.end());
  widest.erase(std::unique(widest.begin(), widest.end()), widest.end());
  std::vector<std::vector<FacePatch>> single_by_widest(widest.size(),
                                                       std::vector<FacePatch>(stones.size()));
  std::vector<std::vector<StoneCapacity>> by_key(distinct.size(),
                                                 std::vector<StoneCapacity>(stones.size()));
  const std::size_t single_jobs = widest.size() * stones.size();
  const std::size_t jobs = single_jobs + distinct.size() * stones.size();
  std::mutex lock;
  std::size_t done = 0;
  detail::parallel_for(jobs, s.threads, [&](std::size_t job) {
    if (job < single_jobs) {
      const std::size_t k = job / stones.size(), i = job % stones.size();
      single_by_widest[k][i] = StoneSearch(stones[i].mesh, s).single(1e-3 * double(widest[k]));
    } else {
      const std::size_t k = (job - single_jobs) / stones.size(),
                        i = (job - single_jobs) % stones.size();
      StoneCapacity& c = by_key[k][i];
      c.id = stones[i].id;
      c.volume_m3 = stones[i].mass_properties.volume;
      std::tie(c.through_near, c.through_far_m2) =
          StoneSearch(stones[i].mesh, s)
              .through(1e-3 * double(distinct[k].first), 1e-3 * double(distinct[k].second));
    }
    const std::scoped_lock guard(lock);
    ++done;
    if (progress) progress(done, jobs);
  });
  for (std::size_t k = 0; k < distinct.size(); ++k) {
    const auto w = static_cast<std::size_t>(
        std::lower_bound(widest.begin(), widest.end(), distinct[k].second) - widest.begin());
    for (std::size_t i = 0; i < stones.size(); ++i) by_key[k][i].single = single_by_widest[w][i];
  }

  double area = 0.0, volume = 0.0;
  for (std::size_t j = 0; j < band_count; ++j) {
    area += out.wall.band_area_m2[j];
    volume += out.wall.band_volume_m3[j];
    const auto k = static_cast<std::size_t>(
        std::lower_bound(distinct.begin(), distinct.end(), keys[j]) - distinct.begin());
    HeightCapacity h;
    h.height_m = double(j + 1) * s.band_height_m;
    h.width_min_m = 1e-3 * double(keys[j].first);
    h.width_max_m = 1e-3 * double(keys[j].second);
    h.face_area_m2 = area;
    h.cover_needed_m2 = s.band_min_coverage * area;
    h.wall_volume_m3 = volume;
    h.stones = by_key[k];
    for (const StoneCapacity& c : h.stones) h.bound_m2 += c.bound_m2();
    out.heights.push_back(std::move(h));
  }
  return out;
}

}  // namespace drystone::planner

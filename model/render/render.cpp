// Headless preview renderer: ray casting with model::RayCaster, PNG output with libpng.
#include "drystone/model/render.hpp"

#include "drystone/model/mesh_io.hpp"
#include "drystone/model/raycast.hpp"

#include <png.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <thread>
#include <unordered_map>

namespace drystone::model {
namespace {

// ---- small helpers
// -------------------------------------------------------------------------------

using Color = Eigen::Vector3d;  // linear 0..1 working colour

Color to_color(Rgb c) {
  return Color(c.r, c.g, c.b) / 255.0;
}

Rgb to_rgb(const Color& c) {
  auto channel = [](double v) {
    return static_cast<std::uint8_t>(std::lround(std::clamp(v, 0.0, 1.0) * 255.0));
  };
  return {channel(c.x()), channel(c.y()), channel(c.z())};
}

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

Rgb hsv_to_rgb(double h, double s, double v) {
  const double h6 = (h - std::floor(h)) * 6.0;
  const int sector = static_cast<int>(h6) % 6;
  const double f = h6 - std::floor(h6);
  const double p = v * (1.0 - s), q = v * (1.0 - s * f), t = v * (1.0 - s * (1.0 - f));
  Color c;
  switch (sector) {
    case 0:
      c = Color(v, t, p);
      break;
    case 1:
      c = Color(q, v, p);
      break;
    case 2:
      c = Color(p, v, t);
      break;
    case 3:
      c = Color(p, q, v);
      break;
    case 4:
      c = Color(t, p, v);
      break;
    default:
      c = Color(v, p, q);
      break;
  }
  return to_rgb(c);
}

std::string format_number(double v) {
  std::string s = std::to_string(v);
  while (s.size() > 1 && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

/// Distance from p to the segment [a, b].
double segment_distance(const Vector3& p, const Vector3& a, const Vector3& b) {
  const Vector3 ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + t * ab)).norm();
}

// ---- scene
// ----------------------------------------------------------------------------------------

/// One geometry in the caster: an item, or one component of an item.
struct Surface {
  TriangleMesh mesh;  // kept for outline edges
  Color color;
  double opacity{1.0};
  bool outline{false};
  std::vector<std::array<bool, 3>> outline_edges;  // per face, edge k = (v[k], v[k+1])
};

/// Marks boundary edges, non-manifold edges and creases sharper than `crease_deg`.
std::vector<std::array<bool, 3>> find_outline_edges(const TriangleMesh& mesh, double crease_deg) {
  std::unordered_map<std::uint64_t, std::vector<std::pair<std::size_t, int>>> edges;
  edges.reserve(mesh.faces.size() * 2);
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      auto a = static_cast<std::uint32_t>(mesh.faces[f][k]);
      auto b = static_cast<std::uint32_t>(mesh.faces[f][(k + 1) % 3]);
      if (a > b) std::swap(a, b);
      edges[(std::uint64_t(a) << 32) | b].emplace_back(f, k);
    }
  }
  const double cos_crease = std::cos(crease_deg * std::numbers::pi / 180.0);
  std::vector<std::array<bool, 3>> flags(mesh.faces.size(), {false, false, false});
  for (const auto& [key, uses] : edges) {
    bool mark = uses.size() != 2;
    if (!mark) {
      const Vector3 n0 = mesh.face_normal(uses[0].first), n1 = mesh.face_normal(uses[1].first);
      // Two-sided: a folded-over sheet is as much an outline as a crease.
      mark = std::abs(n0.dot(n1)) < cos_crease;
    }
    if (mark)
      for (const auto& [f, k] : uses) flags[f][k] = true;
  }
  return flags;
}

struct Scene {
  RayCaster all;                  // everything, for primary rays
  RayCaster opaque;               // shadow casters only
  std::vector<Surface> surfaces;  // indexed by GeometryId of `all`
  bool has_opaque{false};
};

void build_scene(Scene& scene, std::span<const RenderItem> items, const RenderSettings& settings) {
  std::size_t palette_index = 0;
  auto add = [&](const TriangleMesh& mesh, Color color, const RenderItem& item) {
    if (mesh.empty()) return;
    Surface s;
    s.mesh = mesh;
    s.color = color;
    s.opacity = item.opacity;
    s.outline = item.outline;
    if (item.outline) s.outline_edges = find_outline_edges(mesh, settings.outline_crease_deg);
    // Ids are dense from 0, so surfaces[id] is the geometry's surface.
    scene.all.add_mesh(mesh);
    scene.surfaces.push_back(std::move(s));
    if (item.opacity >= 1.0) {
      scene.opaque.add_mesh(mesh);
      scene.has_opaque = true;
    }
  };
  for (const auto& item : items) {
    if (item.color_components) {
      for (const auto& component : split_components(item.mesh))
        add(component, to_color(render_palette_color(settings.palette_seed, palette_index++)),
            item);
    } else {
      add(item.mesh, to_color(item.color), item);
    }
  }
  scene.all.commit();
  scene.opaque.commit();
}

// ---- shading
// --------------------------------------------------------------------------------------

const Vector3 kSunDirection = Vector3(-0.4, -0.6, 1.0).normalized();  // towards the sun

struct Ground {
  bool enabled{false};
  double z{0.0};
  Aabb area;  // x/y extent of the ground patch
  double step{1.0};
};

double nice_step(double extent) {
  if (!(extent > 0.0)) return 1.0;
  const double raw = extent / 10.0;
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * decade >= raw * 0.999) return m * decade;
  return 10.0 * decade;
}

class Shader {
 public:
  Shader(const Scene& scene, const Camera& camera, const RenderSettings& settings,
         const Aabb& bounds)
      : scene_(scene), camera_(camera), settings_(settings) {
    const double diag = std::max(bounds.size().norm(), 1e-3);
    eps_ = diag * 1e-6;
    background_ = to_color(settings.background);
    if (settings.ground_grid) {
      ground_.enabled = true;
      ground_.z = bounds.min.z();
      const double grow = 0.5 * std::max({bounds.size().x(), bounds.size().y(), 1e-3});
      ground_.area.extend(Vector3(bounds.min.x() - grow, bounds.min.y() - grow, ground_.z));
      ground_.area.extend(Vector3(bounds.max.x() + grow, bounds.max.y() + grow, ground_.z));
      ground_.step = nice_step(std::max(bounds.size().x(), bounds.size().y()));
    }
  }

  Rgb pixel(int i, int j) const {
    const CameraRay primary = camera_.ray(i + 0.5, j + 0.5);
    Ray ray;
    ray.origin = primary.origin;
    ray.direction = primary.direction;
    const Vector3 dir = primary.direction;
    Color sum = Color::Zero();
    double transmit = 1.0;
    for (int layer = 0; layer < 64 && transmit > 1e-3; ++layer) {
      const RayHit hit = scene_.all.cast(ray);
      if (!hit.hit()) break;
      const Surface& s = scene_.surfaces[static_cast<std::size_t>(hit.geometry)];
      Color c = s.color * light(hit.point, hit.normal, dir);
      double alpha = s.opacity;
      if (s.outline && on_outline(s, hit)) {
        c = 0.35 * s.color;
        alpha = std::max(alpha, 0.85);
      }
      sum += transmit * alpha * c;
      transmit *= 1.0 - alpha;
      ray.min_distance = hit.distance + eps_;
    }
    if (transmit > 0.0) sum += transmit * behind(ray, dir);
    return to_rgb(sum);
  }

 private:
  /// Light arriving at a point with geometric normal n seen along dir (two-sided).
  double light(const Vector3& point, Vector3 n, const Vector3& dir) const {
    if (n.dot(dir) > 0.0) n = -n;
    const double lambert = std::max(0.0, n.dot(kSunDirection));
    double lit = 1.0;
    if (settings_.shadows && lambert > 0.0 && scene_.has_opaque) {
      Ray shadow;
      shadow.origin = point + 4.0 * eps_ * n;
      shadow.direction = kSunDirection;
      shadow.min_distance = eps_;
      if (scene_.opaque.occluded(shadow)) lit = 0.0;
    }
    const double head = std::abs(n.dot(dir));
    const double a = settings_.ambient;
    return std::min(1.0, a + (1.0 - a) * (0.75 * lambert * lit + 0.25 * head));
  }

  /// Pixel footprint (m) at a scene point.
  double footprint(const Vector3& point) const {
    if (!camera_.perspective) return camera_.scale;
    return std::max(0.0, (point - camera_.position).dot(camera_.forward)) * camera_.scale;
  }

  bool on_outline(const Surface& s, const RayHit& hit) const {
    const auto f = static_cast<std::size_t>(hit.face);
    if (f >= s.outline_edges.size()) return false;
    const double limit = 0.5 * settings_.outline_px * footprint(hit.point);
    const Face& face = s.mesh.faces[f];
    for (int k = 0; k < 3; ++k) {
      if (!s.outline_edges[f][k]) continue;
      const Vector3& a = s.mesh.vertices[static_cast<std::size_t>(face[k])];
      const Vector3& b = s.mesh.vertices[static_cast<std::size_t>(face[(k + 1) % 3])];
      if (segment_distance(hit.point, a, b) <= limit) return true;
    }
    return false;
  }

  /// What a ray sees after the last surface: the ground patch or the background.
  Color behind(const Ray& ray, const Vector3& dir) const {
    if (!ground_.enabled || dir.z() > -1e-9) return background_;
    const double t = (ground_.z - ray.origin.z()) / dir.z();
    if (t < ray.min_distance) return background_;
    const Vector3 p = ray.origin + t * dir;
    if (!(p.x() >= ground_.area.min.x() && p.x() <= ground_.area.max.x() &&
          p.y() >= ground_.area.min.y() && p.y() <= ground_.area.max.y()))
      return background_;
    const double half_line = 0.6 * footprint(p) / std::max(std::abs(dir.z()), 0.2);
    auto near_line = [&](double v) {
      const double r = v / ground_.step;
      return std::abs(r - std::round(r)) * ground_.step <= half_line;
    };
    const bool line = near_line(p.x()) || near_line(p.y());
    const Color base = line ? Color(0.62, 0.64, 0.66) : Color(0.86, 0.87, 0.85);
    return base * light(p, Vector3::UnitZ(), dir);
  }

  const Scene& scene_;
  const Camera& camera_;
  const RenderSettings& settings_;
  double eps_{1e-9};
  Color background_;
  Ground ground_;
};

struct ViewBasis {
  Vector3 forward, right, up;
};

ViewBasis view_basis(RenderView view) {
  switch (view) {
    case RenderView::kFront:
      return {Vector3::UnitY(), Vector3::UnitX(), Vector3::UnitZ()};
    case RenderView::kBack:
      return {-Vector3::UnitY(), -Vector3::UnitX(), Vector3::UnitZ()};
    case RenderView::kLeft:
      return {Vector3::UnitX(), -Vector3::UnitY(), Vector3::UnitZ()};
    case RenderView::kRight:
      return {-Vector3::UnitX(), Vector3::UnitY(), Vector3::UnitZ()};
    case RenderView::kTop:
      return {-Vector3::UnitZ(), Vector3::UnitX(), Vector3::UnitY()};
    case RenderView::kIso:
      break;
  }
  const Vector3 f = Vector3(1.0, 1.0, -0.8).normalized();
  const Vector3 r = f.cross(Vector3::UnitZ()).normalized();
  return {f, r, r.cross(f)};
}

Aabb items_bounds(std::span<const RenderItem> items) {
  Aabb box;
  for (const auto& item : items)
    if (!item.mesh.empty()) box.extend(item.mesh.bounds());
  return box;
}

// ---- PNG
// ------------------------------------------------------------------------------------------

struct PngSink {
  std::string* out;
  bool failed;
};

void png_write_callback(png_structp png, png_bytep data, png_size_t length) {
  auto* sink = static_cast<PngSink*>(png_get_io_ptr(png));
  try {
    sink->out->append(reinterpret_cast<const char*>(data), length);
  } catch (...) {
    sink->failed = true;
  }
  if (sink->failed) png_error(png, "out of memory");
}

void png_flush_callback(png_structp) {}

void png_error_callback(png_structp png, png_const_charp message) {
  auto* text = static_cast<char*>(png_get_error_ptr(png));
  if (text) std::snprintf(text, 256, "%s", message);
  png_longjmp(png, 1);
}

void png_warning_callback(png_structp, png_const_charp) {}

/// Only trivially destructible objects live in this frame, so libpng's longjmp is safe here.
bool encode_png_raw(const Image& image, std::string& out, char* error_text) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, error_text, png_error_callback,
                                            png_warning_callback);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  PngSink sink{&out, false};
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, &sink, png_write_callback, png_flush_callback);
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.width),
               static_cast<png_uint_32>(image.height), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  const std::size_t stride = static_cast<std::size_t>(image.width) * 3;
  for (int y = 0; y < image.height; ++y)
    png_write_row(png, image.rgb.data() + static_cast<std::size_t>(y) * stride);
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

// ---- public API
// -----------------------------------------------------------------------------------

RenderView parse_render_view(std::string_view name) {
  for (RenderView v : {RenderView::kFront, RenderView::kBack, RenderView::kLeft, RenderView::kRight,
                       RenderView::kTop, RenderView::kIso})
    if (name == to_string(v)) return v;
  throw InputError("view: unknown view '" + std::string(name) +
                   "' (expected front, back, left, right, top or iso)");
}

std::string_view to_string(RenderView view) {
  switch (view) {
    case RenderView::kFront:
      return "front";
    case RenderView::kBack:
      return "back";
    case RenderView::kLeft:
      return "left";
    case RenderView::kRight:
      return "right";
    case RenderView::kTop:
      return "top";
    case RenderView::kIso:
      return "iso";
  }
  return "?";
}

void validate(const RenderSettings& s) {
  auto fail = [](const std::string& field, const std::string& value, const std::string& expected) {
    throw InputError("render settings: " + field + " = " + value + ": " + expected);
  };
  if (s.width_px < 1 || s.width_px > kMaxImageSide)
    fail("width_px", std::to_string(s.width_px), "must be in [1, 16384]");
  if (s.height_px < 0 || s.height_px > kMaxImageSide)
    fail("height_px", std::to_string(s.height_px), "must be 0 (from aspect) or in [1, 16384]");
  if (!(s.margin_fraction >= 0.0 && s.margin_fraction <= 1.0))
    fail("margin_fraction", format_number(s.margin_fraction), "must be in [0, 1]");
  if (!(s.ambient >= 0.0 && s.ambient <= 1.0))
    fail("ambient", format_number(s.ambient), "must be in [0, 1]");
  if (!(s.iso_fov_deg > 0.0 && s.iso_fov_deg < 120.0))
    fail("iso_fov_deg", format_number(s.iso_fov_deg), "must be in (0, 120)");
  if (!(s.outline_px > 0.0 && s.outline_px < 1000.0))
    fail("outline_px", format_number(s.outline_px), "must be positive");
  if (!(s.outline_crease_deg >= 0.0 && s.outline_crease_deg <= 180.0))
    fail("outline_crease_deg", format_number(s.outline_crease_deg), "must be in [0, 180]");
  if (s.threads < 0) fail("threads", std::to_string(s.threads), "must be >= 0");
}

CameraRay Camera::ray(double px, double py) const {
  const double a = (px - cx) * scale, b = (cy - py) * scale;
  CameraRay r;
  if (perspective) {
    r.origin = position;
    r.direction = (forward + a * right + b * up).normalized();
  } else {
    r.origin = position + a * right + b * up - near_offset_m * forward;
    r.direction = forward;
  }
  return r;
}

Eigen::Vector2d Camera::project(const Vector3& point) const {
  const Vector3 d = point - position;
  double a = d.dot(right), b = d.dot(up);
  if (perspective) {
    const double z = d.dot(forward);
    a /= z;
    b /= z;
  }
  return {cx + a / scale, cy - b / scale};
}

Camera make_camera(std::span<const RenderItem> items, const RenderSettings& settings) {
  validate(settings);
  const Aabb box = items_bounds(items);
  if (box.empty()) throw InputError("render: nothing to render (no mesh has a face)");
  const ViewBasis basis = view_basis(settings.view);
  Camera cam;
  cam.perspective = settings.view == RenderView::kIso;
  cam.forward = basis.forward;
  cam.right = basis.right;
  cam.up = basis.up;
  const double radius = std::max(0.5 * box.size().norm(), 1e-3);
  if (cam.perspective) {
    const double half_fov = 0.5 * settings.iso_fov_deg * std::numbers::pi / 180.0;
    cam.position = box.center() - cam.forward * (radius / std::sin(half_fov));
  } else {
    cam.position = box.center();
    cam.near_offset_m = radius + 1.0;
  }

  // Tight frame: project every vertex (image-plane coordinates, or tangents for perspective).
  double a0 = std::numeric_limits<double>::infinity(), a1 = -a0, b0 = a0, b1 = -a0;
  for (const auto& item : items) {
    if (item.mesh.empty()) continue;
    for (const auto& v : item.mesh.vertices) {
      const Vector3 d = v - cam.position;
      double a = d.dot(cam.right), b = d.dot(cam.up);
      if (cam.perspective) {
        const double z = d.dot(cam.forward);
        a /= z;
        b /= z;
      }
      a0 = std::min(a0, a);
      a1 = std::max(a1, a);
      b0 = std::min(b0, b);
      b1 = std::max(b1, b);
    }
  }
  double extent = std::max(a1 - a0, b1 - b0);
  if (!(extent > 0.0)) extent = cam.perspective ? 0.1 : 1.0;  // a single point
  const double margin = settings.margin_fraction * extent;
  const double min_span = 1e-3 * extent;
  const double span_a = std::max(a1 - a0 + 2.0 * margin, min_span);
  const double span_b = std::max(b1 - b0 + 2.0 * margin, min_span);

  cam.width = settings.width_px;
  if (settings.height_px > 0) {
    cam.height = settings.height_px;
  } else {
    const double h = std::round(span_b / (span_a / cam.width));
    cam.height = static_cast<int>(std::clamp(h, 1.0, double(kMaxImageSide)));
  }
  cam.scale = std::max(span_a / cam.width, span_b / cam.height);
  const double ac = 0.5 * (a0 + a1), bc = 0.5 * (b0 + b1);
  cam.cx = 0.5 * cam.width - ac / cam.scale;
  cam.cy = 0.5 * cam.height + bc / cam.scale;
  return cam;
}

Image::Image(int w, int h, Rgb fill)
    : width(w), height(h), rgb(static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3) {
  for (std::size_t i = 0; i < rgb.size(); i += 3) {
    rgb[i] = fill.r;
    rgb[i + 1] = fill.g;
    rgb[i + 2] = fill.b;
  }
}

Rgb Image::at(int x, int y) const {
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                         static_cast<std::size_t>(x)) *
                        3;
  return {rgb[i], rgb[i + 1], rgb[i + 2]};
}

void Image::set(int x, int y, Rgb c) {
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                         static_cast<std::size_t>(x)) *
                        3;
  rgb[i] = c.r;
  rgb[i + 1] = c.g;
  rgb[i + 2] = c.b;
}

RenderResult render(std::span<const RenderItem> items, const RenderSettings& settings) {
  for (std::size_t i = 0; i < items.size(); ++i)
    if (!(items[i].opacity >= 0.0 && items[i].opacity <= 1.0))
      throw InputError("render: mesh " + std::to_string(i) +
                       ": opacity = " + format_number(items[i].opacity) + ": must be in [0, 1]");
  RenderResult result;
  result.camera = make_camera(items, settings);
  const Camera& cam = result.camera;
  Scene scene;
  build_scene(scene, items, settings);
  const Shader shader(scene, cam, settings, items_bounds(items));

  result.image = Image(cam.width, cam.height, settings.background);
  Image& image = result.image;
  const int hardware = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  const int threads =
      std::clamp(settings.threads > 0 ? settings.threads : std::min(hardware, 8), 1, cam.height);
  std::atomic<int> next_row{0};
  auto work = [&] {
    for (int y = next_row++; y < cam.height; y = next_row++)
      for (int x = 0; x < cam.width; ++x) image.set(x, y, shader.pixel(x, y));
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  return result;
}

Rgb render_palette_color(std::uint64_t seed, std::size_t index) {
  constexpr double kGolden = 0.6180339887498949;
  const double start = static_cast<double>(splitmix64(seed) >> 11) * 0x1.0p-53;
  const double hue = start + static_cast<double>(index % 1000003) * kGolden;
  static constexpr std::array<double, 3> kSaturation{0.55, 0.38, 0.68};
  static constexpr std::array<double, 2> kValue{0.90, 0.78};
  return hsv_to_rgb(hue - std::floor(hue), kSaturation[index % 3], kValue[(index / 3) % 2]);
}

std::string encode_png(const Image& image) {
  if (image.width < 1 || image.height < 1 ||
      image.rgb.size() != static_cast<std::size_t>(image.width) * image.height * 3)
    throw std::invalid_argument("encode_png: image size " + std::to_string(image.width) + " x " +
                                std::to_string(image.height) + " does not match its pixel data");
  std::string out;
  char error_text[256] = "libpng failed";
  if (!encode_png_raw(image, out, error_text))
    throw std::runtime_error(std::string("encode_png: ") + error_text);
  return out;
}

void write_png(const std::filesystem::path& path, const Image& image) {
  write_file_atomically(path, encode_png(image));
}

}  // namespace drystone::model

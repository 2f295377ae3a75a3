#pragma once
/// @file render.hpp
/// Headless preview renderer: triangle meshes to an RGB image (and PNG), by ray casting with
/// model::RayCaster, one primary ray per pixel. Used by `drystone render` to look at planned walls
/// (`asbuilt.ply`, `target.ply`) and at stones without a GUI.
///
/// Frames and units: meshes are given in one common frame (normally the site frame: ENU, x east,
/// y north, z up), metres. Images are row-major, row 0 at the top, 8-bit sRGB-ish RGB, no alpha;
/// pixel (i, j) covers [i, i+1) x [j, j+1) in pixel coordinates and its ray goes through the
/// pixel centre (i + 0.5, j + 0.5).
///
/// Views (all framing every vertex of every mesh, plus a margin):
/// - `front`: orthographic, looking along +y (image right = +x, image up = +z);
/// - `back`: orthographic, looking along -y (right = -x, up = +z);
/// - `left`: orthographic, looking along +x (right = -y, up = +z), i.e. seen from the -x side;
/// - `right`: orthographic, looking along -x (right = +y, up = +z);
/// - `top`: orthographic, looking down -z (right = +x, up = +y);
/// - `iso`: perspective from the (-x, -y, +z) corner towards the scene centre.
///
/// Shading: ambient + Lambert from a fixed sun (from above, front-left: direction towards the sun
/// (-0.4, -0.6, 1) normalised) with an optional shadow ray (only opaque meshes cast shadows) +
/// a weak headlight. Faces are shaded two-sided (open surfaces look the same from both sides).
/// Semi-transparent meshes are composited front to back along the primary ray.
///
/// Determinism: the output depends only on the inputs (meshes, items' order, settings); the
/// number of threads does not change a single pixel.
///
/// Thread-safety: every function here is reentrant; render() uses its own worker threads
/// internally and shares nothing between calls.

#include "drystone/model/errors.hpp"
#include "drystone/model/geometry.hpp"
#include "drystone/model/mesh.hpp"

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace drystone::model {

/// 8-bit RGB colour.
struct Rgb {
  std::uint8_t r{0};
  std::uint8_t g{0};
  std::uint8_t b{0};
  friend bool operator==(const Rgb&, const Rgb&) = default;
};

enum class RenderView { kFront, kBack, kLeft, kRight, kTop, kIso };

/// "front", "back", "left", "right", "top", "iso" (exact, lower case). Anything else throws
/// drystone::InputError naming the value and the accepted names.
RenderView parse_render_view(std::string_view name);
std::string_view to_string(RenderView view);

/// One mesh to draw.
struct RenderItem {
  TriangleMesh mesh;         ///< any triangle mesh, open or closed; copied into the scene
  Rgb color{176, 160, 140};  ///< base colour (ignored when color_components is set)
  double opacity{1.0};       ///< in [0, 1]; below 1 the mesh is composited semi-transparently
  /// Colour every face-connected component (model::split_components) with its own palette
  /// colour (render_palette_color with the settings' palette_seed), e.g. one per stone.
  bool color_components{false};
  /// Darken boundary edges and creases (dihedral angle above outline_crease_deg) so that open
  /// surfaces such as target faces read as outlines; width RenderSettings::outline_px.
  bool outline{false};
};

struct RenderSettings {
  RenderView view{RenderView::kFront};
  int width_px{1024};  ///< image width, [1, kMaxImageSide]
  /// Image height; 0 derives it from the framed extents' aspect ratio (clamped to kMaxImageSide).
  int height_px{0};
  /// Margin on each side, as a fraction of the larger framed extent, [0, 1].
  double margin_fraction{0.05};
  Rgb background{255, 255, 255};
  double ambient{0.22};  ///< ambient light, [0, 1]
  bool shadows{true};    ///< cast a shadow ray towards the sun from every visible point
  /// Draw a ground plane with a grid at the lowest z of the scene (extending half the scene's
  /// size around it; grid step 1, 2 or 5 x 10^k m for about 10 lines). Off: plain background.
  bool ground_grid{false};
  double iso_fov_deg{35.0};  ///< iso only: sets the camera distance (wider = closer), (0, 120)
  double outline_px{1.5};    ///< outline width in pixels, > 0
  double outline_crease_deg{35.0};
  std::uint64_t palette_seed{1};
  /// Worker threads; 0 = hardware concurrency (at most 8). Does not change the result.
  int threads{0};
};

inline constexpr int kMaxImageSide = 16384;

/// Throws drystone::InputError naming the field and value when a setting is out of range.
void validate(const RenderSettings& settings);

/// A primary ray: origin and unit direction, scene frame.
struct CameraRay {
  Vector3 origin{Vector3::Zero()};
  Vector3 direction{Vector3::UnitY()};
};

/// The camera of one render: maps pixel coordinates to rays and scene points to pixel
/// coordinates. Orthographic: `position` is a point on the optical axis, `scale` metres per
/// pixel. Perspective: `position` is the eye, `scale` is the tangent of the angle per pixel.
struct Camera {
  bool perspective{false};
  Vector3 position{Vector3::Zero()};
  Vector3 forward{Vector3::UnitY()};  ///< viewing direction, unit
  Vector3 right{Vector3::UnitX()};    ///< image +x, unit
  Vector3 up{Vector3::UnitZ()};       ///< image -y (rows go down), unit
  double scale{1.0};
  double cx{0.0};  ///< pixel coordinates of the optical axis
  double cy{0.0};
  double near_offset_m{0.0};  ///< orthographic: rays start this far before `position`
  int width{1};
  int height{1};

  /// The primary ray through pixel coordinates (px, py) (pixel centre of (i, j): i+0.5, j+0.5).
  CameraRay ray(double px, double py) const;
  /// Pixel coordinates of a scene point (perspective: the point must be in front of the eye).
  Eigen::Vector2d project(const Vector3& point) const;
};

/// Frames every vertex of `items` for `settings.view` (validated first). Throws InputError
/// when no item has a face.
Camera make_camera(std::span<const RenderItem> items, const RenderSettings& settings);

/// Row-major RGB image, 3 bytes per pixel.
struct Image {
  int width{0};
  int height{0};
  std::vector<std::uint8_t> rgb;

  Image() = default;
  Image(int w, int h, Rgb fill = {});
  Rgb at(int x, int y) const;  ///< precondition: inside
  void set(int x, int y, Rgb c);
};

struct RenderResult {
  Image image;
  Camera camera;
};

/// Renders the items. Throws InputError for bad settings, opacities outside [0, 1] or when
/// there is nothing (no faces) to render.
RenderResult render(std::span<const RenderItem> items, const RenderSettings& settings);

/// Palette colour `index` for `seed`: well-separated hues (golden-ratio steps from a seeded
/// start), medium saturation, bright. Deterministic across platforms.
Rgb render_palette_color(std::uint64_t seed, std::size_t index);

/// Encodes an image as an 8-bit RGB PNG (no timestamps: same image, same bytes).
std::string encode_png(const Image& image);
/// Writes encode_png(image) atomically (temporary file + rename, see write_file_atomically);
/// throws std::runtime_error naming the path on failure.
void write_png(const std::filesystem::path& path, const Image& image);

}  // namespace drystone::model

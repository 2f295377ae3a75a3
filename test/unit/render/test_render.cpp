// drystone::model renderer: camera framing, coverage, compositing, palette, PNG output.
#include "drystone/model/render.hpp"

#include <gtest/gtest.h>
#include <png.h>
#include <unistd.h>

#include <filesystem>
#include <set>
#include <tuple>

namespace drystone::model {
namespace {

/// Axis-aligned box [lo, hi], outward-facing triangles.
TriangleMesh box_mesh(const Vector3& lo, const Vector3& hi) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.emplace_back(i & 1 ? hi.x() : lo.x(), i & 2 ? hi.y() : lo.y(),
                            i & 4 ? hi.z() : lo.z());
  m.faces = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
             {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

TriangleMesh unit_cube() {
  return box_mesh(Vector3::Zero(), Vector3::Ones());
}

RenderItem item(TriangleMesh mesh, Rgb color = {200, 60, 40}, double opacity = 1.0) {
  RenderItem it;
  it.mesh = std::move(mesh);
  it.color = color;
  it.opacity = opacity;
  return it;
}

TEST(Render, UnitCubeFromFrontCoversExpectedRectangle) {
  const std::vector<RenderItem> items{item(unit_cube())};
  RenderSettings s;
  s.view = RenderView::kFront;
  s.width_px = 110;  // frame 1.1 m (5 % margin each side) -> 1 cm per pixel
  const auto result = render(items, s);
  ASSERT_EQ(result.image.width, 110);
  ASSERT_EQ(result.image.height, 110);
  EXPECT_NEAR(result.camera.scale, 0.01, 1e-12);
  // The cube spans x, z in [0, 1] -> columns and rows [5, 105).
  const Eigen::Vector2d top_left = result.camera.project(Vector3(0, 0, 1));
  EXPECT_NEAR(top_left.x(), 5.0, 1e-9);
  EXPECT_NEAR(top_left.y(), 5.0, 1e-9);
  int covered = 0, background = 0;
  for (int y = 0; y < 110; ++y) {
    for (int x = 0; x < 110; ++x) {
      const bool inside = x >= 5 && x < 105 && y >= 5 && y < 105;
      const Rgb c = result.image.at(x, y);
      if (inside) {
        EXPECT_NE(c, s.background) << x << "," << y;
        covered += c != s.background;
      } else {
        EXPECT_EQ(c, s.background) << x << "," << y;
        background += c == s.background;
      }
    }
  }
  EXPECT_EQ(covered, 100 * 100);
  EXPECT_EQ(background, 110 * 110 - 100 * 100);
  // The front face (normal -y) is lit by the sun and the headlight: a shade of the cube colour.
  const Rgb c = result.image.at(55, 55);
  EXPECT_GT(c.r, c.g);
  EXPECT_GT(c.g, c.b / 2);
}

TEST(Render, ViewsFrameTheMeshOnTheirAxes) {
  const std::vector<RenderItem> items{item(box_mesh(Vector3(0, 0, 0), Vector3(2, 1, 0.5)))};
  RenderSettings s;
  s.width_px = 220;
  // 2 m along x, 0.5 m along z, margin 0.1 m: 2.2 x 0.7 m -> 220 x 70 px.
  s.view = RenderView::kFront;
  auto r = render(items, s);
  EXPECT_EQ(r.image.height, 70);
  EXPECT_NEAR(r.camera.project(Vector3(0, 0, 0)).x(), 10.0, 1e-9);  // x grows to the right
  s.view = RenderView::kBack;
  r = render(items, s);
  EXPECT_NEAR(r.camera.project(Vector3(0, 0, 0)).x(), 210.0, 1e-9);  // x grows to the left
  // Top: 2 m along x, 1 m along y -> 2.2 x 1.2 m; +y is up in the image.
  s.view = RenderView::kTop;
  r = render(items, s);
  EXPECT_EQ(r.image.height, 120);
  EXPECT_LT(r.camera.project(Vector3(0, 1, 0)).y(), r.camera.project(Vector3(0, 0, 0)).y());
  // Left (along +x): y to the left; 1 m along y, 0.5 m along z, margin 0.05 m.
  s.view = RenderView::kLeft;
  r = render(items, s);
  EXPECT_EQ(r.image.height, 220 * 6 / 11);
  EXPECT_LT(r.camera.project(Vector3(0, 1, 0)).x(), r.camera.project(Vector3(0, 0, 0)).x());
  s.view = RenderView::kRight;
  r = render(items, s);
  EXPECT_GT(r.camera.project(Vector3(0, 1, 0)).x(), r.camera.project(Vector3(0, 0, 0)).x());
}

TEST(Render, IsoViewSeesTheWholeCube) {
  const std::vector<RenderItem> items{item(unit_cube())};
  RenderSettings s;
  s.view = RenderView::kIso;
  s.width_px = 200;
  s.ground_grid = true;
  const auto r = render(items, s);
  ASSERT_TRUE(r.camera.perspective);
  for (int i = 0; i < 8; ++i) {
    const Vector3 corner(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    const auto p = r.camera.project(corner);
    EXPECT_GE(p.x(), 0.0);
    EXPECT_LE(p.x(), r.image.width);
    EXPECT_GE(p.y(), 0.0);
    EXPECT_LE(p.y(), r.image.height);
  }
  const auto centre = r.camera.project(Vector3(0.5, 0.5, 0.5));
  const Rgb c = r.image.at(int(centre.x()), int(centre.y()));
  EXPECT_GT(c.r, c.b);  // the cube, not the grey ground or the white background
  // Perspective: every primary ray starts at the eye.
  EXPECT_EQ(r.camera.ray(centre.x(), centre.y()).origin, r.camera.position);
}

TEST(Render, UnknownViewRejected) {
  EXPECT_THROW(parse_render_view("side"), InputError);
  EXPECT_THROW(parse_render_view("Front"), InputError);
  EXPECT_THROW(parse_render_view(""), InputError);
  for (const char* name : {"front", "back", "left", "right", "top", "iso"})
    EXPECT_EQ(to_string(parse_render_view(name)), name);
  try {
    parse_render_view("side");
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'side'"), std::string::npos) << e.what();
  }
}

TEST(Render, BadSettingsAndEmptyScenesRejected) {
  const std::vector<RenderItem> items{item(unit_cube())};
  RenderSettings s;
  s.width_px = 0;
  EXPECT_THROW(render(items, s), InputError);
  s.width_px = kMaxImageSide + 1;
  EXPECT_THROW(render(items, s), InputError);
  s = {};
  s.height_px = -1;
  EXPECT_THROW(render(items, s), InputError);
  s = {};
  s.margin_fraction = -0.1;
  EXPECT_THROW(validate(s), InputError);
  EXPECT_THROW(render(std::vector<RenderItem>{item(TriangleMesh{})}, RenderSettings{}), InputError);
  EXPECT_THROW(render(std::vector<RenderItem>{}, RenderSettings{}), InputError);
  EXPECT_THROW(render(std::vector<RenderItem>{item(unit_cube(), {}, 1.5)}, RenderSettings{}),
               InputError);
}

TEST(Render, ComponentsGetDistinctPaletteColours) {
  TriangleMesh two = unit_cube();
  two.append(box_mesh(Vector3(2, 0, 0), Vector3(3, 1, 1)));
  RenderItem it = item(two);
  it.color_components = true;
  RenderSettings s;
  s.width_px = 100;
  s.shadows = false;
  const auto r = render(std::vector<RenderItem>{it}, s);
  const auto a = r.camera.project(Vector3(0.5, 0, 0.5));
  const auto b = r.camera.project(Vector3(2.5, 0, 0.5));
  const Rgb ca = r.image.at(int(a.x()), int(a.y())), cb = r.image.at(int(b.x()), int(b.y()));
  EXPECT_NE(ca, cb);
  EXPECT_NE(ca, s.background);
  EXPECT_NE(cb, s.background);
  // Palette: deterministic, distinct for neighbouring indices, seed-dependent.
  std::set<std::tuple<int, int, int>> seen;
  for (std::size_t i = 0; i < 12; ++i) {
    const Rgb c = render_palette_color(7, i);
    EXPECT_EQ(c, render_palette_color(7, i));
    seen.insert({c.r, c.g, c.b});
  }
  EXPECT_EQ(seen.size(), 12u);
  EXPECT_NE(render_palette_color(1, 0), render_palette_color(2, 0));
}

TEST(Render, TranslucentSheetBlendsOverTheCube) {
  TriangleMesh sheet;  // a 3 x 3 m sheet in front of the cube (y = -0.5)
  sheet.vertices = {{-1, -0.5, -1}, {2, -0.5, -1}, {2, -0.5, 2}, {-1, -0.5, 2}};
  sheet.faces = {{0, 1, 2}, {0, 2, 3}};
  RenderSettings s;
  s.width_px = 120;
  const auto opaque_only =
      render(std::vector<RenderItem>{item(unit_cube()), item(sheet, {0, 0, 255}, 0.0)}, s);
  const auto veiled =
      render(std::vector<RenderItem>{item(unit_cube()), item(sheet, {0, 0, 255}, 0.4)}, s);
  const auto p = veiled.camera.project(Vector3(0.5, 0, 0.5));
  const Rgb bare = opaque_only.image.at(int(p.x()), int(p.y()));
  const Rgb blend = veiled.image.at(int(p.x()), int(p.y()));
  EXPECT_LT(blend.r, bare.r);  // less red, more blue: the cube shows through the blue sheet
  EXPECT_GT(blend.b, bare.b);
  EXPECT_GT(blend.r, 40);
  // The sheet alone over the background is a light blue, not the background.
  const Rgb corner = veiled.image.at(10, 10);
  EXPECT_NE(corner, s.background);
  EXPECT_GT(corner.b, corner.r);
}

TEST(Render, OutlinesDarkenSheetBorders) {
  TriangleMesh sheet;
  sheet.vertices = {{0, 0, 0}, {1, 0, 0}, {1, 0, 1}, {0, 0, 1}};
  sheet.faces = {{0, 1, 2}, {0, 2, 3}};
  RenderItem it = item(sheet, {70, 130, 200}, 0.3);
  it.outline = true;
  RenderSettings s;
  s.width_px = 110;
  const auto r = render(std::vector<RenderItem>{it}, s);
  const Rgb border = r.image.at(5, 55), inner = r.image.at(55, 30);
  EXPECT_LT(int(border.r) + border.g + border.b, int(inner.r) + inner.g + inner.b);
  // The diagonal between the two coplanar triangles is no outline.
  EXPECT_EQ(r.image.at(55, 55), inner);
}

TEST(Render, ThreadCountDoesNotChangeThePixels) {
  TriangleMesh two = unit_cube();
  two.append(box_mesh(Vector3(1.5, 0.3, 0), Vector3(2.2, 1, 1.6)));
  RenderItem it = item(two);
  it.color_components = true;
  RenderSettings s;
  s.view = RenderView::kIso;
  s.width_px = 160;
  s.ground_grid = true;
  s.threads = 1;
  const auto one = render(std::vector<RenderItem>{it}, s);
  s.threads = 3;
  const auto three = render(std::vector<RenderItem>{it}, s);
  EXPECT_EQ(one.image.rgb, three.image.rgb);
  EXPECT_EQ(encode_png(one.image), encode_png(three.image));
}

TEST(Render, PngWrittenAndReadableWithLibpng) {
  const std::vector<RenderItem> items{item(unit_cube())};
  RenderSettings s;
  s.width_px = 64;
  s.height_px = 48;
  const auto r = render(items, s);
  ASSERT_EQ(r.image.width, 64);
  ASSERT_EQ(r.image.height, 48);
  const auto dir = std::filesystem::temp_directory_path() /
                   ("drystone-render-test-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto path = dir / "cube.png";
  write_png(path, r.image);
  EXPECT_FALSE(std::filesystem::exists(path.string() + ".partial"));

  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  ASSERT_TRUE(png_image_begin_read_from_file(&png, path.c_str())) << png.message;
  EXPECT_EQ(png.width, 64u);
  EXPECT_EQ(png.height, 48u);
  png.format = PNG_FORMAT_RGB;
  std::vector<std::uint8_t> pixels(PNG_IMAGE_SIZE(png));
  ASSERT_TRUE(png_image_finish_read(&png, nullptr, pixels.data(), 0, nullptr)) << png.message;
  EXPECT_EQ(pixels, r.image.rgb);
  const auto pixel = [&](int x, int y) {
    const std::size_t i = (std::size_t(y) * 64 + std::size_t(x)) * 3;
    return Rgb{pixels[i], pixels[i + 1], pixels[i + 2]};
  };
  EXPECT_EQ(pixel(0, 0), s.background);
  EXPECT_EQ(pixel(32, 24), r.image.at(32, 24));
  EXPECT_NE(pixel(32, 24), s.background);
  std::filesystem::remove_all(dir);

  EXPECT_THROW(write_png(dir / "no" / "such" / "dir.png", r.image), std::runtime_error);
}

}  // namespace
}  // namespace drystone::model

# Renderer unit tests: framing, compositing, palette, PNG round trip (read back with libpng itself).
find_package(PNG REQUIRED)
drystone_add_test(test_unit_render
  SOURCES test_render.cpp
  LIBS drystone::render PNG::PNG
  LABELS "unit;render")

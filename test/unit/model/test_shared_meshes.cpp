// Reads the 132 real stone meshes of ../shared/data/stones/stonepacking3d (when present) the way
// `drystone stones info` does.
#include "drystone/model/mesh_io.hpp"
#include "drystone/model/stone.hpp"

#include <gtest/gtest.h>

#include <filesystem>

namespace drystone::model {
namespace {

TEST(SharedMeshes, AllStonePacking3dMeshesLoadAsClosedStones) {
  const std::filesystem::path dir = std::filesystem::path(DRYSTONE_SHARED_DIR) / "data/stones/stonepacking3d";
  if (!std::filesystem::is_directory(dir)) GTEST_SKIP() << "no shared data at " << dir << " (../shared is absent)";
  std::size_t count = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".obj") continue;
    auto mesh = read_mesh(entry.path());
    mesh.scale(0.05);  // about centimetres -> boulder size (0.35-0.8 m)
    const Stone stone = make_stone(entry.path().stem().string(), std::move(mesh));
    EXPECT_TRUE(analyze_mesh(stone.mesh).is_valid_solid()) << entry.path();
    EXPECT_GT(stone.mass(), 10.0) << entry.path();
    ++count;
  }
  EXPECT_EQ(count, 132u);
}

}  // namespace
}  // namespace drystone::model

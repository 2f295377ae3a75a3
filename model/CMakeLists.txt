# drystone_model: the shared vocabulary under every other module (geometry, meshes, point clouds,
# stones, the site, the machine model). Depends on nothing of drystone.
file(GLOB model_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
drystone_add_library(model
  SOURCES ${model_sources}
  PUBLIC_DEPS Eigen3::Eigen spdlog::spdlog
  PRIVATE_DEPS yaml-cpp nlohmann_json::nlohmann_json urdfdom::urdfdom_model)

# The PCL bridge lives in its own small library so that only modules that really use PCL pay for
# its headers and link line.
drystone_add_library(model_pcl
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/pcl/pcl_bridge.cpp
  PUBLIC_DEPS drystone::model ${PCL_COMMON_LIBRARIES})
target_include_directories(drystone_model_pcl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/pcl/include)
# SYSTEM: warnings inside PCL's (and, through it, Eigen's) headers are not ours to fix.
target_include_directories(drystone_model_pcl SYSTEM PUBLIC ${PCL_INCLUDE_DIRS})

# The ray caster (Embree 3) is its own small library for the same reason.
find_package(embree 3 REQUIRED)
drystone_add_library(raycast
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/raycast/raycast.cpp
  PUBLIC_DEPS drystone::model
  PRIVATE_DEPS embree)
target_include_directories(drystone_raycast PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/raycast/include)

# The headless preview renderer (ray casting + PNG), also its own small library.
find_package(PNG REQUIRED)
drystone_add_library(render
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/render/render.cpp
  PUBLIC_DEPS drystone::model
  PRIVATE_DEPS drystone::raycast PNG::PNG)
target_include_directories(drystone_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/render/include)

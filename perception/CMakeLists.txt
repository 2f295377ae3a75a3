# drystone_perception: point clouds -> scene maps, stone detections, in-grapple reconstructions and
# ICP-refined poses (paper section 3.2). Plain data in (model clouds, poses, meshes, parameters),
# plain data + status out; no dependency on hal/, fsm/ or CAN. PCL stays private: the public
# headers expose only model/Eigen types, and PCL is confined to five translation units
# (scene_map, detection, reconstruction, refinement, cloud_io) because each costs 15-20 s to compile.
drystone_add_library(perception
  SOURCES
    ${CMAKE_CURRENT_SOURCE_DIR}/src/cloud_ops.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/cloud_io.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/detection.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/mesh_repair.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/params.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/reconstruction.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/refinement.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/scene_map.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/self_filter.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/visibility.cpp
  PUBLIC_DEPS drystone::model
  PRIVATE_DEPS drystone::raycast drystone::model_pcl ${PCL_LIBRARIES} yaml-cpp)
target_include_directories(drystone_perception PRIVATE ${PCL_INCLUDE_DIRS})

# drystone_perception_testing: a small VLP-16-like scanner over model::RayCaster, scene builders
# (staging area, partly built wall, held stone in the grapple) and a point-to-mesh distance, for
# tests and benchmarks only. Swap the scanner for the simulator's once sim/ provides its VLP-16s.
drystone_add_library(perception_testing
  SOURCES
    ${CMAKE_CURRENT_SOURCE_DIR}/testing/src/lidar_scanner.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/testing/src/scenes.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/testing/src/surface_distance.cpp
  PUBLIC_DEPS drystone::perception drystone::raycast
  PRIVATE_DEPS drystone::model_pcl ${PCL_LIBRARIES})
target_include_directories(drystone_perception_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/testing/include)
target_include_directories(drystone_perception_testing PRIVATE ${PCL_INCLUDE_DIRS})

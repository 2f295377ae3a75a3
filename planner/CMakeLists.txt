# drystone_planner: where the next stone goes (geometric planner, validated with ODE), how to
# grasp it and how to move the arm. Plain data in, plain data + status out: no CAN, no FSM.
# PCL stays in the .cpp files.
file(GLOB planner_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
drystone_add_library(planner
  SOURCES ${planner_sources}
  PUBLIC_DEPS drystone::model drystone::physics drystone::raycast
  PRIVATE_DEPS drystone::model_pcl ${PCL_LIBRARIES} ${OMPL_LIBRARIES} PkgConfig::CCD nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads yaml-cpp)
target_include_directories(drystone_planner SYSTEM PRIVATE ${PCL_INCLUDE_DIRS} ${OMPL_INCLUDE_DIRS})
# GCC 12 reports -Warray-bounds false positives inside Eigen's SSE code once it is inlined into
# PCL's registration templates; the code is correct (it is Eigen's aligned load path).
set_source_files_properties(src/pcl_tools.cpp PROPERTIES COMPILE_OPTIONS "-Wno-array-bounds")

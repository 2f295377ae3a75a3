# drystone_firmware_like: the runtime and the command-line entry points. The `drystone`
# executable (build/bin/drystone) is a thin main() over this library so that tests can call the
# same command functions.
#
# drystone_firmware_like_runtime: the control cycle (src/runtime*.cpp) on its own, over the fsm,
# tasks and hal libraries only (no PCL, planner or simulator), so that its functional tests and
# the control-cycle benchmark build without them.
file(GLOB runtime_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/runtime*.cpp)
drystone_add_library(firmware_like_runtime
  SOURCES ${runtime_sources}
  PUBLIC_DEPS drystone::fsm drystone::tasks drystone::hal drystone::hal_mock
  PRIVATE_DEPS yaml-cpp)

file(GLOB firmware_like_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(FILTER firmware_like_sources EXCLUDE REGEX "/runtime[^/]*\\.cpp$")
drystone_add_library(firmware_like
  SOURCES ${firmware_like_sources}
  PUBLIC_DEPS drystone::model drystone::planner drystone::render drystone::perception CLI11::CLI11
    drystone::firmware_like_runtime
  PRIVATE_DEPS drystone::sim nlohmann_json::nlohmann_json spdlog::spdlog)

add_executable(drystone main.cpp)
target_link_libraries(drystone PRIVATE drystone::firmware_like drystone_warnings)

# drystone_firmware_like: the runtime and the command-line entry points. The `drystone`
# executable (build/bin/drystone) is a thin main() over this library so that tests can call the
# same command functions.
file(GLOB firmware_like_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
drystone_add_library(firmware_like
  SOURCES ${firmware_like_sources}
  PUBLIC_DEPS drystone::model drystone::planner drystone::render drystone::perception CLI11::CLI11
  PRIVATE_DEPS drystone::sim nlohmann_json::nlohmann_json spdlog::spdlog)

add_executable(drystone main.cpp)
target_link_libraries(drystone PRIVATE drystone::firmware_like drystone_warnings)

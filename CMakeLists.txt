cmake_minimum_required(VERSION 3.25)
project(drystone VERSION 0.1.0 LANGUAGES CXX C)

# ---- build settings -------------------------------------------------------------------------------
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(DRYSTONE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(DRYSTONE_BUILD_TESTS "Build the test suites" ON)
option(DRYSTONE_BUILD_BENCHMARKS "Build the benchmarks" ON)
# Developer aid: leave modules (and their tests) out of a build tree, e.g. "sim;perception".
set(DRYSTONE_SKIP_MODULES "" CACHE STRING "Modules to leave out of this build tree")

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

include(cmake/DrystoneTargets.cmake)

# ---- dependencies (all Debian 12 packages, see scripts/install-deps.sh) ----------------------------
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
pkg_check_modules(CCD REQUIRED IMPORTED_TARGET ccd)
find_package(PCL 1.13 REQUIRED COMPONENTS common io kdtree search filters features sample_consensus
             segmentation surface registration)
find_package(ompl REQUIRED)
find_package(urdfdom REQUIRED)
if(DRYSTONE_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
endif()
if(DRYSTONE_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# ---- modules: one library target per folder, dependencies point downwards --------------------------
# model       shared vocabulary: geometry, meshes, clouds, stones, site, machine model
# physics     ODE world: terrain + stones as rigid bodies (used by sim and planner)
# hal         machine interfaces, CAN protocol, transports, HEAP CAN driver, HAL mock
# sim         the simulated HEAP: ODE machine + LiDARs speaking the real CAN/VLP-16 bytes
# perception  point clouds -> maps, detections, reconstructions, refined poses
# planner     placements (geometric planner), grasps and arm motions
# tasks       task graph executor
# fsm         hierarchical state machine (pure logic)
# firmware_like  runtime, control cycle, CLI entry points -> build/bin/drystone
foreach(module model physics hal sim perception planner tasks fsm firmware_like)
  if(NOT module IN_LIST DRYSTONE_SKIP_MODULES)
    add_subdirectory(${module})
  endif()
endforeach()

if(DRYSTONE_BUILD_TESTS)
  add_subdirectory(test)
endif()

# drystone_physics: the ODE world (terrain + stones as rigid bodies + kinematic jaws) and the
# planner's settle/placement validation. Used by sim (the simulated HEAP) and planner.
# ODE and qhull stay private: public headers expose only model/Eigen types.
find_package(Qhull CONFIG REQUIRED)  # libqhull-dev (reentrant qhull_r for thread-safe hulls)

drystone_add_library(physics
  SOURCES
    ${CMAKE_CURRENT_SOURCE_DIR}/src/contact_manifold.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/convex_hull.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/ode_runtime.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/settle.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/terrain_contact.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/world.cpp
  PUBLIC_DEPS drystone::model
  PRIVATE_DEPS PkgConfig::ODE PkgConfig::CCD Qhull::qhull_r spdlog::spdlog)
# ODE's precision.h picks double unless dIDESINGLE; dIDEDOUBLE makes the choice explicit without
# redefining dDOUBLE (which precision.h defines itself). ode_runtime.hpp static_asserts it.
target_compile_definitions(drystone_physics PRIVATE dIDEDOUBLE)

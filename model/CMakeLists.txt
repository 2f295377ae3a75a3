# drystone_model: the shared vocabulary under every other module.
drystone_add_library(model
  SOURCES
    src/assert.cpp
  PUBLIC_DEPS Eigen3::Eigen spdlog::spdlog)

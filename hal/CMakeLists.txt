# drystone_hal: machine interfaces, the HEAP CAN protocol (hal/dbc/heap.dbc), CAN transports and
# the HEAP CAN driver. drystone_hal_mock: in-memory arm/grapple/LiDAR/pose with fault knobs.
drystone_add_library(hal
  SOURCES
    src/can_uri.cpp
    src/candump_log.cpp
    src/cannelloni_bus.cpp
    src/command_limits.cpp
    src/crc8.cpp
    src/dbc.cpp
    src/e2e.cpp
    src/fault_injecting_bus.cpp
    src/hal_strings.cpp
    src/heap_can_driver.cpp
    src/heap_protocol.cpp
    src/inproc_bus.cpp
    src/lifecycle.cpp
    src/lockstep_bus.cpp
    src/socketcan_bus.cpp
  PUBLIC_DEPS drystone::model Eigen3::Eigen
  PRIVATE_DEPS spdlog::spdlog)
target_compile_definitions(drystone_hal PRIVATE
  DRYSTONE_HAL_DBC_PATH="${CMAKE_CURRENT_SOURCE_DIR}/dbc/heap.dbc")

# The HAL mock is a product (ros2_control mock_components): built and tested like every backend.
add_library(drystone_hal_mock src/mock/mock_machine.cpp)
add_library(drystone::hal_mock ALIAS drystone_hal_mock)
target_link_libraries(drystone_hal_mock PUBLIC drystone::hal PRIVATE drystone_warnings)

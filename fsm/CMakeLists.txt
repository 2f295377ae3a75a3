# drystone_fsm: the hierarchical state machine of the controller, pure logic (events, fault flags
# and time in; actions and log records out). No threads, sockets, PCL or clocks.
file(GLOB fsm_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
drystone_add_library(fsm
  SOURCES ${fsm_sources}
  PUBLIC_DEPS drystone::model)

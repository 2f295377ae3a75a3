# drystone_tasks: the task graph (named tasks with dependencies, budgets and cooperative
# cancellation) on a small worker pool; see tasks/include/drystone/tasks/task_graph.hpp for why
# it is our own executor and not oneTBB's flow graph.
file(GLOB tasks_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
drystone_add_library(tasks
  SOURCES ${tasks_sources}
  PUBLIC_DEPS drystone::model Threads::Threads)

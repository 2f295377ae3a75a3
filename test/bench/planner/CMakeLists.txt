if(DRYSTONE_BUILD_BENCHMARKS)
  # Grasp and motion planning time per pick-and-place on the paper-wall placements.
  add_executable(bench_grasp_motion bench_grasp_motion.cpp)
  target_link_libraries(bench_grasp_motion PRIVATE drystone::planner benchmark::benchmark_main drystone_warnings)
  target_include_directories(bench_grasp_motion PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/planner)
  target_compile_definitions(bench_grasp_motion PRIVATE DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
if(DRYSTONE_BUILD_BENCHMARKS)
  # Geometric planner: time per planned stone with 10, 40 and 160 stones in the inventory.
  add_executable(bench_placement bench_placement.cpp)
  target_link_libraries(bench_placement PRIVATE drystone::planner benchmark::benchmark_main drystone_warnings)
  target_compile_definitions(bench_placement PRIVATE DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

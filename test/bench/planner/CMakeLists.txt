if(DRYSTONE_BUILD_BENCHMARKS)
  # Grasp and motion planning time per pick-and-place on the paper-wall placements.
  add_executable(bench_grasp_motion bench_grasp_motion.cpp)
  target_link_libraries(bench_grasp_motion PRIVATE drystone::planner benchmark::benchmark_main drystone_warnings)
  target_include_directories(bench_grasp_motion PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/planner)
  target_compile_definitions(bench_grasp_motion PRIVATE DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

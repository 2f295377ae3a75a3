if(DRYSTONE_BUILD_BENCHMARKS)
  add_executable(bench_perception bench_perception.cpp)
  target_link_libraries(bench_perception PRIVATE drystone::perception drystone::perception_testing
                                                 benchmark::benchmark_main drystone_warnings)
  target_compile_definitions(bench_perception PRIVATE DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

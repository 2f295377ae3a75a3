if(DRYSTONE_BUILD_BENCHMARKS)
  add_executable(bench_physics bench_physics.cpp)
  target_link_libraries(bench_physics PRIVATE drystone::physics benchmark::benchmark_main
                                              drystone_warnings)
  target_include_directories(bench_physics PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/physics)
endif()

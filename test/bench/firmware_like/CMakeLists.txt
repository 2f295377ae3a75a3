if(DRYSTONE_BUILD_BENCHMARKS)
  add_executable(bench_control_cycle bench_control_cycle.cpp)
  target_link_libraries(bench_control_cycle PRIVATE drystone::firmware_like_runtime
                        benchmark::benchmark_main drystone_warnings)
  set_target_properties(bench_control_cycle PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench-bin)
endif()

# bench_sim: simulated seconds per wall-clock second of the simulated HEAP (paper-wall site,
# 40 stones), idle and at full arm speed with both VLP-16s casting. Not a ctest: run by hand.
add_executable(bench_sim bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE drystone::sim drystone_warnings)
target_include_directories(bench_sim PRIVATE ${PROJECT_SOURCE_DIR}/test/unit/sim)
target_compile_definitions(bench_sim PRIVATE DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

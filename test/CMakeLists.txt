# Test tiers (CTest labels):
#   unit        one library at a time, no processes, no sockets beyond loopback
#   functional  runtime + HAL mock, or two processes over loopback
#   scenario    whole cycles on the simulated site, stepping a fake clock
#   long        slow runs kept out of the default test command (`ctest -LE long`)
include(GoogleTest)

# drystone_add_test(NAME SOURCES ... LIBS ... LABELS ...)
# One GTest executable; every TEST() becomes its own CTest entry carrying LABELS.
function(drystone_add_test NAME)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${NAME} ${ARG_SOURCES})
  target_link_libraries(${NAME} PRIVATE ${ARG_LIBS} GTest::gmock GTest::gtest_main drystone_warnings)
  target_compile_definitions(${NAME} PRIVATE
    DRYSTONE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    DRYSTONE_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    DRYSTONE_BINARY_DIR="${CMAKE_BINARY_DIR}")
  set_target_properties(${NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/test-bin)
  # CMake 3.25's gtest_discover_tests keeps only the first of several labels, so the labels are
  # joined into one ("unit:model:long"); `ctest -L unit`, `-L model` and `-LE long` match it as
  # the regular expressions they are.
  string(REPLACE ";" ":" escaped_labels "${ARG_LABELS}")
  gtest_discover_tests(${NAME}
    TEST_PREFIX "${NAME}."
    DISCOVERY_MODE PRE_TEST
    DISCOVERY_TIMEOUT 120
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR}
    PROPERTIES LABELS "${escaped_labels}")
endfunction()

# Each tier folder holds one sub-folder per module (test/unit/model, test/unit/hal, ...).
foreach(tier unit functional scenario bench)
  file(GLOB children RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/${tier} ${CMAKE_CURRENT_SOURCE_DIR}/${tier}/*)
  list(SORT children)
  foreach(child IN LISTS children)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${tier}/${child}/CMakeLists.txt AND NOT child IN_LIST DRYSTONE_SKIP_MODULES)
      add_subdirectory(${tier}/${child})
    endif()
  endforeach()
endforeach()

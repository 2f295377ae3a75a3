# Fast perception tests (default `ctest -LE long`) and the issue's "Done when" measurements
# (label long: full cabin slews, 5 detection seeds, 20 reconstructions, 200 + 50 refinements).
drystone_add_test(test_unit_perception
  SOURCES test_self_filter.cpp test_params.cpp test_bad_input.cpp test_pipeline.cpp test_mesh_repair.cpp
    test_visibility.cpp test_unexplained_objects.cpp
  LIBS drystone::perception drystone::perception_testing
  LABELS "unit;perception")
drystone_add_test(test_unit_perception_long
  SOURCES test_measurements.cpp
  LIBS drystone::perception drystone::perception_testing
  LABELS "unit;perception;long")

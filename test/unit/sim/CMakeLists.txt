drystone_add_test(test_unit_sim
  SOURCES test_vlp16.cpp test_hydraulic_arm.cpp test_heap_simulator.cpp
  LIBS drystone::sim
  LABELS "unit;sim")

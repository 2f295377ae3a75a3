drystone_add_test(test_unit_machine
  SOURCES test_machine_model.cpp
  LIBS drystone::model
  LABELS "unit;machine")

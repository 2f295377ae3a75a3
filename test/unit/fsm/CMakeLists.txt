drystone_add_test(test_unit_fsm
  SOURCES test_state_machine.cpp test_fsm_diagram.cpp
  LIBS drystone::fsm
  LABELS "unit;fsm")

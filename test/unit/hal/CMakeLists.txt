drystone_add_test(test_unit_hal
  SOURCES
    test_dbc_codec.cpp
    test_heap_driver.cpp
    test_transports.cpp
  LIBS drystone::hal
  LABELS "unit;hal")

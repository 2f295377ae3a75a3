drystone_add_test(test_unit_hal
  SOURCES
    test_dbc_codec.cpp
    test_heap_driver.cpp
    test_mock.cpp
    test_python_crosscheck.cpp
    test_transports.cpp
  LIBS drystone::hal drystone::hal_mock nlohmann_json::nlohmann_json
  LABELS "unit;hal")

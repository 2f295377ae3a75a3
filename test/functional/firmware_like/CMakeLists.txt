drystone_add_test(test_functional_firmware_like
  SOURCES test_runtime_mock.cpp test_self_test.cpp test_runtime_can.cpp
  LIBS drystone::firmware_like_runtime nlohmann_json::nlohmann_json
  LABELS "functional;firmware_like")

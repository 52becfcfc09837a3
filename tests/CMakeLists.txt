include(GoogleTest)

add_library(fabmap_test_support INTERFACE)
target_include_directories(fabmap_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fabmap_test_support INTERFACE fabmap_engine GTest::gtest GTest::gtest_main)
target_compile_definitions(fabmap_test_support INTERFACE
  FABMAP_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data")

foreach(name likelihood chow_liu filter files vocabulary)
  add_executable(test_${name} test_${name}.cpp)
  target_link_libraries(test_${name} PRIVATE fabmap_test_support)
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60)
endforeach()

include(GoogleTest)

add_library(fabmap_test_support INTERFACE)
target_include_directories(fabmap_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fabmap_test_support INTERFACE fabmap_engine GTest::gtest GTest::gtest_main)
target_compile_definitions(fabmap_test_support INTERFACE
  FABMAP_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data"
  FABMAP_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")

foreach(name likelihood chow_liu filter files vocabulary verification bailout race_cost_model postings)
  add_executable(test_${name} test_${name}.cpp)
  target_link_libraries(test_${name} PRIVATE fabmap_test_support)
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60)
endforeach()

# The real command on bad input, and on the real image sequence of ../shared/data.
add_test(NAME cli.bad_input
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_errors.sh $<TARGET_FILE:fabmap>
          ${CMAKE_CURRENT_BINARY_DIR}/cli-errors)
add_test(NAME eval.rtabmap_samples
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/real_sequence_eval.sh $<TARGET_FILE:fabmap>
          ${CMAKE_SOURCE_DIR}/../shared/data ${CMAKE_CURRENT_BINARY_DIR}/real-eval)
set_tests_properties(eval.rtabmap_samples PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)

# Storage on a real LMDB database.
add_test(NAME pipeline.feature_settings
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pipeline_consistency.sh $<TARGET_FILE:fabmap>
          ${CMAKE_SOURCE_DIR}/../shared/data ${CMAKE_CURRENT_BINARY_DIR}/pipeline 31)
set_tests_properties(pipeline.feature_settings PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)

add_executable(test_store test_store.cpp)
target_link_libraries(test_store PRIVATE fabmap_test_support fabmap_storage fabmap_proto)
gtest_discover_tests(test_store DISCOVERY_TIMEOUT 60)

# Crash safety with real processes: store_writer is killed with SIGKILL, the test checks.
add_executable(store_writer store_writer.cpp)
target_link_libraries(store_writer PRIVATE fabmap_storage spdlog::spdlog)
target_include_directories(store_writer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(test_store_crash test_store_crash.cpp)
target_link_libraries(test_store_crash PRIVATE fabmap_test_support fabmap_storage)
target_compile_definitions(test_store_crash PRIVATE
  FABMAP_STORE_WRITER="$<TARGET_FILE:store_writer>" FABMAP_CLI="$<TARGET_FILE:fabmap>")
add_dependencies(test_store_crash store_writer fabmap)
gtest_discover_tests(test_store_crash DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
add_test(NAME store.real_sequence_roundtrip
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/real_sequence_roundtrip.sh $<TARGET_FILE:fabmap>
          ${CMAKE_SOURCE_DIR}/../shared/data ${CMAKE_CURRENT_BINARY_DIR}/real-roundtrip)
set_tests_properties(store.real_sequence_roundtrip PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)

# The DDS service with real processes over loopback (distinct DDS domain per test). CTest runs
# tests side by side (tools/test.sh), so no two may share a domain. In use: 20
# service.real_sequence, 21 test_service, 22 service.fastdds_interop, 23 test_soak, 26
# test_web_view, 27-28 service.dds_security, 29 service.packet_loss, 31 pipeline.feature_settings,
# 41, 43, 44 test_failover, 42 demo.main_job (tools/demo.sh).
add_test(NAME service.real_sequence
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service_real_sequence.sh $<TARGET_FILE:fabmap>
          ${CMAKE_SOURCE_DIR}/../shared/data ${CMAKE_CURRENT_BINARY_DIR}/service-real 20)
set_tests_properties(service.real_sequence PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
# A GoogleTest suite that starts the real `fabmap serve` and talks to it over loopback DDS.
function(add_service_test name timeout)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE fabmap_test_support fabmap_client fabmap_storage)
  target_compile_definitions(${name} PRIVATE FABMAP_CLI="$<TARGET_FILE:fabmap>")
  add_dependencies(${name} fabmap)
  # The tests of one suite share its DDS domain: `ctest -j` must not run two of them at once.
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${timeout}
    RESOURCE_LOCK ${name}
    ENVIRONMENT "CYCLONEDDS_URI=file://${CMAKE_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
endfunction()
add_service_test(test_service 300)

# The server's configuration file.
add_executable(test_server_config test_server_config.cpp)
target_link_libraries(test_server_config PRIVATE fabmap_test_support fabmap_server)
gtest_discover_tests(test_server_config DISCOVERY_TIMEOUT 60)

# The web view's model and renderings, without HTTP.
add_executable(test_map_view test_map_view.cpp)
target_link_libraries(test_map_view PRIVATE fabmap_test_support fabmap_server)
gtest_discover_tests(test_map_view DISCOVERY_TIMEOUT 60)

# The web view (http:) of the real server: promtool on /metrics, headless Chromium on the page.
add_service_test(test_web_view 300)
target_link_libraries(test_web_view PRIVATE PkgConfig::HTTPLIB)
# Its screenshot of the page is kept as a CI artefact in build/artifacts/.
target_compile_definitions(test_web_view PRIVATE FABMAP_ARTIFACTS="${CMAKE_BINARY_DIR}/artifacts")

# Soak and kill: four robots at 10 Hz, the server killed with SIGKILL at random moments.
add_service_test(test_soak 600)

# Failover: a primary and a hot standby, the primary SIGKILLed 20 times under four robots.
add_service_test(test_failover 900)

# 10% random packet loss on a loopback of the test's own network namespace (root).
add_test(NAME service.packet_loss
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/packet_loss.sh $<TARGET_FILE:fabmap>
          ${CMAKE_CURRENT_BINARY_DIR}/packet-loss 29)
set_tests_properties(service.packet_loss PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)

# DDS Security with Cyclone's plugins: a fleet from deploy/security/make-fleet.sh.
add_executable(security_probe security_probe.cpp)
target_link_libraries(security_probe PRIVATE fabmap_dds)
add_test(NAME service.dds_security
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/security.sh $<TARGET_FILE:fabmap>
          $<TARGET_FILE:security_probe> ${CMAKE_CURRENT_BINARY_DIR}/dds-security 27)
set_tests_properties(service.dds_security PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)

if(FABMAP_FUZZ)
  add_subdirectory(fuzz)
endif()

# The README's main job, end to end (not under the sanitizers: it is the release program).
if(NOT FABMAP_SANITIZE)
  add_test(NAME demo.main_job COMMAND ${CMAKE_COMMAND} -E env FABMAP_BUILD_DIR=${CMAKE_BINARY_DIR}
           FABMAP_DEMO_BUILT=1
           FABMAP_DEMO_OUT=${CMAKE_CURRENT_BINARY_DIR}/demo FABMAP_DEMO_REAL=0
           bash ${CMAKE_SOURCE_DIR}/tools/demo.sh)
  set_tests_properties(demo.main_job PROPERTIES TIMEOUT 900)
endif()

# Interoperability: a Fast DDS client (types from fastddsgen, the same IDL) against the server.
if(FABMAP_INTEROP_TESTS)
find_package(fastcdr REQUIRED)
find_package(fastrtps REQUIRED)
find_program(FASTDDSGEN fastddsgen REQUIRED)
set(fastdds_types ${CMAKE_CURRENT_BINARY_DIR}/fastdds-types)
add_custom_command(
  OUTPUT ${fastdds_types}/fabmap.cxx ${fastdds_types}/fabmapPubSubTypes.cxx
  COMMAND ${CMAKE_COMMAND} -E make_directory ${fastdds_types}
  COMMAND ${FASTDDSGEN} -replace -d ${fastdds_types} ${CMAKE_SOURCE_DIR}/idl/fabmap.idl
  DEPENDS ${CMAKE_SOURCE_DIR}/idl/fabmap.idl
  COMMENT "fastddsgen idl/fabmap.idl")
add_executable(fastdds_client interop/fastdds_client.cpp ${fastdds_types}/fabmap.cxx
  ${fastdds_types}/fabmapPubSubTypes.cxx)
set_source_files_properties(${fastdds_types}/fabmap.cxx ${fastdds_types}/fabmapPubSubTypes.cxx
  PROPERTIES COMPILE_OPTIONS -w)
target_include_directories(fastdds_client PRIVATE ${fastdds_types})
target_link_libraries(fastdds_client PRIVATE fastrtps fastcdr)
add_test(NAME service.fastdds_interop
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/interop_fastdds.sh $<TARGET_FILE:fabmap>
          $<TARGET_FILE:fastdds_client> ${CMAKE_CURRENT_BINARY_DIR}/fastdds-interop 22)
set_tests_properties(service.fastdds_interop PROPERTIES TIMEOUT 300)
endif()

# Installation: a project outside the tree uses the installed package.
if(FABMAP_INSTALL_TEST)
add_test(NAME install.find_package
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_consumer.sh ${CMAKE_BINARY_DIR}
          ${CMAKE_CURRENT_BINARY_DIR}/install-consumer)
set_tests_properties(install.find_package PROPERTIES TIMEOUT 600)
endif()

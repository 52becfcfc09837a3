# libFuzzer targets (FABMAP_FUZZ=ON, clang): see docs/RELIABILITY.md. Each CTest case seeds
# (FABMAP_FUZZ_SEEDS), then fuzzes for FABMAP_FUZZ_SECONDS; inputs it finds go to the build
# folder, the committed corpus (tests/fuzz/corpus/<target>) is read as well.
set(FABMAP_FUZZ_SECONDS 15 CACHE STRING "seconds of fuzzing per target in CTest")

set(fuzz_libraries
  request "fabmap_server;fabmap_dds"
  records "fabmap_storage;fabmap_proto"
  model "fabmap_engine"
  config "fabmap_server")
foreach(target request records model config)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_include_directories(fuzz_${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
    ${CMAKE_CURRENT_SOURCE_DIR}/.. ${CMAKE_SOURCE_DIR}/storage/src)
  target_compile_definitions(fuzz_${target} PRIVATE
    FABMAP_LOOPBACK_CONFIG="${CMAKE_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
  target_link_libraries(fuzz_${target} PRIVATE fabmap_engine fabmap_storage spdlog::spdlog)
endforeach()
target_link_libraries(fuzz_request PRIVATE fabmap_server fabmap_dds)
target_link_libraries(fuzz_records PRIVATE fabmap_proto)
target_link_libraries(fuzz_config PRIVATE fabmap_server)

foreach(target request records model config)
  set(found ${CMAKE_CURRENT_BINARY_DIR}/found/${target})
  set(seeds ${CMAKE_CURRENT_BINARY_DIR}/seeds/${target})
  file(MAKE_DIRECTORY ${found} ${seeds})
  set(corpora ${found} ${seeds})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target})
    list(APPEND corpora ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target})
  endif()
  add_test(NAME fuzz.${target}
    COMMAND ${CMAKE_COMMAND} -E env FABMAP_FUZZ_SEEDS=${seeds} FABMAP_FUZZ_DOMAIN=25
            $<TARGET_FILE:fuzz_${target}> -max_total_time=${FABMAP_FUZZ_SECONDS} -timeout=20
            -rss_limit_mb=4096 -print_final_stats=1 -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/crash-${target}-
            ${corpora})
  set_tests_properties(fuzz.${target} PROPERTIES TIMEOUT 300 LABELS fuzz)
endforeach()

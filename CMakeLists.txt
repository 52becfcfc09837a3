cmake_minimum_required(VERSION 3.25)
# C is enabled because Cyclone DDS's idlc generates C sources (server/client, later issues).
project(fabmap VERSION 0.1.0 LANGUAGES CXX C)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
add_compile_options(-Wall -Wextra)

# The second CI build (tools/test.sh): clang with AddressSanitizer and
# UndefinedBehaviorSanitizer over everything, and the libFuzzer targets of tests/fuzz.
option(FABMAP_SANITIZE "build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FABMAP_FUZZ "build the libFuzzer targets (clang; implies FABMAP_SANITIZE)" OFF)
option(FABMAP_INTEROP_TESTS "build the Fast DDS interoperability test" ON)
option(FABMAP_INSTALL_TEST "test installing the package and using it from another project" ON)
if(FABMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "FABMAP_FUZZ needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++ "
                        "-DCMAKE_C_COMPILER=clang")
  endif()
  set(FABMAP_SANITIZE ON)
  # Coverage for the fuzzers in every library they reach.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(FABMAP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Protobuf REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d flann calib3d)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark REQUIRED)
find_package(CycloneDDS REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)

enable_testing()

add_subdirectory(idl)
add_subdirectory(engine)
add_subdirectory(storage)
add_subdirectory(dds)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(cli)
add_subdirectory(bench)
add_subdirectory(tests)

# Installation as a library: `cmake --install build --prefix DIR` puts the `fabmap` program,
# the static libraries, their headers and a CMake package (find_package(fabmap)) under DIR.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS fabmap RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS fabmap_engine fabmap_proto fabmap_storage fabmap_dds fabmap_client fabmap_server
  EXPORT fabmapTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
foreach(dir engine storage dds client server)
  install(DIRECTORY ${dir}/include/fabmap DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endforeach()
install(FILES idl/fabmap.idl idl/model.proto idl/store.proto
  DESTINATION ${CMAKE_INSTALL_DATADIR}/fabmap/idl)
install(FILES deploy/cyclonedds-loopback.xml deploy/server.yaml
  DESTINATION ${CMAKE_INSTALL_DATADIR}/fabmap/deploy)
install(EXPORT fabmapTargets NAMESPACE fabmap::
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fabmap)
configure_package_config_file(cmake/fabmapConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/fabmapConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fabmap)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/fabmapConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/fabmapConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/fabmapConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fabmap)

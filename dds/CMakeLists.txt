# The service on the wire: types generated from idl/fabmap.idl (C, by Cyclone's idlc),
# RAII over the Cyclone C API, the topics and their QoS, the messages as C++ values.
idlc_generate(TARGET fabmap_wire_types FILES ${CMAKE_SOURCE_DIR}/idl/fabmap.idl
  DEFAULT_EXTENSIBILITY final)

add_library(fabmap_dds STATIC src/dds.cpp src/wire.cpp)
target_include_directories(fabmap_dds PUBLIC include PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
# The generated INTERFACE target carries the .c sources: linked PRIVATE into this one library
# so that they are compiled once.
target_link_libraries(fabmap_dds PUBLIC CycloneDDS::ddsc fabmap_engine PRIVATE fabmap_wire_types)

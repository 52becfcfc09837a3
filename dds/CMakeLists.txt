# The service on the wire: types generated from idl/fabmap.idl (C, by Cyclone's idlc),
# RAII over the Cyclone C API, the topics and their QoS, the messages as C++ values.
idlc_generate(TARGET fabmap_wire_types FILES ${CMAKE_SOURCE_DIR}/idl/fabmap.idl
  DEFAULT_EXTENSIBILITY final)
# The generated INTERFACE target only carries the .c sources: they are compiled into this one
# library (not linked as a target, which would compile them into every user and could not be
# installed).
get_target_property(wire_sources fabmap_wire_types INTERFACE_SOURCES)

add_library(fabmap_dds STATIC src/dds.cpp src/wire.cpp src/raw_samples.cpp ${wire_sources})
add_dependencies(fabmap_dds fabmap_wire_types)
target_include_directories(fabmap_dds
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(fabmap_dds PUBLIC CycloneDDS::ddsc fabmap_engine)
set_target_properties(fabmap_dds PROPERTIES EXPORT_NAME dds POSITION_INDEPENDENT_CODE ON)

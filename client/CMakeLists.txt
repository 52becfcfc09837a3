# The robot side: MapClient (connect, wait for the server, quantize locally, query with
# timeout and retry).
add_library(fabmap_client STATIC src/map_client.cpp)
target_include_directories(fabmap_client
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
set_target_properties(fabmap_client PROPERTIES EXPORT_NAME client)
target_link_libraries(fabmap_client PUBLIC fabmap_dds fabmap_engine)

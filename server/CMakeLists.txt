# The map server: configuration (YAML) and MapServer (PersistentMap served over DDS).
add_library(fabmap_server STATIC src/server_config.cpp src/map_server.cpp)
target_include_directories(fabmap_server
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
set_target_properties(fabmap_server PROPERTIES EXPORT_NAME server)
target_link_libraries(fabmap_server PUBLIC fabmap_storage fabmap_dds PRIVATE yaml-cpp)

# The map server: configuration (YAML), MapServer (PersistentMap served over DDS) and its
# read-only web view (cpp-httplib, Debian's libcpp-httplib-dev: maintained, packaged, and
# small enough to read; the view needs no more than HTTP/1.1 GET).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)  # tests use it too

# The page is compiled into the binary: the server serves it with no file beside it.
set(FABMAP_WEB_PAGE_FILE ${CMAKE_CURRENT_SOURCE_DIR}/web/index.html)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${FABMAP_WEB_PAGE_FILE})
file(READ ${FABMAP_WEB_PAGE_FILE} FABMAP_WEB_PAGE)
configure_file(src/web_page.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/web_page.cpp @ONLY)

add_library(fabmap_server STATIC src/server_config.cpp src/map_server.cpp src/replication.cpp src/map_view.cpp
  src/http_view.cpp ${CMAKE_CURRENT_BINARY_DIR}/web_page.cpp)
target_include_directories(fabmap_server
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
set_target_properties(fabmap_server PROPERTIES EXPORT_NAME server)
target_link_libraries(fabmap_server PUBLIC fabmap_storage fabmap_dds
  PRIVATE yaml-cpp PkgConfig::HTTPLIB)

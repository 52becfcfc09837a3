# The map server's persistent state: PlaceStore (LMDB + Protobuf records) and PersistentMap
# (the engine's filter kept in a PlaceStore).
find_library(LMDB_LIBRARY lmdb REQUIRED)
find_path(LMDB_INCLUDE_DIR lmdb.h REQUIRED)

add_library(fabmap_storage STATIC
  src/lmdb.cpp
  src/records.cpp
  src/place_store.cpp
  src/export.cpp
  src/isolated_check.cpp
  src/persistent_map.cpp
  src/store_diff.cpp
)
target_include_directories(fabmap_storage
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
         $<BUILD_INTERFACE:${LMDB_INCLUDE_DIR}>)
set_target_properties(fabmap_storage PROPERTIES EXPORT_NAME storage)
target_link_libraries(fabmap_storage PUBLIC fabmap_engine ${LMDB_LIBRARY} PRIVATE fabmap_proto)

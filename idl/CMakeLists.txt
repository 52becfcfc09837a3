# Protobuf schemas of the files the engine writes (model files) and of the place database.
add_library(fabmap_proto STATIC model.proto store.proto)
protobuf_generate(TARGET fabmap_proto LANGUAGE cpp)
target_include_directories(fabmap_proto PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}>)
set_target_properties(fabmap_proto PROPERTIES EXPORT_NAME proto)
target_link_libraries(fabmap_proto PUBLIC protobuf::libprotobuf)
set_target_properties(fabmap_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
# Generated code is not ours to keep warning-clean.
target_compile_options(fabmap_proto PRIVATE -w)

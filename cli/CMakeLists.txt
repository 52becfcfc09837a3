add_executable(fabmap main.cpp parameters.cpp sequence.cpp train.cpp words.cpp run.cpp db.cpp bench_store.cpp serve.cpp stream.cpp bench_service.cpp bench_world.cpp routes.cpp dense_copy.cpp simulate.cpp bench.cpp explain.cpp)
target_link_libraries(fabmap PRIVATE fabmap_engine fabmap_storage fabmap_server fabmap_client spdlog::spdlog CLI11::CLI11
  PkgConfig::HTTPLIB)

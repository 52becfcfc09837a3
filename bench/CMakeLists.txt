# Benchmarks: run by hand (tools/bench.sh), never as timed tests.
add_executable(likelihood_bench likelihood_bench.cpp)
target_link_libraries(likelihood_bench PRIVATE fabmap_engine benchmark::benchmark)

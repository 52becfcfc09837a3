# The FAB-MAP library: the model, the likelihoods, the filter, the vocabulary and the
# evaluation. No DDS and no storage here.
add_library(fabmap_engine STATIC
  src/types.cpp
  src/chow_liu_tree.cpp
  src/observation_model.cpp
  src/place_model.cpp
  src/dense_likelihood.cpp
  src/place_index.cpp
  src/postings_list.cpp
  src/location_filter.cpp
  src/concentration_bounds.cpp
  src/bailout_search.cpp
  src/exponentials.cpp
  src/race_cost_model.cpp
  src/synthetic.cpp
  src/word_file.cpp
  src/model_io.cpp
  src/vocabulary.cpp
  src/geometric_verification.cpp
  src/descriptor_signature.cpp
  src/worker_pool.cpp
  src/image_folder.cpp
  src/ground_truth.cpp
  src/evaluation.cpp
  src/progress.cpp
  src/plot.cpp
  src/race_trace.cpp
)
target_include_directories(fabmap_engine
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
set_target_properties(fabmap_engine PROPERTIES EXPORT_NAME engine)
target_link_libraries(fabmap_engine
  PUBLIC ${OpenCV_LIBS} fmt::fmt
  PUBLIC spdlog::spdlog PRIVATE fabmap_proto PkgConfig::MATIO)

# The polynomial's selects (clamping, the values that round to 0) are vectorised only when the
# compiler may assume that comparisons do not trap; nothing in the engine uses FP exceptions.
# No contraction into fused multiply-adds (-march=native or -mfma would otherwise fuse the
# polynomial's steps): its results are the same to the bit on every x86-64.
set_source_files_properties(src/exponentials.cpp PROPERTIES COMPILE_OPTIONS
  "-fno-trapping-math;-ffp-contract=off")

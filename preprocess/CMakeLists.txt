# preprocess: feature extraction, resampling, quantization (issue 3; see preprocess.hpp) and flat blocking (blocks.hpp).
add_library(tvz_preprocess STATIC
  eigen3.cpp
  gradient.cpp
  features.cpp
  nan_policy.cpp
  resample.cpp
  range.cpp
  quantize.cpp
  pipeline.cpp
  blocks.cpp
  tsp.cpp
  convert_state.cpp
)
target_link_libraries(tvz_preprocess PUBLIC tvz_archive tvz_formats tvz_core PRIVATE tvz_codec_decoder)

# codec: block encoder and CPU reference decoder (issue 4); bitstream spec in README.md.
# The decoder builds without the encoder: readers, the renderer and the GPU path link only it.
add_library(tvz_codec_decoder STATIC block_codec.cpp decoder.cpp)
target_link_libraries(tvz_codec_decoder PUBLIC tvz_core)

add_library(tvz_codec STATIC encoder.cpp)
target_link_libraries(tvz_codec PUBLIC tvz_codec_decoder)

# synth: built-in datasets generated in code (tvz synth): analytic and synthetic flows for
# demos and verification, written through formats' raw + JSON writer.
add_library(tvz_synth STATIC synth.cpp)
target_link_libraries(tvz_synth PUBLIC tvz_formats)

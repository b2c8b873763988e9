# playback: the frame pipeline render, view and eval share (planning, loading, brick residency,
# ray casting with either backend); the streaming engine that reads ahead of the playhead.
add_library(tvz_playback STATIC frame.cpp engine.cpp)
target_link_libraries(tvz_playback PUBLIC tvz_archive tvz_render tvz_gpu tvz_core PRIVATE tvz_codec_decoder)

add_library(tvz_preprocess STATIC blocks.cpp)
target_link_libraries(tvz_preprocess PUBLIC tvz_formats)

# core: small value types every room may use (Status/Result, parallel_for). No I/O, no policy.
add_library(tvz_core STATIC status.cpp parallel.cpp)
target_include_directories(tvz_core PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(tvz_core PUBLIC Threads::Threads)

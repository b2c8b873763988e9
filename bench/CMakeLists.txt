# Every bench/bench_<name>.cpp is one Google Benchmark executable linked against all libraries.
# Benchmarks are not tests: run them by hand (see README) and quote their output.
find_package(zfp REQUIRED)  # the reference compressor benchmarks compare against
file(GLOB benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
get_filename_component(TVZ_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" ABSOLUTE)
foreach(src IN LISTS benches)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE tvz_all benchmark::benchmark zfp::zfp)
  target_compile_definitions(${name} PRIVATE TVZ_SOURCE_DIR="${PROJECT_SOURCE_DIR}" TVZ_SHARED_DATA_DIR="${TVZ_SHARED_DATA_DIR}")
endforeach()

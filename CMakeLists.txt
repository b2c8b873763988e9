cmake_minimum_required(VERSION 3.25)
# C is needed: zfp's CMake config asks for OpenMP's C component.
project(tvz VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TVZ_WERROR "Treat warnings as errors" OFF)
option(TVZ_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(TVZ_FUZZ "Build libFuzzer targets (needs clang)" OFF)
option(TVZ_BUILD_TESTS "Build tests" ON)
option(TVZ_BUILD_BENCH "Build benchmarks" ON)

# The archive format version is separate from the program version (see archive/FORMAT.md).
set(TVZ_FORMAT_VERSION 4)  # .tvz format written; archive::kArchiveFormatVersion must agree (checked in cli/main.cpp)

add_compile_options(-Wall -Wextra)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 reports false -Wrestrict positives inside libstdc++'s std::string operator+ at -O3
  # (GCC bug 105329, fixed in 13).
  add_compile_options(-Wno-restrict)
endif()
if(TVZ_WERROR)
  add_compile_options(-Werror)
endif()
if(TVZ_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(TVZ_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "TVZ_FUZZ needs clang (CXX=clang++-14)")
  endif()
  # Everything is instrumented for coverage; the fuzz executables add -fsanitize=fuzzer at link.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)
find_package(OpenEXR 3 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
# Header-only vector math (Debian libglm-dev; scripts/setup.sh installs it).
find_package(glm 0.9.9 REQUIRED)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)

configure_file(core/version.hpp.in ${CMAKE_BINARY_DIR}/generated/tvz/version.hpp @ONLY)

add_subdirectory(core)
add_subdirectory(formats)
add_subdirectory(archive)
add_subdirectory(synth)
add_subdirectory(preprocess)
add_subdirectory(codec)
add_subdirectory(render)
include(cmake/peers.cmake)
add_subdirectory(eval)

# Everything tests, benchmarks and the cli may link.
add_library(tvz_all INTERFACE)
target_link_libraries(tvz_all INTERFACE tvz_core tvz_formats tvz_archive tvz_synth tvz_preprocess tvz_codec tvz_render tvz_eval)
if(EXISTS ${PROJECT_SOURCE_DIR}/gpu/CMakeLists.txt)
  add_subdirectory(gpu)
  target_link_libraries(tvz_all INTERFACE tvz_gpu)
  add_subdirectory(playback)
  target_link_libraries(tvz_all INTERFACE tvz_playback)
  # The interactive viewer (tvz view) draws with gpu into a GLFW window.
  find_package(glfw3 3.3 REQUIRED)
  add_subdirectory(viewer)
  target_link_libraries(tvz_all INTERFACE tvz_viewer)
endif()

add_subdirectory(cli)

if(TVZ_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(TVZ_BUILD_BENCH AND NOT TVZ_FUZZ AND NOT TVZ_SANITIZE)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()

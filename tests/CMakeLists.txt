# Every tests/unit/test_<name>.cpp is one GoogleTest executable linked against all libraries.
# Tests whose name starts with test_gl_ get the ctest label `gl` (they need an OpenGL context).
# The source folder is passed as TVZ_SOURCE_DIR so tests find committed fixtures, and the shared
# data folder (../shared/data) as TVZ_SHARED_DATA_DIR: tests that use it skip when it is absent.
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(tvz_test_support INTERFACE)
target_link_libraries(tvz_test_support INTERFACE tvz_all GTest::gtest GTest::gtest_main)
get_filename_component(TVZ_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" ABSOLUTE)
target_compile_definitions(tvz_test_support INTERFACE
  TVZ_SOURCE_DIR="${PROJECT_SOURCE_DIR}" TVZ_SHARED_DATA_DIR="${TVZ_SHARED_DATA_DIR}")

file(GLOB unit_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_*.cpp)
foreach(src IN LISTS unit_tests)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE tvz_test_support)
  if(name MATCHES "^test_gl_")
    gtest_discover_tests(${name} PROPERTIES LABELS "gl" DISCOVERY_TIMEOUT 60)
  else()
    gtest_discover_tests(${name} PROPERTIES LABELS "unit" DISCOVERY_TIMEOUT 60)
  endif()
endforeach()

# Fuzz targets: tests/fuzz/fuzz_<name>.cpp defines LLVMFuzzerTestOneInput. With TVZ_FUZZ they
# become libFuzzer executables; in every build they are also linked with replay_main.cpp and the
# saved corpus in tests/fuzz/corpus/<name>/ is replayed as an ordinary test (label `fuzz-replay`).
file(GLOB fuzz_targets CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_*.cpp)
foreach(src IN LISTS fuzz_targets)
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "^fuzz_" "" short ${name})
  add_executable(replay_${short} ${src} fuzz/replay_main.cpp)
  target_link_libraries(replay_${short} PRIVATE tvz_all)
  add_test(NAME fuzz_replay_${short}
           COMMAND replay_${short} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${short})
  set_tests_properties(fuzz_replay_${short} PROPERTIES LABELS "unit;fuzz-replay")
  if(TVZ_FUZZ)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE tvz_all)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  endif()
endforeach()

# LeakSanitizer next to the GL driver (sanitizer builds only): GPU work without a leak passes,
# a deliberate leak in tvz code after the same work is caught (tests/sanitizer/lsan_test.sh).
if(TVZ_SANITIZE)
  add_executable(lsan_probe sanitizer/lsan_probe.cpp)
  target_link_libraries(lsan_probe PRIVATE tvz_all ${CMAKE_DL_LIBS})
  # A module named like a DRI driver (tvz_probe_dri.so) that leaks and is unloaded, as Mesa's is.
  add_library(tvz_probe_dri MODULE sanitizer/probe_dri.c)
  set_target_properties(tvz_probe_dri PROPERTIES PREFIX "" OUTPUT_NAME "tvz_probe" SUFFIX "_dri.so")
  add_test(NAME sanitizer_lsan_gl_driver
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sanitizer/lsan_test.sh $<TARGET_FILE:lsan_probe>
                   $<TARGET_FILE:tvz_probe_dri>)
  set_tests_properties(sanitizer_lsan_gl_driver PROPERTIES LABELS "unit" SKIP_RETURN_CODE 77 TIMEOUT 300)
endif()

# The documents agree with the code: FORMAT.md's version, no citations of notes outside the
# product, every relative Markdown link resolves (tests/docs_check.cmake).
add_test(NAME docs_consistency
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DFORMAT_VERSION=${TVZ_FORMAT_VERSION}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/docs_check.cmake)
set_tests_properties(docs_consistency PROPERTIES LABELS "unit")

# The command line end to end (exit codes, help, messages, JSON output, demo).
add_test(NAME cli_end_to_end COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_end_to_end PROPERTIES LABELS "unit")
# Temporal coding (TSP tree) end to end: convert, info, verify, decode, resume.
add_test(NAME cli_tsp COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/tsp_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_tsp PROPERTIES LABELS "unit")
# tvz convert's range of interest (full range by default, --range in values or percentiles), the
# error over every voxel in convert/info/verify, and the checks before any long pass.
add_test(NAME cli_range COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/range_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_range PROPERTIES LABELS "unit")
# Samples wider than 16 bits where the bound needs them: convert, info, verify, decode, render.
add_test(NAME cli_wide COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/wide_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_wide PROPERTIES LABELS "unit")
# Interrupted conversions: SIGKILL in every phase, resume, byte-identical archives; SIGINT; leftovers.
add_test(NAME cli_resume COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/resume_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_resume PROPERTIES LABELS "unit")
# Block bitstream versions (--bitstream 1/2): metadata, verify, v2 full level = v1, coarse means, render.
add_test(NAME cli_bitstream COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/bitstream_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_bitstream PROPERTIES LABELS "unit")
# Temporal reuse in rendering (--tau-t): fewer bytes over a played series, stats, bad values.
add_test(NAME cli_tau COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/tau_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_tau PROPERTIES LABELS "unit")
# The interactive viewer end to end under xvfb-run: screenshots against tvz render --backend gpu,
# playback, errors. Skipped (exit 77) where xvfb-run is missing.
add_test(NAME cli_view COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/view_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_view PROPERTIES LABELS "gl" SKIP_RETURN_CODE 77 TIMEOUT 180)
# tvz features end to end: series outputs with their times (.json / .pvd), refusing to overwrite
# the input, creating output folders.
add_test(NAME cli_features COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/features_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_features PROPERTIES LABELS "unit")
# tvz eval end to end: records against tvz convert and tvz verify, determinism, outputs, archives,
# every input format, bad options; tvz convert --steps.
add_test(NAME cli_eval COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/eval_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_eval PROPERTIES LABELS "unit" TIMEOUT 600)
# The image overlay of tvz render (--legend, --label, --axes): only the reported regions change,
# each in its place; nothing changes without the flags; ink follows the background; EXR too.
add_test(NAME cli_overlay COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/overlay_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_overlay PROPERTIES LABELS "unit")
# Transfer functions end to end: presets placed with the field's statistics and their warnings,
# ParaView maps stretched over the field's range (or :own-range), TF JSON shape errors.
add_test(NAME cli_tf COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/tf_test.sh $<TARGET_FILE:tvz>)
set_tests_properties(cli_tf PROPERTIES LABELS "unit")

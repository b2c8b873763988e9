# cli: the `tvz` command. Each subcommand lives in its own cmd_<name>.cpp and is registered in
# main.cpp; shared helpers (errors, progress, formatting) in common.* and progress.*.
file(GLOB cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(tvz ${cli_sources})
target_link_libraries(tvz PRIVATE tvz_all CLI11::CLI11 nlohmann_json::nlohmann_json PkgConfig::XXHASH)
set_target_properties(tvz PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

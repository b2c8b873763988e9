# render: scene description (transfer functions), colour science and LOD selection; later the
# CPU reference ray caster. Reads archive statistics only (formats value types).
add_library(tvz_render STATIC color.cpp transfer_function.cpp lod.cpp)
target_link_libraries(tvz_render PUBLIC tvz_formats tvz_core PRIVATE nlohmann_json::nlohmann_json)

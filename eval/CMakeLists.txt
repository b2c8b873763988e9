# eval: what tvz eval measures and writes, as library code: voxel and image error metrics, the
# Pareto front, SVG plots, the record list (JSON / CSV / table) and the peer compressors (zfp,
# SZ3) run on the same volumes. The sweep itself joins the rooms in cli/cmd_eval.cpp.
add_library(tvz_eval STATIC metrics.cpp plot.cpp record.cpp peers.cpp)
target_link_libraries(tvz_eval PUBLIC tvz_formats tvz_core nlohmann_json::nlohmann_json PRIVATE tvz_render)
if(zfp_FOUND)
  target_link_libraries(tvz_eval PRIVATE zfp::zfp)
  target_compile_definitions(tvz_eval PRIVATE TVZ_HAVE_ZFP=1)
endif()
if(TVZ_HAVE_SZ3)
  target_sources(tvz_eval PRIVATE peer_sz3.cpp)
  target_link_libraries(tvz_eval PRIVATE tvz_sz3)
  # Third-party templates: measured, not checked. Our warnings and sanitizers stay off here
  # (SZ3's own code would fail -Werror and is not what the sanitizer runs are for).
  set_source_files_properties(peer_sz3.cpp PROPERTIES COMPILE_OPTIONS "-w;-fno-sanitize=all")
endif()
if(EXISTS "${TVZ_PEERS_DIR}/vtk_render.py")
  get_filename_component(_peers_dir "${TVZ_PEERS_DIR}" ABSOLUTE)
  target_compile_definitions(tvz_eval PRIVATE TVZ_PEERS_DIR="${_peers_dir}")
endif()

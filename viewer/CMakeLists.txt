# viewer: the interactive window of `tvz view` (GLFW 3.3 window + input, orbit camera, playback,
# presenting frames, the Dear ImGui panel). It draws what gpu renders and never reads archives
# itself: the pipeline from archive to frame stays in playback/ and cli/render_setup (the viewer
# adopts its window's context into gpu through gpu::Context::adopt_current); the panel edits a
# playback::FrameSettings. orbit.* and playback.* are pure logic, unit-tested without a window.
# Dear ImGui: Debian's libimgui-dev (1.86), whose libimgui.a holds the GLFW and OpenGL 3 backends.
pkg_check_modules(IMGUI REQUIRED IMPORTED_TARGET imgui)
set(viewer_dir ${CMAKE_CURRENT_SOURCE_DIR})
add_library(tvz_viewer STATIC ${viewer_dir}/window.cpp ${viewer_dir}/orbit.cpp ${viewer_dir}/playback.cpp ${viewer_dir}/presenter.cpp
                              ${viewer_dir}/ui.cpp ${viewer_dir}/panel.cpp)
target_link_libraries(tvz_viewer PUBLIC tvz_core tvz_formats tvz_render tvz_gpu tvz_playback PRIVATE PkgConfig::IMGUI glfw ${CMAKE_DL_LIBS})
# ImGui's headers are a system library's: its own warnings are not ours.
target_include_directories(tvz_viewer SYSTEM PRIVATE ${IMGUI_INCLUDE_DIRS})

# viewer: the interactive window of `tvz view` (GLFW 3.3 window + input, orbit camera, playback,
# presenting frames). It draws what gpu renders and never reads archives itself: the pipeline
# from archive to frame stays in cli/render_setup (the viewer adopts its window's context into
# gpu through gpu::Context::adopt_current). orbit.* and playback.* are pure logic, unit-tested
# without a window.
set(viewer_dir ${CMAKE_CURRENT_SOURCE_DIR})
add_library(tvz_viewer STATIC ${viewer_dir}/window.cpp ${viewer_dir}/orbit.cpp ${viewer_dir}/playback.cpp ${viewer_dir}/presenter.cpp)
target_link_libraries(tvz_viewer PUBLIC tvz_core tvz_formats tvz_render tvz_gpu PRIVATE glfw)

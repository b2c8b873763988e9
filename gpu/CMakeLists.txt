# gpu: OpenGL 4.5 context (headless EGL or an adopted window context), shader variants, and the
# data layouts shared with GLSL (issue 6). GL functions come through libepoxy; the library does
# not need GLFW: a window's context is made current by the caller and adopted.
set(gpu_dir ${CMAKE_CURRENT_SOURCE_DIR})
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
pkg_check_modules(EPOXY REQUIRED IMPORTED_TARGET epoxy)

# Shaders are embedded at build time: gpu/shaders/*.comp and *.glsl become bytes in one
# generated source, looked up by file name (gpu/shader_source.hpp).
file(GLOB tvz_shader_files CONFIGURE_DEPENDS ${gpu_dir}/shaders/*.comp ${gpu_dir}/shaders/*.glsl)
set(tvz_shaders_cpp ${CMAKE_CURRENT_BINARY_DIR}/generated/shaders_embedded.cpp)
add_custom_command(
  OUTPUT ${tvz_shaders_cpp}
  COMMAND ${CMAKE_COMMAND} -DOUT=${tvz_shaders_cpp} "-DSHADERS=${tvz_shader_files}"
          -P ${gpu_dir}/embed_shaders.cmake
  DEPENDS ${tvz_shader_files} ${gpu_dir}/embed_shaders.cmake
  COMMENT "Embedding GLSL shaders"
  VERBATIM)

# GL-free part: shader sources, variant keys, source assembly, log mapping. Tools that only
# print or check shaders (tvz_shader_dump) link this without needing a GL driver.
add_library(tvz_gpu_shaders STATIC ${gpu_dir}/shader_source.cpp ${tvz_shaders_cpp})
target_link_libraries(tvz_gpu_shaders PUBLIC tvz_core)

add_library(tvz_gpu STATIC ${gpu_dir}/context.cpp ${gpu_dir}/driver_sanitizer.cpp ${gpu_dir}/shader.cpp ${gpu_dir}/block_decoder.cpp
            ${gpu_dir}/volume_renderer.cpp)
# The block decoder driver parses headers on the CPU only to trim uploads; it needs the decoder,
# never the encoder.
# The volume renderer takes render's scene types (camera, TFs, LOD selection, brick cache policy)
# and reads archives (formats, through render).
target_link_libraries(tvz_gpu PUBLIC tvz_core tvz_gpu_shaders tvz_codec_decoder tvz_render PkgConfig::EPOXY OpenGL::EGL
                      PRIVATE ${CMAKE_DL_LIBS})

# Prints a shader variant as the runtime assembles it: tvz_shader_dump NAME [DEFINE[=VALUE]...]
add_executable(tvz_shader_dump ${gpu_dir}/tools/shader_dump.cpp)
target_link_libraries(tvz_shader_dump PRIVATE tvz_gpu_shaders)

if(TVZ_BUILD_TESTS)
  # The top level enables testing only after adding this folder; without this the test is dropped.
  enable_testing()
  find_program(TVZ_GLSLANG_VALIDATOR glslangValidator)
  if(TVZ_GLSLANG_VALIDATOR)
    add_test(NAME gpu_shader_variants_validate
             COMMAND ${CMAKE_COMMAND} -DDUMP=$<TARGET_FILE:tvz_shader_dump>
                     -DVALIDATOR=${TVZ_GLSLANG_VALIDATOR} -DMANIFEST=${gpu_dir}/shaders/variants.txt
                     -DSHADER_DIR=${gpu_dir}/shaders -P ${gpu_dir}/validate_shaders.cmake)
    set_tests_properties(gpu_shader_variants_validate PROPERTIES LABELS "unit")
  else()
    message(WARNING "glslangValidator not found: shader variants are not validated (apt-get install glslang-tools)")
  endif()
endif()

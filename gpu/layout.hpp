#pragma once
// C++ side of the data layouts shared with GLSL (declared once, in gpu/shaders/common_layout.glsl).
// The glsl:: types mirror std430 base alignments, so a C++ struct built from them has the
// offsets, size and array stride GLSL gives the same struct in a std430 buffer; the static_asserts
// below pin the expected numbers and tests/unit/test_gl_layout.cpp checks them on the GPU.
#include <cstddef>
#include <cstdint>

namespace tvz::gpu {

namespace glsl {
struct alignas(8) vec2 { float x, y; };
struct alignas(8) uvec2 { std::uint32_t x, y; };
struct alignas(8) ivec2 { std::int32_t x, y; };
struct alignas(16) vec4 { float x, y, z, w; };
struct alignas(16) uvec4 { std::uint32_t x, y, z, w; };
struct alignas(16) ivec4 { std::int32_t x, y, z, w; };
// Member types by their GLSL spelling, pasted as type_<name> because int and float are C++
// keywords and cannot follow glsl::.
using type_uint = std::uint32_t;
using type_int = std::int32_t;
using type_float = float;
using type_vec2 = vec2;
using type_uvec2 = uvec2;
using type_ivec2 = ivec2;
using type_vec4 = vec4;
using type_uvec4 = uvec4;
using type_ivec4 = ivec4;
}  // namespace glsl

#define TVZ_LAYOUT_MEMBER(type, name) glsl::type_##type name;
#define TVZ_LAYOUT_STRUCT(name, members) \
  struct name {                          \
    members(TVZ_LAYOUT_MEMBER)           \
  };

#include "gpu/shaders/common_layout.glsl"

// Sizes as std430 gives them (the GPU test checks the same numbers).
static_assert(sizeof(BlockDescriptor) == 24 && alignof(BlockDescriptor) == 4);
static_assert(sizeof(DecodeParams) == 48 && alignof(DecodeParams) == 16);
static_assert(offsetof(DecodeParams, value_range) == 32, "vec2 is 8-byte aligned in std430");
static_assert(sizeof(RaycastParams) == 17 * 16 && alignof(RaycastParams) == 16, "17 vec4-sized members, no padding");
static_assert(offsetof(RaycastParams, flags) == 15 * 16);

}  // namespace tvz::gpu

// Self-test of the layouts in common_layout.glsl (tests/unit/test_gl_layout.cpp). One work
// group per array element i. Every member gets a known pattern: component k of the members in
// declaration order holds seed + k (uint), -(seed + k) (int), seed + k + 0.5 (float), with seed
// = 1000 (i + 1) for DecodeParams and 500000 + 1000 (i + 1) for BlockDescriptor.
// Default variant: the GPU writes the patterns and the C++ side reads them through its structs.
// READ_CHECK: the C++ side wrote them and the GPU reports, per element, a bit mask of the
// members whose value it did not find where GLSL puts them.
// report[0], report[1]: params.length(), blocks.length() (the GLSL array strides, as the C++
// side sized the buffers by sizeof); report[2 + 2 i], report[3 + 2 i]: the masks of element i.
#include "common_layout.glsl"

layout(local_size_x = 1) in;
layout(std430, binding = 0) buffer Params { DecodeParams params[]; };
layout(std430, binding = 1) buffer Blocks { BlockDescriptor blocks[]; };
layout(std430, binding = 2) buffer Report { uint report[]; };

void pattern(out uint v, inout uint s) { v = s; s += 1u; }
void pattern(out int v, inout uint s) { v = -int(s); s += 1u; }
void pattern(out float v, inout uint s) { v = float(s) + 0.5; s += 1u; }
void pattern(out uvec2 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); }
void pattern(out ivec2 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); }
void pattern(out vec2 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); }
void pattern(out uvec4 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); pattern(v.z, s); pattern(v.w, s); }
void pattern(out ivec4 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); pattern(v.z, s); pattern(v.w, s); }
void pattern(out vec4 v, inout uint s) { pattern(v.x, s); pattern(v.y, s); pattern(v.z, s); pattern(v.w, s); }

#ifdef READ_CHECK
#define CHECK_PARAMS(type, name) { type e; pattern(e, seed); if (params[i].name != e) bad |= 1u << member; member++; }
#define CHECK_BLOCK(type, name) { type e; pattern(e, seed); if (blocks[i].name != e) bad |= 1u << member; member++; }
#else
#define FILL_PARAMS(type, name) { type e; pattern(e, seed); params[i].name = e; }
#define FILL_BLOCK(type, name) { type e; pattern(e, seed); blocks[i].name = e; }
#endif

void main() {
  const uint i = gl_WorkGroupID.x;
  if (i == 0u) {
    report[0] = uint(params.length());
    report[1] = uint(blocks.length());
  }
  if (i < uint(params.length())) {
    uint seed = 1000u * (i + 1u);
#ifdef READ_CHECK
    uint bad = 0u;
    uint member = 0u;
    TVZ_DECODE_PARAMS_MEMBERS(CHECK_PARAMS)
    report[2u + 2u * i] = bad;
#else
    TVZ_DECODE_PARAMS_MEMBERS(FILL_PARAMS)
#endif
  }
  if (i < uint(blocks.length())) {
    uint seed = 500000u + 1000u * (i + 1u);
#ifdef READ_CHECK
    uint bad = 0u;
    uint member = 0u;
    TVZ_BLOCK_DESCRIPTOR_MEMBERS(CHECK_BLOCK)
    report[3u + 2u * i] = bad;
#else
    TVZ_BLOCK_DESCRIPTOR_MEMBERS(FILL_BLOCK)
#endif
  }
}

// Self-test shader (tests/unit/test_gl_context.cpp): values[i] = i * SCALE, plus 1000 when the
// variant defines BIAS. SCALE defaults to 1.
#ifndef SCALE
#define SCALE 1
#endif

layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer Values { uint values[]; };

void main() {
  const uint i = gl_GlobalInvocationID.x;
  if (i >= uint(values.length())) return;
  uint v = i * uint(SCALE);
#ifdef BIAS
  v += 1000u;
#endif
  values[i] = v;
}

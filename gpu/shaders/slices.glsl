// Slice planes (render/slices.hpp), included by raycast.comp after sample_at and transfer; the
// variant SLICES compiles it in, so a scene without planes runs the caster unchanged. The twin of
// SliceCrossings and Renderer::composite_slices in render/raycast.cpp: the crossings of the ray
// with the planes that are on, nearest first, each composited (the TF colour of the field value
// there, the convex weight of two fields' colours, opacity slice_opacity, unlit) before the
// first volume sample behind it that composites something, and the rest at the ray's end.
#ifdef SLICES
uniform vec4 slice_planes[3];  // per axis: (1 when on, voxel coordinate of the plane, 0, 0)
uniform float slice_opacity;

struct SliceHits {
  int count, next;
  vec3 t, coord;
  ivec3 axis;
};

SliceHits slice_crossings(vec3 ov, vec3 dv, float t_near, float t_far) {
  SliceHits s;
  s.count = 0;
  s.next = 0;
  s.t = vec3(0.0);
  s.coord = vec3(0.0);
  s.axis = ivec3(0);
  for (int a = 0; a < 3; ++a) {
    if (slice_planes[a].x == 0.0 || dv[a] == 0.0) continue;
    const float t = (slice_planes[a].y - ov[a]) / dv[a];
    if (!(t >= t_near && t <= t_far)) continue;
    s.t[s.count] = t;
    s.coord[s.count] = slice_planes[a].y;
    s.axis[s.count] = a;
    ++s.count;
  }
  for (int i = 1; i < s.count; ++i)
    for (int j = i; j > 0 && s.t[j] < s.t[j - 1]; --j) {
      const float tt = s.t[j]; s.t[j] = s.t[j - 1]; s.t[j - 1] = tt;
      const float cc = s.coord[j]; s.coord[j] = s.coord[j - 1]; s.coord[j - 1] = cc;
      const int aa = s.axis[j]; s.axis[j] = s.axis[j - 1]; s.axis[j - 1] = aa;
    }
  return s;
}

// Composites the pending crossings nearer than t_limit into acc; true when the ray terminated.
bool composite_slices(inout SliceHits s, float t_limit, vec3 ov, vec3 dv, uint mask, int active_count, inout vec4 acc) {
  const vec3 hi = vec3(P.dims.xyz - 1);
  while (s.next < s.count && s.t[s.next] < t_limit) {
    const int k = s.next++;
    vec3 v = clamp(ov + dv * s.t[k], vec3(0.0), hi);
    v[s.axis[k]] = s.coord[k];
    vec2 code;
    if (!sample_at(v, mask, code)) continue;
    vec3 rgb = vec3(0.0);
    for (int j = 0; j < NF; ++j) {
      if (j >= active_count) break;
      rgb += P.field[j] * transfer(j, code[j]).rgb;
    }
    acc += (1.0 - acc.a) * vec4(rgb * slice_opacity, slice_opacity);
    if (acc.a >= P.atlas_texels.w) return true;
  }
  return false;
}
#endif

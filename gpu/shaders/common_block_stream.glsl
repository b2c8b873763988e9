// Helpers of the block bitstream (codec/README.md, versions 1 and 2) shared by GLSL decoders. The
// constants (bitstream, tvz::ErrorCode values, TSP residual offset) come from
// bitstream_constants.glsl, which gpu/shader_source.cpp generates from the C++ constants.
#ifndef TVZ_COMMON_BLOCK_STREAM_GLSL
#define TVZ_COMMON_BLOCK_STREAM_GLSL

#include "bitstream_constants.glsl"

// Codes a level L adds to level L/2 (before edge-block trimming).
uint level_new_samples(uint level) {
  const uint h = level / 2u;
  return level * level * level - h * h * h;
}

// Largest byte length a valid segment of level L has (stream_header.hpp, segment_bound).
uint segment_bound(uint level) {
  const uint n = level_new_samples(level);
  const uint groups = (n + kGroupSize - 1u) / kGroupSize;
  return (groups * kGroupHeaderBits + n * (kMaxRiceK + 1u) + 7u) / 8u;
}

// Largest byte length of a valid mean segment of level λ (version 2; mean_segment_bound).
uint mean_segment_bound(uint level) {
  const uint n = level * level * level;
  const uint groups = (n + kGroupSize - 1u) / kGroupSize;
  return (groups * kGroupHeaderBits + n * (kMaxRiceK + 1u) + 7u) / 8u;
}

int clamp16(int v) { return clamp(v, 0, 65535); }

int unzigzag(uint u) { return int(u >> 1) ^ -int(u & 1u); }

#endif

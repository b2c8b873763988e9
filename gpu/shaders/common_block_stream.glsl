// Constants of the block bitstream (codec/README.md, version 1), mirrored from
// codec/block_layout.hpp and codec/stream_header.hpp, and the ErrorCode values (core/status.hpp,
// which never change) that GLSL decoders report per block.
#ifndef TVZ_COMMON_BLOCK_STREAM_GLSL
#define TVZ_COMMON_BLOCK_STREAM_GLSL

const uint kStreamVersion = 1u;
const uint kTagExtentFlag = 4u;
const uint kGroupSize = 64u;
const uint kGroupHeaderBits = 5u;
const uint kMaxRiceK = 17u;
const uint kQuadBase = kMaxRiceK + 2u;
const uint kMaxQuadK = 2u;
const uint kMaxZigzag = 131070u;
const uint kMaxTolerance = 65535u;
const uint kMaxVarintBytes = 3u;

// tvz::ErrorCode values.
const uint kErrOk = 0u;
const uint kErrBadVersion = 3u;
const uint kErrTruncated = 8u;
const uint kErrOutOfRange = 9u;
const uint kErrCorrupt = 10u;
const uint kErrBadArgument = 14u;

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

int clamp16(int v) { return clamp(v, 0, 65535); }

int unzigzag(uint u) { return int(u >> 1) ^ -int(u & 1u); }

#endif

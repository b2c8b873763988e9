#pragma once
// Block encoder (codec/README.md is the bitstream spec). Target tvz_codec; readers and the GPU
// path link only the decoder.
#include <cstdint>
#include <vector>

#include "codec/block_codec.hpp"
#include "core/status.hpp"

namespace tvz::codec {

// Encodes one block of block_size³ 16-bit samples (x fastest) so that every decoded voxel, at
// every level, is within `tolerance` sample units of the input (0 = lossless; values above
// kMaxTolerance act as kMaxTolerance). Appends the stream to `out` (at most
// encode_bound(block_size) bytes) and, when level_ends is not null, stores the prefix length of
// each level counted from the start of this block. Edge blocks padded by repeating samples cost
// little: a level whose residual codes are all zero takes no bytes.
// Errors: bad_argument for a block size other than 8, 16, 32 or null samples.
Status encode_block(const uint16_t* samples, int block_size, uint32_t tolerance,
                    std::vector<uint8_t>& out, LevelOffsets* level_ends = nullptr);

}  // namespace tvz::codec

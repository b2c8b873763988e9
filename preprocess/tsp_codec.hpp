#pragma once
// The TSP driver's codec callbacks (preprocess::BlockCodec) bound to tvz's own block codec
// (codec/encoder.hpp, codec/decoder.hpp). Header-only on purpose: preprocess/tsp.* takes the
// codec as callbacks so the preprocess library does not link the encoder; whoever includes this
// header (the cli, benchmarks, tests) links tvz_codec and tvz_codec_decoder itself.
#include <array>
#include <cstdint>
#include <vector>

#include "codec/decoder.hpp"
#include "codec/encoder.hpp"
#include "preprocess/tsp.hpp"

namespace tvz::preprocess {

// Encode: codec::encode_block at the tolerance the driver asks for, level ends from the codec's
// LevelOffsets; decode: the full-resolution block. `block_size` must be one the codec supports
// (the encoder reports bad_argument otherwise); `options` picks the stream version (1 default).
inline BlockCodec tvz_block_codec(int block_size, const codec::EncodeOptions& options = {}) {
  BlockCodec c;
  c.encode = [block_size, options](const uint16_t* samples, uint32_t tolerance, std::vector<uint8_t>& out,
                                   std::array<uint32_t, archive::kArchiveMaxLevels>& ends) -> Status {
    codec::LevelOffsets lo;
    TVZ_TRY(codec::encode_block(samples, block_size, tolerance, options, out, &lo));
    for (int l = 0; l < lo.count; ++l) ends[static_cast<size_t>(l)] = lo.end[static_cast<size_t>(l)];
    return Status{};
  };
  c.decode = [block_size](const uint8_t* data, size_t size, uint16_t* out) {
    return codec::decode_block(data, size, block_size, block_size, out);
  };
  return c;
}

}  // namespace tvz::preprocess

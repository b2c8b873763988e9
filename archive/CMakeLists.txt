# archive: the .tvz container (FORMAT.md) and its semantics: the metadata schema, the node,
# chunk and index tables, the TSP parent chain (reconstruction through the residual rule), the
# time tree and its traversals, the leaf lookup. Decodes payloads with the codec's decoder only.
add_library(tvz_archive STATIC archive.cpp info.cpp tsp.cpp)
target_link_libraries(tvz_archive PUBLIC tvz_formats tvz_core nlohmann_json::nlohmann_json
                      PRIVATE tvz_codec_decoder PkgConfig::XXHASH PkgConfig::ZSTD)

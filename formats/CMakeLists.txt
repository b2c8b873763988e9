# formats: readers and writers of outside formats, image output, the record log of resumable work (the .tvz container is archive/).
add_library(tvz_formats STATIC
  dataset.cpp
  io.cpp
  raw_json.cpp
  nrrd.cpp
  opendx.cpp
  vtk_xml.cpp
  vtk_legacy.cpp
  image.cpp
  record_log.cpp
)
target_link_libraries(tvz_formats PUBLIC tvz_core PRIVATE ZLIB::ZLIB PNG::PNG OpenEXR::OpenEXR nlohmann_json::nlohmann_json PkgConfig::XXHASH PkgConfig::ZSTD)

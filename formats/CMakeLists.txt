# formats: readers and writers of outside formats, image output, and the .tvz container (FORMAT.md).
add_library(tvz_formats STATIC
  dataset.cpp
  io.cpp
  raw_json.cpp
  nrrd.cpp
  opendx.cpp
  vtk_xml.cpp
  vtk_legacy.cpp
  image.cpp
  archive.cpp
  record_log.cpp
)
target_link_libraries(tvz_formats PUBLIC tvz_core PRIVATE ZLIB::ZLIB PNG::PNG OpenEXR::OpenEXR nlohmann_json::nlohmann_json PkgConfig::XXHASH PkgConfig::ZSTD)

add_library(tvz_codec INTERFACE)

# base: what every layer uses and that knows nothing of tensors, images or
# the Earth: errors, angles, reading files, atomic files, byte order, CRC-32, CSV.
ccvpe_add_layer(base
  angles.cpp
  atomic_file.cpp
  crc32.cpp
  csv.cpp
  files.cpp
)
target_link_libraries(ccvpe_base PRIVATE ZLIB::ZLIB)

# format: the files of tensors: the weight file container (weights.hpp,
# weights_format.md), .npy / .npz (zip) and half floats.
ccvpe_add_layer(format
  file_mapping.cpp
  half.cpp
  npy.cpp
  zip.cpp
  weight_file.cpp
  weight_writer.cpp
)
target_link_libraries(ccvpe_format PUBLIC ccvpe_runtime ccvpe_base PRIVATE ZLIB::ZLIB)

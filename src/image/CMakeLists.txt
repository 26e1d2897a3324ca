# image: images to network inputs: Pillow-exact resize and normalisation
# (preprocess.hpp), Pillow's rotate / shift (image_transform.hpp) and, with
# OpenCV, decoding image files (image_io.hpp, whose interface is cv::Mat).
ccvpe_add_layer(image
  preprocess.cpp
  image_transform.cpp
)
target_link_libraries(ccvpe_image PUBLIC ccvpe_runtime ccvpe_base)
# Pillow's geometry rounds every product and sum on its own, as Pillow does:
# no fused multiply-adds.
set_source_files_properties(image_transform.cpp PROPERTIES COMPILE_OPTIONS $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)
if(CCVPE_WITH_OPENCV)
  target_sources(ccvpe_image PRIVATE image_io.cpp)
  target_link_libraries(ccvpe_image PUBLIC ${OpenCV_LIBS})
endif()

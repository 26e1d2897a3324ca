# geo: geo references, crops and local frames (GeographicLib); no OpenCV.
ccvpe_add_layer(geo geo.cpp enu.cpp)
target_link_libraries(ccvpe_geo PUBLIC ccvpe_base PRIVATE GeographicLib::GeographicLib)

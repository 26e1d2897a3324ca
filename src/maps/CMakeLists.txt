# maps: every map a user keeps (map_source.hpp): decoded images with a world
# file or geo tile, and GDAL rasters in any CRS read by window (maps.hpp).
ccvpe_add_layer(maps maps.cpp map_source.cpp)
target_link_libraries(ccvpe_maps PUBLIC ccvpe_geo ccvpe_image PRIVATE GDAL::GDAL GeographicLib::GeographicLib)

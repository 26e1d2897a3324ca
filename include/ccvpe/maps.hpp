// Maps as users keep them: any GDAL raster with a geotransform and a CRS
// (GeoTIFF / COG, VRT mosaics, MBTiles, PNG / JPEG with a world file and
// MapOptions::crs), read by window around a GNSS fix. Library ccvpe::maps
// (links GDAL and PROJ; the core library does not).
//
// Conventions: as geo.hpp. Pixels (u, v) in the corner convention (GDAL's
// geotransform is for pixel corners too: x = gt0 + u gt1 + v gt2,
// y = gt3 + u gt4 + v gt5); headings degrees clockwise, "image" from crop up,
// "true" from true north; lat / lon WGS 84. Map CRS coordinates are in the
// traditional GIS order (easting / longitude first).
//
// Two ways to cut a crop:
// - Direct: the map is "conformal north-up": a projected CRS, gt2 = gt4 = 0,
//   gt1 > 0 > gt5, |gt1| = |gt5| to 1e-6 relative, and at the fix a pixel's
//   ground lengths along u and v agree to 1% at right angles to 0.1 deg (UTM,
//   RD New, LV95, BNG, Web Mercator...). The window of side
//   round(extent / ground m/px at the fix) is read by GDAL RasterIO alone,
//   centred and shifted inside as crop_around does, so its pixels are the
//   map's own. Headings are corrected by the grid's convergence at the
//   point, from PROJ: the geodesic azimuth (GeographicLib) of the step
//   between the PROJ-inverted positions of (u, v +- 0.5).
// - Warped (any other grid: EPSG:4326, rotated or non-square pixels): the
//   window is warped in memory (GDALWarp, bilinear) onto a north-up grid of
//   the fix's UTM zone, centred on the fix, with pixels of the map's ground
//   size at the fix (geometric mean of the u and v steps). Only the source
//   pixels under that window are read. Areas of it off the map are nodata.
// Either way the crop is then used as any aerial image: the model resizes it
// Pillow-exactly to its input (preprocess.hpp).
//
// Memory does not grow with the map: a crop reads its window, and GDAL's
// block cache is capped at 128 MB unless GDAL_CACHEMAX is set.
// Threads: a GeoRaster (and its copies, which share the GDAL dataset) is for
// one thread at a time; open one per thread. RasterCrops are independent.
//
// Errors (ccvpe::Error, one line, naming the file): not a raster GDAL
// reads; no geotransform; no CRS and no MapOptions::crs; an unknown CRS;
// bands other than 1 (grey), 3 (RGB), 4 (RGBA) of 8 bits; a fix off the
// map; a read that fails (corrupt / truncated file, a VRT source missing);
// more than max_nodata_fraction of the crop nodata -- pixels the map's mask
// marks, or in a VRT mosaic those outside all its sources, nodata value or
// not -- (below it, a warning in
// RasterCrop::warnings); a crop upsampled more than max_upsampling times
// to the network's side (the map's GSD too coarse for the model); a crop
// side over kMaxCropSide (too fine: checked before anything is allocated).
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "ccvpe/geo.hpp"

namespace ccvpe {

// geo.hpp's window as OpenCV's, to cut it out of a cv::Mat.
inline cv::Rect to_cv_rect(const PixelRect& r) { return {r.x, r.y, r.width, r.height}; }

// What GeoRaster::open throws for a raster with no geotransform, or no CRS
// and no MapOptions::crs: an argument is missing (the CLI exits 2).
class MissingGeoreference : public Error {
 public:
  using Error::Error;
};

// 8192 px: a crop 16 times the network's 512 (192 MiB as BGR).
constexpr int kMaxCropSide = 8192;

struct MapOptions {
  std::string crs;                   // e.g. "EPSG:28992": the map's CRS (overrides the file's)
  double max_nodata_fraction = 0.5;  // a crop with more nodata (or off-map) pixels is refused
  double max_upsampling = 2.0;       // network_side / crop side above this is refused
  int network_side = 512;            // the aerial input of the model (ModelConfig::aerial_size)
};

// A point in every frame a user needs.
struct MapPoint {
  GeoPose geo;                    // WGS 84, the point's standard UTM zone, true heading, ground m/px
  double map_x = 0, map_y = 0;    // in the map's CRS (GIS order)
  double map_u = 0, map_v = 0;    // map pixels (corner convention)
  double image_up_true_deg = 0;   // bearing of crop up, clockwise from true north, at the point
};

namespace maps_detail {
struct Grid;  // a geotransform + CRS and its PROJ transforms (maps.cpp)
}

struct RasterCrop {
  cv::Mat image;             // side x side, CV_8UC3, BGR (as read_image gives)
  cv::Rect roi;              // map pixels read: the window (direct) or the source box under it (warped)
  bool warped = false;
  bool shifted = false;      // direct: moved to stay inside the map
  double fix_u = 0, fix_v = 0;  // the fix in crop pixels
  double nodata_fraction = 0;   // of the crop's pixels
  std::vector<std::string> warnings;
  std::string describe;      // e.g. "EPSG:28992 window" or "warped to utm:31N, 0.1 m"

  // A crop pixel (u, v) and an image heading in every frame.
  MapPoint locate(double u, double v, double heading_image_deg) const;

  std::shared_ptr<const maps_detail::Grid> grid;  // of the crop image
  std::shared_ptr<const maps_detail::Grid> map_grid;
};

class GeoRaster {
 public:
  // Opens the raster (metadata only). Errors as above.
  static GeoRaster open(const std::string& path, const MapOptions& options = {});

  int width() const { return width_; }
  int height() const { return height_; }
  const std::string& path() const { return path_; }
  std::string crs_name() const;  // "EPSG:28992" or the CRS's name
  // Whether a crop at this fix is read directly (see above).
  bool conformal_at(double lat, double lon) const;
  // "EPSG:28992, 0.5 m, 4000 x 3000 (GTiff)"
  std::string describe() const;

  // Map pixel of a lat / lon (not checked against the map's extent).
  std::pair<double, double> pixel_of(double lat, double lon) const;
  // A map pixel and an image heading (from map up) in every frame.
  MapPoint locate(double u, double v, double heading_image_deg) const;

  // The crop of extent_m metres around the fix (see above).
  RasterCrop crop_around(double lat, double lon, double extent_m) const;

 private:
  std::string path_;
  MapOptions options_;
  int width_ = 0, height_ = 0, bands_ = 0;
  std::shared_ptr<void> dataset_;  // GDALDatasetH
  std::shared_ptr<const maps_detail::Grid> grid_;
  std::vector<cv::Rect2d> footprint_;  // a VRT with gaps: its sources' rectangles (map pixels), else empty
};

}  // namespace ccvpe

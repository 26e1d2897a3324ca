// Every map `ccvpe estimate --map` and `ccvpe track` accept, behind one
// type: an image with a world file and UTM zone, or a Web-Mercator geo tile,
// decoded whole (GeoReference, geo.hpp); or any GDAL raster with a
// geotransform and a CRS (or MapSourceOptions::crs), read by window
// (GeoRaster, maps.hpp). A MapSource cuts the aerial crop around a fix at a
// model family's extent and places every crop pixel on the Earth
// (MapPoint). MetricFrame is the metric frame a filter works in over one map.
// Library ccvpe::maps.
//
// Conventions: as geo.hpp and maps.hpp (pixels in the corner convention,
// headings clockwise, "image" from crop up, "true" from true north).
// Threads: a MapSource is for one thread at a time (GeoRaster's rule);
// MapSourceCrops are independent values.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "ccvpe/geo.hpp"
#include "ccvpe/maps.hpp"

namespace ccvpe {

// How a map is placed on the Earth. geo_tile "LAT,LON,ZOOM[,SCALE]", or
// world_file with utm_zone ("32N"): a decoded image; neither: a GDAL raster,
// whose CRS crs ("EPSG:28992") overrides or supplies.
struct MapSourceOptions {
  std::string geo_tile, world_file, utm_zone, crs;
  int network_side = 512;  // the model's aerial input (ModelConfig::aerial_size)
};

// A crop of a MapSource (or a whole geo-referenced aerial image).
struct MapSourceCrop {
  cv::Mat image;                 // BGR, the aerial image the model reads
  cv::Rect roi;                  // map pixels: the window (direct) or the source box under it (warped)
  bool whole = false;            // the whole image, not a crop (MapSource::whole)
  bool shifted = false, warped = false;
  double nodata_fraction = 0;
  std::vector<std::string> warnings;
  std::string describe;          // a GDAL crop's description ("EPSG:28992 window"), else empty
  std::optional<RasterCrop> raster_crop;  // GDAL maps
};

class MapSource {
 public:
  // Opens the map at path: decoded whole with geo_tile / world_file, else
  // by GDAL (metadata only). Errors (ccvpe::Error) name the file or option.
  static MapSource open(const std::string& path, const MapSourceOptions& options);
  // A decoded image (BGR, any size; kept, not copied) with geo_tile or
  // world_file; without either, an Error.
  static MapSource from_image(const cv::Mat& image, const MapSourceOptions& options);
  // Only the placement of a width x height image (geo_tile or world_file):
  // locate() works, crops have no pixels.
  static MapSource placement(int width, int height, const MapSourceOptions& options);

  bool is_raster() const { return raster_.has_value(); }
  int width() const;
  int height() const;
  std::string describe() const;
  // Where a crop lies, in words: the map and the crop ("utm 18N, pixel 0.2 m,
  // 320 x 320" for the window of a decoded image).
  std::string describe(const MapSourceCrop& crop) const;
  // A GDAL map's CRS ("EPSG:28992"), else empty.
  std::string crs_name() const;
  // Whether crops at this fix are read directly (always for a decoded image).
  bool conformal_at(double lat, double lon) const;
  // Map pixel of a lat / lon (not checked against the map's extent).
  std::pair<double, double> pixel_of(double lat, double lon) const;

  // The crop of extent_m metres around the fix (geo.hpp crop_around, maps.hpp
  // GeoRaster::crop_around). A fix off the map is an Error.
  MapSourceCrop crop_around(double lat, double lon, double extent_m) const;
  // The whole map as one "crop" (an aerial image with its own geo-reference).
  MapSourceCrop whole() const;

  // A map pixel, or a pixel of a crop, and an image heading in every frame.
  MapPoint locate(double u, double v, double heading_image_deg) const;
  MapPoint locate(const MapSourceCrop& crop, double u, double v, double heading_image_deg) const;

 private:
  std::optional<GeoRaster> raster_;
  cv::Mat image_;
  GeoReference geo_;
};

// Where a crop's pixels lie in a metric frame: pixel (u, v) of the crop is
// at (x0 + u * metres_per_pixel, y0 + v * metres_per_pixel).
struct CropPlacement {
  double x0 = 0, y0 = 0, metres_per_pixel = 0;
};

// The metric frame of a filter over one map (x right, y down, metres), set
// at a first fix:
// - a map read directly there (conformal north-up: world-file images, geo
//   tiles, UTM / RD New GeoTIFFs): map pixels times the metres per pixel at
//   that fix; every later crop must be read directly too;
// - a map whose crops are warped (EPSG:4326, rotated or non-square pixels):
//   the fix's UTM zone, x = easting, y = -northing (geo.hpp utm_forward:
//   continuous across the equator). A crop of another zone (a drive across a
//   zone boundary) is an Error.
// Image headings in the frame are from its up (the map's up, or the zone's
// grid north).
class MetricFrame {
 public:
  MetricFrame(const MapSource& map, double lat, double lon);  // the map must outlive the frame

  bool utm() const { return zone_.zone != 0; }
  // "pixels of MAP at M m" or "utm:18N"
  std::string name() const;
  // Frame (x, y) of a lat / lon.
  std::pair<double, double> of(double lat, double lon) const;
  // Where a crop of the map lies; one that is not north-up with square pixels
  // in the frame is an Error.
  CropPlacement place(const MapSourceCrop& crop) const;
  // Bearing of the frame's up at a lat / lon, clockwise from true north.
  double up_true_deg(double lat, double lon) const;
  // Frame (x, y) and a heading from the frame's up in every frame.
  MapPoint locate(double x, double y, double heading_deg) const;
  // Ground distance from a point to a lat / lon, metres: map pixels times the
  // metres per pixel at the lat / lon in a direct frame, else geodesic.
  double distance_m(const MapPoint& a, double lat, double lon) const;

 private:
  const MapSource* map_;
  double mpp_ = 0;  // direct: metres per map pixel at the first fix
  UtmZone zone_{};  // UTM: zone 0 in a direct frame
};

}  // namespace ccvpe

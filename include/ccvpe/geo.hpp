// Geo-referencing of the aerial image: from a pixel of a north-up aerial
// image (and a heading clockwise from image up, as ccvpe::Estimate reports
// them) to latitude / longitude, UTM and a heading from true north; the
// inverse; and the crop of a large orthophoto around a coarse GNSS fix.
//
// Conventions (the same as ccvpe::Estimate):
// - Pixel coordinates (u, v): u right, v down, (0, 0) = the top-left CORNER
//   of the top-left pixel, so the centre of pixel (i, j) (column i, row j) is
//   (i + 0.5, j + 0.5) and an image of W x H pixels spans [0, W] x [0, H].
//   Any finite (u, v) is accepted, also outside the image (extrapolated).
// - Headings are degrees clockwise; "image heading" from image up,
//   "true heading" from true (geographic) north, returned in [0, 360).
// - Latitude / longitude in degrees on WGS 84; longitudes returned in
//   [-180, 180).
//
// Two kinds of reference:
// - Web-Mercator tile (EPSG:3857, spherical, R = 6378137 m), as Google Static
//   Maps gives it: the image centre (W/2, H/2) -- a pixel corner when W or H
//   is even -- is exactly at (centre_lat, centre_lon), and image pixels are
//   pixels of the global Mercator pyramid of 256 * 2^zoom * scale pixels
//   around the equator. Pixel <-> lat/lon is the closed-form Mercator map
//   (no flat-earth step). Image up is true north everywhere. Metres per pixel
//   are those of the sphere: 156543.03392 * cos(lat) / 2^zoom / scale at the
//   point's latitude (WGS 84 ground distances differ from it by under 0.7 %).
// - World file (.pgw/.jgw/.tfw) of a north-up orthophoto in UTM coordinates
//   (WGS 84, zone 1..60, hemisphere N/S with the usual 10 000 km false
//   northing in the south). The six numbers A, D, B, E, C, F give map
//   x = C + A * i + B * j, y = F + D * i + E * j for the CENTRE of pixel
//   (column i, row j); so in our corner convention
//       x = C + A * (u - 0.5),  y = F + E * (v - 0.5).
//   B and D must be 0 (rotated / sheared files are refused), A > 0, E < 0,
//   |A| = |E| to 1e-6 relative (square pixels).
//   Image up is GRID north. The meridian convergence gamma (GeographicLib's
//   sign: the bearing of grid north measured clockwise from true north;
//   gamma ~ (lon - lon0) * sin(lat), positive east of the central meridian
//   in the northern hemisphere) is ADDED:
//       heading_true = heading_image + gamma.
//   Metres per pixel on the ground = A / k with k the point scale of the
//   projection (0.9996 on the central meridian).
#pragma once

#include <string>
#include <utility>

#include "ccvpe/error.hpp"

namespace ccvpe {

// Where a pixel is on Earth.
struct GeoPose {
  double lat = 0, lon = 0;   // degrees, WGS 84; lon in [-180, 180)
  // UTM of the point: for a world-file reference the file's own zone and
  // hemisphere (easting / northing = the world file's map coordinates); for a
  // Web-Mercator tile the point's standard UTM zone (utm_zone 0 = UPS, polar).
  int utm_zone = 0;
  bool northern = true;
  double easting = 0, northing = 0;  // metres
  double heading_true_deg = 0;       // [0, 360) clockwise from true north
  double metres_per_pixel = 0;       // local, at that point, along the image axes
};

// The six numbers of a world file, in file order.
struct WorldFile {
  double a = 0;  // x pixel size
  double d = 0;  // rotation term (must be 0)
  double b = 0;  // rotation term (must be 0)
  double e = 0;  // y pixel size (negative)
  double c = 0;  // map x of the centre of the top-left pixel
  double f = 0;  // map y of the centre of the top-left pixel
};

// Strict reader: exactly six finite numbers, one per line; blank lines and
// whitespace around the numbers (CR of CRLF files included) are allowed,
// nothing else. Errors are "PATH:LINE: ..." (or "PATH: ..." for the count).
WorldFile read_world_file(const std::string& path);

// A hemisphere-qualified UTM zone.
struct UtmZone {
  int zone = 0;  // 1..60
  bool northern = true;
};

class GeoReference {
 public:
  enum class Kind { WebMercator, Utm };

  // An empty reference (0 x 0; its methods throw ccvpe::Error). Lets
  // MapCrop and similar be default-constructed.
  GeoReference() = default;

  // zoom 0..30, scale 1 or 2, |centre_lat| <= 85.0511287798 (the Mercator
  // limit), centre_lon in [-180, 180], width, height >= 1.
  static GeoReference web_mercator_tile(double centre_lat, double centre_lon, int zoom, double scale, int width,
                                        int height);
  // Reads the world file (read_world_file) then as below; errors name the file.
  static GeoReference world_file(const std::string& path_to_pgw_jgw_tfw, int utm_zone, bool northern, int width,
                                 int height);
  // Also checks that the image corners are UTM coordinates GeographicLib
  // accepts (easting [0, 1000] km, northing [-9100, 9600] km north /
  // [900, 19600] km south): a file in another CRS is refused.
  static GeoReference world_file(const WorldFile& numbers, int utm_zone, bool northern, int width, int height);

  Kind kind() const { return kind_; }
  int width() const { return width_; }
  int height() const { return height_; }

  // heading_deg_from_image_up: any finite value (wrapped).
  GeoPose pose_at(double u, double v, double heading_deg_from_image_up) const;
  double metres_per_pixel_at(double u, double v) const;
  // Bearing of image up, clockwise from true north, at (u, v): 0 for a
  // Web-Mercator tile, gamma for UTM. heading_true = heading_image + this.
  double convergence_deg_at(double u, double v) const;
  // The inverse of pose_at: (u, v) of a lat / lon (|lat| < 90; a Web-Mercator
  // longitude is taken in the turn nearest the image centre).
  std::pair<double, double> pixel_of(double lat, double lon) const;
  // The image heading of a true heading at (u, v) (inverse of pose_at's).
  double image_heading_of(double u, double v, double heading_true_deg) const;

  // The reference of the sub-image whose top-left corner is pixel (x, y) of
  // this one, w x h pixels (any integers; w, h >= 1).
  GeoReference cropped(int x, int y, int w, int h) const;

  // One line for logs / JSON, e.g. "web-mercator zoom 18 scale 2, 512 x 512"
  // or "utm 32N, pixel 0.2 m, 2000 x 1500".
  std::string describe() const;

 private:
  // The map x / y (UTM) or world pixel (Web Mercator, y down) of image (u, v).
  void map_of(double u, double v, double& x, double& y) const;

  Kind kind_ = Kind::WebMercator;
  int width_ = 0, height_ = 0;
  // Web Mercator: world pixel coordinates of the image corner (0, 0), the
  // pyramid's size in pixels (256 * 2^zoom * scale), zoom and scale.
  // UTM: map coordinates of the image corner (0, 0) (x0 = C - A/2,
  // y0 = F - E/2), pixel sizes, zone, hemisphere.
  double x0_ = 0, y0_ = 0;
  double world_size_ = 0;
  int zoom_ = 0;
  double scale_ = 1;
  double pixel_x_ = 0, pixel_y_ = 0;  // A (> 0) and E (< 0)
  int zone_ = 0;
  bool northern_ = true;
};


// A rectangle of pixels: columns [x, x + width), rows [y, y + height). Geodesy's
// own, so that this layer needs no image library (maps.hpp converts to cv::Rect).
struct PixelRect {
  int x = 0, y = 0, width = 0, height = 0;
  bool operator==(const PixelRect& o) const {
    return x == o.x && y == o.y && width == o.width && height == o.height;
  }
};

// A square window of a large geo-referenced orthophoto around a GNSS fix.
struct MapCrop {
  PixelRect roi;                 // in the big map, pixels
  double scale = 0;              // crop px -> 512 grid (512 / roi.width)
  GeoReference crop_reference;   // of the crop image (its own pixels, corner convention)
  double fix_u = 0, fix_v = 0;   // the fix in crop pixels
  bool shifted = false;          // the window was moved to stay inside the map
};

// The window of side round(extent_m / metres_per_pixel_at(fix)) pixels whose
// centre is the integer-rounded position of the fix (so the fix is within
// half a pixel of the crop's centre), unless the window would cross a border
// of the map: then it is SHIFTED inside (clamped to [0, W - side] and
// [0, H - side]; shifted = true, fix_u / fix_v tell where the fix lies). A
// fix off the map (outside [0, W) x [0, H)), a window larger than the map and
// a bad extent are ccvpe::Errors naming the fix / the sizes.
// map_width / map_height must equal map.width() / height() (the orthophoto's
// size as loaded; a mismatch is an Error naming both).
// The square window of side x side pixels whose centre is the
// integer-rounded (u, v), clamped inside a width x height map (side <= both);
// *shifted says whether the clamp moved it. crop_around's rule.
PixelRect square_window_around(double u, double v, int side, int width, int height, bool* shifted);

MapCrop crop_around(const GeoReference& map, int map_width, int map_height, double lat, double lon,
                    double extent_m);
MapCrop crop_around(const GeoReference& map, double lat, double lon, double extent_m);

// A pose found in the crop (u, v in crop-image pixels, as Estimate reports
// them for the crop; heading clockwise from image up, which the crop shares
// with the map) in the big map.
struct MapPose {
  double u = 0, v = 0;  // big-map pixels, corner convention
  GeoPose geo;
};
MapPose map_pose_from_crop(const MapCrop& crop, const GeoReference& map, double u_crop, double v_crop,
                           double heading_deg_from_image_up);

// One UTM zone's grid, used also for points outside the zone's standard
// area (a drive that leaves it stays on its grid): easting with the 500 km
// false easting, northing with the 10 000 km false northing in the south,
// and the meridian convergence (GeographicLib's sign, as above).
struct UtmGridPoint {
  double easting = 0, northing = 0, convergence_deg = 0;
};
// The standard zone of a point (GeographicLib UTMUPS::StandardZone); polar
// points (UPS) are an Error naming them.
UtmZone standard_utm_zone(double lat, double lon);
UtmGridPoint utm_forward(const UtmZone& zone, double lat, double lon);
// The inverse: lat / lon in degrees (lon in [-180, 180]), the convergence and
// the point scale (grid metres per ground metre there).
struct UtmLatLon {
  double lat = 0, lon = 0, convergence_deg = 0, scale = 1;
};
UtmLatLon utm_reverse(const UtmZone& zone, double easting, double northing);
// The geodesic distance on WGS 84 between two points, metres.
double geodesic_distance_m(double lat1, double lon1, double lat2, double lon2);

// CLI helpers. Errors name the argument and what is wrong with it.
// "LAT,LON,ZOOM[,SCALE]" (SCALE 1 or 2, default 1; ZOOM an integer).
GeoReference parse_geo_tile_arg(const std::string& arg, int width, int height);
// "LAT,LON" -> (lat, lon), |lat| <= 90, |lon| <= 180.
std::pair<double, double> parse_lat_lon_arg(const std::string& arg);
// "32N", "32s", "32north", "32 South" ... (the hemisphere, not an MGRS
// latitude band; a bare number is refused as ambiguous).
UtmZone parse_utm_zone_arg(const std::string& arg);

}  // namespace ccvpe

// One type for every map (see include/ccvpe/map_source.hpp).
#include "ccvpe/map_source.hpp"

#include <cmath>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/image_io.hpp"

namespace ccvpe {
namespace {

GeoReference reference_of(const MapSourceOptions& o, int width, int height) {
  if (!o.geo_tile.empty()) {
    if (!o.world_file.empty()) throw Error("map: give a geo tile or a world file, not both");
    return parse_geo_tile_arg(o.geo_tile, width, height);
  }
  if (o.world_file.empty()) throw Error("map: an image needs a world file and a UTM zone, or a geo tile");
  if (o.utm_zone.empty()) throw Error("map: the world file " + o.world_file + " needs a UTM zone");
  const UtmZone z = parse_utm_zone_arg(o.utm_zone);
  return GeoReference::world_file(o.world_file, z.zone, z.northern, width, height);
}

}  // namespace

MapSource MapSource::open(const std::string& path, const MapSourceOptions& options) {
  if (options.geo_tile.empty() && options.world_file.empty()) {
    MapOptions o;
    o.crs = options.crs;
    o.network_side = options.network_side;
    MapSource m;
    m.raster_ = GeoRaster::open(path, o);
    return m;
  }
  if (!options.crs.empty()) throw Error("map: a CRS is for a GDAL map, not with a world file or geo tile");
  return from_image(read_image(path), options);
}

MapSource MapSource::from_image(const cv::Mat& image, const MapSourceOptions& options) {
  if (image.empty()) throw Error("map: the image is empty");
  MapSource m = placement(image.cols, image.rows, options);
  m.image_ = image;
  return m;
}

MapSource MapSource::placement(int width, int height, const MapSourceOptions& options) {
  if (!options.crs.empty()) throw Error("map: a CRS is for a GDAL map, not with a world file or geo tile");
  MapSource m;
  m.geo_ = reference_of(options, width, height);
  return m;
}

int MapSource::width() const { return raster_ ? raster_->width() : geo_.width(); }
int MapSource::height() const { return raster_ ? raster_->height() : geo_.height(); }
std::string MapSource::describe() const { return raster_ ? raster_->describe() : geo_.describe(); }
std::string MapSource::describe(const MapSourceCrop& c) const {
  if (raster_) return raster_->describe() + "; " + c.describe;
  return geo_.cropped(c.roi.x, c.roi.y, c.roi.width, c.roi.height).describe();
}
std::string MapSource::crs_name() const { return raster_ ? raster_->crs_name() : std::string(); }

bool MapSource::conformal_at(double lat, double lon) const { return !raster_ || raster_->conformal_at(lat, lon); }

std::pair<double, double> MapSource::pixel_of(double lat, double lon) const {
  return raster_ ? raster_->pixel_of(lat, lon) : geo_.pixel_of(lat, lon);
}

MapSourceCrop MapSource::crop_around(double lat, double lon, double extent_m) const {
  MapSourceCrop c;
  if (raster_) {
    c.raster_crop = raster_->crop_around(lat, lon, extent_m);
    c.image = c.raster_crop->image, c.roi = c.raster_crop->roi, c.shifted = c.raster_crop->shifted;
    c.warped = c.raster_crop->warped, c.nodata_fraction = c.raster_crop->nodata_fraction;
    c.warnings = c.raster_crop->warnings, c.describe = c.raster_crop->describe;
    return c;
  }
  const MapCrop crop = ccvpe::crop_around(geo_, geo_.width(), geo_.height(), lat, lon, extent_m);
  c.roi = to_cv_rect(crop.roi), c.shifted = crop.shifted;
  if (!image_.empty()) c.image = image_(c.roi).clone();
  return c;
}

MapSourceCrop MapSource::whole() const {
  if (raster_) throw Error("map: a GDAL map is read by crops, not whole");
  MapSourceCrop c;
  c.whole = true;
  c.roi = cv::Rect(0, 0, geo_.width(), geo_.height());
  c.image = image_;
  return c;
}

MapPoint MapSource::locate(double u, double v, double heading_image_deg) const {
  if (raster_) return raster_->locate(u, v, heading_image_deg);
  MapPoint p;
  p.geo = geo_.pose_at(u, v, heading_image_deg);
  p.map_u = u, p.map_v = v;
  p.map_x = p.geo.easting, p.map_y = p.geo.northing;
  p.image_up_true_deg = geo_.convergence_deg_at(u, v);
  return p;
}

MapPoint MapSource::locate(const MapSourceCrop& c, double u, double v, double heading_image_deg) const {
  if (c.raster_crop) return c.raster_crop->locate(u, v, heading_image_deg);
  return locate(u + c.roi.x, v + c.roi.y, heading_image_deg);
}

// ---------------------------------------------------------------- MetricFrame

MetricFrame::MetricFrame(const MapSource& map, double lat, double lon) : map_(&map) {
  if (map.conformal_at(lat, lon)) {
    const auto [u, v] = map.pixel_of(lat, lon);
    mpp_ = map.locate(u, v, 0).geo.metres_per_pixel;
    return;
  }
  try {
    zone_ = standard_utm_zone(lat, lon);
  } catch (const Error&) {
    throw Error("(" + number_text(lat) + ", " + number_text(lon) +
                ") is in a polar region: the map must be conformal north-up there");
  }
}

std::string MetricFrame::name() const {
  if (!utm()) return "pixels of the map at " + number_text(mpp_) + " m";
  return "utm:" + std::to_string(zone_.zone) + (zone_.northern ? "N" : "S");
}

std::pair<double, double> MetricFrame::of(double lat, double lon) const {
  if (!utm()) {
    const auto [u, v] = map_->pixel_of(lat, lon);
    return {u * mpp_, v * mpp_};
  }
  const UtmGridPoint g = utm_forward(zone_, lat, lon);
  return {g.easting, -g.northing};
}

CropPlacement MetricFrame::place(const MapSourceCrop& c) const {
  if (!utm()) {
    if (c.warped)
      throw Error("the map is not conformal north-up at the fix (" + c.describe +
                  ") but was at the first fix: the filter works in its pixels (gdalwarp -t_srs the map to UTM)");
    return {c.roi.x * mpp_, c.roi.y * mpp_, mpp_};
  }
  const double side = c.image.cols;
  auto at = [&](double u, double v) {
    const MapPoint p = map_->locate(c, u, v, 0);
    return of(p.geo.lat, p.geo.lon);
  };
  const auto [x0, y0] = at(0, 0);
  const auto [x1, y1] = at(side, 0);
  const auto [x2, y2] = at(0, side);
  const double px = (x1 - x0) / side, tolerance = 1e-4 * side * px;
  if (!(px > 0) || c.image.rows != c.image.cols || std::fabs(y1 - y0) > tolerance ||
      std::fabs(x2 - x0) > tolerance || std::fabs(y2 - y0 - side * px) > tolerance)
    throw Error("the crop (" + (c.describe.empty() ? std::string("window") : c.describe) +
                ") is not north-up with square pixels in the filter's frame (" + name() +
                ", the first fix's UTM zone): a drive across a UTM zone boundary is not supported (split it there)");
  return {x0, y0, px};
}

double MetricFrame::up_true_deg(double lat, double lon) const {
  if (!utm()) {
    const auto [u, v] = map_->pixel_of(lat, lon);
    return map_->locate(u, v, 0).image_up_true_deg;
  }
  return utm_forward(zone_, lat, lon).convergence_deg;  // the bearing of grid north
}

MapPoint MetricFrame::locate(double x, double y, double heading_deg) const {
  if (!utm()) {
    MapPoint p = map_->locate(x / mpp_, y / mpp_, heading_deg);
    p.map_u = x / mpp_, p.map_v = y / mpp_;
    return p;
  }
  const UtmLatLon g = utm_reverse(zone_, x, -y);
  const auto [u, v] = map_->pixel_of(g.lat, g.lon);
  MapPoint p = map_->locate(u, v, 0);
  p.geo.lat = g.lat, p.geo.lon = g.lon;
  p.geo.heading_true_deg = wrap360(heading_deg + g.convergence_deg);
  p.image_up_true_deg = g.convergence_deg;
  return p;
}

double MetricFrame::distance_m(const MapPoint& a, double lat, double lon) const {
  if (!utm()) {
    const auto [u, v] = map_->pixel_of(lat, lon);
    return std::hypot(a.map_u - u, a.map_v - v) * map_->locate(u, v, 0).geo.metres_per_pixel;
  }
  return geodesic_distance_m(a.geo.lat, a.geo.lon, lat, lon);
}

}  // namespace ccvpe

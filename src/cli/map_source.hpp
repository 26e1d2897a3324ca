// The --map of `estimate` and `track`: an image with --world-file/--utm-zone
// or --geo-tile, decoded whole as before (GeoReference), or any GDAL raster
// with a geotransform and a CRS (or --map-crs), read by window (GeoRaster,
// maps.hpp). Both give crops and points in every frame (MapPoint).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ccvpe/enu.hpp"
#include "ccvpe/geo.hpp"
#include "ccvpe/maps.hpp"
#include "ccvpe/image_io.hpp"

namespace ccvpe::cli {

struct MapArgs {
  std::string path, geo_tile, world_file, utm_zone, crs;
};

// How a map (or an aerial image) is placed on the Earth, as estimate and
// track declare it: --geo-tile, or --world-file with --utm-zone, or (a GDAL
// raster without a CRS) --map-crs. `subject` names what they describe.
struct GeoReferenceOptions {
  CLI::Option *tile, *world, *zone, *crs;
};
inline GeoReferenceOptions add_geo_reference_options(CLI::App* app, MapArgs& m, const std::string& subject) {
  GeoReferenceOptions o;
  o.tile = app->add_option("--geo-tile", m.geo_tile,
                           subject + " is a Web-Mercator tile: LAT,LON,ZOOM[,SCALE] of its centre");
  o.world = app->add_option("--world-file", m.world_file,
                            subject + " is a north-up UTM orthophoto with this world file (.pgw/.jgw/.tfw)");
  o.zone = app->add_option("--utm-zone", m.utm_zone, "UTM zone of --world-file, e.g. 32N");
  o.world->needs(o.zone)->excludes(o.tile);
  o.zone->needs(o.world);
  o.crs = app->add_option("--map-crs", m.crs, "the CRS of a GDAL --map without one, e.g. EPSG:28992 (a PNG + world file)");
  o.crs->excludes(o.world)->excludes(o.tile);
  return o;
}

struct MapSourceCrop {
  cv::Mat image;
  cv::Rect roi;
  bool shifted = false, warped = false;
  double nodata_fraction = 0;
  std::vector<std::string> warnings;
  std::optional<MapCrop> image_crop;    // decoded-image maps
  std::optional<RasterCrop> raster_crop;  // GDAL maps
};

class MapSource {
 public:
  MapSource(const MapArgs& a, int network_side) {
    if (a.geo_tile.empty() && a.world_file.empty()) {
      MapOptions o;
      o.crs = a.crs;
      o.network_side = network_side;
      raster_ = GeoRaster::open(a.path, o);
      return;
    }
    image_ = read_image(a.path);
    if (!a.geo_tile.empty()) {
      geo_ = parse_geo_tile_arg(a.geo_tile, image_.cols, image_.rows);
    } else {
      const UtmZone z = parse_utm_zone_arg(a.utm_zone);
      geo_ = GeoReference::world_file(a.world_file, z.zone, z.northern, image_.cols, image_.rows);
    }
  }

  bool is_raster() const { return raster_.has_value(); }
  std::string describe() const { return raster_ ? raster_->describe() : geo_.describe(); }
  // Whether crops at this fix are read directly (always for a decoded image).
  bool conformal_at(double lat, double lon) const { return !raster_ || raster_->conformal_at(lat, lon); }
  std::pair<double, double> pixel_of(double lat, double lon) const {
    return raster_ ? raster_->pixel_of(lat, lon) : geo_.pixel_of(lat, lon);
  }

  MapSourceCrop crop_around(double lat, double lon, double extent_m) const {
    MapSourceCrop c;
    if (raster_) {
      c.raster_crop = raster_->crop_around(lat, lon, extent_m);
      c.image = c.raster_crop->image, c.roi = c.raster_crop->roi, c.shifted = c.raster_crop->shifted;
      c.warped = c.raster_crop->warped, c.nodata_fraction = c.raster_crop->nodata_fraction;
      c.warnings = c.raster_crop->warnings;
    } else {
      c.image_crop = ccvpe::crop_around(geo_, image_.cols, image_.rows, lat, lon, extent_m);
      c.roi = c.image_crop->roi, c.shifted = c.image_crop->shifted;
      c.image = image_(c.roi).clone();
    }
    return c;
  }

  // A map pixel, or a pixel of a crop, and an image heading in every frame.
  MapPoint locate(double u, double v, double heading_image_deg) const {
    if (raster_) return raster_->locate(u, v, heading_image_deg);
    MapPoint p;
    p.geo = geo_.pose_at(u, v, heading_image_deg);
    p.map_u = u, p.map_v = v;
    p.map_x = p.geo.easting, p.map_y = p.geo.northing;
    p.image_up_true_deg = geo_.convergence_deg_at(u, v);
    return p;
  }
  MapPoint locate(const MapSourceCrop& c, double u, double v, double heading_image_deg) const {
    if (c.raster_crop) return c.raster_crop->locate(u, v, heading_image_deg);
    return locate(u + c.roi.x, v + c.roi.y, heading_image_deg);
  }

 private:
  std::optional<GeoRaster> raster_;
  cv::Mat image_;
  GeoReference geo_;
};

// The `enu` block: frame, x_m, y_m, yaw_rad, covariance (3x3 row-major, or
// null when the heatmap gave no position covariance).
inline nlohmann::ordered_json enu_json(const EnuPose& p, bool covariance_valid) {
  nlohmann::ordered_json j{{"frame", p.frame}, {"x_m", p.x_m}, {"y_m", p.y_m}, {"yaw_rad", p.yaw_rad}};
  if (covariance_valid)
    j["covariance"] = p.covariance;
  else
    j["covariance"] = nullptr;
  return j;
}

}  // namespace ccvpe::cli

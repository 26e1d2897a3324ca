// The map options of `estimate` and `track`: --map with --world-file /
// --utm-zone, --geo-tile or --map-crs, turned into ccvpe::MapSourceOptions.
#pragma once

#include <string>

#include <CLI/CLI.hpp>

#include "ccvpe/map_source.hpp"

namespace ccvpe::cli {

struct MapArgs {
  std::string path, geo_tile, world_file, utm_zone, crs;

  MapSourceOptions options(int network_side) const {
    MapSourceOptions o;
    o.geo_tile = geo_tile, o.world_file = world_file, o.utm_zone = utm_zone, o.crs = crs;
    o.network_side = network_side;
    return o;
  }
  bool placed() const { return !geo_tile.empty() || !world_file.empty(); }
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

}  // namespace ccvpe::cli

// GDAL rasters read by window (see include/ccvpe/maps.hpp).
#include "ccvpe/maps.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>

#include <cpl_conv.h>
#include <cpl_error.h>
#include <cpl_minixml.h>
#include <gdal.h>
#include <gdalwarper.h>
#include <ogr_spatialref.h>
#include <opencv2/imgproc.hpp>

#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"

namespace ccvpe {
namespace maps_detail {

// A CRS and its transforms to / from WGS 84, both in GIS order (x = lon).
struct Crs {
  OGRSpatialReference srs;
  std::unique_ptr<OGRCoordinateTransformation> to_wgs, from_wgs;
  std::string name;
};

struct Grid {
  std::shared_ptr<const Crs> crs;
  double gt[6] = {0, 1, 0, 0, 0, -1}, inv[6] = {0, 1, 0, 0, 0, -1};

  void map_xy(double u, double v, double& x, double& y) const {
    x = gt[0] + u * gt[1] + v * gt[2];
    y = gt[3] + u * gt[4] + v * gt[5];
  }
  bool lat_lon(double u, double v, double& lat, double& lon) const {
    double x, y;
    map_xy(u, v, x, y);
    if (!crs->to_wgs->Transform(1, &x, &y)) return false;
    lon = x, lat = y;
    return std::isfinite(lat) && std::isfinite(lon);
  }
};

}  // namespace maps_detail

namespace {

using maps_detail::Crs;
using maps_detail::Grid;

// GDAL's own messages go to CPLGetLastErrorMsg, not to stderr, while one lives.
struct QuietGdal {
  QuietGdal() {
    CPLPushErrorHandler(CPLQuietErrorHandler);
    CPLErrorReset();
  }
  ~QuietGdal() { CPLPopErrorHandler(); }
  QuietGdal(const QuietGdal&) = delete;
  QuietGdal& operator=(const QuietGdal&) = delete;
};

std::string gdal_message() {
  std::string m = CPLGetLastErrorMsg();
  for (char& c : m)
    if (c == '\n' || c == '\r') c = ' ';
  return m.empty() ? "GDAL gave no reason" : m;
}

void init_gdal() {
  static std::once_flag once;
  std::call_once(once, [] {
    GDALAllRegister();
    if (!CPLGetConfigOption("GDAL_CACHEMAX", nullptr)) GDALSetCacheMax64(int64_t{128} << 20);
  });
}

std::shared_ptr<const Crs> make_crs(const OGRSpatialReference& srs, const std::string& what) {
  auto c = std::make_shared<Crs>();
  c->srs = srs;
  c->srs.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  OGRSpatialReference wgs;
  wgs.SetWellKnownGeogCS("WGS84");
  wgs.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  c->to_wgs.reset(OGRCreateCoordinateTransformation(&c->srs, &wgs));
  c->from_wgs.reset(OGRCreateCoordinateTransformation(&wgs, &c->srs));
  if (!c->to_wgs || !c->from_wgs) throw Error(what + ": no transformation to WGS 84 (" + gdal_message() + ")");
  const char* auth = c->srs.GetAuthorityName(nullptr);
  const char* code = c->srs.GetAuthorityCode(nullptr);
  c->name = auth && code ? std::string(auth) + ":" + code : (c->srs.GetName() ? c->srs.GetName() : "unnamed CRS");
  return c;
}

std::shared_ptr<const Crs> utm_crs(int zone, bool northern) {
  static std::mutex m;
  static std::map<int, std::shared_ptr<const Crs>> cache;
  const int epsg = (northern ? 32600 : 32700) + zone;
  std::lock_guard<std::mutex> lock(m);
  auto& c = cache[epsg];
  if (!c) {
    OGRSpatialReference srs;
    if (srs.importFromEPSG(epsg) != OGRERR_NONE) throw Error("maps: EPSG:" + std::to_string(epsg) + " unknown to PROJ");
    c = make_crs(srs, "EPSG:" + std::to_string(epsg));
  }
  return c;
}

std::pair<double, double> pixel_in(const Grid& g, double lat, double lon, const std::string& what) {
  double x = lon, y = lat;
  if (!g.crs->from_wgs->Transform(1, &x, &y) || !std::isfinite(x) || !std::isfinite(y))
    throw Error(what + ": (" + number_text(lat) + ", " + number_text(lon) + ") has no coordinates in " + g.crs->name);
  return {g.inv[0] + x * g.inv[1] + y * g.inv[2], g.inv[3] + x * g.inv[4] + y * g.inv[5]};
}

// Ground length (m) and azimuth (deg) of the step from (u - du/2, v - dv/2)
// to (u + du/2, v + dv/2), at its middle.
struct Step {
  double metres = 0, azimuth_deg = 0;
};
Step ground_step(const Grid& g, double u, double v, double du, double dv) {
  double lat1, lon1, lat2, lon2;
  if (!g.lat_lon(u - du / 2, v - dv / 2, lat1, lon1) || !g.lat_lon(u + du / 2, v + dv / 2, lat2, lon2))
    throw Error("maps: pixel (" + number_text(u) + ", " + number_text(v) + ") has no latitude / longitude in " + g.crs->name);
  double s12, azi1, azi2;
  GeographicLib::Geodesic::WGS84().Inverse(lat1, lon1, lat2, lon2, s12, azi1, azi2);
  return {s12, azi1 + std::remainder(azi2 - azi1, 360.0) / 2};
}

MapPoint locate_in(const Grid& g, const Grid& map, double u, double v, double heading_image_deg) {
  MapPoint p;
  if (!g.lat_lon(u, v, p.geo.lat, p.geo.lon))
    throw Error("maps: pixel (" + number_text(u) + ", " + number_text(v) + ") has no latitude / longitude in " + g.crs->name);
  // Image up is the step towards smaller v.
  const Step up = ground_step(g, u, v, 0, -1), right = ground_step(g, u, v, 1, 0);
  p.image_up_true_deg = wrap360(up.azimuth_deg);
  p.geo.heading_true_deg = wrap360(heading_image_deg + up.azimuth_deg);
  p.geo.metres_per_pixel = std::sqrt(up.metres * right.metres);
  double gamma, k;
  GeographicLib::UTMUPS::Forward(p.geo.lat, p.geo.lon, p.geo.utm_zone, p.geo.northern, p.geo.easting,
                                 p.geo.northing, gamma, k);
  std::tie(p.map_u, p.map_v) = pixel_in(map, p.geo.lat, p.geo.lon, "maps");
  map.map_xy(p.map_u, p.map_v, p.map_x, p.map_y);
  return p;
}

int count_zeros(const std::vector<uint8_t>& mask) {
  return static_cast<int>(std::count(mask.begin(), mask.end(), uint8_t{0}));
}

}  // namespace

MapPoint RasterCrop::locate(double u, double v, double heading_image_deg) const {
  if (!grid) throw Error("RasterCrop::locate: empty crop");
  return locate_in(*grid, *map_grid, u, v, heading_image_deg);
}

bool in_footprint(const std::vector<cv::Rect2d>& rects, double u, double v) {
  for (const cv::Rect2d& r : rects)
    if (u >= r.x && u < r.x + r.width && v >= r.y && v < r.y + r.height) return true;
  return false;
}

// A VRT's footprint: the destination rectangles of band 1's sources, in map
// pixels; empty when the sources cover the whole raster (or it is no VRT).
// A VRT without a nodata value reads its gaps as valid black pixels, and its
// mask band says "all valid": the footprint is what tells them apart.
std::vector<cv::Rect2d> vrt_footprint(GDALDatasetH ds, int width, int height) {
  if (std::string(GDALGetDriverShortName(GDALGetDatasetDriver(ds))) != "VRT") return {};
  char** xml = GDALGetMetadata(ds, "xml:VRT");
  if (!xml || !xml[0]) return {};
  std::unique_ptr<CPLXMLNode, void (*)(CPLXMLNode*)> root(CPLParseXMLString(xml[0]), CPLDestroyXMLNode);
  const CPLXMLNode* vrt = root ? CPLGetXMLNode(root.get(), "=VRTDataset") : nullptr;
  std::vector<cv::Rect2d> rects;
  for (const CPLXMLNode* band = vrt ? vrt->psChild : nullptr; band; band = band->psNext) {
    if (band->eType != CXT_Element || std::string(band->pszValue) != "VRTRasterBand" ||
        std::string(CPLGetXMLValue(band, "band", "1")) != "1")
      continue;
    for (const CPLXMLNode* src = band->psChild; src; src = src->psNext) {
      const CPLXMLNode* dst = src->eType == CXT_Element ? CPLGetXMLNode(src, "DstRect") : nullptr;
      if (!dst) continue;
      rects.emplace_back(CPLAtof(CPLGetXMLValue(dst, "xOff", "0")), CPLAtof(CPLGetXMLValue(dst, "yOff", "0")),
                         CPLAtof(CPLGetXMLValue(dst, "xSize", "0")), CPLAtof(CPLGetXMLValue(dst, "ySize", "0")));
    }
  }
  if (rects.empty()) return {cv::Rect2d()};  // no sources: all nodata
  // Covered whole? Pixel centres on a grid fine enough for tile-sized rectangles, the last row and column too.
  const int step = std::max(1, std::min(width, height) / 256);
  for (int y = 0;; y = std::min(y + step, height - 1)) {
    for (int x = 0;; x = std::min(x + step, width - 1)) {
      if (!in_footprint(rects, x + 0.5, y + 0.5)) return rects;
      if (x == width - 1) break;
    }
    if (y == height - 1) break;
  }
  return {};
}

GeoRaster GeoRaster::open(const std::string& path, const MapOptions& options) {
  init_gdal();
  QuietGdal quiet;
  GeoRaster r;
  r.path_ = path;
  r.options_ = options;
  GDALDatasetH ds = GDALOpenEx(path.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr);
  if (!ds) throw Error(path + ": cannot open as a raster: " + gdal_message());
  r.dataset_ = std::shared_ptr<void>(ds, [](void* d) { GDALClose(static_cast<GDALDatasetH>(d)); });
  r.width_ = GDALGetRasterXSize(ds), r.height_ = GDALGetRasterYSize(ds), r.bands_ = GDALGetRasterCount(ds);
  if (r.bands_ != 1 && r.bands_ != 3 && r.bands_ != 4)
    throw Error(path + ": " + std::to_string(r.bands_) + " bands: maps must be grey (1), RGB (3) or RGBA (4)");
  for (int b = 1; b <= r.bands_; ++b) {
    GDALRasterBandH band = GDALGetRasterBand(ds, b);
    if (GDALGetRasterDataType(band) != GDT_Byte)
      throw Error(path + ": band " + std::to_string(b) + " is " + GDALGetDataTypeName(GDALGetRasterDataType(band)) +
                  ": maps must be 8-bit (gdal_translate -ot Byte -scale)");
    if (GDALGetRasterColorTable(band))
      throw Error(path + ": band " + std::to_string(b) + " has a colour table: expand it (gdal_translate -expand rgb)");
  }
  auto grid = std::make_shared<Grid>();
  if (GDALGetGeoTransform(ds, grid->gt) != CE_None)
    throw MissingGeoreference(path + ": no geotransform (a GeoTIFF's tags, or a world file beside the image)");
  for (int k = 0; k < 6; ++k)
    if (!std::isfinite(grid->gt[k]))
      throw Error(path + ": the geotransform (a GeoTIFF's tags, or the world file beside it) holds " +
                  number_text(grid->gt[k]) + ": not a finite number");
  if (!GDALInvGeoTransform(grid->gt, grid->inv)) throw Error(path + ": the geotransform is not invertible");
  OGRSpatialReference srs;
  if (!options.crs.empty()) {
    // AUTHORITY:CODE strictly: PROJ reads "EPSG:28992abc" as EPSG:28992.
    const std::size_t colon = options.crs.find(':');
    if (colon != std::string::npos && options.crs.find(':', colon + 1) == std::string::npos &&
        options.crs.find_first_of(" [{") == std::string::npos) {
      const std::string code = options.crs.substr(colon + 1);
      if (code.empty() || code.find_first_not_of("0123456789") != std::string::npos)
        throw Error("--map-crs " + options.crs + ": expected AUTHORITY:CODE with a number for CODE (EPSG:28992)");
    }
    if (srs.SetFromUserInput(options.crs.c_str(), OGRSpatialReference::SET_FROM_USER_INPUT_LIMITATIONS) !=
        OGRERR_NONE)
      throw Error("--map-crs " + options.crs + ": unknown CRS (" + gdal_message() + ")");
  } else {
    const OGRSpatialReferenceH own = GDALGetSpatialRef(ds);
    if (!own) throw MissingGeoreference(path + ": the raster has no CRS: give it with --map-crs EPSG:N");
    srs = *OGRSpatialReference::FromHandle(own);
  }
  grid->crs = make_crs(srs, path);
  r.grid_ = grid;
  r.footprint_ = vrt_footprint(ds, r.width_, r.height_);
  return r;
}

std::string GeoRaster::crs_name() const { return grid_->crs->name; }

std::string GeoRaster::describe() const {
  const char* driver = GDALGetDriverShortName(GDALGetDatasetDriver(static_cast<GDALDatasetH>(dataset_.get())));
  return crs_name() + ", pixel " + number_text(std::hypot(grid_->gt[1], grid_->gt[4])) + ", " + std::to_string(width_) +
         " x " + std::to_string(height_) + " (" + driver + ")";
}

std::pair<double, double> GeoRaster::pixel_of(double lat, double lon) const { return pixel_in(*grid_, lat, lon, path_); }

MapPoint GeoRaster::locate(double u, double v, double heading_image_deg) const {
  return locate_in(*grid_, *grid_, u, v, heading_image_deg);
}

bool GeoRaster::conformal_at(double lat, double lon) const {
  const double* gt = grid_->gt;
  if (!grid_->crs->srs.IsProjected() || gt[2] != 0 || gt[4] != 0 || !(gt[1] > 0) || !(gt[5] < 0) ||
      std::fabs(gt[1] + gt[5]) > 1e-6 * gt[1])
    return false;
  const auto [u, v] = pixel_of(lat, lon);
  const Step up = ground_step(*grid_, u, v, 0, -1), right = ground_step(*grid_, u, v, 1, 0);
  return std::fabs(up.metres / right.metres - 1) <= 0.01 &&
         std::fabs(std::remainder(right.azimuth_deg - up.azimuth_deg - 90, 360.0)) <= 0.1;
}

RasterCrop GeoRaster::crop_around(double lat, double lon, double extent_m) const {
  QuietGdal quiet;
  GDALDatasetH ds = static_cast<GDALDatasetH>(dataset_.get());
  if (!std::isfinite(extent_m) || !(extent_m > 0))
    throw Error(path_ + ": crop extent " + number_text(extent_m) + " m is not a positive number");
  const std::string fix = "GNSS fix (" + number_text(lat) + ", " + number_text(lon) + ")";
  const std::string map_size = std::to_string(width_) + " x " + std::to_string(height_);
  std::pair<double, double> at;
  try {
    at = pixel_of(lat, lon);
  } catch (const Error& e) {
    throw Error(fix + ": " + e.what());
  }
  const auto [uf, vf] = at;
  if (!(uf >= 0 && uf < width_ && vf >= 0 && vf < height_))
    throw Error(fix + " is off the map " + path_ + ": it falls at pixel (" + number_text(uf) + ", " + number_text(vf) + ") of the " +
                map_size + " raster");
  const Step up = ground_step(*grid_, uf, vf, 0, -1), right = ground_step(*grid_, uf, vf, 1, 0);
  const double mpp = std::sqrt(up.metres * right.metres);
  const long side_l = std::lround(extent_m / mpp);
  const double upsampling = options_.network_side / static_cast<double>(std::max(side_l, 1L));
  if (upsampling > options_.max_upsampling)
    throw Error(path_ + ": the map's " + number_text(mpp) + " m pixels are too coarse: the " + number_text(extent_m) + " m crop is " +
                std::to_string(side_l) + " px, upsampled " + number_text(upsampling) + "x to " +
                std::to_string(options_.network_side) + " (more than " + number_text(options_.max_upsampling) + "x)");
  if (side_l > kMaxCropSide)
    throw Error(path_ + ": the map's " + number_text(mpp) + " m pixels are too fine: the " + number_text(extent_m) + " m crop would be " +
                std::to_string(side_l) + " px, over " + std::to_string(kMaxCropSide) +
                " (resample the map, e.g. gdal_translate -tr)");
  const int side = static_cast<int>(side_l);

  RasterCrop c;
  c.map_grid = grid_;
  std::vector<uint8_t> valid(static_cast<std::size_t>(side) * side, 255);
  std::vector<uint8_t> rgb(static_cast<std::size_t>(side) * side * 3);
  const bool grey = bands_ == 1;
  int band_map[3] = {3, 2, 1};  // BGR
  if (conformal_at(lat, lon)) {
    if (side > width_ || side > height_)
      throw Error(path_ + ": a window of " + number_text(extent_m) + " m = " + std::to_string(side) + " px does not fit in the " +
                  map_size + " raster");
    c.roi = to_cv_rect(square_window_around(uf, vf, side, width_, height_, &c.shifted));
    c.fix_u = uf - c.roi.x, c.fix_v = vf - c.roi.y;
    const std::string window = "window (" + std::to_string(c.roi.x) + ", " + std::to_string(c.roi.y) + ") " +
                               std::to_string(side) + " x " + std::to_string(side);
    CPLErr err;
    if (grey) {
      band_map[0] = 1;
      err = GDALDatasetRasterIO(ds, GF_Read, c.roi.x, c.roi.y, side, side, rgb.data(), side, side, GDT_Byte, 1,
                                band_map, 1, side, 1);
    } else {
      err = GDALDatasetRasterIO(ds, GF_Read, c.roi.x, c.roi.y, side, side, rgb.data(), side, side, GDT_Byte, 3,
                                band_map, 3, 3 * side, 1);
    }
    GDALRasterBandH b1 = GDALGetRasterBand(ds, 1);
    if (err == CE_None && !(GDALGetMaskFlags(b1) & GMF_ALL_VALID))
      err = GDALRasterIO(GDALGetMaskBand(b1), GF_Read, c.roi.x, c.roi.y, side, side, valid.data(), side, side, GDT_Byte,
                         0, 0);
    if (err != CE_None) throw Error(path_ + ": cannot read the " + window + ": " + gdal_message());
    if (!footprint_.empty())
      for (int y = 0; y < side; ++y)
        for (int x = 0; x < side; ++x)
          if (!in_footprint(footprint_, c.roi.x + x + 0.5, c.roi.y + y + 0.5)) valid[y * side + x] = 0;
    auto g = std::make_shared<Grid>(*grid_);
    const double* gt = grid_->gt;
    g->gt[0] = gt[0] + c.roi.x * gt[1] + c.roi.y * gt[2];
    g->gt[3] = gt[3] + c.roi.x * gt[4] + c.roi.y * gt[5];
    if (!GDALInvGeoTransform(g->gt, g->inv)) throw Error(path_ + ": the window's geotransform is not invertible");
    c.grid = g;
    c.describe = crs_name() + " window";
  } else {
    // A north-up grid of the fix's UTM zone, centred on it, of the map's ground pixel size.
    int zone;
    bool northern;
    double xf, yf;
    GeographicLib::UTMUPS::Forward(lat, lon, zone, northern, xf, yf);
    if (zone == GeographicLib::UTMUPS::UPS)
      throw Error(path_ + ": " + fix + " is in a polar region: the map must be conformal north-up there");
    auto g = std::make_shared<Grid>();
    g->crs = utm_crs(zone, northern);
    double x = lon, y = lat;
    g->crs->from_wgs->Transform(1, &x, &y);
    const double half = side / 2.0 * mpp;
    const double gt[6] = {x - half, mpp, 0, y + half, 0, -mpp};
    std::copy(gt, gt + 6, g->gt);
    if (!GDALInvGeoTransform(g->gt, g->inv)) throw Error(path_ + ": the crop's geotransform is not invertible");
    c.grid = g;
    c.warped = true;
    c.fix_u = c.fix_v = side / 2.0;
    c.describe = "warped to utm:" + std::to_string(zone) + (northern ? "N" : "S") + ", " + number_text(mpp) + " m";

    GDALDatasetH mem = GDALCreate(GDALGetDriverByName("MEM"), "", side, side, 4, GDT_Byte, nullptr);
    if (!mem) throw Error(path_ + ": cannot make the warp's in-memory raster: " + gdal_message());
    std::unique_ptr<void, void (*)(void*)> mem_owner(mem, [](void* d) { GDALClose(static_cast<GDALDatasetH>(d)); });
    GDALSetGeoTransform(mem, g->gt);
    GDALSetSpatialRef(mem, OGRSpatialReference::ToHandle(const_cast<OGRSpatialReference*>(&g->crs->srs)));
    GDALWarpOptions* wo = GDALCreateWarpOptions();
    wo->hSrcDS = ds;
    wo->hDstDS = mem;
    wo->eResampleAlg = GRA_Bilinear;
    const int colour = grey ? 1 : 3;
    wo->nBandCount = colour;
    wo->panSrcBands = static_cast<int*>(CPLMalloc(sizeof(int) * colour));
    wo->panDstBands = static_cast<int*>(CPLMalloc(sizeof(int) * colour));
    for (int b = 0; b < colour; ++b) wo->panSrcBands[b] = wo->panDstBands[b] = b + 1;
    wo->nDstAlphaBand = 4;
    if (bands_ == 4) wo->nSrcAlphaBand = 4;
    int has_nodata = 0;
    const double nodata = GDALGetRasterNoDataValue(GDALGetRasterBand(ds, 1), &has_nodata);
    if (has_nodata) {
      wo->padfSrcNoDataReal = static_cast<double*>(CPLMalloc(sizeof(double) * colour));
      for (int b = 0; b < colour; ++b) wo->padfSrcNoDataReal[b] = nodata;
    }
    wo->papszWarpOptions = CSLSetNameValue(wo->papszWarpOptions, "INIT_DEST", "0");
    wo->pTransformerArg = GDALCreateGenImgProjTransformer2(ds, mem, nullptr);
    wo->pfnTransformer = GDALGenImgProjTransform;
    CPLErr err = CE_Failure;
    if (wo->pTransformerArg) {
      GDALWarpOperation op;
      err = op.Initialize(wo);
      if (err == CE_None) err = op.ChunkAndWarpImage(0, 0, side, side);
      GDALDestroyGenImgProjTransformer(wo->pTransformerArg);
    }
    GDALDestroyWarpOptions(wo);
    if (err != CE_None) throw Error(path_ + ": cannot warp the crop around the " + fix + ": " + gdal_message());
    if (grey) band_map[0] = 1;
    err = GDALDatasetRasterIO(mem, GF_Read, 0, 0, side, side, rgb.data(), side, side, GDT_Byte, grey ? 1 : 3, band_map,
                              grey ? 1 : 3, grey ? side : 3 * side, 1);
    if (err == CE_None)
      err = GDALRasterIO(GDALGetRasterBand(mem, 4), GF_Read, 0, 0, side, side, valid.data(), side, side, GDT_Byte, 0, 0);
    if (err != CE_None) throw Error(path_ + ": cannot read the warped crop: " + gdal_message());
    // The source pixels under the crop: the box of its corners' map pixels.
    double lo_u = 1e300, lo_v = 1e300, hi_u = -1e300, hi_v = -1e300;
    for (const auto& [cu, cv] : {std::pair<double, double>{0, 0}, {side, 0.0}, {0.0, side}, {side, side}}) {
      double la = lat, lo = lon;
      g->lat_lon(cu, cv, la, lo);
      const auto [mu, mv] = pixel_of(la, lo);
      lo_u = std::min(lo_u, mu), hi_u = std::max(hi_u, mu), lo_v = std::min(lo_v, mv), hi_v = std::max(hi_v, mv);
    }
    if (!footprint_.empty()) {
      // Each crop pixel's map pixel, bilinear between exact ones every 1/8 of the side (the warp is smooth
      // over a crop): a pixel outside the VRT's sources is nodata, as it would be with a nodata value.
      constexpr int kGrid = 8;
      std::vector<std::pair<double, double>> knots((kGrid + 1) * (kGrid + 1));
      for (int j = 0; j <= kGrid; ++j)
        for (int i = 0; i <= kGrid; ++i) {
          double la = lat, lo = lon;
          g->lat_lon(side * i / double(kGrid), side * j / double(kGrid), la, lo);
          knots[j * (kGrid + 1) + i] = pixel_of(la, lo);
        }
      for (int y = 0; y < side; ++y)
        for (int x = 0; x < side; ++x) {
          const double fx = (x + 0.5) * kGrid / side, fy = (y + 0.5) * kGrid / side;
          const int i = std::min(static_cast<int>(fx), kGrid - 1), j = std::min(static_cast<int>(fy), kGrid - 1);
          const double ax = fx - i, ay = fy - j;
          auto at = [&](int di, int dj) { return knots[(j + dj) * (kGrid + 1) + i + di]; };
          const double u = (1 - ay) * ((1 - ax) * at(0, 0).first + ax * at(1, 0).first) +
                           ay * ((1 - ax) * at(0, 1).first + ax * at(1, 1).first);
          const double v = (1 - ay) * ((1 - ax) * at(0, 0).second + ax * at(1, 0).second) +
                           ay * ((1 - ax) * at(0, 1).second + ax * at(1, 1).second);
          if (!in_footprint(footprint_, u, v)) valid[y * side + x] = 0;
        }
    }
    const int x0 = std::clamp(static_cast<int>(std::floor(lo_u)), 0, width_);
    const int y0 = std::clamp(static_cast<int>(std::floor(lo_v)), 0, height_);
    c.roi = cv::Rect(x0, y0, std::clamp(static_cast<int>(std::ceil(hi_u)), 0, width_) - x0,
                     std::clamp(static_cast<int>(std::ceil(hi_v)), 0, height_) - y0);
  }
  if (grey) {
    cv::Mat one(side, side, CV_8UC1, rgb.data());
    cv::cvtColor(one, c.image, cv::COLOR_GRAY2BGR);
  } else {
    c.image = cv::Mat(side, side, CV_8UC3, rgb.data()).clone();
  }
  c.nodata_fraction = count_zeros(valid) / static_cast<double>(valid.size());
  // Nodata that GDAL complained about while reading is more likely unreadable tiles (a corrupt MBTiles or
  // COG tile comes back empty, with a warning) than a gap of the map: say so, with GDAL's words.
  const std::string why = c.nodata_fraction > 0 && CPLGetLastErrorType() != CE_None
                              ? " (GDAL, reading it: " + gdal_message() + "; corrupt tiles?)"
                              : std::string();
  const std::string percent = number_text(std::round(c.nodata_fraction * 1000) / 10);
  if (c.nodata_fraction > options_.max_nodata_fraction)
    throw Error(path_ + ": the crop around the " + fix + " is " + percent + "% nodata (more than " +
                number_text(options_.max_nodata_fraction * 100) + "%)" + why);
  if (c.nodata_fraction > 0) c.warnings.push_back("map crop is " + percent + "% nodata" + why);
  return c;
}

}  // namespace ccvpe

// ccvpe::maps: rasters made here with GDAL's API from the golden aerial image
// in EPSG:32616, 3857, 28992, 4326 and with a rotated geotransform; positions
// checked against PROJ's C API directly (1 mm) and the RD New control point
// (to the transformation's 1 m), convergence against GeographicLib and
// proj_factors, seams of a 4-tile VRT bit for bit, and the errors.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <gdal.h>
#include <gdal_utils.h>
#include <ogr_srs_api.h>
#include <opencv2/imgcodecs.hpp>
#include <proj.h>

#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include "ccvpe/maps.hpp"
#include "ccvpe/image_io.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
const std::string kAerial = std::string(CCVPE_TEST_DATA) + "/golden/vigor-pano/aerial.png";

struct TempDir {
  fs::path path = fs::temp_directory_path() / ("ccvpe-maps-" + std::to_string(getpid()));
  TempDir() { fs::create_directories(path); }
  ~TempDir() { fs::remove_all(path); }
  std::string operator/(const std::string& name) const { return (path / name).string(); }
};

cv::Mat golden() {
  cv::Mat m = cv::imread(kAerial, cv::IMREAD_COLOR);
  REQUIRE(m.cols == 640);
  return m;
}

// A tiled RGB GeoTIFF of the BGR image with this CRS and geotransform.
void write_tiff(const std::string& path, const cv::Mat& bgr, const char* crs, const double gt[6],
                const char* nodata = nullptr) {
  GDALAllRegister();
  const char* opts[] = {"TILED=YES", "BLOCKXSIZE=128", "BLOCKYSIZE=128", nullptr};
  GDALDatasetH ds = GDALCreate(GDALGetDriverByName("GTiff"), path.c_str(), bgr.cols, bgr.rows, 3, GDT_Byte,
                               const_cast<char**>(opts));
  REQUIRE(ds);
  GDALSetGeoTransform(ds, const_cast<double*>(gt));
  OGRSpatialReferenceH srs = OSRNewSpatialReference(nullptr);
  REQUIRE(OSRSetFromUserInput(srs, crs) == OGRERR_NONE);
  GDALSetSpatialRef(ds, srs);
  OSRDestroySpatialReference(srs);
  int bands[3] = {3, 2, 1};
  REQUIRE(GDALDatasetRasterIO(ds, GF_Write, 0, 0, bgr.cols, bgr.rows, const_cast<uint8_t*>(bgr.data), bgr.cols,
                              bgr.rows, GDT_Byte, 3, bands, 3, static_cast<int>(bgr.step), 1) == CE_None);
  if (nodata)
    for (int b = 1; b <= 3; ++b) GDALSetRasterNoDataValue(GDALGetRasterBand(ds, b), std::atof(nodata));
  GDALClose(ds);
}

// PROJ directly: (x, y) of crs -> (lat, lon), and back.
struct Proj {
  PJ_CONTEXT* ctx = proj_context_create();
  PJ* pj = nullptr;
  explicit Proj(const char* crs) {
    PJ* p = proj_create_crs_to_crs(ctx, crs, "EPSG:4326", nullptr);
    REQUIRE(p);
    pj = proj_normalize_for_visualization(ctx, p);
    proj_destroy(p);
  }
  ~Proj() {
    proj_destroy(pj);
    proj_context_destroy(ctx);
  }
  std::pair<double, double> lat_lon(double x, double y) const {
    const PJ_COORD r = proj_trans(pj, PJ_FWD, proj_coord(x, y, 0, 0));
    return {r.xy.y, r.xy.x};
  }
  std::pair<double, double> xy(double lat, double lon) const {
    const PJ_COORD r = proj_trans(pj, PJ_INV, proj_coord(lon, lat, 0, 0));
    return {r.xy.x, r.xy.y};
  }
};

// proj_factors' meridian convergence of a projected CRS at (lat, lon), degrees.
double proj_convergence_deg(const char* crs, double lat, double lon) {
  PJ_CONTEXT* ctx = proj_context_create();
  PJ* p = proj_create(ctx, crs);
  const PJ_FACTORS f = proj_factors(p, proj_coord(lon * kPi / 180, lat * kPi / 180, 0, 0));
  proj_destroy(p);
  proj_context_destroy(ctx);
  return f.meridian_convergence * 180 / kPi;
}

double metres_between(double lat1, double lon1, double lat2, double lon2) {
  double s12;
  GeographicLib::Geodesic::WGS84().Inverse(lat1, lon1, lat2, lon2, s12);
  return s12;
}

int differing(const cv::Mat& a, const cv::Mat& b) {
  REQUIRE(a.size() == b.size());
  REQUIRE(a.type() == b.type());
  cv::Mat d;
  cv::absdiff(a, b, d);
  return cv::countNonZero(d.reshape(1));
}

}  // namespace

TEST_CASE("maps: a UTM GeoTIFF is read by window, its pixels the map's own, positions as PROJ's", "[maps]") {
  TempDir tmp;
  const cv::Mat img = golden();
  const double gt[6] = {300000, 0.1, 0, 4600000, 0, -0.1};  // 200 km west of zone 16's meridian
  write_tiff(tmp / "utm.tif", img, "EPSG:32616", gt);
  const GeoRaster map = GeoRaster::open(tmp / "utm.tif");
  CHECK(map.crs_name() == "EPSG:32616");
  const Proj proj("EPSG:32616");
  const auto [lat, lon] = proj.lat_lon(300000 + 32.0, 4600000 - 32.0);  // map pixel (320, 320)
  CHECK(map.conformal_at(lat, lon));
  const RasterCrop c = map.crop_around(lat, lon, 30.0);
  CHECK_FALSE(c.warped);
  CHECK(c.image.cols == 300);
  CHECK(c.roi == cv::Rect(170, 170, 300, 300));
  CHECK(differing(c.image, img(c.roi)) == 0);
  CHECK(c.nodata_fraction == 0);
  CHECK(c.warnings.empty());
  CHECK(std::fabs(c.fix_u - 150) < 1e-6);

  // A crop pixel: position vs PROJ (1 mm), convergence vs GeographicLib's UTM gamma.
  const double u = 37.25, v = 211.5;
  const MapPoint p = c.locate(u, v, 10.0);
  const auto [plat, plon] = proj.lat_lon(300000 + 0.1 * (u + 170), 4600000 - 0.1 * (v + 170));
  CHECK(metres_between(p.geo.lat, p.geo.lon, plat, plon) < 1e-3);
  CHECK(std::fabs(p.map_u - (u + 170)) < 1e-6);
  CHECK(std::fabs(p.map_x - (300000 + 0.1 * (u + 170))) < 1e-6);
  int zone;
  bool north;
  double x, y, gamma, k;
  GeographicLib::UTMUPS::Forward(plat, plon, zone, north, x, y, gamma, k, 16);
  CHECK(std::fabs(p.image_up_true_deg - (gamma + 360)) * kPi / 180 < 1e-6);  // gamma < 0 here: wrapped
  CHECK(gamma < -1.0);
  CHECK(std::fabs(p.geo.heading_true_deg - std::fmod(10.0 + gamma + 360, 360)) < 1e-4);
  CHECK(std::fabs(p.geo.metres_per_pixel - 0.1 / k) < 1e-7);
}

TEST_CASE("maps: RD New holds the Amersfoort control point and PROJ's convergence", "[maps]") {
  TempDir tmp;
  const cv::Mat img = golden();
  // Pixel (320, 320) = RD (155000, 463000), the origin; 0.1 m pixels.
  const double gt[6] = {155000 - 32, 0.1, 0, 463000 + 32, 0, -0.1};
  write_tiff(tmp / "rd.tif", img, "EPSG:28992", gt);
  const GeoRaster map = GeoRaster::open(tmp / "rd.tif");
  const MapPoint p = map.locate(320, 320, 0);
  // RDNAPTRANS: 52.15517440 N, 5.38720621 E; PROJ's default transformation
  // (Amersfoort to WGS 84 (4), EPSG accuracy 1 m) lands ~0.3 m from it.
  CHECK(metres_between(p.geo.lat, p.geo.lon, 52.15517440, 5.38720621) < 1.0);
  const Proj proj("EPSG:28992");
  const auto [plat, plon] = proj.lat_lon(155000, 463000);
  CHECK(metres_between(p.geo.lat, p.geo.lon, plat, plon) < 1e-3);
  const RasterCrop c = map.crop_around(plat, plon, 40);
  CHECK_FALSE(c.warped);
  CHECK(differing(c.image, img(c.roi)) == 0);

  // 100 km east of the origin grid north is > 1 deg off true north.
  const double gt_east[6] = {255000 - 32, 0.1, 0, 463000 + 32, 0, -0.1};
  write_tiff(tmp / "rd-east.tif", img, "EPSG:28992", gt_east);
  const MapPoint q = GeoRaster::open(tmp / "rd-east.tif").locate(100, 500, 0);
  // proj_factors takes the CRS's own (Amersfoort, Bessel) latitude / longitude.
  const Proj amersfoort("EPSG:4289");
  const auto [blon, blat] = amersfoort.xy(q.geo.lat, q.geo.lon);
  const double expected = proj_convergence_deg("EPSG:28992", blat, blon);
  CHECK(std::fabs(expected) > 1.0);
  CHECK(std::fabs(q.image_up_true_deg - expected) < 5e-5);
  CHECK(std::fabs(q.geo.heading_true_deg - q.image_up_true_deg) < 1e-9);
}

TEST_CASE("maps: Web Mercator is read directly", "[maps]") {
  TempDir tmp;
  const cv::Mat img = golden();
  const Proj proj("EPSG:3857");
  const auto [x0, y0] = proj.xy(40.75, -73.99);
  const double gt[6] = {x0, 0.15, 0, y0, 0, -0.15};
  write_tiff(tmp / "wm.tif", img, "EPSG:3857", gt);
  const GeoRaster map = GeoRaster::open(tmp / "wm.tif");
  const auto [lat, lon] = proj.lat_lon(x0 + 300 * 0.15, y0 - 310 * 0.15);
  const RasterCrop c = map.crop_around(lat, lon, 30);
  CHECK_FALSE(c.warped);
  CHECK(differing(c.image, img(c.roi)) == 0);
  const MapPoint p = c.locate(10, 20, 0);
  const auto [plat, plon] = proj.lat_lon(x0 + 0.15 * (c.roi.x + 10), y0 - 0.15 * (c.roi.y + 20));
  CHECK(metres_between(p.geo.lat, p.geo.lon, plat, plon) < 1e-3);
  CHECK(std::fabs(std::remainder(p.image_up_true_deg, 360.0)) < 1e-6);  // Mercator: north-up

  // The same map as MBTiles (GDAL resamples it to a zoom level's pixels): read directly too.
  GDALDatasetH src = GDALOpen((tmp / "wm.tif").c_str(), GA_ReadOnly);
  const char* argv[] = {"-of", "MBTILES", nullptr};
  GDALTranslateOptions* topt = GDALTranslateOptionsNew(const_cast<char**>(argv), nullptr);
  int err = 0;
  GDALClose(GDALTranslate((tmp / "wm.mbtiles").c_str(), src, topt, &err));
  GDALTranslateOptionsFree(topt);
  GDALClose(src);
  REQUIRE(err == 0);
  const GeoRaster mb = GeoRaster::open(tmp / "wm.mbtiles");
  CHECK(mb.crs_name() == "EPSG:3857");
  const RasterCrop m = mb.crop_around(lat, lon, 40);
  CHECK_FALSE(m.warped);
  const MapPoint f = m.locate(m.fix_u, m.fix_v, 0);
  CHECK(metres_between(f.geo.lat, f.geo.lon, lat, lon) < 1e-3);
}

namespace {
// A smooth BGR gradient: R = 0.25 u + 20, G = 0.25 v + 20 at pixel centre (u, v) (corner convention).
cv::Mat gradient(int side) {
  cv::Mat m(side, side, CV_8UC3);
  for (int r = 0; r < side; ++r)
    for (int c = 0; c < side; ++c) m.at<cv::Vec3b>(r, c) = cv::Vec3b(128, cv::saturate_cast<uint8_t>(r / 4.0 + 20),
                                                                       cv::saturate_cast<uint8_t>(c / 4.0 + 20));
  return m;
}
// Every 7th crop pixel's colour says which source pixel it shows: it must be
// the one locate() names (to a pixel and a half of the gradient's steps).
void check_warp_geometry(const RasterCrop& c) {
  int checked = 0;
  for (int r = 3; r < c.image.rows; r += 7)
    for (int col = 3; col < c.image.cols; col += 7) {
      const MapPoint p = c.locate(col + 0.5, r + 0.5, 0);
      const cv::Vec3b px = c.image.at<cv::Vec3b>(r, col);
      const double su = (px[2] - 20) * 4.0 + 0.5, sv = (px[1] - 20) * 4.0 + 0.5;
      INFO("crop pixel (" << col << ", " << r << ") shows source (" << su << ", " << sv << "), locate says ("
                          << p.map_u << ", " << p.map_v << ")");
      REQUIRE(std::fabs(su - p.map_u) <= 6.0);
      REQUIRE(std::fabs(sv - p.map_v) <= 6.0);
      ++checked;
    }
  CHECK(checked > 100);
}
}  // namespace

TEST_CASE("maps: a lat / lon grid (EPSG:4326) is warped to UTM, window only", "[maps]") {
  TempDir tmp;
  const cv::Mat img = gradient(800);
  const double gt[6] = {4.36, 1.2e-6, 0, 52.0, 0, -0.6e-6};  // ~0.082 x 0.067 m, not square on the ground
  write_tiff(tmp / "ll.tif", img, "EPSG:4326", gt);
  const GeoRaster map = GeoRaster::open(tmp / "ll.tif");
  const double lat = 52.0 - 0.6e-6 * 400, lon = 4.36 + 1.2e-6 * 400;
  CHECK_FALSE(map.conformal_at(lat, lon));
  const RasterCrop c = map.crop_around(lat, lon, 30);
  CHECK(c.warped);
  CHECK(c.describe.find("utm:31N") != std::string::npos);
  const MapPoint centre = c.locate(c.fix_u, c.fix_v, 0);
  CHECK(metres_between(centre.geo.lat, centre.geo.lon, lat, lon) < 1e-3);
  CHECK(c.nodata_fraction == 0);
  CHECK(c.roi.width < 400);  // only the source under the crop
  check_warp_geometry(c);
  // The crop is UTM: up is grid north, true heading = image heading + gamma.
  int zone;
  bool north;
  double x, y, gamma, k;
  GeographicLib::UTMUPS::Forward(lat, lon, zone, north, x, y, gamma, k);
  CHECK(std::fabs(std::remainder(centre.image_up_true_deg - gamma, 360.0)) < 1e-5);
}

TEST_CASE("maps: a rotated geotransform is warped", "[maps]") {
  TempDir tmp;
  const cv::Mat img = gradient(800);
  const double a = 30 * kPi / 180, s = 0.1;
  const double gt[6] = {400000, s * std::cos(a), s * std::sin(a), 4600000, s * std::sin(a), -s * std::cos(a)};
  write_tiff(tmp / "rot.tif", img, "EPSG:32616", gt);
  const GeoRaster map = GeoRaster::open(tmp / "rot.tif");
  const MapPoint mid = map.locate(400, 400, 0);
  // Image up is (-sin a, cos a) in map x / y: 30 deg west of grid north, grid north gamma east of true.
  int zone;
  bool north;
  double x, y, gamma, k;
  GeographicLib::UTMUPS::Forward(mid.geo.lat, mid.geo.lon, zone, north, x, y, gamma, k, 16);
  CHECK(std::fabs(std::remainder(mid.image_up_true_deg - (gamma - 30), 360.0)) < 1e-5);
  const RasterCrop c = map.crop_around(mid.geo.lat, mid.geo.lon, 30);
  CHECK(c.warped);
  check_warp_geometry(c);
}

TEST_CASE("maps: a crop across the seams of a 4-tile VRT is the untiled crop, network input bit for bit", "[maps]") {
  TempDir tmp;
  const cv::Mat img = golden();
  write_tiff(tmp / "whole.tif", img, "EPSG:32616", std::vector<double>{400000, 0.1, 0, 4600000, 0, -0.1}.data());
  std::vector<std::string> tiles;
  for (int ty = 0; ty < 2; ++ty)
    for (int tx = 0; tx < 2; ++tx) {
      const double gt[6] = {400000 + 32.0 * tx, 0.1, 0, 4600000 - 32.0 * ty, 0, -0.1};
      tiles.push_back(tmp / ("t" + std::to_string(tx) + std::to_string(ty) + ".tif"));
      write_tiff(tiles.back(), img(cv::Rect(320 * tx, 320 * ty, 320, 320)).clone(), "EPSG:32616", gt);
    }
  std::vector<const char*> names;
  for (const std::string& t : tiles) names.push_back(t.c_str());
  int err = 0;
  GDALDatasetH vrt = GDALBuildVRT((tmp / "mosaic.vrt").c_str(), static_cast<int>(names.size()), nullptr,
                                  names.data(), nullptr, &err);
  REQUIRE(vrt);
  GDALClose(vrt);
  const GeoRaster whole = GeoRaster::open(tmp / "whole.tif"), mosaic = GeoRaster::open(tmp / "mosaic.vrt");
  const MapPoint fix = whole.locate(318.3, 322.9, 0);
  const RasterCrop a = whole.crop_around(fix.geo.lat, fix.geo.lon, 40), b = mosaic.crop_around(fix.geo.lat, fix.geo.lon, 40);
  CHECK(a.roi == b.roi);
  CHECK(a.roi.contains(cv::Point(320, 320)));
  CHECK(differing(a.image, b.image) == 0);
  const Tensor ta = preprocess(view_of(a.image), 512, 512), tb = preprocess(view_of(b.image), 512, 512);
  REQUIRE(ta.size() == tb.size());
  for (int64_t i = 0; i < ta.size(); ++i) {
    INFO("network input element " << i);
    REQUIRE(std::memcmp(ta.data() + i, tb.data() + i, sizeof(float)) == 0);
  }
}

TEST_CASE("maps: PNG with a world file needs --map-crs", "[maps]") {
  TempDir tmp;
  fs::copy_file(kAerial, tmp / "map.png");
  std::ofstream(tmp / "map.pgw") << "0.1\n0\n0\n-0.1\n400000.05\n4599999.95\n";
  CHECK_THROWS_WITH(GeoRaster::open(tmp / "map.png"), Contains("map.png") && Contains("no CRS") &&
                                                          Contains("--map-crs"));
  MapOptions o;
  o.crs = "EPSG:32616";
  const GeoRaster map = GeoRaster::open(tmp / "map.png", o);
  const MapPoint p = map.locate(320, 320, 0);
  const RasterCrop c = map.crop_around(p.geo.lat, p.geo.lon, 30);
  CHECK(differing(c.image, golden()(c.roi)) == 0);
  o.crs = "EPSG:999999";
  CHECK_THROWS_WITH(GeoRaster::open(tmp / "map.png", o), Contains("--map-crs EPSG:999999") && Contains("unknown CRS"));
}

TEST_CASE("maps: bad rasters and fixes are one-line errors", "[maps]") {
  TempDir tmp;
  const cv::Mat img = golden();
  const double gt[6] = {400000, 0.1, 0, 4600000, 0, -0.1};
  write_tiff(tmp / "utm.tif", img, "EPSG:32616", gt);
  const GeoRaster map = GeoRaster::open(tmp / "utm.tif");
  const MapPoint p = map.locate(320, 320, 0);

  SECTION("a fix off the map") {
    CHECK_THROWS_WITH(map.crop_around(p.geo.lat + 0.01, p.geo.lon, 30), Contains("off the map") &&
                                                                           Contains("utm.tif"));
  }
  SECTION("not a raster") {
    std::ofstream(tmp / "junk.tif") << "not a tiff";
    CHECK_THROWS_WITH(GeoRaster::open(tmp / "junk.tif"), Contains("junk.tif") && Contains("cannot open"));
  }
  SECTION("a truncated GeoTIFF") {
    fs::copy_file(tmp / "utm.tif", tmp / "cut.tif");
    fs::resize_file(tmp / "cut.tif", fs::file_size(tmp / "cut.tif") / 2);
    // The header (at the end for GDAL's tiled writer) or the tiles are gone: open or read fails.
    CHECK_THROWS_WITH(GeoRaster::open(tmp / "cut.tif").crop_around(p.geo.lat, p.geo.lon, 60), Contains("cut.tif"));
  }
  SECTION("a VRT whose tile is missing") {
    const char* names[] = {(tmp / "utm.tif").c_str()};
    const std::string copy = tmp / "gone.tif";
    fs::copy_file(tmp / "utm.tif", copy);
    names[0] = copy.c_str();
    int err = 0;
    GDALClose(GDALBuildVRT((tmp / "m.vrt").c_str(), 1, nullptr, names, nullptr, &err));
    fs::remove(copy);
    CHECK_THROWS_WITH(GeoRaster::open(tmp / "m.vrt").crop_around(p.geo.lat, p.geo.lon, 30),
                      Contains("m.vrt") && Contains("gone.tif"));
  }
  SECTION("a map far coarser than the model's ground sampling") {
    const double coarse[6] = {400000, 1.0, 0, 4600000, 0, -1.0};
    write_tiff(tmp / "coarse.tif", img, "EPSG:32616", coarse);
    const GeoRaster m = GeoRaster::open(tmp / "coarse.tif");
    const MapPoint q = m.locate(320, 320, 0);
    CHECK_THROWS_WITH(m.crop_around(q.geo.lat, q.geo.lon, 72.479), Contains("too coarse") && Contains("upsampled"));
  }
  SECTION("a map so fine that the crop would be huge, refused before allocating") {
    const double fine[6] = {400000, 0.005, 0, 4600000, 0, -0.005};
    write_tiff(tmp / "fine.tif", img, "EPSG:32616", fine);
    const GeoRaster m = GeoRaster::open(tmp / "fine.tif");
    const MapPoint q = m.locate(320, 320, 0);
    CHECK_THROWS_WITH(m.crop_around(q.geo.lat, q.geo.lon, 72.479), Contains("too fine") && Contains("8192"));
  }
  SECTION("nodata: an error above the fraction, a warning below") {
    cv::Mat holes = img.clone();
    holes(cv::Rect(0, 0, 400, 640)).setTo(cv::Scalar(0, 0, 0));
    write_tiff(tmp / "holes.tif", holes, "EPSG:32616", gt, "0");
    const GeoRaster m = GeoRaster::open(tmp / "holes.tif");
    const MapPoint left = m.locate(300, 320, 0), right = m.locate(460, 320, 0);
    CHECK_THROWS_WITH(m.crop_around(left.geo.lat, left.geo.lon, 30), Contains("nodata") && Contains("50%"));
    const RasterCrop c = m.crop_around(right.geo.lat, right.geo.lon, 30);  // columns 310..609: 90 of 300 nodata
    CHECK(std::fabs(c.nodata_fraction - 0.3) < 1e-9);
    REQUIRE(c.warnings.size() == 1);
    CHECK_THAT(c.warnings[0], Contains("30% nodata"));
  }
  SECTION("16-bit bands") {
    GDALAllRegister();
    GDALDatasetH ds = GDALCreate(GDALGetDriverByName("GTiff"), (tmp / "u16.tif").c_str(), 64, 64, 1, GDT_UInt16,
                                 nullptr);
    GDALSetGeoTransform(ds, const_cast<double*>(gt));
    GDALClose(ds);
    CHECK_THROWS_WITH(GeoRaster::open(tmp / "u16.tif"), Contains("UInt16") && Contains("8-bit"));
  }
}

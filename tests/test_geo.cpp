// Geo-referencing: Web-Mercator tiles and UTM world files against numbers
// computed here independently (closed-form Mercator, the Krueger series for
// UTM as written out in Karney 2011 / the Wikipedia UTM article, GeographicLib's
// published GeoConvert example, textbook convergence and scale
// approximations), round trips, strict parsing, and map crops at the borders.
//
// Tolerances are chosen so that a half-pixel slip (the corner vs centre
// convention) fails every position test by orders of magnitude.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

#include "ccvpe/family.hpp"
#include "ccvpe/geo.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// ---- WGS 84 and the Krueger series (to n^3), forward only, written from
// Karney (2011) "Transverse Mercator with an accuracy of a few nanometers",
// eqs. as summarised in the Wikipedia article "Universal Transverse Mercator
// coordinate system" (section "From latitude, longitude to UTM"):
//   n = f / (2 - f),  A = a / (1 + n) (1 + n^2/4 + n^4/64)
//   alpha1 = n/2 - 2n^2/3 + 5n^3/16, alpha2 = 13n^2/48 - 3n^3/5, alpha3 = 61n^3/240
//   t = sinh(atanh(sin phi) - 2 sqrt(n)/(1+n) atanh(2 sqrt(n)/(1+n) sin phi))
//   xi' = atan(t / cos dl), eta' = atanh(sin dl / sqrt(1 + t^2))
//   E = E0 + k0 A (eta' + sum alpha_j cos(2j xi') sinh(2j eta'))
//   N = N0 + k0 A (xi' + sum alpha_j sin(2j xi') cosh(2j eta'))
//   sigma = 1 + sum 2j alpha_j cos(2j xi') cosh(2j eta')
//   tau = sum 2j alpha_j sin(2j xi') sinh(2j eta')
//   k = k0 A / a sqrt((1 + ((1-n)/(1+n) tan phi)^2) (sigma^2 + tau^2) / (t^2 + cos^2 dl))
//   gamma = atan((tau sqrt(1+t^2) + sigma t tan dl) / (sigma sqrt(1+t^2) - tau t tan dl))
// Truncation error O(n^4) ~ 1e-13 relative: far under a millimetre.
constexpr double kA = 6378137.0;
constexpr double kF = 1 / 298.257223563;
constexpr double kK0 = 0.9996;

struct Utm {
  double easting, northing, gamma_deg, k;
};

Utm kruger_utm(double lat_deg, double lon_deg, int zone, bool northern) {
  const double n = kF / (2 - kF);
  const double A = kA / (1 + n) * (1 + n * n / 4 + n * n * n * n / 64);
  const double alpha[4] = {0, n / 2 - 2 * n * n / 3 + 5 * n * n * n / 16, 13 * n * n / 48 - 3 * n * n * n / 5,
                           61 * n * n * n / 240};
  const double phi = lat_deg * kDeg;
  const double dl = (lon_deg - (6.0 * zone - 183.0)) * kDeg;
  const double c = 2 * std::sqrt(n) / (1 + n);
  const double t = std::sinh(std::atanh(std::sin(phi)) - c * std::atanh(c * std::sin(phi)));
  const double xi = std::atan(t / std::cos(dl));
  const double eta = std::atanh(std::sin(dl) / std::sqrt(1 + t * t));
  double e = eta, nn = xi, sigma = 1, tau = 0;
  for (int j = 1; j <= 3; ++j) {
    e += alpha[j] * std::cos(2 * j * xi) * std::sinh(2 * j * eta);
    nn += alpha[j] * std::sin(2 * j * xi) * std::cosh(2 * j * eta);
    sigma += 2 * j * alpha[j] * std::cos(2 * j * xi) * std::cosh(2 * j * eta);
    tau += 2 * j * alpha[j] * std::sin(2 * j * xi) * std::sinh(2 * j * eta);
  }
  Utm u;
  u.easting = 500000 + kK0 * A * e;
  u.northing = (northern ? 0 : 10000000) + kK0 * A * nn;
  const double q = (1 - n) / (1 + n) * std::tan(phi);
  u.k = kK0 * A / kA * std::sqrt((1 + q * q) * (sigma * sigma + tau * tau) / (t * t + std::cos(dl) * std::cos(dl)));
  const double s = std::sqrt(1 + t * t);
  u.gamma_deg = std::atan((tau * s + sigma * t * std::tan(dl)) / (sigma * s - tau * t * std::tan(dl))) / kDeg;
  return u;
}

// World-file numbers of an image whose top-left CORNER is at map (x0, y0),
// pixels of `size` metres: C, F are the centre of the top-left pixel.
WorldFile world(double x0, double y0, double size) {
  return WorldFile{size, 0, 0, -size, x0 + size / 2, y0 - size / 2};
}

// Closed-form spherical Mercator, written independently of src/geo/geo.cpp:
//   world pixel x = (lon + 180) / 360 * S
//   world pixel y = (1 - ln(tan(pi/4 + lat/2)) / pi) / 2 * S
//   lat = 2 atan(exp(pi (1 - 2 y / S))) - pi/2   (the inverse Gudermannian form)
double merc_x(double lon, double S) { return (lon + 180.0) / 360.0 * S; }
double merc_y(double lat, double S) { return (1 - std::log(std::tan(kPi / 4 + lat * kDeg / 2)) / kPi) / 2 * S; }
double merc_lon(double x, double S) { return x / S * 360.0 - 180.0; }
double merc_lat(double y, double S) { return (2 * std::atan(std::exp(kPi * (1 - 2 * y / S))) - kPi / 2) / kDeg; }

std::filesystem::path temp_dir() {
  const auto dir = std::filesystem::temp_directory_path() / ("ccvpe_geo_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = (temp_dir() / name).string();
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

}  // namespace

// ------------------------------------------------------------------ Web Mercator

TEST_CASE("geo: web mercator zoom 0 tile has the published Mercator limits", "[geo]") {
  // The whole world, 256 x 256, centred on (0, 0): the corners are at
  // +-85.0511287798 deg (atan(sinh(pi)), the EPSG:3857 latitude limit) and the
  // quarter points at atan(sinh(pi/2)) = 66.5132604431 deg.
  const GeoReference r = GeoReference::web_mercator_tile(0, 0, 0, 1, 256, 256);
  const GeoPose tl = r.pose_at(0, 0, 0);
  CHECK(tl.lat == Approx(85.0511287798).epsilon(0).margin(1e-9));
  CHECK(tl.lon == Approx(-180).epsilon(0).margin(1e-12));
  const GeoPose q = r.pose_at(64, 64, 0);
  CHECK(q.lat == Approx(66.5132604431).epsilon(0).margin(1e-9));
  CHECK(q.lon == Approx(-90).epsilon(0).margin(1e-12));
  const GeoPose c = r.pose_at(128, 128, 0);
  CHECK(c.lat == Approx(0).epsilon(0).margin(1e-12));
  CHECK(c.lon == Approx(0).epsilon(0).margin(1e-12));
  // the centre of the top-left pixel is half a pixel in: lon -180 + 0.5 * 360 / 256
  CHECK(r.pose_at(0.5, 0.5, 0).lon == Approx(-180 + 0.703125).epsilon(0).margin(1e-12));
  // longitudes come back in [-180, 180): the right edge is -180 again
  CHECK(r.pose_at(256, 128, 0).lon == Approx(-180).epsilon(0).margin(1e-12));
}

TEST_CASE("geo: web mercator tile corners match the closed-form Mercator formulas", "[geo]") {
  struct Case {
    double lat, lon;
    int zoom;
    double scale;
    int w, h;
  };
  // KITTI (Karlsruhe, zoom 18, scale 2, 512 px), VIGOR-like New York (zoom 20, 640 px),
  // an odd-sized southern tile, a low zoom.
  const Case cases[] = {{49.015, 8.43, 18, 2, 512, 512},
                        {40.758, -73.9855, 20, 1, 640, 640},
                        {-33.8568, 151.2153, 17, 2, 333, 201},
                        {60.0, 25.0, 8, 1, 1024, 768}};
  for (const Case& k : cases) {
    const double S = 256.0 * std::pow(2.0, k.zoom) * k.scale;
    const GeoReference r = GeoReference::web_mercator_tile(k.lat, k.lon, k.zoom, k.scale, k.w, k.h);
    // The image centre (w/2, h/2) is the world pixel of (lat, lon); (0, 0) is w/2, h/2 left / up of it.
    const double cx = merc_x(k.lon, S), cy = merc_y(k.lat, S);
    const double us[] = {0, 0.5, double(k.w), k.w / 2.0, 17.25};
    const double vs[] = {0, 0.5, double(k.h), k.h / 2.0, 101.75};
    for (double u : us)
      for (double v : vs) {
        const GeoPose p = r.pose_at(u, v, 0);
        // 1e-10 deg ~ 1e-5 m, a half pixel is >= 0.06 m here at these zooms but at zoom 8 (300 m)
        CHECK(p.lat == Approx(merc_lat(cy - k.h / 2.0 + v, S)).epsilon(0).margin(1e-10));
        CHECK(p.lon == Approx(merc_lon(cx - k.w / 2.0 + u, S)).epsilon(0).margin(1e-10));
      }
    const GeoPose centre = r.pose_at(k.w / 2.0, k.h / 2.0, 0);
    CHECK(centre.lat == Approx(k.lat).epsilon(0).margin(1e-11));
    CHECK(centre.lon == Approx(k.lon).epsilon(0).margin(1e-11));
  }
  // One corner as a literal, worked out by hand for the KITTI case:
  // S = 2^27 = 134217728; cx = 188.43/360 S = 70252340.34; the corner is 256 px
  // left: lon = (70252340.3431 - 256)/S*360 - 180 = 8.4293133544 deg.
  const GeoReference kitti = GeoReference::web_mercator_tile(49.015, 8.43, 18, 2, 512, 512);
  CHECK(kitti.pose_at(0, 0, 0).lon == Approx(8.43 - 256 * 360.0 / 134217728.0).epsilon(0).margin(1e-12));
}

TEST_CASE("geo: web mercator metres per pixel is 156543.03392 cos(lat) over 2^zoom over scale", "[geo]") {
  const GeoReference kitti = GeoReference::web_mercator_tile(49.015, 8.43, 18, 2, 512, 512);
  const double expected = 156543.03392 * std::cos(49.015 * kDeg) / std::pow(2.0, 18) / 2;  // 0.195828...
  CHECK(kitti.metres_per_pixel_at(256, 256) == Approx(expected).epsilon(1e-9));
  CHECK(kitti.metres_per_pixel_at(256, 256) == Approx(0.19583).epsilon(0).margin(1e-5));
  CHECK(kitti.pose_at(256, 256, 0).metres_per_pixel == Approx(expected).epsilon(1e-9));
  // at the top row the latitude of that row counts (exact, not the centre's)
  const double lat_top = kitti.pose_at(0, 0, 0).lat;
  CHECK(kitti.metres_per_pixel_at(3, 0) == Approx(156543.03392 * std::cos(lat_top * kDeg) / std::pow(2.0, 19)).epsilon(1e-9));
  CHECK(kitti.metres_per_pixel_at(3, 0) < expected);  // further north
  // scale 2 halves the pixel; zoom + 1 halves it too
  const GeoReference s1 = GeoReference::web_mercator_tile(49.015, 8.43, 18, 1, 256, 256);
  CHECK(s1.metres_per_pixel_at(128, 128) == Approx(2 * expected).epsilon(1e-9));
}

TEST_CASE("geo: web mercator headings are from true north", "[geo]") {
  const GeoReference r = GeoReference::web_mercator_tile(40.758, -73.9855, 20, 1, 640, 640);
  CHECK(r.pose_at(10, 600, 0).heading_true_deg == Approx(0).epsilon(0).margin(1e-12));
  CHECK(r.pose_at(10, 600, 123.5).heading_true_deg == Approx(123.5).epsilon(1e-12));
  CHECK(r.pose_at(10, 600, 370).heading_true_deg == Approx(10).epsilon(1e-12));
  CHECK(r.pose_at(10, 600, -10).heading_true_deg == Approx(350).epsilon(1e-12));
  CHECK(r.pose_at(10, 600, 360).heading_true_deg == Approx(0).epsilon(0).margin(1e-12));
  CHECK(r.convergence_deg_at(10, 600) == 0);
  CHECK(r.image_heading_of(10, 600, 45) == Approx(45).epsilon(1e-12));
  // UTM of the point: New York is zone 18 north
  const GeoPose p = r.pose_at(320, 320, 0);
  CHECK(p.utm_zone == 18);
  CHECK(p.northern);
  const Utm expected = kruger_utm(p.lat, p.lon, 18, true);
  CHECK(p.easting == Approx(expected.easting).epsilon(0).margin(1e-3));
  CHECK(p.northing == Approx(expected.northing).epsilon(0).margin(1e-3));
}

TEST_CASE("geo: web mercator pixel to lat lon to pixel round trips within 1e-6 px", "[geo]") {
  struct Case {
    double lat, lon;
    int zoom;
    double scale;
    int w, h;
  };
  const Case cases[] = {{49.015, 8.43, 18, 2, 512, 512},     {40.758, -73.9855, 20, 2, 640, 640},
                        {-33.8568, 151.2153, 12, 1, 333, 201}, {10.0, 20.0, 3, 1, 256, 256},
                        {70.0, 179.9999, 19, 2, 640, 640},      {-45.0, -179.9999, 16, 1, 800, 600}};
  for (const Case& k : cases) {
    const GeoReference r = GeoReference::web_mercator_tile(k.lat, k.lon, k.zoom, k.scale, k.w, k.h);
    for (double u : {0.0, 0.5, 1.25, k.w / 2.0, k.w - 0.5, double(k.w), -40.0, k.w + 40.0})
      for (double v : {0.0, 0.5, 7.75, k.h / 2.0, double(k.h), -3.0, k.h + 3.0}) {
        const GeoPose p = r.pose_at(u, v, 0);
        CHECK(p.lon >= -180);
        CHECK(p.lon < 180);
        const auto back = r.pixel_of(p.lat, p.lon);
        CHECK(back.first == Approx(u).epsilon(0).margin(1e-6));
        CHECK(back.second == Approx(v).epsilon(0).margin(1e-6));
      }
  }
  // across the antimeridian: a tile centred at lon 179.9999 holds lon -179.9999
  const GeoReference r = GeoReference::web_mercator_tile(70.0, 179.9999, 19, 2, 640, 640);
  const auto east = r.pixel_of(70.0, -179.9999);
  CHECK(east.first > 320);
  CHECK(east.first < 640);
}

// ------------------------------------------------------------------ UTM world files

TEST_CASE("geo: UTM world file matches the published GeoConvert example", "[geo]") {
  // GeoConvert's documentation: 33.3 N 44.4 E is "38N 444140.54 3684706.36"
  // (printed to the centimetre). Image corner at (444000, 3684900), 0.25 m
  // pixels: the point is at u = 140.54 / 0.25 = 562.16, v = 193.64 / 0.25 = 774.56.
  const GeoReference r = GeoReference::world_file(world(444000, 3684900, 0.25), 38, true, 1000, 1000);
  const auto px = r.pixel_of(33.3, 44.4);
  CHECK(px.first == Approx(562.16).epsilon(0).margin(0.03));  // 0.005 m printing / 0.25 m + slack
  CHECK(px.second == Approx(774.56).epsilon(0).margin(0.03));
  const GeoPose p = r.pose_at(562.16, 774.56, 0);
  CHECK(p.easting == Approx(444140.54).epsilon(0).margin(1e-6));
  CHECK(p.northing == Approx(3684706.36).epsilon(0).margin(1e-6));
  CHECK(p.lat == Approx(33.3).epsilon(0).margin(1e-7));  // 1 cm ~ 1e-7 deg
  CHECK(p.lon == Approx(44.4).epsilon(0).margin(1e-7));
  CHECK(p.utm_zone == 38);
  CHECK(p.northern);
}

TEST_CASE("geo: UTM world file matches the Krueger series at landmarks", "[geo]") {
  struct Case {
    const char* name;
    double lat, lon;
    int zone;
    bool northern;
  };
  const Case cases[] = {{"Eiffel Tower", 48.8583701, 2.2944813, 31, true},
                        {"Sydney Opera House", -33.8567844, 151.2152967, 56, false},
                        {"Karlsruhe palace", 49.0134, 8.4044, 32, true},
                        {"beyond the zone edge, far north", 64.5, 27.0 + 3.7, 35, true},
                        {"south, west of the meridian", -52.1, -71.9, 19, false}};
  for (const Case& k : cases) {
    INFO(k.name);
    const Utm ref = kruger_utm(k.lat, k.lon, k.zone, k.northern);
    // an image whose corner is a round number a little up-left of the point
    const double size = 0.2;
    const double x0 = std::floor(ref.easting / 100) * 100 - 37, y0 = std::floor(ref.northing / 100) * 100 + 163;
    const GeoReference r = GeoReference::world_file(world(x0, y0, size), k.zone, k.northern, 2000, 2000);
    const double u = (ref.easting - x0) / size, v = (y0 - ref.northing) / size;
    const auto px = r.pixel_of(k.lat, k.lon);
    CHECK(px.first == Approx(u).epsilon(0).margin(0.005));  // 1 mm
    CHECK(px.second == Approx(v).epsilon(0).margin(0.005));
    const GeoPose p = r.pose_at(u, v, 0);
    CHECK(p.lat == Approx(k.lat).epsilon(0).margin(1e-8));  // ~1 mm
    CHECK(p.lon == Approx(k.lon).epsilon(0).margin(1e-8));
    CHECK(p.easting == Approx(ref.easting).epsilon(0).margin(1e-6));
    CHECK(p.northing == Approx(ref.northing).epsilon(0).margin(1e-6));
    CHECK(p.utm_zone == k.zone);
    CHECK(p.northern == k.northern);
    // convergence and scale from the same series
    CHECK(r.convergence_deg_at(u, v) == Approx(ref.gamma_deg).epsilon(0).margin(1e-8));
    CHECK(p.heading_true_deg == Approx(std::fmod(ref.gamma_deg + 360, 360)).epsilon(0).margin(1e-8));
    CHECK(p.metres_per_pixel == Approx(size / ref.k).epsilon(1e-9));
  }
}

TEST_CASE("geo: world file C F are the centre of the top-left pixel", "[geo]") {
  // A = 0.5 m: C, F = 400000.25, 5430000 - 0.25 put the top-left CORNER at (400000, 5430000).
  const WorldFile w{0.5, 0, 0, -0.5, 400000.25, 5429999.75};
  const GeoReference r = GeoReference::world_file(w, 32, true, 100, 80);
  CHECK(r.pose_at(0.5, 0.5, 0).easting == Approx(400000.25).epsilon(0).margin(1e-9));
  CHECK(r.pose_at(0.5, 0.5, 0).northing == Approx(5429999.75).epsilon(0).margin(1e-9));
  CHECK(r.pose_at(0, 0, 0).easting == Approx(400000).epsilon(0).margin(1e-9));
  CHECK(r.pose_at(0, 0, 0).northing == Approx(5430000).epsilon(0).margin(1e-9));
  CHECK(r.pose_at(100, 80, 0).easting == Approx(400050).epsilon(0).margin(1e-9));
  CHECK(r.pose_at(100, 80, 0).northing == Approx(5429960).epsilon(0).margin(1e-9));
  // and back: the lat / lon of the top-left pixel's centre is pixel (0.5, 0.5)
  const GeoPose centre = r.pose_at(0.5, 0.5, 0);
  const auto px = r.pixel_of(centre.lat, centre.lon);
  CHECK(px.first == Approx(0.5).epsilon(0).margin(1e-6));
  CHECK(px.second == Approx(0.5).epsilon(0).margin(1e-6));
  // the lat / lon there is the Krueger value of (400000.25, 5429999.75): forward it and compare
  const Utm ref = kruger_utm(centre.lat, centre.lon, 32, true);
  CHECK(ref.easting == Approx(400000.25).epsilon(0).margin(1e-3));
  CHECK(ref.northing == Approx(5429999.75).epsilon(0).margin(1e-3));
}

TEST_CASE("geo: UTM convergence sign and size against the textbook approximation", "[geo]") {
  // gamma = dl sin(phi) + dl^3/3 sin(phi) cos^2(phi) (1 + 3 eta^2 + 2 eta^4) + O(dl^5)
  // (dl = lon - lon0 in radians, eta^2 = e'^2 cos^2 phi; e.g. Snyder 1987 eq. 8-?
  // series / Redfearn). At dl = 1.5 deg the dl^5 term is < 1e-8 rad.
  const double ep2 = kF * (2 - kF) / ((1 - kF) * (1 - kF));
  struct Case {
    double lat, dlon;
    int zone;
    bool northern;
  };
  const Case cases[] = {{48.0, 1.5, 32, true}, {48.0, -1.5, 32, true}, {-33.0, 1.2, 56, false},
                        {-33.0, -1.2, 56, false}, {5.0, 0.9, 31, true}};
  for (const Case& k : cases) {
    const double lon0 = 6.0 * k.zone - 183.0;
    const double lat = k.lat, lon = lon0 + k.dlon;
    const Utm ref = kruger_utm(lat, lon, k.zone, k.northern);
    const GeoReference r =
        GeoReference::world_file(world(std::floor(ref.easting) - 50, std::floor(ref.northing) + 50, 0.1), k.zone,
                                 k.northern, 1000, 1000);
    const auto px = r.pixel_of(lat, lon);
    const double gamma = r.convergence_deg_at(px.first, px.second);
    const double phi = lat * kDeg, dl = k.dlon * kDeg;
    const double eta2 = ep2 * std::cos(phi) * std::cos(phi);
    const double approx =
        (dl * std::sin(phi) +
         dl * dl * dl / 3 * std::sin(phi) * std::cos(phi) * std::cos(phi) * (1 + 3 * eta2 + 2 * eta2 * eta2)) /
        kDeg;
    CHECK(gamma == Approx(approx).epsilon(0).margin(2e-6));
    // first order only: error about dl^3/3 sin cos^2 < 1.2e-4 deg here
    CHECK(gamma == Approx(k.dlon * std::sin(phi)).epsilon(0).margin(2e-4));
    // sign: positive east of the central meridian in the north, negative west; reversed in the south
    CHECK((gamma > 0) == ((k.dlon > 0) == (lat > 0)));
    // heading_true = heading_image + gamma
    CHECK(r.pose_at(px.first, px.second, 90).heading_true_deg == Approx(std::fmod(90 + gamma + 360, 360)).epsilon(1e-12));
    CHECK(r.image_heading_of(px.first, px.second, std::fmod(90 + gamma + 360, 360)) == Approx(90).epsilon(1e-12));
  }
}

TEST_CASE("geo: UTM image up points along the geodesic azimuth gamma", "[geo]") {
  // Independent of the convergence formula: step 50 px (5 m) straight up in the
  // image, take both lat / lon, and compute the azimuth of the short step with
  // the local radii M = a(1-e^2)/W^3, N = a/W (W = sqrt(1 - e^2 sin^2 phi)):
  // az = atan2(N cos(phi) dlon, M dphi). That is true heading of image up.
  const double e2 = kF * (2 - kF);
  const int zones[] = {32, 32, 56};
  const bool north[] = {true, true, false};
  const double lats[] = {52.0, 52.0, -40.0}, dlons[] = {2.5, -2.0, 2.2};
  for (int i = 0; i < 3; ++i) {
    const double lon0 = 6.0 * zones[i] - 183.0;
    const Utm ref = kruger_utm(lats[i], lon0 + dlons[i], zones[i], north[i]);
    const GeoReference r = GeoReference::world_file(world(std::floor(ref.easting) - 50, std::floor(ref.northing) + 50, 0.1),
                                                    zones[i], north[i], 1000, 1000);
    const double u = 500, v = 500;
    const GeoPose a = r.pose_at(u, v + 25, 0), b = r.pose_at(u, v - 25, 0);
    const double phi = (a.lat + b.lat) / 2 * kDeg;
    const double W = std::sqrt(1 - e2 * std::sin(phi) * std::sin(phi));
    const double M = kA * (1 - e2) / (W * W * W), N = kA / W;
    const double az = std::atan2(N * std::cos(phi) * (b.lon - a.lon) * kDeg, M * (b.lat - a.lat) * kDeg) / kDeg;
    const GeoPose mid = r.pose_at(u, v, 0);
    CHECK(mid.heading_true_deg == Approx(std::fmod(az + 360, 360)).epsilon(0).margin(1e-5));
    CHECK(std::fabs(az) > 1.0);  // a real convergence, not 0
    // and the step's length is 50 px of mid.metres_per_pixel
    const double len = std::hypot(N * std::cos(phi) * (b.lon - a.lon) * kDeg, M * (b.lat - a.lat) * kDeg);
    CHECK(len == Approx(50 * mid.metres_per_pixel).epsilon(1e-6));
  }
}

TEST_CASE("geo: UTM metres per pixel is the pixel size over the point scale", "[geo]") {
  // k = k0 (1 + x^2 / (2 k0^2 R^2)) + O(x^4), R^2 = M N (the Gaussian radius):
  // at x = 200 km the next term is ~ (x/R)^4 / 24 ~ 4e-8 relative.
  const double e2 = kF * (2 - kF);
  const GeoReference r = GeoReference::world_file(world(299000, 5400000, 0.5), 32, true, 4000, 4000);
  for (double u : {2000.0, 2050.0}) {
    const GeoPose p = r.pose_at(u, 1000, 0);
    const double x = p.easting - 500000;
    const double phi = p.lat * kDeg;
    const double W = std::sqrt(1 - e2 * std::sin(phi) * std::sin(phi));
    const double R2 = kA * (1 - e2) / (W * W * W) * kA / W;
    const double k = kK0 * (1 + x * x / (2 * kK0 * kK0 * R2));
    CHECK(r.metres_per_pixel_at(u, 1000) == Approx(0.5 / k).epsilon(2e-7));
  }
  // on the central meridian k = k0 exactly
  const GeoReference cm = GeoReference::world_file(world(499900, 5400000, 0.5), 32, true, 400, 400);
  CHECK(cm.metres_per_pixel_at(200, 200) == Approx(0.5 / 0.9996).epsilon(1e-12));
}

TEST_CASE("geo: UTM pixel to lat lon to pixel round trips within 1e-6 px", "[geo]") {
  struct Case {
    int zone;
    bool northern;
    double x0, y0, size;
  };
  const Case cases[] = {{32, true, 455000, 5433000, 0.1},  {56, false, 334000, 6252000, 0.25},
                        {31, true, 448000, 5411000, 0.05}, {19, false, 710000, 4226000, 1.0},
                        {35, true, 760000, 7160000, 0.3}};
  for (const Case& k : cases) {
    const GeoReference r = GeoReference::world_file(world(k.x0, k.y0, k.size), k.zone, k.northern, 3000, 2000);
    for (double u : {0.0, 0.5, 1.25, 1500.0, 2999.5, 3000.0, -100.0})
      for (double v : {0.0, 0.5, 999.75, 2000.0, 2100.0}) {
        const GeoPose p = r.pose_at(u, v, 33);
        const auto back = r.pixel_of(p.lat, p.lon);
        CHECK(back.first == Approx(u).epsilon(0).margin(1e-6));
        CHECK(back.second == Approx(v).epsilon(0).margin(1e-6));
        CHECK(r.image_heading_of(u, v, p.heading_true_deg) == Approx(33).epsilon(0).margin(1e-9));
      }
  }
}

// ------------------------------------------------------------------ parsing

TEST_CASE("geo: world files are parsed strictly", "[geo]") {
  const std::string good = write_file("good.pgw", "0.2\n0\n-0.0\n-0.2\n455000.1\n5432999.9\n");
  const WorldFile w = read_world_file(good);
  CHECK(w.a == 0.2);
  CHECK(w.d == 0);
  CHECK(w.b == 0);
  CHECK(w.e == -0.2);
  CHECK(w.c == 455000.1);
  CHECK(w.f == 5432999.9);
  // CRLF, surrounding blanks, blank lines, '+' and exponents are fine
  const WorldFile crlf =
      read_world_file(write_file("crlf.jgw", "  2.0E-1 \r\n\r\n0\r\n+0\r\n-2e-1\r\n455000.1\r\n5432999.9\r\n\r\n"));
  CHECK(crlf.a == 0.2);
  CHECK(crlf.f == 5432999.9);
  const GeoReference r = GeoReference::world_file(good, 32, true, 100, 100);
  CHECK(r.pose_at(0.5, 0.5, 0).easting == Approx(455000.1).epsilon(0).margin(1e-9));

  const std::string five = write_file("five.tfw", "0.2\n0\n0\n-0.2\n455000.1\n");
  CHECK_THROWS_WITH(read_world_file(five), Contains(five) && Contains("has 5 numbers") && Contains("F ("));
  const std::string seven = write_file("seven.tfw", "0.2\n0\n0\n-0.2\n455000.1\n5432999.9\n7\n");
  CHECK_THROWS_WITH(read_world_file(seven), Contains(seven + ":7:") && Contains("more than six"));
  const std::string two = write_file("two.tfw", "0.2 0\n0\n-0.2\n455000.1\n5432999.9\n1\n");
  CHECK_THROWS_WITH(read_world_file(two), Contains(two + ":1:") && Contains("one number per line"));
  const std::string word = write_file("word.tfw", "0.2\n0\n0\n-0.2x\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(read_world_file(word), Contains(word + ":4:") && Contains("not a number") && Contains("E ("));
  const std::string comma = write_file("comma.tfw", "0,2\n0\n0\n-0.2\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(read_world_file(comma), Contains(comma + ":1:") && Contains("not a number"));
  const std::string nan = write_file("nan.tfw", "0.2\n0\n0\n-0.2\nnan\n5432999.9\n");
  CHECK_THROWS_WITH(read_world_file(nan), Contains(nan + ":5:") && Contains("not a finite number"));
  const std::string inf = write_file("inf.tfw", "0.2\n0\n0\n-0.2\n455000.1\n-inf\n");
  CHECK_THROWS_WITH(read_world_file(inf), Contains(inf + ":6:") && Contains("not a finite number"));
  const std::string missing = (temp_dir() / "no_such.pgw").string();
  CHECK_THROWS_WITH(read_world_file(missing), Contains(missing) && Contains("cannot open"));

  // refused numbers, the error names the file
  const std::string rotated = write_file("rotated.pgw", "0.2\n0.01\n0\n-0.2\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(rotated, 32, true, 100, 100),
                    Contains(rotated) && Contains("rotation") && Contains("not supported"));
  const std::string rotated_b = write_file("rotated_b.pgw", "0.2\n0\n-0.003\n-0.2\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(rotated_b, 32, true, 100, 100), Contains("rotation"));
  const std::string up = write_file("up.pgw", "0.2\n0\n0\n0.2\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(up, 32, true, 100, 100), Contains(up) && Contains("E (y pixel size)"));
  const std::string mirrored = write_file("mirrored.pgw", "-0.2\n0\n0\n-0.2\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(mirrored, 32, true, 100, 100), Contains("A (x pixel size)"));
  const std::string nonsquare = write_file("nonsquare.pgw", "0.2\n0\n0\n-0.3\n455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(nonsquare, 32, true, 100, 100), Contains("not square"));
  const std::string degrees = write_file("degrees.pgw", "1e-6\n0\n0\n-1e-6\n8.4\n49.0\n");
  CHECK_THROWS_WITH(GeoReference::world_file(degrees, 32, true, 100, 100), Contains(degrees) && Contains("implausible"));
  const std::string far = write_file("far.pgw", "0.2\n0\n0\n-0.2\n1455000.1\n5432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(far, 32, true, 100, 100), Contains(far) && Contains("not UTM zone 32N"));
  const std::string south = write_file("south.pgw", "0.2\n0\n0\n-0.2\n455000.1\n432999.9\n");
  CHECK_THROWS_WITH(GeoReference::world_file(south, 32, false, 100, 100), Contains("not UTM zone 32S"));
  CHECK_THROWS_WITH(GeoReference::world_file(good, 61, true, 100, 100), Contains("zone 61"));
  CHECK_THROWS_WITH(GeoReference::world_file(good, 32, true, 0, 100), Contains("image size"));
  std::filesystem::remove_all(temp_dir());
}

TEST_CASE("geo: CLI argument helpers parse and refuse clearly", "[geo]") {
  const GeoReference t = parse_geo_tile_arg("49.015,8.43,18,2", 512, 512);
  CHECK(t.kind() == GeoReference::Kind::WebMercator);
  CHECK(t.pose_at(256, 256, 0).lat == Approx(49.015).epsilon(0).margin(1e-12));
  CHECK(t.metres_per_pixel_at(256, 256) == Approx(0.19583).epsilon(0).margin(1e-5));
  const GeoReference t1 = parse_geo_tile_arg(" 40.758 , -73.9855 , 20 ", 640, 640);  // scale 1 by default
  CHECK(t1.metres_per_pixel_at(320, 320) == Approx(156543.03392 * std::cos(40.758 * kDeg) / std::pow(2.0, 20)).epsilon(1e-9));
  CHECK_THROWS_WITH(parse_geo_tile_arg("49.015,8.43", 512, 512), Contains("49.015,8.43") && Contains("LAT,LON,ZOOM"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("49.015,8.43,18.5", 512, 512), Contains("zoom") && Contains("integer"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("49.015,8.43,18,3", 512, 512), Contains("scale 3"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("x,8.43,18", 512, 512), Contains("latitude"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("89,8.43,18", 512, 512), Contains("Mercator limit"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("49,8.43,31", 512, 512), Contains("zoom 31"));
  CHECK_THROWS_WITH(parse_geo_tile_arg("49,8.43,18,2,1", 512, 512), Contains("5 fields"));

  const auto fix = parse_lat_lon_arg("49.0134,8.4044");
  CHECK(fix.first == 49.0134);
  CHECK(fix.second == 8.4044);
  CHECK_THROWS_WITH(parse_lat_lon_arg("49.0134"), Contains("LAT,LON"));
  CHECK_THROWS_WITH(parse_lat_lon_arg("91,8"), Contains("latitude 91"));
  CHECK_THROWS_WITH(parse_lat_lon_arg("49,181"), Contains("longitude 181"));
  CHECK_THROWS_WITH(parse_lat_lon_arg("49,8e"), Contains("longitude"));

  CHECK(parse_utm_zone_arg("32N").zone == 32);
  CHECK(parse_utm_zone_arg("32N").northern);
  CHECK_FALSE(parse_utm_zone_arg("56s").northern);
  CHECK_FALSE(parse_utm_zone_arg(" 56 South").northern);
  CHECK(parse_utm_zone_arg("1north").zone == 1);
  CHECK_THROWS_WITH(parse_utm_zone_arg("32"), Contains("no hemisphere"));
  CHECK_THROWS_WITH(parse_utm_zone_arg("32U"), Contains("not N or S"));
  CHECK_THROWS_WITH(parse_utm_zone_arg("61N"), Contains("zone 61"));
  CHECK_THROWS_WITH(parse_utm_zone_arg("N32"), Contains("expected a zone"));
}

// ------------------------------------------------------------------ map crops

TEST_CASE("geo: training extents per family follow docs/reference.md section 6", "[geo]") {
  CHECK(training_extent_m(Family::Vigor) == Approx(640 * 0.113248).epsilon(1e-12));  // 72.479 m
  CHECK(training_extent_m(Family::Kitti) == Approx(100.264).epsilon(0).margin(1e-3));  // 512 * 0.195828
  CHECK(training_extent_m(Family::Oxford) == Approx(800 * 0.092404).epsilon(1e-12));  // 73.923 m
}

namespace {
// A 2000 x 1500 orthophoto, 0.1 m pixels, zone 32N, corner at (400000, 5430000).
GeoReference test_map() { return GeoReference::world_file(world(400000, 5430000, 0.1), 32, true, 2000, 1500); }
}  // namespace

TEST_CASE("geo: crop around a fix inside the map is centred on it", "[geo]") {
  const GeoReference map = test_map();
  const double extent = training_extent_m(Family::Vigor);
  const GeoPose at = map.pose_at(1000.3, 750.7, 0);
  const MapCrop c = crop_around(map, 2000, 1500, at.lat, at.lon, extent);
  // metres per pixel at the fix from the Krueger scale: 0.1 / k, k ~ 0.99972 at 100 km from the meridian
  const Utm ref = kruger_utm(at.lat, at.lon, 32, true);
  const int side = static_cast<int>(std::lround(extent / (0.1 / ref.k)));
  REQUIRE(side == 725);
  CHECK(c.roi.width == side);
  CHECK(c.roi.height == side);
  // side / 2 = 362.5: x = round(1000.3 - 362.5) = 638, y = round(750.7 - 362.5) = 388
  CHECK(c.roi.x == 638);
  CHECK(c.roi.y == 388);
  CHECK(c.fix_u == Approx(362.3).epsilon(0).margin(1e-6));
  CHECK(c.fix_v == Approx(362.7).epsilon(0).margin(1e-6));
  CHECK_FALSE(c.shifted);
  CHECK(c.scale == Approx(512.0 / 725).epsilon(1e-12));
  // the crop's reference is the map's, moved by the roi
  CHECK(c.crop_reference.width() == side);
  CHECK(c.crop_reference.height() == side);
  const GeoPose in_crop = c.crop_reference.pose_at(10.5, 700.25, 45);
  const GeoPose in_map = map.pose_at(648.5, 1088.25, 45);
  CHECK(in_crop.easting == Approx(in_map.easting).epsilon(0).margin(1e-9));
  CHECK(in_crop.northing == Approx(in_map.northing).epsilon(0).margin(1e-9));
  CHECK(in_crop.heading_true_deg == Approx(in_map.heading_true_deg).epsilon(0).margin(1e-12));
  // the crop's own corner is the roi's corner in map coordinates: 400000 + 63.8, 5430000 - 38.8
  CHECK(c.crop_reference.pose_at(0, 0, 0).easting == Approx(400063.8).epsilon(0).margin(1e-6));
  CHECK(c.crop_reference.pose_at(0, 0, 0).northing == Approx(5429961.2).epsilon(0).margin(1e-6));
  // the same with the size-less overload
  CHECK(crop_around(map, at.lat, at.lon, extent).roi == c.roi);
}

TEST_CASE("geo: crop windows at the four borders and corners are shifted inside", "[geo]") {
  const GeoReference map = test_map();
  const double extent = training_extent_m(Family::Vigor);  // 725 px here
  struct Case {
    double u, v;
    int x, y;
    bool shifted;
  };
  const Case cases[] = {
      {10.2, 750.2, 0, 388, true},            // left border
      {1995.0, 750.2, 1275, 388, true},       // right: W - side = 1275
      {1000.2, 1e-4, 638, 0, true},           // top, the fix on the very edge
      {1000.2, 1499.9, 638, 775, true},       // bottom: H - side = 775
      {0.01, 0.01, 0, 0, true},               // top-left corner
      {1999.99, 0.01, 1275, 0, true},         // top-right
      {0.01, 1499.99, 0, 775, true},          // bottom-left
      {1999.99, 1499.99, 1275, 775, true},    // bottom-right
      {362.5, 362.5, 0, 0, false},            // window just touching the top-left corner: not shifted
      {361.9, 1137.2, 0, 775, true},          // one pixel over on the left (x would be -1)
      {1637.6, 1137.6, 1275, 775, false},     // just touching bottom-right: round(1275.1), round(775.1)
  };
  for (const Case& k : cases) {
    INFO("fix at pixel " << k.u << ", " << k.v);
    const GeoPose at = map.pose_at(k.u, k.v, 0);
    const MapCrop c = crop_around(map, 2000, 1500, at.lat, at.lon, extent);
    CHECK(c.roi.width == 725);
    CHECK(c.roi.x == k.x);
    CHECK(c.roi.y == k.y);
    CHECK(c.shifted == k.shifted);
    CHECK(c.roi.x >= 0);
    CHECK(c.roi.y >= 0);
    CHECK(c.roi.x + c.roi.width <= 2000);
    CHECK(c.roi.y + c.roi.height <= 1500);
    CHECK(c.fix_u == Approx(k.u - k.x).epsilon(0).margin(1e-6));
    CHECK(c.fix_v == Approx(k.v - k.y).epsilon(0).margin(1e-6));
    CHECK(c.fix_u >= 0);
    CHECK(c.fix_u < 725);
    CHECK(c.fix_v >= 0);
    CHECK(c.fix_v < 725);
  }
}

TEST_CASE("geo: crop refuses fixes off the map and windows larger than it", "[geo]") {
  const GeoReference map = test_map();
  const double extent = training_extent_m(Family::Vigor);
  // just off each border (the map spans [0, W) x [0, H))
  for (const auto& uv : {std::pair<double, double>{-0.001, 700}, {2000.001, 700}, {900, -0.001}, {900, 1500.001},
                         {-5, -5}, {2005, 1505}}) {
    INFO("fix at pixel " << uv.first << ", " << uv.second);
    const GeoPose at = map.pose_at(uv.first, uv.second, 0);
    CHECK_THROWS_WITH(crop_around(map, 2000, 1500, at.lat, at.lon, extent),
                      Contains("GNSS fix") && Contains("off the map") && Contains("2000 x 1500"));
  }
  // far away: the message names the fix
  CHECK_THROWS_WITH(crop_around(map, 2000, 1500, 48.8583701, 2.2944813, extent),
                    Contains("(48.8583701, 2.2944813)") && Contains("off the map"));
  CHECK_THROWS_WITH(crop_around(map, 2000, 1500, 90, 0, extent), Contains("GNSS fix") && Contains("latitude 90"));
  // 200 m = 2000 px does not fit in 1500 rows
  const GeoPose mid = map.pose_at(1000, 750, 0);
  CHECK_THROWS_WITH(crop_around(map, 2000, 1500, mid.lat, mid.lon, 200.0),
                    Contains("does not fit") && Contains("2000 x 1500"));
  CHECK_THROWS_WITH(crop_around(map, 2000, 1500, mid.lat, mid.lon, 0.0), Contains("extent"));
  CHECK_THROWS_WITH(crop_around(map, 2000, 1501, mid.lat, mid.lon, extent), Contains("2000 x 1501"));
}

TEST_CASE("geo: a pose found in the crop maps back to the big map", "[geo]") {
  SECTION("UTM orthophoto") {
    const GeoReference map = test_map();
    const GeoPose at = map.pose_at(30.0, 1400.0, 0);  // near the bottom-left corner: a shifted window
    const MapCrop c = crop_around(map, at.lat, at.lon, training_extent_m(Family::Kitti));
    REQUIRE(c.shifted);
    // a pose at the centre of 512-grid cell (row 100, col 7): crop pixel (col + 0.5) / scale
    const double u_crop = 7.5 / c.scale, v_crop = 100.5 / c.scale;
    const MapPose p = map_pose_from_crop(c, map, u_crop, v_crop, 10.0);
    CHECK(p.u == Approx(u_crop + c.roi.x).epsilon(1e-12));
    CHECK(p.v == Approx(v_crop + c.roi.y).epsilon(1e-12));
    const GeoPose direct = c.crop_reference.pose_at(u_crop, v_crop, 10.0);
    CHECK(p.geo.lat == Approx(direct.lat).epsilon(0).margin(1e-12));
    CHECK(p.geo.lon == Approx(direct.lon).epsilon(0).margin(1e-12));
    CHECK(p.geo.heading_true_deg == Approx(direct.heading_true_deg).epsilon(0).margin(1e-12));
    CHECK(p.geo.easting == Approx(400000 + 0.1 * p.u).epsilon(0).margin(1e-6));
    CHECK(p.geo.northing == Approx(5430000 - 0.1 * p.v).epsilon(0).margin(1e-6));
  }
  SECTION("web mercator mosaic") {
    const GeoReference map = GeoReference::web_mercator_tile(49.015, 8.43, 18, 2, 4096, 4096);
    const GeoPose at = map.pose_at(4000.25, 100.75, 0);
    const MapCrop c = crop_around(map, at.lat, at.lon, training_extent_m(Family::Kitti));
    // side = round(100.264 / (0.195828 * cos(lat at fix)/cos(49.015))) ~ 512
    CHECK(std::abs(c.roi.width - 512) <= 1);
    CHECK(c.roi.x == 4096 - c.roi.width);  // shifted left, fix near the right border
    CHECK(c.roi.y == 0);
    const MapPose p = map_pose_from_crop(c, map, c.fix_u, c.fix_v, 0.0);
    CHECK(p.u == Approx(4000.25).epsilon(0).margin(1e-6));
    CHECK(p.v == Approx(100.75).epsilon(0).margin(1e-6));
    CHECK(p.geo.lat == Approx(at.lat).epsilon(0).margin(1e-12));
    CHECK(p.geo.lon == Approx(at.lon).epsilon(0).margin(1e-12));
    // the crop reference is the mosaic's, moved: same closed-form Mercator
    const double S = 256.0 * std::pow(2.0, 18) * 2;
    const GeoPose corner = c.crop_reference.pose_at(0, 0, 0);
    CHECK(corner.lon == Approx(merc_lon(merc_x(8.43, S) - 2048 + c.roi.x, S)).epsilon(0).margin(1e-10));
    CHECK(corner.lat == Approx(merc_lat(merc_y(49.015, S) - 2048 + c.roi.y, S)).epsilon(0).margin(1e-10));
  }
}

TEST_CASE("geo: an empty reference throws instead of crashing", "[geo]") {
  const GeoReference empty;
  CHECK_THROWS_AS(empty.pose_at(0, 0, 0), Error);
  CHECK_THROWS_AS(empty.pixel_of(0, 0), Error);
  CHECK_THROWS_AS(crop_around(empty, 0, 0, 10), Error);
  CHECK_THROWS_WITH(GeoReference::web_mercator_tile(49, 8, 18, 2, 512, 512).pose_at(NAN, 0, 0), Contains("pixel u"));
}

// Geo-referencing (see include/ccvpe/geo.hpp for the conventions).
#include "ccvpe/geo.hpp"

#include "ccvpe/angles.hpp"
#include "ccvpe/files.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <GeographicLib/Constants.hpp>
#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/TransverseMercator.hpp>
#include <GeographicLib/UTMUPS.hpp>

namespace ccvpe {
namespace {

constexpr double kEarthRadius = 6378137.0;      // EPSG:3857 sphere
constexpr double kMercatorMaxLat = 85.0511287798066;  // atan(sinh(pi)), degrees
constexpr double kUtmFalseEasting = 500000.0;
constexpr double kUtmFalseNorthingSouth = 10000000.0;


double wrap180(double lon) {
  if (lon >= -180.0 && lon < 180.0) return lon;
  return wrap360(lon + 180.0) - 180.0;
}

void require_finite(double value, const char* what) {
  if (!std::isfinite(value)) throw Error(std::string("geo: ") + what + " is not a finite number");
}

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f'; }

std::string trim(const std::string& s) {
  std::size_t begin = 0, end = s.size();
  while (begin < end && is_space(s[begin])) ++begin;
  while (end > begin && is_space(s[end - 1])) --end;
  return s.substr(begin, end - begin);
}

// The whole of `token` as a double (an optional leading '+' allowed); false if
// it is not exactly one number. Locale-independent.
bool parse_double(const std::string& token, double& value) {
  if (token.empty()) return false;
  const char* first = token.data();
  const char* last = token.data() + token.size();
  if (*first == '+') {
    ++first;
    if (first == last || *first == '-' || *first == '+') return false;
  }
  const auto result = std::from_chars(first, last, value);
  return result.ec == std::errc() && result.ptr == last;
}

bool parse_int(const std::string& token, int& value) {
  if (token.empty()) return false;
  const char* first = token.data();
  const char* last = token.data() + token.size();
  if (*first == '+') ++first;
  const auto result = std::from_chars(first, last, value);
  return result.ec == std::errc() && result.ptr == last;
}

std::string shown(const std::string& s) {
  std::string out = s.size() > 40 ? s.substr(0, 40) + "..." : s;
  for (char& c : out)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return "\"" + out + "\"";
}

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = s.find(',', start);
    out.push_back(trim(s.substr(start, comma == std::string::npos ? std::string::npos : comma - start)));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

double utm_lon0(int zone) { return 6.0 * zone - 183.0; }

}  // namespace

// ---------------------------------------------------------------- world file

WorldFile read_world_file(const std::string& path) {
  // Six numbers: anything over 64 KiB is not a world file.
  std::istringstream in(read_file(path, 64 << 10, "world file: "));
  static const char* const names[6] = {"A (x pixel size)", "D (rotation)", "B (rotation)", "E (y pixel size)",
                                       "C (x of the top-left pixel centre)", "F (y of the top-left pixel centre)"};
  double values[6] = {0, 0, 0, 0, 0, 0};
  int count = 0;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    const std::string token = trim(line);
    if (token.empty()) continue;
    const std::string where = path + ":" + std::to_string(line_number) + ": ";
    if (count == 6) throw Error(where + "more than six numbers in the world file (got " + shown(token) + ")");
    if (std::any_of(token.begin(), token.end(), is_space))
      throw Error(where + "expected one number per line for " + names[count] + ", got " + shown(token));
    double value = 0;
    if (!parse_double(token, value))
      throw Error(where + "not a number for " + names[count] + ": " + shown(token));
    if (!std::isfinite(value)) throw Error(where + "not a finite number for " + names[count] + ": " + shown(token));
    values[count++] = value;
  }
  if (in.bad()) throw Error(path + ": read error");
  if (count < 6)
    throw Error(path + ": world file has " + std::to_string(count) +
                " numbers, needs six (A, D, B, E, C, F, one per line); missing " + names[count]);
  return WorldFile{values[0], values[1], values[2], values[3], values[4], values[5]};
}

// ---------------------------------------------------------------- GeoReference

GeoReference GeoReference::web_mercator_tile(double centre_lat, double centre_lon, int zoom, double scale, int width,
                                             int height) {
  require_finite(centre_lat, "web-mercator tile: centre latitude");
  require_finite(centre_lon, "web-mercator tile: centre longitude");
  if (std::fabs(centre_lat) > kMercatorMaxLat)
    throw Error("web-mercator tile: centre latitude " + number_text(centre_lat) + " is beyond the Mercator limit +-" +
                number_text(kMercatorMaxLat) + " deg");
  if (centre_lon < -180.0 || centre_lon > 180.0)
    throw Error("web-mercator tile: centre longitude " + number_text(centre_lon) + " is not in [-180, 180]");
  if (zoom < 0 || zoom > 30) throw Error("web-mercator tile: zoom " + std::to_string(zoom) + " is not in 0..30");
  if (!(scale == 1.0 || scale == 2.0))
    throw Error("web-mercator tile: scale " + number_text(scale) + " is not 1 or 2");
  if (width < 1 || height < 1)
    throw Error("web-mercator tile: image size " + std::to_string(width) + " x " + std::to_string(height) +
                " is not positive");
  GeoReference r;
  r.kind_ = Kind::WebMercator;
  r.width_ = width;
  r.height_ = height;
  r.zoom_ = zoom;
  r.scale_ = scale;
  r.world_size_ = std::ldexp(256.0 * scale, zoom);
  const double cx = (centre_lon + 180.0) / 360.0 * r.world_size_;
  const double cy = (0.5 - std::asinh(std::tan(centre_lat * kRadPerDeg)) / (2.0 * kPi)) * r.world_size_;
  r.x0_ = cx - width / 2.0;
  r.y0_ = cy - height / 2.0;
  return r;
}

GeoReference GeoReference::world_file(const std::string& path, int utm_zone, bool northern, int width, int height) {
  const WorldFile numbers = read_world_file(path);
  try {
    return world_file(numbers, utm_zone, northern, width, height);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
}

GeoReference GeoReference::world_file(const WorldFile& w, int utm_zone, bool northern, int width, int height) {
  const double all[6] = {w.a, w.d, w.b, w.e, w.c, w.f};
  for (double value : all)
    if (!std::isfinite(value)) throw Error("world file: the six numbers must be finite");
  if (utm_zone < 1 || utm_zone > 60)
    throw Error("world file: UTM zone " + std::to_string(utm_zone) + " is not in 1..60");
  if (width < 1 || height < 1)
    throw Error("world file: image size " + std::to_string(width) + " x " + std::to_string(height) +
                " is not positive");
  if (!(w.a > 0)) throw Error("world file: A (x pixel size) = " + number_text(w.a) + " must be > 0");
  if (!(w.e < 0))
    throw Error("world file: E (y pixel size) = " + number_text(w.e) + " must be < 0 (north-up image, rows going south)");
  if (w.a < 1e-3 || w.a > 1e4)
    throw Error("world file: pixel size A = " + number_text(w.a) +
                " m is implausible for UTM metres (1 mm .. 10 km; a world file in degrees?)");
  if (std::fabs(w.b) > 1e-10 * w.a || std::fabs(w.d) > 1e-10 * w.a)
    throw Error("world file: rotation terms D = " + number_text(w.d) + ", B = " + number_text(w.b) +
                " are not 0: rotated or sheared images are not supported (resample to north-up)");
  if (std::fabs(w.a + w.e) > 1e-6 * w.a)
    throw Error("world file: pixels are not square (A = " + number_text(w.a) + ", E = " + number_text(w.e) + ")");
  GeoReference r;
  r.kind_ = Kind::Utm;
  r.width_ = width;
  r.height_ = height;
  r.pixel_x_ = w.a;
  r.pixel_y_ = w.e;
  r.x0_ = w.c - 0.5 * w.a;  // C, F: centre of the top-left pixel = corner (0.5, 0.5)
  r.y0_ = w.f - 0.5 * w.e;
  r.zone_ = utm_zone;
  r.northern_ = northern;
  // The image must lie where UTM coordinates of this zone can (GeographicLib's ranges).
  const double x_min = r.x0_, x_max = r.x0_ + w.a * width;
  const double y_max = r.y0_, y_min = r.y0_ + w.e * height;
  const double n_lo = northern ? -9100e3 : 900e3, n_hi = northern ? 9600e3 : 19600e3;
  if (x_min < 0 || x_max > 1000e3 || y_min < n_lo || y_max > n_hi)
    throw Error("world file: the image spans easting [" + number_text(x_min) + ", " + number_text(x_max) + "] m, northing [" +
                number_text(y_min) + ", " + number_text(y_max) + "] m, not UTM zone " + std::to_string(utm_zone) +
                (northern ? "N" : "S") + " coordinates (easting 0..1000 km, northing " + number_text(n_lo / 1e3) + ".." +
                number_text(n_hi / 1e3) + " km)");
  return r;
}

void GeoReference::map_of(double u, double v, double& x, double& y) const {
  if (width_ == 0) throw Error("geo: empty (default-constructed) GeoReference");
  require_finite(u, "pixel u");
  require_finite(v, "pixel v");
  if (kind_ == Kind::WebMercator) {
    x = x0_ + u;
    y = y0_ + v;
  } else {
    x = x0_ + pixel_x_ * u;
    y = y0_ + pixel_y_ * v;
  }
}

GeoPose GeoReference::pose_at(double u, double v, double heading_deg_from_image_up) const {
  require_finite(heading_deg_from_image_up, "heading");
  double x = 0, y = 0;
  map_of(u, v, x, y);
  GeoPose p;
  if (kind_ == Kind::WebMercator) {
    p.lon = wrap180(x / world_size_ * 360.0 - 180.0);
    p.lat = std::atan(std::sinh(kPi * (1.0 - 2.0 * y / world_size_))) / kRadPerDeg;
    p.metres_per_pixel = 2.0 * kPi * kEarthRadius * std::cos(p.lat * kRadPerDeg) / world_size_;
    p.heading_true_deg = wrap360(heading_deg_from_image_up);
    try {
      double gamma = 0, k = 0;
      GeographicLib::UTMUPS::Forward(p.lat, p.lon, p.utm_zone, p.northern, p.easting, p.northing, gamma, k);
    } catch (const GeographicLib::GeographicErr& e) {
      throw Error(std::string("geo: UTM of lat ") + number_text(p.lat) + ", lon " + number_text(p.lon) + ": " + e.what());
    }
  } else {
    double gamma = 0, k = 0;
    const double northing = y - (northern_ ? 0.0 : kUtmFalseNorthingSouth);
    GeographicLib::TransverseMercator::UTM().Reverse(utm_lon0(zone_), x - kUtmFalseEasting, northing, p.lat, p.lon,
                                                     gamma, k);
    p.lon = wrap180(p.lon);
    p.utm_zone = zone_;
    p.northern = northern_;
    p.easting = x;
    p.northing = y;
    p.heading_true_deg = wrap360(heading_deg_from_image_up + gamma);
    p.metres_per_pixel = std::sqrt(pixel_x_ * -pixel_y_) / k;
  }
  return p;
}

double GeoReference::metres_per_pixel_at(double u, double v) const { return pose_at(u, v, 0.0).metres_per_pixel; }

double GeoReference::convergence_deg_at(double u, double v) const {
  double x = 0, y = 0;
  map_of(u, v, x, y);
  if (kind_ == Kind::WebMercator) return 0.0;
  double lat = 0, lon = 0, gamma = 0, k = 0;
  GeographicLib::TransverseMercator::UTM().Reverse(utm_lon0(zone_), x - kUtmFalseEasting,
                                                   y - (northern_ ? 0.0 : kUtmFalseNorthingSouth), lat, lon, gamma,
                                                   k);
  return gamma;
}

double GeoReference::image_heading_of(double u, double v, double heading_true_deg) const {
  require_finite(heading_true_deg, "true heading");
  return wrap360(heading_true_deg - convergence_deg_at(u, v));
}

std::pair<double, double> GeoReference::pixel_of(double lat, double lon) const {
  if (width_ == 0) throw Error("geo: empty (default-constructed) GeoReference");
  require_finite(lat, "latitude");
  require_finite(lon, "longitude");
  if (!(std::fabs(lat) < 90.0)) throw Error("geo: latitude " + number_text(lat) + " is not in (-90, 90)");
  if (kind_ == Kind::WebMercator) {
    double x = (lon + 180.0) / 360.0 * world_size_;
    const double centre = x0_ + width_ / 2.0;
    x += world_size_ * std::round((centre - x) / world_size_);  // the turn nearest the image
    const double y = (0.5 - std::asinh(std::tan(lat * kRadPerDeg)) / (2.0 * kPi)) * world_size_;
    return {x - x0_, y - y0_};
  }
  double x = 0, y = 0, gamma = 0, k = 0;
  GeographicLib::TransverseMercator::UTM().Forward(utm_lon0(zone_), lat, lon, x, y, gamma, k);
  x += kUtmFalseEasting;
  if (!northern_) y += kUtmFalseNorthingSouth;
  return {(x - x0_) / pixel_x_, (y - y0_) / pixel_y_};
}

GeoReference GeoReference::cropped(int x, int y, int w, int h) const {
  if (width_ == 0) throw Error("geo: empty (default-constructed) GeoReference");
  if (w < 1 || h < 1)
    throw Error("geo: crop size " + std::to_string(w) + " x " + std::to_string(h) + " is not positive");
  GeoReference r = *this;
  r.width_ = w;
  r.height_ = h;
  if (kind_ == Kind::WebMercator) {
    r.x0_ += x;
    r.y0_ += y;
  } else {
    r.x0_ += pixel_x_ * x;
    r.y0_ += pixel_y_ * y;
  }
  return r;
}

std::string GeoReference::describe() const {
  const std::string size = std::to_string(width_) + " x " + std::to_string(height_);
  if (width_ == 0) return "empty geo reference";
  if (kind_ == Kind::WebMercator)
    return "web-mercator zoom " + std::to_string(zoom_) + " scale " + number_text(scale_) + ", " + size;
  return "utm " + std::to_string(zone_) + (northern_ ? "N" : "S") + ", pixel " + number_text(pixel_x_) + " m, " + size;
}

// ---------------------------------------------------------------- crops

MapCrop crop_around(const GeoReference& map, int map_width, int map_height, double lat, double lon,
                    double extent_m) {
  if (map_width != map.width() || map_height != map.height())
    throw Error("crop_around: map image is " + std::to_string(map_width) + " x " + std::to_string(map_height) +
                " but its geo reference is for " + std::to_string(map.width()) + " x " +
                std::to_string(map.height()));
  return crop_around(map, lat, lon, extent_m);
}

MapCrop crop_around(const GeoReference& map, double lat, double lon, double extent_m) {
  const int W = map.width(), H = map.height();
  const std::string map_size = std::to_string(W) + " x " + std::to_string(H);
  if (W == 0) throw Error("crop_around: empty (default-constructed) GeoReference");
  if (!std::isfinite(extent_m) || !(extent_m > 0))
    throw Error("crop_around: extent " + number_text(extent_m) + " m is not a positive number");
  const std::string fix = "GNSS fix (" + number_text(lat) + ", " + number_text(lon) + ")";
  std::pair<double, double> at;
  try {
    at = map.pixel_of(lat, lon);
  } catch (const Error& e) {
    throw Error("crop_around: " + fix + ": " + e.what());
  }
  const double uf = at.first, vf = at.second;
  if (!(uf >= 0 && uf < W && vf >= 0 && vf < H))
    throw Error("crop_around: " + fix + " is off the map: it falls at pixel (" + number_text(uf) + ", " + number_text(vf) +
                ") of the " + map_size + " map");
  const double mpp = map.metres_per_pixel_at(uf, vf);
  const long side_l = std::lround(extent_m / mpp);
  if (side_l < 1)
    throw Error("crop_around: extent " + number_text(extent_m) + " m is under one pixel (" + number_text(mpp) + " m/px)");
  if (side_l > W || side_l > H)
    throw Error("crop_around: a window of " + number_text(extent_m) + " m = " + std::to_string(side_l) + " px (" + number_text(mpp) +
                " m/px) does not fit in the " + map_size + " map");
  const int side = static_cast<int>(side_l);
  MapCrop crop;
  crop.roi = square_window_around(uf, vf, side, W, H, &crop.shifted);
  const int x = crop.roi.x, y = crop.roi.y;
  crop.scale = 512.0 / side;
  crop.crop_reference = map.cropped(x, y, side, side);
  crop.fix_u = uf - x;
  crop.fix_v = vf - y;
  return crop;
}

PixelRect square_window_around(double u, double v, int side, int width, int height, bool* shifted) {
  const int x_wanted = static_cast<int>(std::floor(u - side / 2.0 + 0.5));
  const int y_wanted = static_cast<int>(std::floor(v - side / 2.0 + 0.5));
  const int x = std::clamp(x_wanted, 0, width - side);
  const int y = std::clamp(y_wanted, 0, height - side);
  if (shifted) *shifted = x != x_wanted || y != y_wanted;
  return PixelRect{x, y, side, side};
}

MapPose map_pose_from_crop(const MapCrop& crop, const GeoReference& map, double u_crop, double v_crop,
                           double heading_deg_from_image_up) {
  MapPose p;
  p.u = u_crop + crop.roi.x;
  p.v = v_crop + crop.roi.y;
  p.geo = map.pose_at(p.u, p.v, heading_deg_from_image_up);
  return p;
}

// ---------------------------------------------------------------- UTM grids

UtmZone standard_utm_zone(double lat, double lon) {
  require_finite(lat, "latitude");
  require_finite(lon, "longitude");
  const int zone = GeographicLib::UTMUPS::StandardZone(lat, lon);
  if (zone == GeographicLib::UTMUPS::UPS)
    throw Error("(" + number_text(lat) + ", " + number_text(lon) + ") is in a polar region (UPS, no UTM zone)");
  return UtmZone{zone, lat >= 0};
}

UtmGridPoint utm_forward(const UtmZone& zone, double lat, double lon) {
  double x = 0, y = 0, gamma = 0, k = 0;
  GeographicLib::TransverseMercator::UTM().Forward(utm_lon0(zone.zone), lat, lon, x, y, gamma, k);
  return {x + kUtmFalseEasting, y + (zone.northern ? 0.0 : kUtmFalseNorthingSouth), gamma};
}

UtmLatLon utm_reverse(const UtmZone& zone, double easting, double northing) {
  UtmLatLon p;
  GeographicLib::TransverseMercator::UTM().Reverse(utm_lon0(zone.zone), easting - kUtmFalseEasting,
                                                   northing - (zone.northern ? 0.0 : kUtmFalseNorthingSouth), p.lat,
                                                   p.lon, p.convergence_deg, p.scale);
  p.lon = std::remainder(p.lon, 360.0);
  return p;
}

double geodesic_distance_m(double lat1, double lon1, double lat2, double lon2) {
  double s12 = 0;
  GeographicLib::Geodesic::WGS84().Inverse(lat1, lon1, lat2, lon2, s12);
  return s12;
}

// ---------------------------------------------------------------- CLI helpers

GeoReference parse_geo_tile_arg(const std::string& arg, int width, int height) {
  const std::string what = "geo tile " + shown(arg) + ": ";
  const std::vector<std::string> f = split_commas(arg);
  if (f.size() != 3 && f.size() != 4)
    throw Error(what + "expected LAT,LON,ZOOM[,SCALE] (" + std::to_string(f.size()) + " fields)");
  double lat = 0, lon = 0, scale = 1;
  int zoom = 0;
  if (!parse_double(f[0], lat) || !std::isfinite(lat)) throw Error(what + "latitude " + shown(f[0]) + " is not a number");
  if (!parse_double(f[1], lon) || !std::isfinite(lon))
    throw Error(what + "longitude " + shown(f[1]) + " is not a number");
  if (!parse_int(f[2], zoom)) throw Error(what + "zoom " + shown(f[2]) + " is not an integer");
  if (f.size() == 4 && (!parse_double(f[3], scale) || !std::isfinite(scale)))
    throw Error(what + "scale " + shown(f[3]) + " is not a number");
  try {
    return GeoReference::web_mercator_tile(lat, lon, zoom, scale, width, height);
  } catch (const Error& e) {
    throw Error(what + e.what());
  }
}

std::pair<double, double> parse_lat_lon_arg(const std::string& arg) {
  const std::string what = "position " + shown(arg) + ": ";
  const std::vector<std::string> f = split_commas(arg);
  if (f.size() != 2) throw Error(what + "expected LAT,LON (" + std::to_string(f.size()) + " fields)");
  double lat = 0, lon = 0;
  if (!parse_double(f[0], lat) || !std::isfinite(lat)) throw Error(what + "latitude " + shown(f[0]) + " is not a number");
  if (!parse_double(f[1], lon) || !std::isfinite(lon))
    throw Error(what + "longitude " + shown(f[1]) + " is not a number");
  if (std::fabs(lat) > 90) throw Error(what + "latitude " + number_text(lat) + " is not in [-90, 90]");
  if (std::fabs(lon) > 180) throw Error(what + "longitude " + number_text(lon) + " is not in [-180, 180]");
  return {lat, lon};
}

UtmZone parse_utm_zone_arg(const std::string& arg) {
  const std::string what = "UTM zone " + shown(arg) + ": ";
  const std::string s = trim(arg);
  std::size_t digits = 0;
  while (digits < s.size() && s[digits] >= '0' && s[digits] <= '9') ++digits;
  if (digits == 0 || digits > 2) throw Error(what + "expected a zone 1..60 and a hemisphere, e.g. 32N or 33S");
  const int zone = std::stoi(s.substr(0, digits));
  std::string rest = trim(s.substr(digits));
  for (char& c : rest) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (zone < 1 || zone > 60) throw Error(what + "zone " + std::to_string(zone) + " is not in 1..60");
  if (rest.empty())
    throw Error(what + "no hemisphere: write " + std::to_string(zone) + "N or " + std::to_string(zone) + "S");
  if (rest == "n" || rest == "north") return {zone, true};
  if (rest == "s" || rest == "south") return {zone, false};
  throw Error(what + "hemisphere " + shown(rest) + " is not N or S (a hemisphere, not an MGRS latitude band)");
}

}  // namespace ccvpe

// Poses in a stack's metric frame (see include/ccvpe/enu.hpp).
#include "ccvpe/enu.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <tuple>

#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/geo.hpp"

namespace ccvpe {
namespace {


// (-pi, pi]
double wrap_pi(double a) {
  a = std::remainder(a, 2 * kPi);
  return a <= -kPi ? a + 2 * kPi : a;
}

std::string fmt(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

void require(bool ok, const std::string& what) {
  if (!ok) throw Error("enu: " + what);
}

struct UtmPoint {
  int zone = 0;
  bool northern = true;
  double x = 0, y = 0, gamma_deg = 0;
};

UtmPoint utm_of(double lat, double lon) {
  UtmPoint p;
  const int zone = GeographicLib::UTMUPS::StandardZone(lat, lon);
  require(zone != GeographicLib::UTMUPS::UPS,
          "(" + fmt(lat) + ", " + fmt(lon) + ") is in a polar (UPS) region: give --enu-origin");
  double k = 0;
  GeographicLib::UTMUPS::Forward(lat, lon, p.zone, p.northern, p.x, p.y, p.gamma_deg, k, zone);
  return p;
}

}  // namespace

double enu_yaw_of_heading(double lat, double lon, double heading_true_deg, const std::optional<EnuOrigin>& origin) {
  require(std::isfinite(heading_true_deg), "heading " + fmt(heading_true_deg) + " is not finite");
  if (!origin) {
    // gamma: bearing of grid north clockwise from true north (GeographicLib's sign).
    const double grid_bearing = heading_true_deg - utm_of(lat, lon).gamma_deg;
    return wrap_pi((90.0 - grid_bearing) * kRadPerDeg);
  }
  // The direction of a +-0.5 m geodesic step along the heading, in the plane.
  const GeographicLib::LocalCartesian lc(origin->lat, origin->lon, origin->height);
  const GeographicLib::Geodesic& g = GeographicLib::Geodesic::WGS84();
  double lat_a, lon_a, lat_b, lon_b, xa, ya, za, xb, yb, zb;
  g.Direct(lat, lon, heading_true_deg, -0.5, lat_a, lon_a);
  g.Direct(lat, lon, heading_true_deg, 0.5, lat_b, lon_b);
  lc.Forward(lat_a, lon_a, origin->height, xa, ya, za);
  lc.Forward(lat_b, lon_b, origin->height, xb, yb, zb);
  return wrap_pi(std::atan2(yb - ya, xb - xa));
}

EnuPose enu_pose(double lat, double lon, double heading_true_deg, double image_up_true_deg,
                 const std::array<double, 9>& cov_image, const std::optional<EnuOrigin>& origin) {
  require(std::isfinite(lat) && std::fabs(lat) <= 90 && std::isfinite(lon),
          "(" + fmt(lat) + ", " + fmt(lon) + ") is not a latitude / longitude");
  require(cov_image[8] >= 0, "heading variance " + fmt(cov_image[8]) + " is negative");
  EnuPose p;
  if (origin) {
    const GeographicLib::LocalCartesian lc(origin->lat, origin->lon, origin->height);
    double z = 0;
    lc.Forward(lat, lon, origin->height, p.x_m, p.y_m, z);
    p.frame = "local:" + fmt(origin->lat) + "," + fmt(origin->lon) + "," + fmt(origin->height);
  } else {
    const UtmPoint u = utm_of(lat, lon);
    p.x_m = u.x, p.y_m = u.y;
    p.frame = "utm:" + std::to_string(u.zone) + (u.northern ? "N" : "S");
  }
  p.yaw_rad = enu_yaw_of_heading(lat, lon, heading_true_deg, origin);
  // J = d(x, y, yaw) / d(image x, image y, heading): image right / down as frame vectors (the
  // columns of its 2x2 block; up is at yaw a, right at a - 90 deg, down at a + 180 deg), and
  // yaw = const - heading. The covariance is J C J^T.
  const double a = enu_yaw_of_heading(lat, lon, image_up_true_deg, origin);
  const double j[3][3] = {{std::sin(a), -std::cos(a), 0}, {-std::cos(a), -std::sin(a), 0}, {0, 0, -1}};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      double s = 0;
      for (int k = 0; k < 3; ++k)
        for (int l = 0; l < 3; ++l) s += j[r][k] * cov_image[static_cast<std::size_t>(k * 3 + l)] * j[c][l];
      p.covariance[static_cast<std::size_t>(r * 3 + c)] = s;
    }
  return p;
}

EnuOrigin parse_enu_origin_arg(const std::string& arg) {
  const std::string what = "--enu-origin \"" + arg + "\": ";
  std::string lat_lon = arg;
  EnuOrigin o;
  const std::size_t first = arg.find(','), last = arg.rfind(',');
  if (first != std::string::npos && last != first) {
    lat_lon = arg.substr(0, last);
    const std::string h = arg.substr(last + 1);
    char* end = nullptr;
    o.height = std::strtod(h.c_str(), &end);
    if (h.empty() || *end != '\0' || !std::isfinite(o.height))
      throw Error(what + "height \"" + h + "\" is not a number (expected LAT,LON[,H])");
  }
  try {
    std::tie(o.lat, o.lon) = parse_lat_lon_arg(lat_lon);
  } catch (const Error& e) {
    throw Error(what + e.what());
  }
  return o;
}

}  // namespace ccvpe

// A pose in the metric frame a localization stack takes (ROS REP-103/105):
// x east, y north, yaw counter-clockwise from the frame's x axis, with a 3x3
// covariance over (x, y, yaw).
//
// Frames:
// - UTM (default): the standard UTM zone of the point (GeographicLib
//   UTMUPS::StandardZone; the Norway / Svalbard exceptions included), x =
//   easting, y = northing in metres, frame name "utm:16N" / "utm:33S". x is
//   grid east, so yaw is measured from grid east: yaw = pi/2 - (heading_true
//   - gamma) with gamma the UTM meridian convergence at the point. Polar
//   points (UPS) are refused.
// - Local tangent plane at an origin (GeographicLib LocalCartesian, WGS 84):
//   x east, y north, z up at the origin; frame "local:LAT,LON,H". The point
//   is placed at the origin's height (z is not estimated). Yaw is measured
//   from the plane's x axis: the true heading is turned into the plane by
//   projecting a 1 m geodesic step from the point along it.
// yaw_rad is in (-pi, pi].
//
// Covariance: the image-axes covariance over (x right m, y down m, heading
// clockwise rad) turned into the frame: the position block rotated, the
// heading's terms negated into yaw's (counter-clockwise).
#pragma once

#include <array>
#include <optional>
#include <string>

namespace ccvpe {

struct EnuOrigin {
  double lat = 0, lon = 0, height = 0;  // degrees WGS 84, metres above the ellipsoid
};

struct EnuPose {
  std::string frame;  // "utm:16N" or "local:52,4.36,0"
  double x_m = 0, y_m = 0;
  double yaw_rad = 0;  // (-pi, pi], counter-clockwise from the frame's x axis
  std::array<double, 9> covariance{};  // row-major 3x3 over (x, y, yaw): m^2, m*rad, rad^2
};

// The pose of a point in the frame (UTM when origin is empty).
// lat / lon: degrees WGS 84; heading_true_deg: clockwise from true north.
// image_up_true_deg: bearing of the image's up axis, clockwise from true north
// at the point (GeoPose::heading_true_deg of an image heading of 0), which
// turns cov_image (3x3 row-major over image x right m, y down m, heading
// clockwise rad) into the frame; its heading variance >= 0. Errors
// (ccvpe::Error) name the bad value.
EnuPose enu_pose(double lat, double lon, double heading_true_deg, double image_up_true_deg,
                 const std::array<double, 9>& cov_image, const std::optional<EnuOrigin>& origin = std::nullopt);

// Yaw (REP-103, radians in (-pi, pi]) of a true heading at the point in the
// frame (UTM when origin is empty).
double enu_yaw_of_heading(double lat, double lon, double heading_true_deg, const std::optional<EnuOrigin>& origin);

// "LAT,LON[,H]" (|lat| <= 90, |lon| <= 180, H metres, default 0); errors name
// --enu-origin.
EnuOrigin parse_enu_origin_arg(const std::string& arg);

}  // namespace ccvpe

#include "ccvpe/pose.hpp"

#include <algorithm>
#include <cmath>

#include "ccvpe/error.hpp"

namespace ccvpe {
double native_angle_deg(double c, double s) { return wrap360(std::atan2(s, c) * 180.0 / kPi); }

// Evaluated as (sign * theta + fov / 2) + offset: the reference's order,
// -theta + fov / 2 - 180, so the headings keep every bit.
double heading_from_native(const ModelConfig& cfg, double theta, double fov) {
  const AngleConventionSpec& a = angle_convention_spec(cfg.angle_convention);
  return wrap360(a.sign * theta + (a.offset_half_fov ? fov / 2.0 : 0.0) + a.offset_deg);
}

double channel_heading(const ModelConfig& cfg, double heading, double fov) {
  const AngleConventionSpec& a = angle_convention_spec(cfg.angle_convention);
  return wrap360(heading - ((a.offset_half_fov ? fov / 2.0 : 0.0) + a.offset_deg));
}

int orientation_channel(const ModelConfig& cfg, double h) {
  const int r = cfg.orientations;
  const long c = std::lrint(std::nearbyint(cfg.orientation_channel_sign * h * r / 360.0));
  return static_cast<int>(((c % r) + r) % r);
}

std::vector<int> prior_channels(const ModelConfig& cfg, double heading, double halfwidth, double fov) {
  if (!(halfwidth >= 0.0) || !std::isfinite(heading))
    throw Error("heading prior: need a finite heading and a half-width >= 0, got " + std::to_string(heading) +
                " +- " + std::to_string(halfwidth));
  const int r = cfg.orientations;
  const int n = static_cast<int>(halfwidth / (360.0 / r));
  const int r0 = orientation_channel(cfg, channel_heading(cfg, heading, fov));
  std::vector<int> out;
  for (int d = -std::min(n, r); d <= std::min(n, r); ++d) out.push_back(((r0 + d) % r + r) % r);
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace ccvpe

// Angle conventions of the three model families (docs/reference.md sections 1, 6, 7).
//
// "Heading" in this library is always degrees clockwise from aerial-image up
// of the ground image's centre (its camera axis; for a panorama, its centre
// column), in [0, 360). "Native angle" is what the orientation field encodes:
// atan2(sin, cos) in [0, 360), whose meaning differs per family.
#pragma once

#include <vector>

#include "ccvpe/angles.hpp"
#include "ccvpe/family.hpp"

namespace ccvpe {

// atan2(sin, cos) in degrees, in [0, 360).
double native_angle_deg(double cos_value, double sin_value);

// Native angle -> heading of the ground image's centre. fov_deg is the field
// of view of the ground input (360 for a full panorama; VIGOR only).
// VIGOR: h_pano = -theta; a crop of the first F degrees has its centre at
// h_pano + F/2 - 180. KITTI / Oxford: h = theta.
double heading_from_native(const ModelConfig& config, double native_deg, double fov_deg = 360.0);

// The inverse: heading of the ground image's centre -> heading the
// orientation channels are indexed by (VIGOR: of the panorama centre).
double channel_heading(const ModelConfig& config, double heading_deg, double fov_deg = 360.0);

// Orientation channel of a channel heading h: round(sign * h * R / 360) mod R,
// rounding half to even as Python's round() does.
int orientation_channel(const ModelConfig& config, double channel_heading_deg);

// Channels kept for a heading prior h0 +- halfwidth: r0 + {-n..n} mod R with
// n = int(halfwidth / (360 / R)), r0 = orientation_channel(channel_heading(h0)).
// Sorted, without duplicates (all R when the window covers the circle).
std::vector<int> prior_channels(const ModelConfig& config, double heading_deg, double halfwidth_deg,
                                double fov_deg = 360.0);

}  // namespace ccvpe

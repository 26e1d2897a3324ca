// Angles: pi, degrees to radians, and wrapping, for every layer.
#pragma once

namespace ccvpe {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadPerDeg = kPi / 180.0;

// deg wrapped into [0, 360).
double wrap360(double deg);

}  // namespace ccvpe

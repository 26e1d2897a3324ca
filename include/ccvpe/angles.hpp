// Angles: pi, degrees to radians, and wrapping, for every layer.
#pragma once

#include <cmath>

namespace ccvpe {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadPerDeg = kPi / 180.0;

// deg wrapped into [0, 360).
double wrap360(double deg);

// Python's float `a % b` for b > 0 (the reference's arithmetic, kept where
// its results must be reproduced to the bit): in [0, b), and b itself when a
// is a tiny negative number whose sum with b rounds up.
inline double python_mod(double a, double b) {
  const double m = std::fmod(a, b);
  return m < 0 ? m + b : m == 0 ? 0.0 : m;
}

}  // namespace ccvpe

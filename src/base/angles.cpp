#include "ccvpe/angles.hpp"

namespace ccvpe {

double wrap360(double deg) {
  double r = std::fmod(deg, 360.0);
  if (r < 0) r += 360.0;
  return r >= 360.0 ? 0.0 : r;
}

}  // namespace ccvpe

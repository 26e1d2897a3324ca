// ccvpe-map-bench MAP LAT LON [EXTENT_M [RUNS]]: the time GeoRaster::crop_around
// takes on MAP (a tiled GeoTIFF, say), median of RUNS (<= 25) runs at distinct
// fixes on a 5 x 5 grid of ~100 m steps around (LAT, LON), so that each run
// reads blocks no earlier run read (cold in GDAL's cache; the OS page cache
// is warm), after one warm-up fix between them. Prints the median and the
// fastest / slowest run in ms.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/maps.hpp"

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: ccvpe-map-bench MAP LAT LON [EXTENT_M [RUNS]]\n");
    return 2;
  }
  try {
    const double lat = std::atof(argv[2]), lon = std::atof(argv[3]);
    const double extent = argc > 4 ? std::atof(argv[4]) : 72.479;
    const int runs = std::min(argc > 5 ? std::atoi(argv[5]) : 25, 25);
    const ccvpe::GeoRaster map = ccvpe::GeoRaster::open(argv[1]);
    std::vector<double> ms;
    for (int r = -1; r < runs; ++r) {
      // ~100 m steps (1e-3 deg is ~111 m of latitude); the warm-up half a step off
      const double dlat = r < 0 ? 4.5e-4 : (r % 5 - 2) * 9e-4, dlon = r < 0 ? 4.5e-4 : (r / 5 - 2) * 1.2e-3;
      const auto t0 = std::chrono::steady_clock::now();
      const ccvpe::RasterCrop c = map.crop_around(lat + dlat, lon + dlon, extent);
      const double t = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (r >= 0) ms.push_back(t);
      if (r == -1)
        std::printf("%s: crop %d x %d px (%s)\n", map.describe().c_str(), c.image.cols, c.image.rows,
                    c.describe.c_str());
    }
    std::sort(ms.begin(), ms.end());
    std::printf("crop_around: median %.2f ms, min %.2f ms, max %.2f ms over %d runs\n", ms[ms.size() / 2], ms.front(),
                ms.back(), runs);
  } catch (const ccvpe::Error& e) {
    std::fprintf(stderr, "ccvpe-map-bench: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

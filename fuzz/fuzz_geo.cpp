// The geo text inputs. The first byte picks the parser, the rest is its
// input: 0 read_world_file (as a file, see memfd.hpp) and the UTM reference
// built from it, 1 parse_geo_tile_arg, 2 parse_lat_lon_arg,
// 3 parse_utm_zone_arg. A reference that parses is then used once.
#include <string>

#include "ccvpe/error.hpp"
#include "ccvpe/geo.hpp"
#include "memfd.hpp"

namespace {

void use(const ccvpe::GeoReference& r) {
  const ccvpe::GeoPose p = r.pose_at(r.width() / 2.0, r.height() / 2.0, 10.0);
  (void)r.pixel_of(p.lat, p.lon);
  (void)r.describe();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  try {
    switch (data[0] % 4) {
      case 0: {
        const MemFile file(data + 1, size - 1);
        const ccvpe::WorldFile w = ccvpe::read_world_file(file.path());
        use(ccvpe::GeoReference::world_file(w, 32, true, 640, 480));
        break;
      }
      case 1: use(ccvpe::parse_geo_tile_arg(text, 512, 512)); break;
      case 2: (void)ccvpe::parse_lat_lon_arg(text); break;
      default: (void)ccvpe::parse_utm_zone_arg(text); break;
    }
  } catch (const ccvpe::Error&) {
  }
  return 0;
}

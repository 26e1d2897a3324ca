// consumer MODEL GROUND AERIAL: one estimate through the installed library,
// then two frames of a ccvpe::Localizer over AERIAL as a geo tile.
#include <cstdio>
#include <exception>

#include "ccvpe/image_io.hpp"
#include "ccvpe/isa.hpp"
#include "ccvpe/localizer.hpp"
#include "ccvpe/model.hpp"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: consumer MODEL GROUND AERIAL\n");
    return 2;
  }
  try {
    const ccvpe::Model model = ccvpe::Model::load(argv[1]);
    const cv::Mat ground = ccvpe::read_image(argv[2]), aerial = ccvpe::read_image(argv[3]);
    const ccvpe::Estimate e = model.estimate(ccvpe::view_of(ground), ccvpe::view_of(aerial));
    std::printf("isa %s cell %d %d heading %.3f\n", ccvpe::isa_name(ccvpe::active_isa()), e.row, e.col, e.heading_deg);

    ccvpe::MapSourceOptions map;
    map.geo_tile = "40.75,-73.99,19";  // VIGOR's 72.5 m are 320 px of it
    ccvpe::Localizer localizer(model, ccvpe::MapSource::open(argv[3], map));
    ccvpe::FrameReport r;
    for (int k = 0; k < 2; ++k) {
      ccvpe::LocalizerFrame f;
      f.timestamp = 0.5 * k, f.lat = 40.75, f.lon = -73.99 + 1e-5 * k;
      r = localizer.step(ccvpe::view_of(ground), f);
    }
    std::printf("track frames %d status %s lat %.6f\n", localizer.frames(), ccvpe::status_name(r.filtered.status),
                r.filtered_pose.point.geo.lat);
    return 0;
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "consumer: %s\n", ex.what());
    return 1;
  }
}

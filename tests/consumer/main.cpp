// consumer MODEL GROUND AERIAL: one estimate through the installed library.
#include <cstdio>
#include <exception>

#include "ccvpe/image_io.hpp"
#include "ccvpe/isa.hpp"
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
    return 0;
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "consumer: %s\n", ex.what());
    return 1;
  }
}

// Heading and orientation-prior conventions per family, from the derivation
// in docs/reference.md (sections 1, 6, 7), with numbers worked out by hand.
#include <catch2/catch.hpp>

#include "ccvpe/pose.hpp"

using namespace ccvpe;

TEST_CASE("pose: native angle is atan2(sin, cos) from 0 up to 360", "[pose]") {
  CHECK(native_angle_deg(1, 0) == Approx(0));
  CHECK(native_angle_deg(0, 1) == Approx(90));
  CHECK(native_angle_deg(-1, 0) == Approx(180));
  CHECK(native_angle_deg(0, -1) == Approx(270));
  // The golden vigor-pano decode: cos -0.32183, sin 0.94680 -> 108.7736 deg.
  CHECK(native_angle_deg(-0.3218297064304352, 0.9467975497245789) == Approx(108.77361392217615).margin(1e-9));
}

TEST_CASE("pose: VIGOR heading is minus the native angle, of the panorama centre", "[pose]") {
  const ModelConfig vigor = default_config(Family::Vigor);
  CHECK(heading_from_native(vigor, 0) == Approx(0));
  CHECK(heading_from_native(vigor, 90) == Approx(270));  // 90 ccw = 270 cw
  CHECK(heading_from_native(vigor, 108.77361392217615) == Approx(251.22638607782385));
  // A crop of the first F degrees: its centre is F/2 - 180 clockwise of the panorama centre.
  CHECK(heading_from_native(vigor, 0, 90) == Approx(360 - 135));
  CHECK(heading_from_native(vigor, 90, 180) == Approx(180));  // 270 + 90 - 180
  // channel_heading undoes the crop offset
  CHECK(channel_heading(vigor, 225, 90) == Approx(0).margin(1e-12));
  CHECK(channel_heading(vigor, 10) == Approx(10));
}

TEST_CASE("pose: KITTI and Oxford headings are the native angle", "[pose]") {
  for (Family f : {Family::Kitti, Family::Oxford}) {
    const ModelConfig c = default_config(f);
    CHECK(heading_from_native(c, 0) == Approx(0));
    CHECK(heading_from_native(c, 99.2062023515333) == Approx(99.2062023515333));
    CHECK(heading_from_native(c, 359.5) == Approx(359.5));
    CHECK(channel_heading(c, 42) == Approx(42));
  }
}

TEST_CASE("pose: orientation channels follow each family's training labels", "[pose]") {
  const ModelConfig vigor = default_config(Family::Vigor), kitti = default_config(Family::Kitti),
                    oxford = default_config(Family::Oxford);
  // Table of docs/reference.md section 1.
  CHECK(orientation_channel(vigor, 36) == 2);
  CHECK(orientation_channel(vigor, 350) == 19);  // round(19.44)
  CHECK(orientation_channel(vigor, -18) == 19);
  CHECK(orientation_channel(kitti, 22.5) == 15);  // round(-1) mod 16
  CHECK(orientation_channel(kitti, 45) == 14);
  CHECK(orientation_channel(oxford, 54) == 3);
  // At bin centres they equal the training label rules of docs/reference.md section 6:
  // VIGOR (20 - int(theta / 18)) mod 20 for the ccw angle theta = -h,
  // KITTI (16 - int(h / 22.5)) mod 16, Oxford int(h / 18).
  for (int b = 0; b < 20; ++b) {
    const double h = b * 18.0;
    const double theta = std::fmod(360.0 - h, 360.0);
    CHECK(orientation_channel(vigor, h) == (20 - static_cast<int>(theta / 18)) % 20);
    CHECK(orientation_channel(oxford, h) == static_cast<int>(h / 18));
  }
  for (int b = 0; b < 16; ++b) {
    const double h = b * 22.5;
    CHECK(orientation_channel(kitti, h) == (16 - static_cast<int>(h / 22.5)) % 16);
  }
}

TEST_CASE("pose: heading prior keeps r0 + {-n..n} mod R", "[pose]") {
  const ModelConfig vigor = default_config(Family::Vigor), kitti = default_config(Family::Kitti);
  // The reference's own use: h0 = 0, north-aligned panorama.
  CHECK(prior_channels(vigor, 0, 36) == std::vector<int>{0, 1, 2, 18, 19});
  CHECK(prior_channels(vigor, 0, 35.9) == std::vector<int>{0, 1, 19});  // n = int(35.9 / 18) = 1
  CHECK(prior_channels(kitti, 0, 45) == std::vector<int>{0, 1, 2, 14, 15});
  CHECK(prior_channels(kitti, 90, 0) == std::vector<int>{12});  // round(-4) mod 16
  CHECK(prior_channels(vigor, 90, 0) == std::vector<int>{5});
  // A crop: the prior is on the crop centre, channels index the panorama centre.
  CHECK(prior_channels(vigor, 225, 0, 90) == std::vector<int>{0});
  CHECK(prior_channels(vigor, 0, 180).size() == 20);
  CHECK_THROWS(prior_channels(vigor, 0, -1));
}

// The Pillow-exact transforms (image_transform.hpp) against Pillow 9.4's own
// outputs, saved by tests/support/make_pillow_transforms.py in
// tests/data/pillow_transforms: every byte equal, else the first pixel that
// differs is named.
#include <catch2/catch.hpp>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ccvpe/image_io.hpp"
#include "ccvpe/image_transform.hpp"

namespace {

const std::string kDir = std::string(CCVPE_TEST_DATA) + "/pillow_transforms/";

ccvpe::RgbImage load(const std::string& name) { return ccvpe::to_rgb(ccvpe::view_of(ccvpe::read_image(kDir + name))); }

// Tile k of an image of side-by-side tiles of width w.
ccvpe::RgbImage tile(const ccvpe::RgbImage& strip, int w, int k) {
  ccvpe::RgbImage t;
  t.width = w;
  t.height = strip.height;
  for (int y = 0; y < strip.height; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) t.data.push_back(strip.at(y, k * w + x, c));
  return t;
}

// "" when equal; else the size or the first pixel that differs.
std::string difference(const ccvpe::RgbImage& got, const ccvpe::RgbImage& want) {
  if (got.width != want.width || got.height != want.height)
    return "size " + std::to_string(got.width) + "x" + std::to_string(got.height) + " != " +
           std::to_string(want.width) + "x" + std::to_string(want.height);
  for (int y = 0; y < want.height; ++y)
    for (int x = 0; x < want.width; ++x)
      for (int c = 0; c < 3; ++c)
        if (got.at(y, x, c) != want.at(y, x, c))
          return "first difference at (y " + std::to_string(y) + ", x " + std::to_string(x) + ", c " +
                 std::to_string(c) + "): " + std::to_string(got.at(y, x, c)) + " != Pillow's " +
                 std::to_string(want.at(y, x, c));
  return "";
}

struct Cases {
  std::vector<double> angles;
  std::vector<std::pair<double, double>> shifts;
  std::vector<std::pair<int, int>> sizes;
  ccvpe::KittiTestAerial kitti;
};

Cases read_cases() {
  std::ifstream in(kDir + "cases.txt");
  REQUIRE(in);
  Cases c;
  std::string line, word;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    s >> word;
    if (word == "angles") {
      for (std::string t; s >> t;) c.angles.push_back(std::stod(t));
    } else if (word == "shifts") {
      for (std::string t; s >> t;) {
        const auto comma = t.find(',');
        c.shifts.emplace_back(std::stod(t.substr(0, comma)), std::stod(t.substr(comma + 1)));
      }
    } else if (word == "size") {
      int w, h;
      s >> w >> h;
      c.sizes.emplace_back(w, h);
    } else if (word == "kitti") {
      auto& k = c.kitti;
      std::string t[6];
      for (auto& x : t) s >> x;
      k.heading_rotation_deg = std::stod(t[0]), k.align_dx = std::stod(t[1]), k.align_dy = std::stod(t[2]);
      k.shift_dx = std::stod(t[3]), k.shift_dy = std::stod(t[4]), k.test_rotation_deg = std::stod(t[5]);
      s >> k.crop_size;
    }
  }
  REQUIRE(c.angles.size() >= 10);
  REQUIRE(c.shifts.size() >= 5);
  REQUIRE(c.sizes.size() >= 3);
  return c;
}

}  // namespace

TEST_CASE("rotate_pil equals Pillow's Image.rotate on every size and angle", "[image_transform]") {
  const Cases c = read_cases();
  for (const auto& [w, h] : c.sizes) {
    const std::string size = std::to_string(w) + "x" + std::to_string(h);
    const ccvpe::RgbImage src = load("src_" + size + ".png"), strip = load("rotate_" + size + ".png");
    REQUIRE(strip.width == w * static_cast<int>(c.angles.size()));
    for (std::size_t k = 0; k < c.angles.size(); ++k) {
      INFO(size << ", angle " << c.angles[k]);
      CHECK(difference(ccvpe::rotate_pil(src, c.angles[k]), tile(strip, w, static_cast<int>(k))) == "");
    }
  }
}

TEST_CASE("translate_bilinear_pil equals Pillow's AFFINE BILINEAR transform on every size and shift",
          "[image_transform]") {
  const Cases c = read_cases();
  for (const auto& [w, h] : c.sizes) {
    const std::string size = std::to_string(w) + "x" + std::to_string(h);
    const ccvpe::RgbImage src = load("src_" + size + ".png"), strip = load("translate_" + size + ".png");
    for (std::size_t k = 0; k < c.shifts.size(); ++k) {
      INFO(size << ", shift " << c.shifts[k].first << ", " << c.shifts[k].second);
      CHECK(difference(ccvpe::translate_bilinear_pil(src, c.shifts[k].first, c.shifts[k].second),
                       tile(strip, w, static_cast<int>(k))) == "");
    }
  }
}

TEST_CASE("kitti_test_aerial equals SatGrdDatasetTest's chain of Pillow transforms", "[image_transform]") {
  const Cases c = read_cases();
  const cv::Mat src = ccvpe::read_image(kDir + "src_kitti.png");
  CHECK(difference(ccvpe::kitti_test_aerial(ccvpe::view_of(src), c.kitti), load("kitti.png")) == "");
}

TEST_CASE("center_crop_tv rounds halves to even and refuses crops larger than the image", "[image_transform]") {
  ccvpe::RgbImage img;
  img.width = 7, img.height = 4;
  for (int i = 0; i < 7 * 4 * 3; ++i) img.data.push_back(static_cast<uint8_t>(i));
  // (7 - 2) / 2 = 2.5 -> 2 and (4 - 2) / 2 = 1: pixel (1, 2) is the corner.
  const ccvpe::RgbImage crop = ccvpe::center_crop_tv(img, 2);
  CHECK(crop.at(0, 0, 0) == img.at(1, 2, 0));
  CHECK(crop.at(1, 1, 2) == img.at(2, 3, 2));
  ccvpe::RgbImage wide = img;
  wide.width = 4, wide.height = 7;
  // (4 - 1) / 2 = 1.5 -> 2 (even), (7 - 1) / 2 = 3.
  CHECK(ccvpe::center_crop_tv(wide, 1).at(0, 0, 1) == wide.at(3, 2, 1));
  CHECK_THROWS_WITH(ccvpe::center_crop_tv(img, 5), Catch::Contains("do not fit"));
  CHECK_THROWS_WITH(ccvpe::rotate_pil(img, std::nan("")), Catch::Contains("not finite"));
}

// Pillow-exact geometric transforms of 8-bit RGB images, as the reference's
// KITTI test loader (CCVPE datasets.py SatGrdDatasetTest) turns and shifts
// each satellite image: Image.rotate with its defaults, Image.transform with
// a translation and BILINEAR, torchvision's center_crop. Bit for bit equal
// to Pillow 9.4 (tests/test_image_transform.cpp holds Pillow's own outputs).
// Pixels the source does not cover are black, as Pillow fills them.
#pragma once

#include <array>

#include "ccvpe/preprocess.hpp"

namespace ccvpe {

// Image.rotate(angle_deg): counter-clockwise as seen, about (w / 2, h / 2),
// nearest neighbour, same size. Pillow's shortcuts too: angles that are 0 or
// 180 modulo 360 (and 90, 270 for a square image) are exact transposes.
RgbImage rotate_pil(const RgbImage& image, double angle_deg);

// The geometry of rotate_pil(angle_deg) on a width x height image, with the
// matrix Pillow rounds (cos and sin to 15 decimals): a point (u, v) of the
// turned image (pixels, (0, 0) the top-left corner) shows the source's point
// to_source(u, v); to_turned is its inverse. A direction's angle clockwise
// from image up is angle_deg less in the turned image.
struct PilRotation {
  std::array<double, 6> m{1, 0, 0, 0, 1, 0};  // source = (m0 u + m1 v + m2, m3 u + m4 v + m5)
  double angle_deg = 0;                        // counter-clockwise, as given
  std::array<double, 2> to_source(double u, double v) const;
  std::array<double, 2> to_turned(double u, double v) const;
};
PilRotation rotation_pil(double angle_deg, int width, int height);

// Image.transform(size, AFFINE, (1, 0, dx, 0, 1, dy), BILINEAR): output
// pixel centre (x + 0.5, y + 0.5) samples the input at (x + 0.5 + dx,
// y + 0.5 + dy), so the content moves by (-dx, -dy).
RgbImage translate_bilinear_pil(const RgbImage& image, double dx, double dy);

// torchvision.transforms.functional.center_crop(image, size) for a size
// within both sides (ccvpe::Error otherwise): the top-left corner at
// (round((w - size) / 2), round((h - size) / 2)), halves to even.
RgbImage center_crop_tv(const RgbImage& image, int size);

// The aerial image SatGrdDatasetTest gives the network, from a north-up
// satellite image centred on the GPS fix:
//   rotate_pil(heading_rotation_deg)             vehicle heading to the east
//   translate_bilinear_pil(align_dx, align_dy)   camera, not GPS, at the centre
//   translate_bilinear_pil(shift_dx, shift_dy)   the test file's shift
//   rotate_pil(test_rotation_deg)                the test file's rotation
//   center_crop_tv(crop_size)
// The parameters are the reference's own numbers (ccvpe-lists kitti
// --help gives their formulas); they travel in PAIRS.csv's kitti_* columns.
struct KittiTestAerial {
  double heading_rotation_deg = 0;
  double align_dx = 0, align_dy = 0;
  double shift_dx = 0, shift_dy = 0;
  double test_rotation_deg = 0;
  int crop_size = 512;
};
RgbImage kitti_test_aerial(const ImageView& satmap, const KittiTestAerial& steps);

}  // namespace ccvpe

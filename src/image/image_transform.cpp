// Pillow's geometry (Image.rotate, Image.transform AFFINE) re-derived from its
// documented behaviour and checked bit for bit against Pillow 9.4 on a grid of
// sizes and angles (tests/test_image_transform.cpp). Compiled with
// -ffp-contract=off: every product and sum rounds as Python's and Pillow's do.
#include "ccvpe/image_transform.hpp"

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"

namespace ccvpe {
namespace {

RgbImage blank(int w, int h) {
  RgbImage out;
  out.width = w;
  out.height = h;
  out.data.assign(static_cast<std::size_t>(w) * h * 3, 0);
  return out;
}

void copy_pixel(const RgbImage& in, int xi, int yi, RgbImage& out, int xo, int yo) {
  const uint8_t* s = &in.data[(static_cast<std::size_t>(yi) * in.width + xi) * 3];
  uint8_t* d = &out.data[(static_cast<std::size_t>(yo) * out.width + xo) * 3];
  d[0] = s[0], d[1] = s[1], d[2] = s[2];
}

// Python's round(x, 15): correctly rounded to 15 decimals, ties to even.
double round15(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.15f", x);
  return std::strtod(buf, nullptr);
}

// Pillow's FLOOR: truncation for positives, floor for negatives.
int pil_floor(double v) { return v < 0.0 ? static_cast<int>(std::floor(v)) : static_cast<int>(v); }
// Pillow's COORD: -1 for every negative.
int pil_coord(double v) { return v < 0.0 ? -1 : static_cast<int>(v); }

// out(x, y) = in(a0 x' + a1 y' + a2, a3 x' + a4 y' + a5) at pixel centres
// x' = x + 0.5, nearest neighbour: Pillow's three engines for it.
RgbImage affine_nearest(const RgbImage& in, const std::array<double, 6>& a) {
  const int w = in.width, h = in.height;
  RgbImage out = blank(w, h);
  if (a[1] == 0 && a[3] == 0) {  // a scaling: per-axis tables
    double yo = a[5] + a[4] * 0.5;
    for (int y = 0; y < h; ++y, yo += a[4]) {
      const int yi = pil_coord(yo);
      if (yi < 0 || yi >= h) continue;
      double xo = a[2] + a[0] * 0.5;
      for (int x = 0; x < w; ++x, xo += a[0]) {
        const int xi = pil_coord(xo);
        if (xi >= 0 && xi < w) copy_pixel(in, xi, yi, out, x, y);
      }
    }
    return out;
  }
  auto fits = [&](int x, int y) {
    return std::fabs(x * a[0] + y * a[1] + a[2]) < 32768.0 && std::fabs(x * a[3] + y * a[4] + a[5]) < 32768.0;
  };
  if (fits(0, 0) && fits(w, h) && fits(0, h) && fits(w, 0)) {  // 16.16 fixed point
    auto fix = [](double v) { return pil_floor(v * 65536.0 + 0.5); };
    const int a0 = fix(a[0]), a1 = fix(a[1]), a3 = fix(a[3]), a4 = fix(a[4]);
    int row_x = fix(a[2] + a[0] * 0.5 + a[1] * 0.5), row_y = fix(a[5] + a[3] * 0.5 + a[4] * 0.5);
    for (int y = 0; y < h; ++y, row_x += a1, row_y += a4) {
      int xx = row_x, yy = row_y;
      for (int x = 0; x < w; ++x, xx += a0, yy += a3) {
        const int xi = xx >> 16, yi = yy >> 16;  // arithmetic shifts: floors
        if (xi >= 0 && xi < w && yi >= 0 && yi < h) copy_pixel(in, xi, yi, out, x, y);
      }
    }
    return out;
  }
  double row_x = a[2] + a[1] * 0.5 + a[0] * 0.5, row_y = a[5] + a[4] * 0.5 + a[3] * 0.5;
  for (int y = 0; y < h; ++y, row_x += a[1], row_y += a[4]) {
    double xx = row_x, yy = row_y;
    for (int x = 0; x < w; ++x, xx += a[0], yy += a[3]) {
      const int xi = pil_coord(xx), yi = pil_coord(yy);
      if (xi >= 0 && xi < w && yi >= 0 && yi < h) copy_pixel(in, xi, yi, out, x, y);
    }
  }
  return out;
}

RgbImage rotate_quarter(const RgbImage& in, int quarters) {  // counter-clockwise, square or 180
  const int w = in.width, h = in.height;
  RgbImage out = blank(quarters == 2 ? w : h, quarters == 2 ? h : w);
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x) {
      if (quarters == 1) copy_pixel(in, w - 1 - y, x, out, x, y);
      else if (quarters == 2) copy_pixel(in, w - 1 - x, h - 1 - y, out, x, y);
      else copy_pixel(in, y, h - 1 - x, out, x, y);
    }
  return out;
}

}  // namespace

PilRotation rotation_pil(double angle_deg, int width, int height) {
  if (!std::isfinite(angle_deg)) throw Error("rotate: the angle is not finite");
  PilRotation p;
  p.angle_deg = angle_deg;
  const double angle = python_mod(angle_deg, 360.0);
  if (angle == 0) return p;  // Pillow copies
  const double cx = width / 2.0, cy = height / 2.0;
  const double r = -(angle * (kPi / 180.0));
  std::array<double, 6>& m = p.m;
  m = {round15(std::cos(r)), round15(std::sin(r)), 0.0, round15(-std::sin(r)), round15(std::cos(r)), 0.0};
  const double tx = m[0] * -cx + m[1] * -cy + m[2], ty = m[3] * -cx + m[4] * -cy + m[5];
  m[2] = tx + cx;
  m[5] = ty + cy;
  return p;
}

std::array<double, 2> PilRotation::to_source(double u, double v) const {
  return {m[0] * u + m[1] * v + m[2], m[3] * u + m[4] * v + m[5]};
}

std::array<double, 2> PilRotation::to_turned(double u, double v) const {
  const double det = m[0] * m[4] - m[1] * m[3];
  const double du = u - m[2], dv = v - m[5];
  return {(m[4] * du - m[1] * dv) / det, (m[0] * dv - m[3] * du) / det};
}

RgbImage rotate_pil(const RgbImage& image, double angle_deg) {
  const PilRotation p = rotation_pil(angle_deg, image.width, image.height);
  const double angle = python_mod(angle_deg, 360.0);
  if (angle == 0) return image;
  if (angle == 180) return rotate_quarter(image, 2);
  if ((angle == 90 || angle == 270) && image.width == image.height) return rotate_quarter(image, angle == 90 ? 1 : 3);
  return affine_nearest(image, p.m);
}

RgbImage translate_bilinear_pil(const RgbImage& in, double dx, double dy) {
  if (!std::isfinite(dx) || !std::isfinite(dy)) throw Error("translate: the shift is not finite");
  const int w = in.width, h = in.height;
  RgbImage out = blank(w, h);
  auto clip = [](int v, int n) { return v < 0 ? 0 : v < n ? v : n - 1; };
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double xin = x + 0.5, yin = y + 0.5;
      double xs = 1.0 * xin + 0.0 * yin + dx, ys = 0.0 * xin + 1.0 * yin + dy;
      if (xs < 0.0 || xs >= w || ys < 0.0 || ys >= h) continue;  // black
      xs -= 0.5;
      ys -= 0.5;
      const int x0 = pil_floor(xs), y0 = pil_floor(ys);
      const double fx = xs - x0, fy = ys - y0;
      const int c0 = clip(x0, w), c1 = clip(x0 + 1, w);
      const uint8_t* r0 = &in.data[static_cast<std::size_t>(clip(y0, h)) * w * 3];
      const uint8_t* r1 = y0 + 1 >= 0 && y0 + 1 < h ? &in.data[static_cast<std::size_t>(y0 + 1) * w * 3] : nullptr;
      uint8_t* d = &out.data[(static_cast<std::size_t>(y) * w + x) * 3];
      for (int c = 0; c < 3; ++c) {
        const int p = r0[c0 * 3 + c], q = r0[c1 * 3 + c];
        const double top = p + (q - p) * fx;
        double bottom = top;
        if (r1) {
          const int s = r1[c0 * 3 + c], t = r1[c1 * 3 + c];
          bottom = s + (t - s) * fx;
        }
        d[c] = static_cast<uint8_t>(top + (bottom - top) * fy);
      }
    }
  return out;
}

RgbImage center_crop_tv(const RgbImage& in, int size) {
  if (size < 1 || size > in.width || size > in.height)
    throw Error("center crop: " + std::to_string(size) + " pixels do not fit in a " + std::to_string(in.width) +
                " x " + std::to_string(in.height) + " image");
  const int left = static_cast<int>(std::nearbyint((in.width - size) / 2.0));
  const int top = static_cast<int>(std::nearbyint((in.height - size) / 2.0));
  RgbImage out = blank(size, size);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) copy_pixel(in, left + x, top + y, out, x, y);
  return out;
}

RgbImage kitti_test_aerial(const ImageView& satmap, const KittiTestAerial& s) {
  RgbImage img = rotate_pil(to_rgb(satmap), s.heading_rotation_deg);
  img = translate_bilinear_pil(img, s.align_dx, s.align_dy);
  img = translate_bilinear_pil(img, s.shift_dx, s.shift_dy);
  img = rotate_pil(img, s.test_rotation_deg);
  return center_crop_tv(img, s.crop_size);
}

}  // namespace ccvpe

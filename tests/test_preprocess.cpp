// Preprocessing (include/ccvpe/preprocess.hpp): Pillow-exact resize and
// torchvision normalisation against the golden network inputs and a naive
// re-implementation of docs/reference.md section 8.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"
#include "ccvpe/image_io.hpp"

using Catch::Matchers::Contains;
using ccvpe::ImageView;
using ccvpe::RgbImage;

namespace {

const std::string kGolden = std::string(CCVPE_TEST_DATA) + "/golden";

nlohmann::json read_case(const std::string& folder) {
  std::ifstream f(kGolden + "/" + folder + "/case.json");
  REQUIRE(f.good());
  return nlohmann::json::parse(f);
}

struct Diff {
  double max_abs = 0;
  int64_t first = -1;  // flat NCHW index of the first element beyond tolerance
  int64_t c = 0, y = 0, x = 0;
  float got = 0, want = 0;
  int64_t differing = 0;  // elements not bit-identical
};

// Compares an HWC tensor with a [1, 3, H, W] (NCHW) golden array.
Diff compare_nchw(const ccvpe::Tensor& hwc, const ccvpe::NpyArray& nchw, double tol) {
  REQUIRE(nchw.shape.size() == 4);
  REQUIRE(nchw.shape[0] == 1);
  REQUIRE(nchw.shape[1] == 3);
  REQUIRE(hwc.rank() == 3);
  REQUIRE(hwc.dim(0) == nchw.shape[2]);
  REQUIRE(hwc.dim(1) == nchw.shape[3]);
  REQUIRE(hwc.dim(2) == 3);
  const int64_t H = nchw.shape[2], W = nchw.shape[3];
  Diff d;
  for (int64_t c = 0; c < 3; ++c)
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < W; ++x) {
        const int64_t i = (c * H + y) * W + x;
        const float want = nchw.data[static_cast<std::size_t>(i)];
        const float got = hwc.at(y, x, c);
        const double e = std::abs(static_cast<double>(got) - want);
        d.max_abs = std::max(d.max_abs, e);
        if (got != want) ++d.differing;
        if (e > tol && d.first < 0) {
          d.first = i;
          d.c = c;
          d.y = y;
          d.x = x;
          d.got = got;
          d.want = want;
        }
      }
  return d;
}

std::string describe(const Diff& d) {
  std::ostringstream s;
  s.precision(9);
  s << "max |diff| " << d.max_abs << ", " << d.differing << " elements not bit-identical";
  if (d.first >= 0)
    s << "; first beyond tolerance at (C,H,W) = (" << d.c << "," << d.y << "," << d.x << "): got " << d.got
      << ", golden " << d.want;
  return s.str();
}

// ---- naive Pillow bilinear resize, straight from docs/reference.md section 8 ----------

struct NaiveTaps {
  int lo = 0;
  std::vector<int32_t> k;
};

std::vector<NaiveTaps> naive_coeffs(int in, int out) {
  std::vector<NaiveTaps> taps(static_cast<std::size_t>(out));
  const double scale = static_cast<double>(in) / out;
  const double fs = std::max(scale, 1.0);
  const double support = fs;
  for (int o = 0; o < out; ++o) {
    const double centre = (o + 0.5) * scale;
    const int lo = std::max(0, static_cast<int>(centre - support + 0.5));
    const int hi = std::min(in, static_cast<int>(centre + support + 0.5));
    std::vector<double> w;
    double sum = 0;
    for (int x = lo; x < hi; ++x) {
      // Pillow multiplies by 1/fs rather than dividing by fs (the same value
      // up to the last bit, which can matter for the rounding below).
      const double v = std::max(0.0, 1.0 - std::abs((x - centre + 0.5) * (1.0 / fs)));
      w.push_back(v);
      sum += v;
    }
    NaiveTaps& t = taps[static_cast<std::size_t>(o)];
    t.lo = lo;
    for (double v : w) {
      if (sum != 0) v /= sum;
      const double scaled = v * (1 << 22);
      t.k.push_back(static_cast<int32_t>(scaled < 0 ? scaled - 0.5 : scaled + 0.5));  // half away from zero
    }
  }
  return taps;
}

uint8_t naive_clamp(int64_t acc) {
  const int64_t v = acc >> 22;
  return static_cast<uint8_t>(std::min<int64_t>(255, std::max<int64_t>(0, v)));
}

// rgb: packed h x w x 3. Horizontal pass over every row, then vertical.
std::vector<uint8_t> naive_resize(const std::vector<uint8_t>& rgb, int w, int h, int ow, int oh) {
  std::vector<uint8_t> cur = rgb;
  int cw = w;
  if (ow != w) {
    const auto taps = naive_coeffs(w, ow);
    std::vector<uint8_t> next(static_cast<std::size_t>(ow) * h * 3);
    for (int y = 0; y < h; ++y)
      for (int o = 0; o < ow; ++o)
        for (int c = 0; c < 3; ++c) {
          const NaiveTaps& t = taps[static_cast<std::size_t>(o)];
          int64_t acc = 1 << 21;
          for (std::size_t j = 0; j < t.k.size(); ++j)
            acc += static_cast<int64_t>(cur[(static_cast<std::size_t>(y) * cw + t.lo + j) * 3 + c]) * t.k[j];
          next[(static_cast<std::size_t>(y) * ow + o) * 3 + c] = naive_clamp(acc);
        }
    cur.swap(next);
    cw = ow;
  }
  if (oh != h) {
    const auto taps = naive_coeffs(h, oh);
    std::vector<uint8_t> next(static_cast<std::size_t>(cw) * oh * 3);
    for (int o = 0; o < oh; ++o)
      for (int x = 0; x < cw; ++x)
        for (int c = 0; c < 3; ++c) {
          const NaiveTaps& t = taps[static_cast<std::size_t>(o)];
          int64_t acc = 1 << 21;
          for (std::size_t j = 0; j < t.k.size(); ++j)
            acc += static_cast<int64_t>(cur[((t.lo + j) * cw + x) * 3 + c]) * t.k[j];
          next[(static_cast<std::size_t>(o) * cw + x) * 3 + c] = naive_clamp(acc);
        }
    cur.swap(next);
  }
  return cur;
}

// Deterministic pseudo-random bytes with some smooth structure.
std::vector<uint8_t> test_pattern(std::size_t n, uint32_t seed) {
  std::vector<uint8_t> v(n);
  uint32_t s = seed * 2654435761u + 1;
  for (std::size_t i = 0; i < n; ++i) {
    s = s * 1664525u + 1013904223u;
    const uint32_t noise = s >> 24;
    v[i] = static_cast<uint8_t>((i % 7 == 0) ? (i * 37 / 11) & 0xFF : noise);
  }
  return v;
}

// The source as stored in some layout: rgb packed -> channels/order/stride.
struct Layout {
  int channels;
  ImageView::ChannelOrder order;
  int pad;  // extra bytes per row
  const char* name;
};

struct Stored {
  std::vector<uint8_t> bytes;
  std::vector<uint8_t> rgb;  // what the layout means as packed RGB
  ImageView view;
};

Stored store(int w, int h, const Layout& L, uint32_t seed) {
  Stored s;
  const std::size_t stride = static_cast<std::size_t>(w) * L.channels + L.pad;
  s.bytes = test_pattern(stride * h, seed);
  s.rgb.resize(static_cast<std::size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const uint8_t* p = &s.bytes[y * stride + static_cast<std::size_t>(x) * L.channels];
      uint8_t* q = &s.rgb[(static_cast<std::size_t>(y) * w + x) * 3];
      if (L.channels == 1) {
        q[0] = q[1] = q[2] = p[0];
      } else if (L.order == ImageView::ChannelOrder::BGR) {
        q[0] = p[2], q[1] = p[1], q[2] = p[0];
      } else {
        q[0] = p[0], q[1] = p[1], q[2] = p[2];
      }
    }
  s.view = ImageView{s.bytes.data(), w, h, static_cast<std::ptrdiff_t>(stride), L.channels, L.order};
  return s;
}

cv::Mat to_rgb_mat(const cv::Mat& bgr) {
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

}  // namespace

TEST_CASE("preprocess: golden network inputs from ground.png and aerial.png", "[preprocess][golden]") {
  for (const char* folder : {"vigor-pano", "kitti", "oxford"}) {
    const nlohmann::json c = read_case(folder);
    struct Input {
      const char* png;
      const char* npy;
      const char* size_key;
    };
    for (const Input& in : {Input{"ground.png", "ground_input.npy", "ground_resize_hw"},
                            Input{"aerial.png", "aerial_input.npy", "aerial_resize_hw"}}) {
      const std::string dir = kGolden + "/" + folder + "/";
      const int h = c.at(in.size_key).at(0).get<int>();
      const int w = c.at(in.size_key).at(1).get<int>();
      const cv::Mat image = ccvpe::read_image(dir + in.png);
      const ccvpe::Tensor t = ccvpe::preprocess(image, h, w, ccvpe::kImageNetMean, ccvpe::kImageNetStd);
      const ccvpe::NpyArray golden = ccvpe::read_npy(dir + in.npy);
      REQUIRE(golden.shape == ccvpe::Shape{1, 3, h, w});
      const Diff d = compare_nchw(t, golden, 1e-6);
      INFO(folder << "/" << in.png << " " << image.cols << "x" << image.rows << " -> " << w << "x" << h << ": "
                  << describe(d));
      CHECK(d.first < 0);
      CHECK(d.max_abs <= 1e-6);
    }
  }
}

TEST_CASE("preprocess: resize equals a naive Pillow reference bit for bit", "[preprocess]") {
  struct Size {
    int w, h, ow, oh;
  };
  const std::vector<Size> sizes = {
      {15, 7, 4, 3},     {17, 33, 33, 9},  {1, 40, 1, 13},   {40, 1, 13, 1},  {1, 1, 5, 3},  {23, 11, 23, 11},
      {20, 20, 7, 20},   {20, 20, 20, 7},  {300, 5, 3, 5},   {9, 4, 31, 17},  {2, 2, 1, 1}, {64, 48, 63, 49},
      {101, 57, 100, 58}, {256, 128, 80, 40},
  };
  const std::vector<Layout> layouts = {
      {3, ImageView::ChannelOrder::RGB, 0, "RGB"},     {3, ImageView::ChannelOrder::BGR, 0, "BGR"},
      {3, ImageView::ChannelOrder::BGR, 5, "BGR+pad"}, {1, ImageView::ChannelOrder::RGB, 0, "grey"},
      {1, ImageView::ChannelOrder::BGR, 3, "grey+pad"}, {4, ImageView::ChannelOrder::RGB, 0, "RGBA"},
      {4, ImageView::ChannelOrder::BGR, 4, "BGRA+pad"},
  };
  uint32_t seed = 1;
  for (const Size& s : sizes)
    for (const Layout& L : layouts) {
      const Stored src = store(s.w, s.h, L, seed++);
      const RgbImage got = ccvpe::resize_bilinear_pil(src.view, s.oh, s.ow);
      const std::vector<uint8_t> want = naive_resize(src.rgb, s.w, s.h, s.ow, s.oh);
      INFO(s.w << "x" << s.h << " -> " << s.ow << "x" << s.oh << " (WxH), " << L.name);
      REQUIRE(got.width == s.ow);
      REQUIRE(got.height == s.oh);
      REQUIRE(got.data.size() == want.size());
      const auto mismatch = std::mismatch(got.data.begin(), got.data.end(), want.begin());
      if (mismatch.first != got.data.end()) {
        const std::size_t i = static_cast<std::size_t>(mismatch.first - got.data.begin());
        FAIL("first difference at (y,x,c) = (" << i / 3 / s.ow << "," << i / 3 % s.ow << "," << i % 3
                                               << "): library " << int(*mismatch.first) << ", naive "
                                               << int(*mismatch.second));
      }
    }
}

TEST_CASE("preprocess: the full-size panorama resize equals the naive reference", "[preprocess]") {
  const Stored src = store(2048, 1024, {3, ImageView::ChannelOrder::BGR, 0, "BGR"}, 99);
  const RgbImage got = ccvpe::resize_bilinear_pil(src.view, 320, 640);
  const bool same = got.data == naive_resize(src.rgb, 2048, 1024, 640, 320);  // not stringified on failure
  CHECK(same);
}

TEST_CASE("preprocess: OpenCV INTER_LINEAR and INTER_AREA do not give the golden input", "[preprocess][golden]") {
  // The test above can tell a Pillow resize from OpenCV's: these differ from
  // the golden ground input by several grey levels (one grey level is about
  // 1 / (255 * 0.229) = 0.017 after normalisation).
  const std::string dir = kGolden + "/vigor-pano/";
  const cv::Mat rgb = to_rgb_mat(ccvpe::read_image(dir + "ground.png"));
  const ccvpe::NpyArray golden = ccvpe::read_npy(dir + "ground_input.npy");
  for (int interpolation : {cv::INTER_LINEAR, cv::INTER_AREA}) {
    cv::Mat small;
    cv::resize(rgb, small, cv::Size(640, 320), 0, 0, interpolation);
    REQUIRE(small.isContinuous());
    const ccvpe::Tensor t =
        ccvpe::to_network_input(small.ptr<uint8_t>(0), 320, 640, ccvpe::kImageNetMean, ccvpe::kImageNetStd);
    const Diff d = compare_nchw(t, golden, 1e-6);
    INFO((interpolation == cv::INTER_LINEAR ? "INTER_LINEAR: " : "INTER_AREA: ") << describe(d));
    CHECK(d.first >= 0);
    CHECK(d.max_abs > 3 * 0.017);
    CHECK(d.differing > golden.size() / 100);
  }
}

TEST_CASE("preprocess: channel orders, grey and alpha convert as documented", "[preprocess]") {
  const cv::Mat bgr = ccvpe::read_image(kGolden + "/oxford/ground.png");
  REQUIRE(bgr.type() == CV_8UC3);
  const ccvpe::Tensor from_bgr = ccvpe::preprocess(bgr, 154, 231);
  // RGB data through an RGB view: the same tensor.
  const cv::Mat rgb = to_rgb_mat(bgr);
  const ImageView rgb_view{rgb.ptr<uint8_t>(0), rgb.cols, rgb.rows, static_cast<std::ptrdiff_t>(rgb.step[0]), 3,
                           ImageView::ChannelOrder::RGB};
  const ccvpe::Tensor from_rgb = ccvpe::preprocess(rgb_view, 154, 231);
  REQUIRE(from_rgb.size() == from_bgr.size());
  CHECK(std::equal(from_rgb.data(), from_rgb.data() + from_rgb.size(), from_bgr.data()));
  // BGRA with two different alpha channels: alpha is ignored.
  cv::Mat bgra;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  std::vector<cv::Mat> planes;
  cv::split(bgra, planes);
  planes[3].setTo(17);
  cv::merge(planes, bgra);
  const ccvpe::Tensor from_bgra = ccvpe::preprocess(bgra, 154, 231);
  CHECK(std::equal(from_bgra.data(), from_bgra.data() + from_bgra.size(), from_bgr.data()));
  // Grey: the same as the grey value replicated into three channels.
  cv::Mat grey, grey3;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::cvtColor(grey, grey3, cv::COLOR_GRAY2BGR);
  const ccvpe::Tensor from_grey = ccvpe::preprocess(grey, 154, 231);
  const ccvpe::Tensor from_grey3 = ccvpe::preprocess(grey3, 154, 231);
  CHECK(std::equal(from_grey.data(), from_grey.data() + from_grey.size(), from_grey3.data()));
  // A non-continuous cv::Mat (a region of a larger image) works through its stride.
  const cv::Mat roi = bgr(cv::Rect(3, 5, 500, 300));
  REQUIRE_FALSE(roi.isContinuous());
  const cv::Mat roi_copy = roi.clone();
  const ccvpe::Tensor a = ccvpe::preprocess(roi, 77, 115), b = ccvpe::preprocess(roi_copy, 77, 115);
  CHECK(std::equal(a.data(), a.data() + a.size(), b.data()));
  // to_rgb and an identity resize are the same conversion.
  const RgbImage same = ccvpe::resize_bilinear_pil(ccvpe::view_of(bgr), bgr.rows, bgr.cols);
  const bool identical = same.data == ccvpe::to_rgb(ccvpe::view_of(bgr)).data;
  CHECK(identical);
  CHECK(same.at(0, 0, 0) == bgr.at<cv::Vec3b>(0, 0)[2]);
}

TEST_CASE("preprocess: to_network_input is torchvision's float32 arithmetic", "[preprocess]") {
  std::vector<uint8_t> rgb(256 * 3);
  for (int v = 0; v < 256; ++v) rgb[v * 3] = rgb[v * 3 + 1] = rgb[v * 3 + 2] = static_cast<uint8_t>(v);
  const std::array<float, 3> mean = {0.485f, 0.456f, 0.406f}, std = {0.229f, 0.224f, 0.225f};
  const ccvpe::Tensor t = ccvpe::to_network_input(rgb.data(), 1, 256, mean, std);
  REQUIRE(t.shape() == ccvpe::Shape{1, 256, 3});
  for (int v = 0; v < 256; ++v)
    for (int c = 0; c < 3; ++c) {
      const float x = static_cast<float>(v) / 255.0f;  // ToTensor: float32 / 255
      const float d = x - mean[static_cast<std::size_t>(c)];  // Normalize: sub_ ...
      const float want = d / std[static_cast<std::size_t>(c)];  // ... then div_
      CHECK(t.at(0, v, c) == want);
    }
  CHECK(ccvpe::kImageNetMean == mean);
  CHECK(ccvpe::kImageNetStd == std);
}

TEST_CASE("preprocess: rejects unusable images and sizes with clear errors", "[preprocess]") {
  const cv::Mat ok(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(cv::Mat(), 4, 4), Contains("empty"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(cv::Mat(8, 8, CV_16UC3), 4, 4), Contains("CV_16U") && Contains("8-bit"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(cv::Mat(8, 8, CV_32FC3), 4, 4), Contains("CV_32F"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(cv::Mat(8, 8, CV_8UC2), 4, 4), Contains("2 channels"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(ok, 0, 4), Contains("output size 0x4"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(ok, 4, -1), Contains("output size"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(ok, 4, 1 << 20), Contains("output size"));

  std::vector<uint8_t> px(64 * 3, 0);
  auto view = [&](int w, int h, std::ptrdiff_t stride, int ch) {
    return ImageView{px.data(), w, h, stride, ch, ImageView::ChannelOrder::RGB};
  };
  REQUIRE_THROWS_WITH(ccvpe::preprocess(view(0, 8, 24, 3), 4, 4), Contains("empty image"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(view(8, -1, 24, 3), 4, 4), Contains("empty image"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(view(1 << 20, 1, 3 << 20, 3), 4, 4), Contains("exceeds"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(view(8, 8, 23, 3), 4, 4), Contains("row stride 23"));
  REQUIRE_THROWS_WITH(ccvpe::preprocess(view(8, 8, 16, 2), 4, 4), Contains("2 channels"));
  ImageView null_view = view(8, 8, 24, 3);
  null_view.data = nullptr;
  REQUIRE_THROWS_WITH(ccvpe::preprocess(null_view, 4, 4), Contains("null"));
  REQUIRE_THROWS_AS(ccvpe::to_network_input(nullptr, 4, 4, ccvpe::kImageNetMean, ccvpe::kImageNetStd), ccvpe::Error);
  const std::array<float, 3> zero_std = {1.0f, 0.0f, 1.0f};
  REQUIRE_THROWS_WITH(ccvpe::to_network_input(px.data(), 4, 4, ccvpe::kImageNetMean, zero_std), Contains("std"));

  const std::string missing = kGolden + "/no-such-image.png";
  REQUIRE_THROWS_WITH(ccvpe::read_image(missing), Contains(missing) && Contains("no such file"));
  const std::string not_image = kGolden + "/README.md";
  REQUIRE_THROWS_WITH(ccvpe::read_image(not_image), Contains(not_image) && Contains("cannot read image"));
}

TEST_CASE("preprocess: resize speed, 2048x1024 -> 640x320", "[.][bench][preprocess]") {
  const Stored src = store(2048, 1024, {3, ImageView::ChannelOrder::BGR, 0, "BGR"}, 7);
  double best = 1e9;
  for (int i = 0; i < 20; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    const ccvpe::Tensor t = ccvpe::preprocess(src.view, 320, 640);
    best = std::min(best, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    CHECK(t.size() == 320 * 640 * 3);
  }
  // Reported, not asserted (shared machines are noisy; docs/performance.md).
  std::printf("preprocess 2048x1024 -> 640x320: best of 20 %.2f ms\n", best);
}

TEST_CASE("preprocess: resize equals Pillow itself bit for bit, up and down", "[preprocess]") {
  // tests/support/pillow_resize.py runs Pillow (python3-pil, which tools/setup.sh installs) on a grid of
  // odd sizes; the library's resize of the same PNGs must give the same bytes.
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("ccvpe-pillow-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  // The build's Python, or Debian's where that one has no Pillow (a sanitizer build configured without
  // -DPython3_EXECUTABLE finds the first python3 on PATH).
  std::string python;
  for (const std::string p : {std::string(CCVPE_PYTHON), std::string("/usr/bin/python3")})
    if (python.empty() && std::system(("'" + p + "' -c 'import PIL' 2> /dev/null").c_str()) == 0) python = p;
  INFO("no Python with Pillow (" << CCVPE_PYTHON << ", /usr/bin/python3): apt-get install python3-pil");
  REQUIRE_FALSE(python.empty());
  const std::string cmd = "'" + python + "' '" + CCVPE_TEST_DATA + "/../support/pillow_resize.py' '" + dir.string() + "'";
  REQUIRE(std::system(cmd.c_str()) == 0);
  std::ifstream cases(dir / "cases.txt");
  int k = 0, w = 0, h = 0, ow = 0, oh = 0, n = 0;
  while (cases >> k >> w >> h >> ow >> oh) {
    ++n;
    INFO("case " << k << ": " << w << " x " << h << " -> " << ow << " x " << oh);
    const cv::Mat in = ccvpe::read_image((dir / ("in_" + std::to_string(k) + ".png")).string());
    const RgbImage got = ccvpe::resize_bilinear_pil(ccvpe::view_of(in), oh, ow);
    std::ifstream f(dir / ("out_" + std::to_string(k) + ".raw"), std::ios::binary);
    const std::string want((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    REQUIRE(want.size() == got.data.size());
    std::size_t first = want.size();
    for (std::size_t i = 0; i < want.size() && first == want.size(); ++i)
      if (static_cast<uint8_t>(want[i]) != got.data[i]) first = i;
    INFO("first differing byte " << first << " (pixel " << first / 3 << ", channel " << first % 3 << ")");
    CHECK(first == want.size());
  }
  CHECK(n >= 40);
  std::filesystem::remove_all(dir);
}

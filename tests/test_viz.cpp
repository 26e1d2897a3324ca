// Overview and heatmap pictures, and the atomic PNG writer.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "ccvpe/error.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/viz.hpp"

using namespace ccvpe;
namespace fs = std::filesystem;

namespace {

Tensor blob_map(int n, double r0, double c0, double sigma) {
  Tensor t({n, n, 1});
  double sum = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double d2 = (i + 0.5 - r0) * (i + 0.5 - r0) + (j + 0.5 - c0) * (j + 0.5 - c0);
      sum += std::exp(-0.5 * d2 / (sigma * sigma));
    }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double d2 = (i + 0.5 - r0) * (i + 0.5 - r0) + (j + 0.5 - c0) * (j + 0.5 - c0);
      t.at(i, j, 0) = static_cast<float>(std::exp(-0.5 * d2 / (sigma * sigma)) / sum);
    }
  return t;
}

// A fresh, empty directory under the system's temporary directory.
struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("ccvpe-test-viz-" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::vector<std::string> entries() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(path)) names.push_back(e.path().filename().string());
    return names;
  }
};

bool is(const cv::Vec3b& px, int b, int g, int r) { return px[0] == b && px[1] == g && px[2] == r; }

}  // namespace

TEST_CASE("viz: overview size and type follow the layout", "[viz]") {
  const cv::Mat aerial(512, 512, CV_8UC3, cv::Scalar(90, 120, 100));
  const cv::Mat ground(320, 640, CV_8UC3, cv::Scalar(200, 180, 160));
  const Tensor hm = blob_map(512, 200.5, 300.5, 5);
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 3, 10);
  const cv::Mat img = render_overview(aerial, ground, hm, Tensor(), modes, {}, nullptr);
  const OverviewLayout l = overview_layout(aerial, ground, 512, 512);
  CHECK(img.type() == CV_8UC3);
  CHECK(img.cols == 768);
  CHECK(l.ground_height == 384);
  CHECK(l.aerial_height == 768);
  CHECK(l.aerial_top >= l.ground_height);
  CHECK(img.rows == l.height);
  CHECK(l.height == l.aerial_top + l.aerial_height + l.caption_height);
  // The ground strip is the ground image (its colour away from the centre line).
  CHECK(is(img.at<cv::Vec3b>(l.ground_height / 2, 100), 200, 180, 160));

  // No ground image, grey aerial, other width: no strip.
  const cv::Mat grey(300, 400, CV_8UC1, cv::Scalar(128));
  OverviewOptions o;
  o.width = 600;
  o.caption = false;
  const cv::Mat img2 = render_overview(grey, cv::Mat(), hm, Tensor(), {}, {}, nullptr, o);
  CHECK(img2.cols == 600);
  CHECK(img2.rows == 450);
  CHECK(img2.type() == CV_8UC3);
}

TEST_CASE("viz: the best mode star and the other modes are drawn where they are", "[viz]") {
  const cv::Mat aerial(512, 512, CV_8UC3, cv::Scalar(128, 128, 128));
  Tensor hm = blob_map(512, 100.5, 300.5, 4);
  // a second, weaker blob
  const Tensor second = blob_map(512, 400.5, 80.5, 4);
  for (int64_t k = 0; k < hm.size(); ++k) hm[k] = 0.7f * hm[k] + 0.3f * second[k];
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 3, 20);
  REQUIRE(modes.size() == 2);
  const std::vector<double> headings = {90, 180};
  const cv::Mat img = render_overview(aerial, cv::Mat(), hm, Tensor(), modes, headings, nullptr);
  const OverviewLayout l = overview_layout(aerial, cv::Mat(), 512, 512);

  const cv::Point2d star = l.to_pixel(modes[0].sub_row, modes[0].sub_col);
  CHECK(star.x == Approx(300.5 * 1.5).margin(0.01));
  CHECK(star.y == Approx(100.5 * 1.5).margin(0.01));
  const cv::Point sp(static_cast<int>(star.x), static_cast<int>(star.y));
  CHECK(is(img.at<cv::Vec3b>(sp), 0, 255, 255));  // yellow fill at the mode
  // Its heading arrow (90 deg: to the right) is yellow too, 40 px right.
  CHECK(is(img.at<cv::Vec3b>(sp + cv::Point(40, 0)), 0, 255, 255));
  // ... and nothing yellow 40 px to the left.
  CHECK_FALSE(is(img.at<cv::Vec3b>(sp - cv::Point(40, 0)), 0, 255, 255));

  // The second mode: a cyan ring around it, inside it the red-tinted grey.
  const cv::Point2d c = l.to_pixel(modes[1].sub_row, modes[1].sub_col);
  int cyan = 0;
  for (int dy = -12; dy <= 12; ++dy)
    for (int dx = -12; dx <= 12; ++dx) cyan += is(img.at<cv::Vec3b>(int(c.y) + dy, int(c.x) + dx), 255, 255, 0);
  CHECK(cyan > 20);
  const cv::Vec3b centre = img.at<cv::Vec3b>(int(c.y) - 4, int(c.x));  // above it (its arrow points down)
  CHECK(centre[2] > centre[0]);  // red overlay
  // Far from everything the (muted) aerial image is still plain grey.
  const cv::Vec3b far = img.at<cv::Vec3b>(700, 700);
  CHECK((far[0] == far[1] && far[1] == far[2]));
  CHECK(far[0] > 90);
}

TEST_CASE("viz: orientation arrows follow to_heading", "[viz]") {
  const cv::Mat aerial(512, 512, CV_8UC3, cv::Scalar(60, 60, 60));
  Tensor hm({512, 512, 1});
  hm.at(0, 0, 0) = 1;
  Tensor ori({512, 512, 2});
  for (int i = 0; i < 512; ++i)
    for (int j = 0; j < 512; ++j) ori.at(i, j, 0) = 1.0f;  // native 0 everywhere
  OverviewOptions o;
  o.caption = false;
  // native 0 -> heading 0: arrows point up, so above the grid cell's centre is white, not below.
  const cv::Mat up = render_overview(aerial, cv::Mat(), hm, ori, {}, {}, [](double) { return 0.0; }, o);
  const OverviewLayout l = overview_layout(aerial, cv::Mat(), 512, 512, o);
  const cv::Point2d c = l.to_pixel(240 + 0.5, 240 + 0.5);  // a grid point (16 + 32 k)
  auto white_near = [&](const cv::Mat& img, cv::Point2d p) {
    int n = 0;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const cv::Vec3b px = img.at<cv::Vec3b>(int(p.y) + dy, int(p.x) + dx);
        n += px[0] > 120 && px[1] > 120 && px[2] > 120;  // white blended in at 60% over grey 51
      }
    return n > 0;
  };
  CHECK(white_near(up, c + cv::Point2d(0, -6)));
  CHECK_FALSE(white_near(up, c + cv::Point2d(6, 0)));
  const cv::Mat right = render_overview(aerial, cv::Mat(), hm, ori, {}, {}, [](double n) { return n + 90; }, o);
  CHECK(white_near(right, c + cv::Point2d(6, 0)));
  CHECK_FALSE(white_near(right, c + cv::Point2d(0, -6)));
  // No to_heading: no arrows.
  const cv::Mat none = render_overview(aerial, cv::Mat(), hm, ori, {}, {}, nullptr, o);
  CHECK(none.at<cv::Vec3b>(int(c.y) - 6, int(c.x)) == none.at<cv::Vec3b>(int(c.y) + 13, int(c.x) + 13));
}

TEST_CASE("viz: bad inputs to render_overview throw", "[viz]") {
  const cv::Mat aerial(64, 64, CV_8UC3, cv::Scalar(0, 0, 0));
  const Tensor hm = blob_map(64, 10.5, 10.5, 2);
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 2, 3);
  CHECK_THROWS_AS(render_overview(aerial, cv::Mat(), hm, Tensor(), modes, {1, 2, 3}, nullptr), Error);
  CHECK_THROWS_AS(render_overview(cv::Mat(64, 64, CV_16UC3), cv::Mat(), hm, Tensor(), modes, {}, nullptr), Error);
  CHECK_THROWS_AS(render_overview(cv::Mat(), cv::Mat(), hm, Tensor(), modes, {}, nullptr), Error);
  CHECK_THROWS_AS(render_overview(aerial, cv::Mat(), hm, Tensor({64, 63, 2}), modes, {}, nullptr), Error);
  CHECK_THROWS_AS(render_overview(aerial, cv::Mat(), Tensor({64, 64, 2}), Tensor(), {}, {}, nullptr), Error);
  CHECK_THROWS_AS(render_heatmap(Tensor({64, 64})), Error);
}

TEST_CASE("viz: the heatmap picture is a colour map normalised to the maximum", "[viz]") {
  Tensor hm({512, 512, 1});
  hm.at(10, 20, 0) = 0.5f;
  hm.at(100, 200, 0) = 0.25f;
  hm.at(5, 5, 0) = std::nanf("");
  const cv::Mat img = render_heatmap(hm, 1.0);
  REQUIRE(img.type() == CV_8UC3);
  CHECK(img.rows == 512);
  CHECK(img.cols == 512);
  cv::Mat lut(1, 256, CV_8UC1);
  for (int k = 0; k < 256; ++k) lut.at<uchar>(0, k) = static_cast<uchar>(k);
  cv::Mat colours;
  cv::applyColorMap(lut, colours, cv::COLORMAP_INFERNO);
  CHECK(img.at<cv::Vec3b>(10, 20) == colours.at<cv::Vec3b>(0, 255));
  CHECK(img.at<cv::Vec3b>(100, 200) == colours.at<cv::Vec3b>(0, 128));
  CHECK(img.at<cv::Vec3b>(0, 0) == colours.at<cv::Vec3b>(0, 0));
  CHECK(img.at<cv::Vec3b>(5, 5) == colours.at<cv::Vec3b>(0, 0));  // NaN shows as 0
  // gamma 0.5 (the default): half the maximum shows at sqrt(0.5) = 0.707 -> 180
  CHECK(render_heatmap(hm).at<cv::Vec3b>(100, 200) == colours.at<cv::Vec3b>(0, 180));
  CHECK(render_heatmap(hm).at<cv::Vec3b>(10, 20) == colours.at<cv::Vec3b>(0, 255));
  // all zero: black-ish everywhere, no error
  const cv::Mat zero = render_heatmap(Tensor({8, 8, 1}));
  CHECK(zero.at<cv::Vec3b>(3, 3) == colours.at<cv::Vec3b>(0, 0));
}

TEST_CASE("viz: write_png_atomically round-trips and leaves nothing behind on failure", "[viz]") {
  TempDir dir;
  cv::Mat img(40, 60, CV_8UC3);
  cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
  const std::string good = (dir.path / "out.png").string();
  write_png_atomically(good, img);
  const cv::Mat back = cv::imread(good, cv::IMREAD_UNCHANGED);
  REQUIRE(back.type() == CV_8UC3);
  CHECK(cv::norm(back, img, cv::NORM_INF) == 0);
  // overwriting works
  write_png_atomically(good, img);
  CHECK(dir.entries() == std::vector<std::string>{"out.png"});

  // A missing directory: an error naming the path.
  const std::string missing = (dir.path / "no-such-dir" / "x.png").string();
  try {
    write_png_atomically(missing, img);
    FAIL("no error");
  } catch (const Error& e) {
    CHECK(std::string(e.what()).find(missing) != std::string::npos);
  }
  // A parent that is a file.
  { std::ofstream(dir.path / "file.txt") << "x"; }
  CHECK_THROWS_AS(write_png_atomically((dir.path / "file.txt" / "x.png").string(), img), Error);
  // The target is a directory: the temporary file is written, the rename fails, and it is removed.
  fs::create_directory(dir.path / "target.png");
  CHECK_THROWS_AS(write_png_atomically((dir.path / "target.png").string(), img), Error);
  std::vector<std::string> names = dir.entries();
  std::sort(names.begin(), names.end());
  CHECK(names == std::vector<std::string>{"file.txt", "out.png", "target.png"});
  CHECK(fs::is_empty(dir.path / "target.png"));
  // An empty image.
  CHECK_THROWS_AS(write_png_atomically((dir.path / "empty.png").string(), cv::Mat()), Error);
  CHECK_FALSE(fs::exists(dir.path / "empty.png"));
}

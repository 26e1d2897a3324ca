// Model::estimate end to end, from the golden cases' PNG files.
#include <catch2/catch.hpp>

#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "ccvpe/angles.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/image_transform.hpp"
#include "golden.hpp"

using namespace ccvpe;
using namespace ccvpe::test;

namespace {

nlohmann::json case_json(const std::string& c) {
  std::ifstream f(golden_path(c, "case.json"));
  return nlohmann::json::parse(f);
}

std::string model_of(const std::string& c) { return c == "vigor-pano" ? "vigor" : c; }

EstimateOptions full_output(int threads) {
  EstimateOptions o;
  o.threads = threads;
  o.keep_maps = o.keep_scores = true;
  return o;
}

// A copy of an RGB image rolled right by `shift` columns.
RgbImage roll_columns(const RgbImage& img, int shift) {
  RgbImage out = img;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      for (int c = 0; c < 3; ++c)
        out.data[(static_cast<std::size_t>(y) * img.width + (x + shift) % img.width) * 3 + c] = img.at(y, x, c);
  return out;
}

}  // namespace

TEST_CASE("model: estimate from the PNGs matches every golden case", "[model][golden]") {
  for (const std::string c : {"vigor-pano", "kitti", "oxford"}) {
    INFO("case " << c);
    const nlohmann::json ref = case_json(c)["reference_decode"];
    const Model& m = cached_model(model_of(c));
    const cv::Mat ground = read_image(golden_path(c, "ground.png"));
    const cv::Mat aerial = read_image(golden_path(c, "aerial.png"));
    const Estimate e = m.estimate(view_of(ground), view_of(aerial), full_output(2));

    const Tensor logits = golden_tensor(c, "logits");
    CHECK_CLOSE_TENSOR(e.logits, logits, 0, 1e-3);
    CHECK_CLOSE_TENSOR(e.scores[0], golden_tensor(c, "scores1"), 0, 1e-4);
    CHECK_CLOSE_TENSOR(e.scores[5], golden_tensor(c, "scores6"), 0, 1e-4);

    // The arg-max cell; a different one only where the reference logit is
    // within 1e-4 of the reference maximum (near-ties, golden README).
    const int row = ref["row"], col = ref["col"];
    const double best = logits[row * 512 + col];
    if (e.row != row || e.col != col) {
      INFO("cell (" << e.row << ", " << e.col << ") instead of (" << row << ", " << col << ")");
      CHECK(best - logits[e.row * 512 + e.col] <= 1e-4);
    }
    CHECK(e.probability == Approx(ref["prob"].get<double>()).epsilon(1e-3));
    CHECK(e.native_angle_deg == Approx(ref["angle_deg"].get<double>()).margin(0.05));
    // Heading convention: VIGOR -theta (panorama centre), KITTI / Oxford theta.
    const double theta = ref["angle_deg"];
    const double heading = c == "vigor-pano" ? std::fmod(360.0 - theta, 360.0) : theta;
    CHECK(e.heading_deg == Approx(heading).margin(0.05));
    // Cell centre in the original aerial image.
    CHECK(e.u == Approx((e.col + 0.5) * aerial.cols / 512.0));
    CHECK(e.v == Approx((e.row + 0.5) * aerial.rows / 512.0));
  }
}

TEST_CASE("model: every family's estimate is the same, bit for bit, at 1, 2 and 3 threads", "[model][threads]") {
  // With two threads or more the encoders and then the decoders run side by
  // side, and whichever of a pair ends first leaves its threads to the other:
  // none of it may change a bit of the result.
  for (const std::string c : {"vigor-pano", "kitti", "oxford"}) {
    INFO("case " << c);
    const Model& m = cached_model(model_of(c));
    const cv::Mat ground = read_image(golden_path(c, "ground.png"));
    const cv::Mat aerial = read_image(golden_path(c, "aerial.png"));
    const Estimate one = m.estimate(view_of(ground), view_of(aerial), full_output(1));
    for (int threads : {2, 3}) {
      INFO(threads << " threads");
      const Estimate e = m.estimate(view_of(ground), view_of(aerial), full_output(threads));
      CHECK(e.logits.shape() == one.logits.shape());
      CHECK(std::memcmp(e.logits.data(), one.logits.data(), sizeof(float) * one.logits.size()) == 0);
      CHECK(std::memcmp(e.orientation.data(), one.orientation.data(), sizeof(float) * one.orientation.size()) == 0);
      CHECK(e.row == one.row);
      CHECK(e.col == one.col);
      CHECK(e.heading_deg == one.heading_deg);
    }
  }
}

TEST_CASE("model: VIGOR heatmap is invariant to 32-column rolls of the panorama", "[model][vigor]") {
  // At the network's 640 columns a roll by 32 shifts the ground descriptor by
  // one orientation step, which the max over orientations absorbs.
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  const RgbImage small = resize_bilinear_pil(view_of(pano), 320, 640);
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  const Model& m = cached_model("vigor");
  const Estimate base = m.estimate(view_of(small), view_of(aerial), full_output(2));
  for (int shift : {32, 96, 320}) {
    INFO("roll by " << shift << " columns");
    const Estimate rolled = m.estimate(view_of(roll_columns(small, shift)), view_of(aerial), full_output(2));
    CHECK_CLOSE_TENSOR(rolled.heatmap, base.heatmap, 1e-5, 0);
    CHECK(rolled.row == base.row);
    CHECK(rolled.col == base.col);
  }
}

TEST_CASE("model: concurrent estimates on one model equal sequential ones", "[model][threads]") {
  const Model& m = cached_model("vigor");
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  cv::Mat flipped;
  cv::flip(pano, flipped, 1);
  const EstimateOptions o = full_output(2);
  const Estimate a1 = m.estimate(view_of(pano), view_of(aerial), o);
  const Estimate b1 = m.estimate(view_of(flipped), view_of(aerial), o);
  Estimate a2, b2;
  std::thread ta([&] { a2 = m.estimate(view_of(pano), view_of(aerial), o); });
  std::thread tb([&] { b2 = m.estimate(view_of(flipped), view_of(aerial), o); });
  ta.join();
  tb.join();
  CHECK_CLOSE_TENSOR(a2.logits, a1.logits, 0, 0);
  CHECK_CLOSE_TENSOR(b2.logits, b1.logits, 0, 0);
  CHECK_CLOSE_TENSOR(b2.orientation, b1.orientation, 0, 0);
  CHECK(a2.heading_deg == a1.heading_deg);
  CHECK(b2.heading_deg == b1.heading_deg);
  // and the two inputs really are different problems
  CHECK_FALSE(compare(b1.logits, a1.logits, 1e-3, 0).ok);
}

TEST_CASE("model: a heading prior restricts the localisation max only", "[model][vigor]") {
  const Model& m = cached_model("vigor");
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  EstimateOptions o = full_output(2);
  const Estimate free = m.estimate(view_of(pano), view_of(aerial), o);
  o.heading_prior_deg = 0;
  o.prior_halfwidth_deg = 36;
  const Estimate prior = m.estimate(view_of(pano), view_of(aerial), o);
  CHECK_CLOSE_TENSOR(prior.scores[0], free.scores[0], 0, 0);        // matching volumes unchanged
  CHECK_CLOSE_TENSOR(prior.orientation, free.orientation, 0, 0);    // the OMU sees all R
  CHECK_FALSE(compare(prior.logits, free.logits, 1e-4, 0).ok);      // the LMU sees 5 of 20
}

TEST_CASE("model: limited field of view options", "[model][vigor]") {
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  EstimateOptions o;
  o.threads = 2;
  o.crop_fov_deg = 180;
  // A circular (360 deg) model refuses a crop; the zero-padding one takes it.
  CHECK_THROWS_WITH(cached_model("vigor").estimate(view_of(pano), view_of(aerial), o), Catch::Contains("--no-circular"));
  const Model& zero = cached_model("vigor-zero");
  const Tensor crop = zero.ground_input(view_of(pano), o);
  CHECK(crop.shape() == Shape{320, 320, 3});
  // The crop is the first 320 columns of the full resized panorama.
  EstimateOptions full;
  const Tensor whole = zero.ground_input(view_of(pano), full);
  CHECK(std::equal(crop.data(), crop.data() + 320 * 3, whole.data()));
  const Estimate e = zero.estimate(view_of(pano), view_of(aerial), o);
  CHECK(e.heading_deg >= 0);
  CHECK(e.heading_deg < 360);
  CHECK(std::isfinite(e.probability));
  // --fov: a narrower image is resized to 320 x int(640 F / 360).
  EstimateOptions narrow;
  narrow.fov_deg = 90;
  CHECK(zero.ground_input(view_of(pano), narrow).shape() == Shape{320, 160, 3});
  EstimateOptions both = o;
  both.fov_deg = 90;
  CHECK_THROWS_WITH(zero.estimate(view_of(pano), view_of(aerial), both), Catch::Contains("either"));
  CHECK_THROWS_WITH(cached_model("kitti").ground_input(view_of(pano), narrow), Catch::Contains("VIGOR"));
}

TEST_CASE("model: ground_roll_deg rolls the resized panorama as torch.roll, halves to even", "[model][vigor]") {
  // 50.90625 / 360 * 640 = 90.5 -> 90 (even); 51.46875 -> 91.5 -> 92; negative and beyond 360 wrap.
  CHECK(ground_roll_columns(50.90625, 640) == 90);
  CHECK(ground_roll_columns(51.46875, 640) == 92);
  CHECK(ground_roll_columns(197.57286141, 640) == 351);
  CHECK(ground_roll_columns(-90, 640) == -160);
  CHECK(ground_roll_columns(720 + 45, 640) == 80);
  CHECK_THROWS_WITH(ground_roll_columns(1.7e308, 640), Catch::Contains("too large"));
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  const Model& m = cached_model("vigor");
  const Tensor plain = m.ground_input(view_of(pano), EstimateOptions{});
  EstimateOptions o;
  o.ground_roll_deg = 50.90625;
  const Tensor rolled = m.ground_input(view_of(pano), o);
  REQUIRE(rolled.shape() == plain.shape());
  const int w = static_cast<int>(plain.dim(1));
  for (int y : {0, 159, 319})
    for (int x : {0, 89, 90, 91, 639}) {
      INFO("row " << y << ", column " << x);
      CHECK(rolled.at(y, x, 1) == plain.at(y, (x - 90 + w) % w, 1));
    }
  // The crop comes after the roll; other families refuse it.
  o.crop_fov_deg = 90;
  const Tensor crop = cached_model("vigor-zero").ground_input(view_of(pano), o);
  CHECK(crop.at(10, 0, 0) == rolled.at(10, 0, 0));
  EstimateOptions k;
  k.ground_roll_deg = 10;
  CHECK_THROWS_WITH(cached_model("kitti").ground_input(view_of(pano), k), Catch::Contains("VIGOR family only"));
}

TEST_CASE("model: aerial_heading_deg equals the estimate on the turned image, mapped back", "[model][kitti]") {
  const cv::Mat ground = read_image(golden_path("kitti", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("kitti", "aerial.png"));
  const Model& m = cached_model("kitti");
  EstimateOptions o;
  o.threads = 2;
  o.aerial_heading_deg = 30;
  o.heading_prior_deg = 35;
  o.prior_halfwidth_deg = 20;
  const Estimate turned_est = m.estimate(view_of(ground), view_of(aerial), o);
  // By hand: the family heads east (90), so the image turns by 30 - 90 = -60 degrees.
  REQUIRE(m.aerial_turn_deg(30) == -60);
  const RgbImage turned = rotate_pil(to_rgb(view_of(aerial)), -60);
  EstimateOptions plain;
  plain.threads = 2;
  plain.heading_prior_deg = 35 + 60;  // the prior in the turned image
  plain.prior_halfwidth_deg = 20;
  const Estimate by_hand = m.estimate(view_of(ground), view_of(turned), plain);
  const auto back = rotation_pil(-60, aerial.cols, aerial.rows).to_source(by_hand.u, by_hand.v);
  CHECK(turned_est.row == by_hand.row);
  CHECK(turned_est.col == by_hand.col);
  CHECK(turned_est.u == back[0]);
  CHECK(turned_est.v == back[1]);
  CHECK(turned_est.heading_deg == wrap360(by_hand.heading_deg - 60));
  CHECK(turned_est.aerial_turn_deg == -60);
  CHECK(turned_est.probability == by_hand.probability);
  // There and back through the turn, exact to 1e-9 px, for any angle.
  for (double angle : {-60.0, 0.7, 90.0, 180.0, 233.3}) {
    const PilRotation r = rotation_pil(angle, aerial.cols, aerial.rows);
    for (auto [u, v] : {std::pair{0.0, 0.0}, {17.25, 400.5}, {511.9, 3.0}}) {
      const auto t = r.to_turned(u, v);
      const auto s = r.to_source(t[0], t[1]);
      CHECK(std::fabs(s[0] - u) < 1e-9);
      CHECK(std::fabs(s[1] - v) < 1e-9);
    }
  }
  // North-up families refuse it, and so does an encoding (of one image).
  CHECK_THROWS_WITH(cached_model("vigor").estimate(view_of(ground), view_of(aerial), o), Catch::Contains("north-up"));
  const AerialEncoding enc = m.encode_aerial(m.aerial_input(view_of(aerial)));
  CHECK_THROWS_WITH(m.estimate(view_of(ground), enc, aerial.cols, aerial.rows, o), Catch::Contains("needs the aerial image"));
}

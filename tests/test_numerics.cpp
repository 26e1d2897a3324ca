// Numerical hazards: zero norms in the matching, overflow, NaN / Inf inputs,
// saturated softmax. Results stay finite; hazards are flagged (Estimate::flags)
// or, for non-finite values, thrown as ccvpe::Error.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include <opencv2/core.hpp>

#include "ccvpe/layers.hpp"
#include "ccvpe/image_io.hpp"
#include "golden.hpp"

using namespace ccvpe;
using namespace ccvpe::test;

namespace {

bool all_finite(const Tensor& t) {
  for (int64_t i = 0; i < t.size(); ++i)
    if (!std::isfinite(t[i])) return false;
  return true;
}

bool has_warning(const Estimate& e, const std::string& part) {
  for (const std::string& w : e.warnings)
    if (w.find(part) != std::string::npos) return true;
  return false;
}

EstimateOptions maps_and_scores() {
  EstimateOptions o;
  o.threads = 2;
  o.keep_maps = o.keep_scores = true;
  return o;
}

}  // namespace

TEST_CASE("numerics: an all-zero aerial and a constant ground image give finite, unflagged estimates",
          "[numerics]") {
  const Model& m = cached_model("vigor");
  const ModelConfig& cfg = m.config();
  const cv::Mat zero(640, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  const cv::Mat gray(1024, 2048, CV_8UC3, cv::Scalar(128, 128, 128));
  // Pixel 0 becomes (0 - mean) / std, not 0, and every layer has a bias: no
  // descriptor window is zero, so the reference gives no NaN here either.
  const Tensor x = m.aerial_input(view_of(zero));
  for (int c = 0; c < 3; ++c) CHECK(x.at(300, 17, c) == Approx(-cfg.normalize_mean[c] / cfg.normalize_std[c]));
  const Estimate e = m.estimate(view_of(gray), view_of(zero), maps_and_scores());
  CHECK(e.flags == 0u);
  CHECK(e.warnings.empty());
  CHECK(all_finite(e.logits));
  CHECK(all_finite(e.orientation));
  for (const Tensor& s : e.scores) CHECK(all_finite(s));
  CHECK(e.probability > 0);
}

TEST_CASE("numerics: zero aerial descriptor cells score 0 (not NaN) and are flagged", "[numerics]") {
  const Model& m = cached_model("vigor");
  const cv::Mat ground = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  const EstimateOptions o = maps_and_scores();
  const AerialEncoding a = m.encode_aerial(m.aerial_input(view_of(aerial)), 2);
  const Estimate normal = m.estimate(view_of(ground), a, aerial.cols, aerial.rows, o);
  CHECK(normal.flags == 0u);

  AerialEncoding holed = a;  // three cells of A_1 [8, 8, D] set to 0: dot / (|w| |G|) = 0 / 0 there
  const int64_t d = holed.descriptor_map.dim(2);
  const int cells[3][2] = {{0, 0}, {3, 5}, {7, 7}};
  for (const auto& c : cells)
    for (int64_t k = 0; k < d; ++k) holed.descriptor_map.at(c[0], c[1], k) = 0;
  const Estimate e = m.estimate(view_of(ground), holed, aerial.cols, aerial.rows, o);
  const int r = m.config().orientations;
  CHECK(e.has(kZeroNormMatching));
  INFO("warnings: " << (e.warnings.empty() ? "" : e.warnings[0]));
  REQUIRE(e.warnings.size() == 1);
  CHECK(has_warning(e, "aerial descriptor norm is zero"));
  CHECK(has_warning(e, " in " + std::to_string(3 * r) + " level-1 matching windows"));  // 3 cells x R rolls
  // Level 1 is matched cell by cell: the zeroed cells score 0 in every roll,
  // all other cells exactly as before.
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j) {
      const bool zeroed = (i == 0 && j == 0) || (i == 3 && j == 5) || (i == 7 && j == 7);
      for (int k = 0; k < r; ++k) {
        const float got = e.scores[0].at(i, j, k);
        if (zeroed) CHECK(got == 0.0f);
        else CHECK(got == normal.scores[0].at(i, j, k));
      }
    }
  CHECK(all_finite(e.logits));
  CHECK(all_finite(e.orientation));
  CHECK(std::isfinite(e.heading_deg));
}

TEST_CASE("numerics: a zero ground descriptor makes every window of its level undefined", "[numerics]") {
  const Model& m = cached_model("vigor");
  const cv::Mat ground = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  GroundEncoding g = m.encode_ground(m.ground_input(view_of(ground), {}), 2);
  const AerialEncoding a = m.encode_aerial(m.aerial_input(view_of(aerial)), 2);
  std::fill(g.descriptors[5].begin(), g.descriptors[5].end(), 0.0f);
  const DecoderOutput out = m.decode(g, a, {}, 2);
  // Level 6 matches A_6 [256, 256, C] (docs/reference.md section 5): 256^2 cells x R rolls.
  CHECK(out.zero_windows[5] == int64_t{256} * 256 * m.config().orientations);
  for (int k = 0; k < 5; ++k) CHECK(out.zero_windows[k] == 0);
  CHECK(all_finite(out.logits));
  CHECK(all_finite(out.orientation));
}

TEST_CASE("numerics: NaN or Inf in a stage input is an Error naming the element", "[numerics]") {
  const Model& m = cached_model("vigor");
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  Tensor aerial({512, 512, 3});
  aerial.at(5, 7, 1) = nan;
  CHECK_THROWS_WITH(m.encode_aerial(aerial), Catch::Contains("encode_aerial: input") &&
                                                 Catch::Contains("nan") && Catch::Contains("(h=5, w=7, c=1)"));
  Tensor ground({320, 640, 3});
  ground.at(0, 639, 2) = -inf;
  CHECK_THROWS_WITH(m.encode_ground(ground), Catch::Contains("encode_ground: input") &&
                                                 Catch::Contains("-inf") && Catch::Contains("(h=0, w=639, c=2)"));

  // Hand-made encodings are checked by decode().
  const cv::Mat img = read_image(golden_path("vigor-pano", "aerial.png"));
  const GroundEncoding g = m.encode_ground(m.ground_input(view_of(read_image(golden_path("vigor-pano", "ground.png"))), {}));
  AerialEncoding a = m.encode_aerial(m.aerial_input(view_of(img)));
  AerialEncoding bad = a;
  bad.descriptor_map.at(2, 3, 4) = inf;
  CHECK_THROWS_WITH(m.decode(g, bad, {}), Catch::Contains("decode: aerial descriptor map") &&
                                              Catch::Contains("(h=2, w=3, c=4)"));
  bad = a;
  bad.taps[1][10] = nan;
  CHECK_THROWS_WITH(m.decode(g, bad, {}), Catch::Contains("decode: aerial encoder tap"));
  GroundEncoding bad_g = g;
  bad_g.descriptors[2][1] = nan;
  CHECK_THROWS_WITH(m.decode(bad_g, a, {}), Catch::Contains("ground descriptor G_3") && Catch::Contains("index 1"));
}

TEST_CASE("numerics: overflow is an Error in the encoders, flagged and finite in the matching", "[numerics]") {
  const Model& m = cached_model("vigor");
  const cv::Mat ground = read_image(golden_path("vigor-pano", "ground.png"));
  const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  // Finite inputs of 1e37 overflow float inside the encoder (Inf - Inf = NaN).
  Tensor x = m.aerial_input(view_of(aerial));
  for (int64_t i = 0; i < x.size(); ++i) x[i] *= 1e37f;
  CHECK_THROWS_WITH(m.encode_aerial(x), Catch::Contains("encode_aerial: the encoder overflowed"));

  // Encodings scaled by 1e20: finite, but every level-1 |w|^2 >= (1e20)^2
  // overflows float; cosine similarity is scale-free, so score 0 and flag.
  AerialEncoding a = m.encode_aerial(m.aerial_input(view_of(aerial)), 2);
  for (Tensor& t : a.taps)
    for (int64_t i = 0; i < t.size(); ++i) t[i] *= 1e20f;
  for (int64_t i = 0; i < a.descriptor_map.size(); ++i) a.descriptor_map[i] *= 1e20f;
  const Estimate e = m.estimate(view_of(ground), a, aerial.cols, aerial.rows, maps_and_scores());
  CHECK(e.has(kZeroNormMatching));
  CHECK(has_warning(e, " in " + std::to_string(64 * m.config().orientations) + " level-1 matching windows"));
  CHECK(all_finite(e.logits));
  CHECK(all_finite(e.heatmap));
  for (const Tensor& s : e.scores) CHECK(all_finite(s));
  CHECK(std::isfinite(e.probability));
}

TEST_CASE("numerics: softmax of saturated logits stays finite", "[numerics]") {
  const float big = 3e38f;
  Tensor t({4});
  t[0] = big, t[1] = -big, t[2] = 0, t[3] = big;
  softmax_all_inplace(t);  // exp(0) twice, exp(-3e38) and exp(-6e38) underflow to 0
  CHECK(t[0] == 0.5f);
  CHECK(t[1] == 0.0f);
  CHECK(t[2] == 0.0f);
  CHECK(t[3] == 0.5f);
  Tensor u({3});
  u[0] = -1e30f, u[1] = 1e30f, u[2] = -1e30f;
  softmax_all_inplace(u);
  CHECK(u[0] == 0.0f);
  CHECK(u[1] == 1.0f);
  CHECK(u[2] == 0.0f);
}

// Every model stage against the tensors the authors' PyTorch code wrote for
// the seeded checkpoints (tests/data/golden, see its README). Inputs are the
// golden network inputs, so preprocessing is tested separately.
//
// Tolerances (relative = max|got - want| / max|want|), from the golden README:
//   encoder outputs, taps and descriptors  rel 1e-4
//   matching volumes                       abs 1e-4 (cosines, |M| <= 1)
//   decoder stages                         rel 1e-4
//   logits                                 abs 1e-3
//   orientation field                      abs 1e-3, except at most 1 pixel in 10^4 (none over 0.25),
//                                          and abs 1e-4 at the reference's arg-max cell (where the
//                                          heading is read):
//     the final L2 norm divides by |y|, so where the decoder's 2-vector is near
//     zero it amplifies float32 rounding that the reference's own output carries
//     too (7 to 10 of 262144 pixels per case, up to 0.048)
#include <catch2/catch.hpp>

#include <fstream>
#include <nlohmann/json.hpp>

#include "golden.hpp"

using namespace ccvpe;
using namespace ccvpe::test;

namespace {

Tensor network_input(const std::string& c, const std::string& name) { return golden_tensor(c, name); }

void check_orientation(const Tensor& got, const std::string& c) {
  std::ifstream f(golden_path(c, "case.json"));
  const nlohmann::json ref = nlohmann::json::parse(f)["reference_decode"];
  const Tensor want = golden_tensor(c, "orientation");
  const int64_t cell = ref["row"].get<int64_t>() * want.dim(1) + ref["col"].get<int64_t>();
  const OrientationCheck r = check_orientation_field(got, want, cell);
  INFO(c << " orientation: " << r.message);
  CHECK(r.ok);
}

void check_descriptor(const GroundEncoding& g, const std::string& c, int k) {
  const Tensor want = golden_tensor(c, "grd_desc" + std::to_string(k));
  CHECK_CLOSE_TENSOR(vector_tensor(g.descriptors[k - 1]), want, 1e-4, 0);
}

}  // namespace

TEST_CASE("golden: vigor-pano ground encoder and descriptors", "[golden][vigor]") {
  const Model& m = cached_model("vigor");
  const GroundEncoding g = m.encode_ground(network_input("vigor-pano", "ground_input"), 2);
  CHECK_CLOSE_TENSOR(g.features, golden_tensor("vigor-pano", "grd_features"), 1e-4, 0);
  for (int k = 1; k <= 6; ++k) check_descriptor(g, "vigor-pano", k);
}

TEST_CASE("golden: vigor-pano aerial encoder taps and descriptor map", "[golden][vigor]") {
  const Model& m = cached_model("vigor");
  const AerialEncoding a = m.encode_aerial(network_input("vigor-pano", "aerial_input"), 2);
  const char* taps[5] = {"sat_block0", "sat_block2", "sat_block4", "sat_block10", "sat_block15"};
  REQUIRE(a.taps.size() == 5);
  for (int i = 0; i < 5; ++i) CHECK_CLOSE_TENSOR(a.taps[i], golden_tensor("vigor-pano", taps[i]), 1e-4, 0);
  CHECK_CLOSE_TENSOR(a.features, golden_tensor("vigor-pano", "sat_features"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(a.descriptor_map, golden_tensor("vigor-pano", "sat_desc_map"), 1e-4, 0);
}

TEST_CASE("golden: vigor-pano decoders, every stage", "[golden][vigor]") {
  const Model& m = cached_model("vigor");
  const GroundEncoding g = m.encode_ground(network_input("vigor-pano", "ground_input"), 2);
  const AerialEncoding a = m.encode_aerial(network_input("vigor-pano", "aerial_input"), 2);
  DecoderTrace t;
  const DecoderOutput d = m.decode(g, a, {}, 2, &t);
  for (int k = 1; k <= 6; ++k)
    CHECK_CLOSE_TENSOR(t.scores[k - 1], golden_tensor("vigor-pano", "scores" + std::to_string(k)), 0, 1e-4);
  CHECK_CLOSE_TENSOR(t.conv6, golden_tensor("vigor-pano", "dec_conv6"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(t.conv5, golden_tensor("vigor-pano", "dec_conv5"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(t.conv4, golden_tensor("vigor-pano", "dec_conv4"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(t.conv6_ori, golden_tensor("vigor-pano", "dec_conv6_ori"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(t.conv5_ori, golden_tensor("vigor-pano", "dec_conv5_ori"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(t.conv4_ori, golden_tensor("vigor-pano", "dec_conv4_ori"), 1e-4, 0);
  CHECK_CLOSE_TENSOR(d.logits, golden_tensor("vigor-pano", "logits"), 0, 1e-3);
  check_orientation(d.orientation, "vigor-pano");
}

TEST_CASE("golden: kitti and oxford, descriptors, level 1 and 6 scores, outputs", "[golden]") {
  for (const char* c : {"kitti", "oxford"}) {
    INFO("case " << c);
    const Model& m = cached_model(c);
    const GroundEncoding g = m.encode_ground(network_input(c, "ground_input"), 2);
    check_descriptor(g, c, 1);
    const AerialEncoding a = m.encode_aerial(network_input(c, "aerial_input"), 2);
    CHECK_CLOSE_TENSOR(a.descriptor_map, golden_tensor(c, "sat_desc_map"), 1e-4, 0);
    DecoderTrace t;
    const DecoderOutput d = m.decode(g, a, {}, 2, &t);
    CHECK_CLOSE_TENSOR(t.scores[0], golden_tensor(c, "scores1"), 0, 1e-4);
    CHECK_CLOSE_TENSOR(t.scores[5], golden_tensor(c, "scores6"), 0, 1e-4);
    CHECK_CLOSE_TENSOR(d.logits, golden_tensor(c, "logits"), 0, 1e-3);
    check_orientation(d.orientation, c);
  }
}

TEST_CASE("golden: circular padding makes the ground encoder equivariant to 32-column rolls", "[golden][vigor]") {
  // Every stride divides 32, so with circular W padding a roll of the input by
  // 32 columns rolls the feature volume by exactly one column. Zero padding
  // breaks this at the panorama's seam.
  const Tensor x = network_input("vigor-pano", "ground_input");  // [320, 640, 3]
  Tensor rolled(x.shape());
  const int64_t h = x.dim(0), w = x.dim(1);
  for (int64_t y = 0; y < h; ++y)
    for (int64_t c = 0; c < w; ++c)
      for (int k = 0; k < 3; ++k) rolled.at(y, (c + 32) % w, k) = x.at(y, c, k);
  auto roll_back = [](const Tensor& f) {
    Tensor out(f.shape());
    for (int64_t y = 0; y < f.dim(0); ++y)
      for (int64_t c = 0; c < f.dim(1); ++c)
        for (int64_t k = 0; k < f.dim(2); ++k) out.at(y, c, k) = f.at(y, (c + 1) % f.dim(1), k);
    return out;
  };
  const Model& circular = cached_model("vigor");
  const Tensor f = circular.encode_ground(x, 2).features;
  const Tensor fr = roll_back(circular.encode_ground(rolled, 2).features);
  CHECK_CLOSE_TENSOR(fr, f, 1e-5, 0);

  const Model& zero = cached_model("vigor-zero");
  const Tensor z = zero.encode_ground(x, 2).features;
  const Tensor zr = roll_back(zero.encode_ground(rolled, 2).features);
  CHECK_FALSE(compare(zr, z, 1e-3, 0).ok);
  // The zero-padding model is not the reference's circular one.
  CHECK_FALSE(compare(z, golden_tensor("vigor-pano", "grd_features"), 1e-3, 0).ok);
}

// The model family numbers exist once, in src/model/families.json: the
// library (which compiles the file in) and tools/ccvpe-convert (which reads
// it) must agree on every one. Also: the table holds what the published
// models are (checked against hand-written values and the file itself).
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "ccvpe/family.hpp"
#include "ccvpe/pose.hpp"

using namespace ccvpe;
using json = nlohmann::json;

namespace {

json converter_families() {
  const std::string cmd = std::string("'") + CCVPE_PYTHON + "' '" + CCVPE_CONVERTER + "' --families";
  std::FILE* p = popen(cmd.c_str(), "r");
  REQUIRE(p != nullptr);
  std::string out;
  char buf[65536];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  REQUIRE(pclose(p) == 0);
  return json::parse(out);
}

json metadata_json(const MetadataValue& v) {
  switch (v.type) {
    case MetadataType::Int64: return v.i;
    case MetadataType::Float64: return v.f;
    case MetadataType::String: return v.s;
    case MetadataType::Int64Array: return v.ints;
    case MetadataType::Float64Array: return v.floats;
  }
  return nullptr;
}

}  // namespace

TEST_CASE("family: the converter writes the library's metadata and tensor set for every family", "[family]") {
  const json conv = converter_families();
  REQUIRE(conv.size() == all_families().size());
  for (Family f : all_families()) {
    INFO("family " << family_name(f));
    REQUIRE(conv.contains(family_name(f)));
    const json& c = conv[family_name(f)];
    // Metadata: same keys in the same order, same types, equal values (bit
    // for bit: JSON doubles round-trip), except who wrote the file.
    const std::vector<MetadataEntry> lib = model_metadata(default_config(f));
    REQUIRE(c["metadata"].size() == lib.size());
    for (std::size_t i = 0; i < lib.size(); ++i) {
      const json& e = c["metadata"][i];
      INFO("metadata entry " << i << " " << lib[i].key);
      CHECK(e[0] == lib[i].key);
      CHECK(e[1] == metadata_type_name(lib[i].value.type));
      if (lib[i].key == "converter") continue;
      if (lib[i].value.type == MetadataType::Float64Array) {
        // normalize_mean / _std: ModelConfig holds them as float32, the
        // precision the network uses; equal there.
        REQUIRE(e[2].size() == lib[i].value.floats.size());
        for (std::size_t k = 0; k < lib[i].value.floats.size(); ++k)
          CHECK(static_cast<float>(e[2][k].get<double>()) == static_cast<float>(lib[i].value.floats[k]));
      } else {
        CHECK(e[2] == metadata_json(lib[i].value));
      }
    }
    const auto tensors = expected_tensors(f);
    REQUIRE(c["tensors"].size() == tensors.size());
    std::size_t first_diff = tensors.size();
    for (std::size_t i = 0; i < tensors.size() && first_diff == tensors.size(); ++i)
      if (c["tensors"][i][0] != tensors[i].first || c["tensors"][i][1].get<Shape>() != tensors[i].second) first_diff = i;
    INFO("first differing tensor: " << (first_diff < tensors.size() ? tensors[first_diff].first : "none"));
    CHECK(first_diff == tensors.size());
  }
}

TEST_CASE("family: the compiled-in table is src/model/families.json", "[family]") {
  std::ifstream in(CCVPE_FAMILIES_JSON);
  REQUIRE(in);
  const json j = json::parse(in);
  CHECK(aerial_input_size() == j["aerial_size"].get<int>());
  for (int c = 0; c < 3; ++c) {
    CHECK(normalize_mean()[c] == static_cast<float>(j["normalize_mean"][c].get<double>()));
    CHECK(normalize_std()[c] == static_cast<float>(j["normalize_std"][c].get<double>()));
  }
  const EfficientNetB0Table& b0 = efficientnet_b0();
  REQUIRE(b0.stages.size() == j["efficientnet_b0"]["stages"].size());
  for (std::size_t s = 0; s < b0.stages.size(); ++s) {
    const B0Stage& st = b0.stages[s];
    CHECK(j["efficientnet_b0"]["stages"][s] == json({st.repeats, st.kernel, st.stride, st.expand, st.in, st.out}));
  }
  REQUIRE(j["families"].size() == all_families().size());
  for (const json& f : j["families"]) {
    Family family;
    REQUIRE(family_from_name(f["name"].get<std::string>(), family));
    const FamilySpec& s = family_spec(family);
    INFO("family " << s.name);
    CHECK(f["ground_size"] == json({s.ground_height, s.ground_width}));
    CHECK(f["ground_feature_size"] == json({s.feature_height, s.feature_width}));
    CHECK(f["descriptor_channels"] == json(s.descriptor_channels));
    CHECK(f["roll_steps"] == json(s.roll_steps));
    CHECK(f["aerial_descriptor_length"] == s.descriptor_length);
    CHECK(f["orientations"] == s.orientations);
    CHECK(f["metres_per_pixel"].get<double>() == s.metres_per_pixel);
    CHECK(f["matching_window"] == window_name(s.window));
    CHECK(f["angle_convention"] == angle_convention_name(s.angle));
  }
}

// Values written out by hand from the published models (docs/reference.md
// section 1), not read from the table.
TEST_CASE("family: the published models' numbers", "[family]") {
  const FamilySpec &v = family_spec(Family::Vigor), &k = family_spec(Family::Kitti), &o = family_spec(Family::Oxford);
  CHECK(v.ground_height == 320);
  CHECK(v.ground_width == 640);
  CHECK(v.ground_circular);
  CHECK(k.descriptor_length == 2048);
  CHECK(k.orientations == 16);
  CHECK(k.roll_steps == std::array<int, 6>{128, 64, 32, 16, 8, 8});
  CHECK(o.window == MatchingWindow::Centre);
  CHECK(o.feature_width == 7);
  // The crop extents: VIGOR 640 px of 0.113248 m, Oxford 800 px of 0.092404 m,
  // KITTI 512 px of zoom-18 tiles at 49.015 deg, halved.
  CHECK(training_extent_m(Family::Vigor) == Approx(640 * 0.113248).epsilon(1e-15));
  CHECK(training_extent_m(Family::Oxford) == Approx(800 * 0.092404).epsilon(1e-15));
  CHECK(training_extent_m(Family::Kitti) ==
        Approx(512 * 156543.03392 * std::cos(49.015 * M_PI / 180) / 262144 / 2).epsilon(1e-15));
  // Heading conventions as sign and offset: VIGOR -theta + F/2 - 180.
  CHECK(heading_convention_of(default_config(Family::Vigor)).sign == -1);
  CHECK(heading_convention_of(default_config(Family::Vigor), 90).offset_deg == Approx(225));
  CHECK(heading_convention_of(default_config(Family::Kitti)).sign == 1);
  CHECK(heading_convention_of(default_config(Family::Oxford)).offset_deg == 0);
  for (Family f : all_families()) {
    const ModelConfig c = default_config(f);
    const HeadingConvention h = heading_convention_of(c, 360);
    for (double theta : {0.0, 37.5, 181.0})
      CHECK(heading_from_native(c, theta) == Approx(wrap360(h.sign * theta + h.offset_deg)).margin(1e-9));
  }
  CHECK(ground_feature_size(640) == 20);
  CHECK(ground_feature_size(231) == 7);
}

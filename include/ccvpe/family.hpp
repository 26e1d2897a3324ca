// The CCVPE model families (docs/reference.md section 1): every number of the
// architecture and of each published model, the configuration a weight file
// declares, and how a weight file is checked against its family.
//
// The numbers live once, in src/model/families.json; CMake compiles that file
// into the library and tools/ccvpe-convert reads it, so the converter and the
// library cannot disagree. Adding a family (say a CVACT model) is an entry
// there plus its enum value here.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "ccvpe/tensor.hpp"
#include "ccvpe/weights.hpp"

namespace ccvpe {

struct ModelConfig;

enum class Family { Vigor, Kitti, Oxford };
enum class MatchingWindow { Front, Centre };       // docs/reference.md section 4
enum class AngleConvention { CcwPanoCentre, CwCamera };  // section 6

const char* family_name(Family family);      // "vigor", "kitti", "oxford"
const char* window_name(MatchingWindow w);    // "front", "centre"
const char* angle_convention_name(AngleConvention a);  // "ccw_pano_centre", "cw_camera"

// How a native angle theta of the orientation field becomes the heading of
// the ground image's centre (degrees clockwise from aerial-image up), for a
// ground input of fov degrees:
//   heading = wrap360(sign * theta + (offset_half_fov ? fov / 2 : 0) + offset_deg)
// VIGOR: sign -1, offset -180, plus half the field of view (the angle is of
// the panorama centre, counter-clockwise). KITTI / Oxford: sign +1, offset 0.
struct AngleConventionSpec {
  double sign;
  double offset_deg;
  bool offset_half_fov;
};
const AngleConventionSpec& angle_convention_spec(AngleConvention a);

// The same map for one field of view: heading = sign * theta + offset_deg.
struct HeadingConvention {
  double sign = 1;
  double offset_deg = 0;
};
HeadingConvention heading_convention_of(const ModelConfig& config, double fov_deg = 360.0);

// One EfficientNet-B0 stage: `repeats` MBConv blocks, the first with `stride`.
struct B0Stage {
  int repeats, kernel, stride, expand, in, out;
};
struct EfficientNetB0Table {
  int stem_channels;               // 3x3 s2 stem, 3 -> 32
  std::vector<B0Stage> stages;     // 7 stages, 16 blocks
  double se_ratio;                 // SE squeeze: max(1, int(in * se_ratio))
  int head_channels;               // 1x1 head, 320 -> 1280
  std::array<int, 5> skip_blocks;  // blocks the aerial decoder taps: 15, 10, 4, 2, 0
};
const EfficientNetB0Table& efficientnet_b0();

// The numbers of one family's published model.
struct FamilySpec {
  Family family;
  std::string name;
  int ground_height, ground_width;                  // full ground input
  int feature_height, feature_width;                // H', W' of the ground features
  bool ground_circular;                             // default padding
  std::array<int, 6> descriptor_channels;           // C_k of the ground descriptors
  int descriptor_length;                            // D
  int orientations;                                 // R
  std::array<int, 6> roll_steps;
  MatchingWindow window;
  AngleConvention angle;
  int orientation_channel_sign;
  // (transposed conv out, double conv out) of levels 6..2 of each decoder.
  std::array<std::pair<int, int>, 5> loc_decoder, ori_decoder;
  double metres_per_pixel;  // ground sampling of the 512 grid
  // Where the training data's vehicle headed in its aerial images (clockwise
  // from image up; KITTI: 90, east), for families trained on turned aerial
  // images; none for north-up training (EstimateOptions::aerial_heading_deg).
  std::optional<double> aligned_heading_deg;
};
const FamilySpec& family_spec(Family family);
// The family a weight file names ("vigor", ...); false when none is.
bool family_from_name(const std::string& name, Family& family);
const std::vector<Family>& all_families();

int aerial_input_size();                      // 512
const std::array<float, 3>& normalize_mean();  // ImageNet statistics, float32
const std::array<float, 3>& normalize_std();

// Ground extent, in metres, of the aerial images the family was trained on
// (aerial_input_size() * metres_per_pixel): the crop a map is cut to.
double training_extent_m(Family family);

// The encoder's five stride-2 stages with static-same padding give
// floor(n / 32) (docs/reference.md section 2).
int ground_feature_size(int n);

// The file's metadata, validated against its family by load_model_file.
struct ModelConfig {
  Family family = Family::Vigor;
  std::string family_name;                  // "vigor" ...
  int ground_height = 0, ground_width = 0, aerial_size = 0;
  bool ground_circular = false;             // ground_padding "circular" (else "zero")
  int orientations = 0;                     // R
  std::array<int, 6> roll_steps{}, descriptor_channels{};
  int aerial_descriptor_length = 0;         // D
  int ground_feature_height = 0, ground_feature_width = 0;  // H', W'
  MatchingWindow window = MatchingWindow::Front;
  AngleConvention angle_convention = AngleConvention::CcwPanoCentre;
  int orientation_channel_sign = 1;         // +1 / -1
  std::array<float, 3> normalize_mean{}, normalize_std{};
  double metres_per_pixel = 0.0;
  std::string converter, source;
};

// The configuration of a published model of this family (VIGOR: full
// 320 x 640 panorama, circular padding). converter = "ccvpe family.cpp",
// source = "".
ModelConfig default_config(Family family);

// The tensors (name, shape) a file of this family must hold, in state_dict
// order: the published manifest less *.num_batches_tracked and *._fc.*
// (716 per family), from the B0 table and the family's numbers.
std::vector<std::pair<std::string, Shape>> expected_tensors(Family family);

// A weight file checked as a CCVPE model: the metadata (every required key,
// its type, and the family's fixed numbers) and the tensor set against
// expected_tensors(family), before the data are read (weights.hpp says in
// which order the container checks). Every error is a ccvpe::Error whose
// message starts with the file path and names the key or tensor at fault.
struct ModelFile {
  WeightFile weights;
  ModelConfig config;
};
// header_only: WeightFile::load_header (the data are neither checked nor readable).
ModelFile load_model_file(const std::string& path, bool header_only = false);

// The metadata a file of this configuration carries (weights_format.md
// order; the family string is cfg.family_name when non-empty, else
// family_name(cfg.family)).
std::vector<MetadataEntry> model_metadata(const ModelConfig& cfg);

// write_weight_file with model_metadata(cfg): the config and values are
// written as given, so tests can make files the loader must refuse.
void write_model_file(const std::string& path, const ModelConfig& cfg, const std::vector<TensorToWrite>& tensors);

}  // namespace ccvpe

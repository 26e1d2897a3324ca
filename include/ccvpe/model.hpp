// The CCVPE network and the one call a user needs: Model::estimate.
//
// A Model is immutable after load; estimate() and the stage functions are
// const and safe to call from several threads at once.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "ccvpe/context.hpp"
#include "ccvpe/efficientnet.hpp"
#include "ccvpe/layers.hpp"
#include "ccvpe/preprocess.hpp"
#include "ccvpe/tensor.hpp"
#include "ccvpe/family.hpp"

namespace ccvpe {

struct EstimateOptions {
  // VIGOR family only, at most one of the two (both 0 = the model's full 360 deg input):
  double fov_deg = 0;       // the ground image shows only this many degrees (docs/reference.md section 7)
  double crop_fov_deg = 0;  // crop a full panorama to its first F degrees, as the reference evaluation does
  // VIGOR family only: roll the resized panorama right by round(deg / 360 * W)
  // columns (halves to even; W the model's ground width), before any crop, as
  // the reference's unknown-orientation test rolls every panorama by its
  // rotation (ccvpe-lists vigor --orientation-test). The estimate then
  // describes the rolled panorama: its centre looks about `deg` degrees
  // counter-clockwise of the stored one's.
  double ground_roll_deg = 0;
  // Families trained on turned aerial images (FamilySpec::aligned_heading_deg;
  // KITTI: the vehicle heads east): the expected heading, degrees clockwise
  // from the aerial image's up. The aerial image is turned about its centre
  // (rotate_pil, as the training data was) so that this heading points the
  // family's way, and every output but the maps is given back in the
  // original image's frame (Estimate::aerial_turn_deg). A heading prior is
  // of the original image too. Only with the aerial image itself, not an
  // AerialEncoding.
  std::optional<double> aerial_heading_deg;
  // Known heading (clockwise from aerial up, of the ground image's centre) +- half-width.
  std::optional<double> heading_prior_deg;
  double prior_halfwidth_deg = 0;
  int threads = 1;
  bool keep_maps = false;    // fill Estimate::logits, heatmap, orientation
  bool keep_scores = false;  // fill Estimate::scores
};

// The columns ground_roll_deg rolls a panorama of `width` columns by (torch.roll's shift).
int ground_roll_columns(double roll_deg, int width);

// Numerical hazards an estimate met; its numbers stay finite. Bits of Estimate::flags.
// (NaN or Inf in a stage's input, or produced by overflow, is a ccvpe::Error instead.)
enum EstimateFlag : unsigned {
  kZeroNormMatching = 1u << 0,  // aerial windows or a ground descriptor of zero norm (or one whose square
                                // overflows): cosine similarity taken as 0 there (the reference: NaN)
  kTiedMaximum = 1u << 1,       // several cells share the top logit; the first (row-major) is reported
  kSaturatedHeatmap = 1u << 2,  // the arg-max cell holds all the mass (1.0f): confidence, spread degenerate
};

struct Estimate {
  int row = 0, col = 0;       // arg-max cell of the heatmap on the 512 x 512 grid
  double u = 0, v = 0;        // that cell's centre in the original aerial image, pixels
                              // (x right, y down, (0, 0) = top-left corner of the top-left pixel)
  double heading_deg = 0;     // clockwise from aerial up, of the ground image's centre, [0, 360)
  double native_angle_deg = 0;  // atan2(sin, cos) of the orientation field at the cell, [0, 360)
  double probability = 0;     // heatmap value at the cell
  // With EstimateOptions::aerial_heading_deg: the image was turned by this
  // (counter-clockwise, rotate_pil); u, v and heading_deg are of the original
  // image, row, col and the maps of the turned one (rotation_pil maps them).
  double aerial_turn_deg = 0;
  Tensor logits;              // [512, 512, 1] before softmax      (keep_maps)
  Tensor heatmap;             // [512, 512, 1] softmax of logits    (keep_maps)
  Tensor orientation;         // [512, 512, 2] cos, sin             (keep_maps)
  std::vector<Tensor> scores; // six [N_k, N_k, R] matching volumes (keep_scores)
  unsigned flags = 0;                 // EstimateFlag bits; 0 on the normal path
  std::vector<std::string> warnings;  // one line per flag set, for people
  bool has(EstimateFlag f) const { return (flags & f) != 0; }
};

// Stage outputs, for reuse (one aerial image, many ground images) and tests.
struct GroundEncoding {
  Tensor features;                          // [H', W', 1280]
  std::array<std::vector<float>, 6> descriptors;  // G_k, length W' * C_k, index w * C_k + c
};
struct AerialEncoding {
  Tensor features;           // [16, 16, 1280]
  std::vector<Tensor> taps;  // blocks 0, 2, 4, 10, 15
  Tensor descriptor_map;     // A_1 [8, 8, D]
};
// Intermediates of the decoders, filled when a trace is passed.
struct DecoderTrace {
  std::array<Tensor, 6> scores;  // [N_k, N_k, R]
  Tensor conv6, conv5, conv4, conv6_ori, conv5_ori, conv4_ori;
};
struct DecoderOutput {
  Tensor logits;       // [512, 512, 1]
  Tensor orientation;  // [512, 512, 2]
  // Per level k: matching windows (i, j, r) scored 0 for want of a norm (matching.hpp).
  std::array<int64_t, 6> zero_windows{};
};

// How Model::load reads a model file.
struct LoadOptions {
  // Directory of the packed-weights cache (weight_cache.hpp); "" = none: the
  // file is checked and its weights repacked on every load.
  std::string cache_dir;
};
// What Model::load did with the cache.
struct LoadInfo {
  std::string cache;       // "off", "hit", "written", or "not written: <why>"
  std::string cache_path;  // the cache file ("" when off)
  std::string rejected;    // why an existing cache file was not used ("" if none was or it was)
};

class Model {
 public:
  static Model load(const std::string& path);
  // With the cache: a valid cache file for this model file, kernel level
  // and library version is mapped read-only in place of checking and
  // repacking the model file (its header is still read and checked);
  // otherwise the file is loaded in full and the cache (re)written
  // atomically. A cache that cannot be read or written never fails the load.
  static Model load(const std::string& path, const LoadOptions& options, LoadInfo* info = nullptr);
  // The weights of a checked model file (family.hpp's load_model_file).
  explicit Model(const ModelFile& file);

  const ModelConfig& config() const { return config_; }

  // 8-bit images as plain views with their channel order (preprocess.hpp;
  // view_of in image_io.hpp makes one of a cv::Mat).
  Estimate estimate(const ImageView& ground, const ImageView& aerial, const EstimateOptions& options = {}) const;
  // With the aerial image already encoded (encode_aerial on its network input).
  Estimate estimate(const ImageView& ground, const AerialEncoding& aerial, int aerial_width, int aerial_height,
                    const EstimateOptions& options = {}) const;
  // The same in a given context: threads from ctx (options.threads is not
  // used), and ctx counts the call's FLOPs and, when it records layers, times
  // each layer. Stage times ("ground_encoder", "aerial_encoder", "matching",
  // "localization_decoder", "orientation_decoder") are always added.
  Estimate estimate(const ImageView& ground, const ImageView& aerial, const EstimateOptions& options,
                    Context& ctx) const;

  // The turn (counter-clockwise degrees) that makes `heading_deg` point the
  // family's aligned way (EstimateOptions::aerial_heading_deg); ccvpe::Error
  // for a family trained on north-up aerial images.
  double aerial_turn_deg(double heading_deg) const;

  // Network input of the ground image for these options: [320, W, 3] etc.
  Tensor ground_input(const ImageView& ground, const EstimateOptions& options) const;
  Tensor aerial_input(const ImageView& aerial) const;

  // The stages throw ccvpe::Error on NaN or Inf in their inputs or outputs.
  GroundEncoding encode_ground(const Tensor& ground_input, int threads = 1) const;
  GroundEncoding encode_ground(const Tensor& ground_input, Context& ctx) const;
  AerialEncoding encode_aerial(const Tensor& aerial_input, int threads = 1) const;
  AerialEncoding encode_aerial(const Tensor& aerial_input, Context& ctx) const;
  // prior: orientation channels the localisation max runs over (empty = all R).
  // With two threads or more the orientation decoder runs beside the
  // localisation decoder (their stage times overlap).
  DecoderOutput decode(const GroundEncoding& ground, const AerialEncoding& aerial, const std::vector<int>& prior,
                       int threads = 1, DecoderTrace* trace = nullptr) const;
  DecoderOutput decode(const GroundEncoding& ground, const AerialEncoding& aerial, const std::vector<int>& prior,
                       Context& ctx, DecoderTrace* trace = nullptr) const;

  // Every field but the config, through a weight-cache archive (weight_cache.cpp).
  template <class Archive>
  void serialize(Archive& ar);

 private:
  Model() = default;  // filled by serialize (weight_cache.cpp)
  void reserve_activation_pool() const;  // reserve_tensor_pool for one estimate's tensors
  struct DoubleConv {  // 3x3 -> ReLU -> 3x3
    Conv2d first, second;
  };
  struct Level {  // one decoder stage: deconv, concat a skip, dconv
    ConvTranspose2x2 up;
    DoubleConv conv;
  };

  double fov_of(const EstimateOptions& options) const;
  // decode + read-out of the pose
  Estimate finish(const GroundEncoding& ground, const AerialEncoding& aerial, int aerial_width, int aerial_height,
                  const EstimateOptions& options, Context& ctx) const;

  ModelConfig config_;
  EfficientNetB0 ground_encoder_, aerial_encoder_;
  std::array<Conv2d, 6> ground_channels_;             // 1x1 1280 -> C_k
  std::array<std::vector<float>, 6> ground_row_mix_;  // .2 weight [H']
  std::array<float, 6> ground_row_bias_{};
  Linear aerial_projector_;                           // 5120 -> D
  std::array<Level, 6> loc_, ori_;                    // index 0 = deconv6/conv6 ... 5 = deconv1/conv1
};

}  // namespace ccvpe

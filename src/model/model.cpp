#include "ccvpe/model.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <future>
#include <cmath>
#include <limits>
#include <sstream>

#include "ccvpe/error.hpp"
#include "ccvpe/image_transform.hpp"
#include "ccvpe/matching.hpp"
#include "ccvpe/pose.hpp"

namespace ccvpe {
namespace {

Conv2d conv3x3(const WeightFile& w, const std::string& name, Activation act) {
  const Shape s = w.shape_of(name + ".weight");  // [out, in, 3, 3]
  if (s.size() != 4 || s[2] != 3 || s[3] != 3)
    throw Error(w.path() + ": tensor " + name + ".weight has shape " + shape_string(s) + ", expected [O, I, 3, 3]");
  Conv2d c(w.get(name + ".weight", s), w.get(name + ".bias", {s[0]}), static_cast<int>(s[1]), static_cast<int>(s[0]),
           3, 3, 1, Padding{1, 1, 1, 1}, 1, PadMode::Zero, act);
  w.release_pages();  // the file's copy is not needed once packed (peak RSS)
  return c;
}

ConvTranspose2x2 deconv(const WeightFile& w, const std::string& name) {
  const Shape s = w.shape_of(name + ".weight");  // [in, out, 2, 2]
  if (s.size() != 4 || s[2] != 2 || s[3] != 2)
    throw Error(w.path() + ": tensor " + name + ".weight has shape " + shape_string(s) + ", expected [I, O, 2, 2]");
  ConvTranspose2x2 up(w.get(name + ".weight", s), w.get(name + ".bias", {s[1]}), static_cast<int>(s[0]),
                      static_cast<int>(s[1]));
  w.release_pages();
  return up;
}

// Threads for one of two stages running side by side: `share` while the
// other runs, `all` once it is done (or when there is none), whichever ends
// first. The partner is a std::async stage, or a flag the caller's stage sets.
template <class T>
ThreadCount all_once_done(const std::future<T>& partner, int all, int share) {
  return [&partner, all, share] {
    return partner.valid() && partner.wait_for(std::chrono::seconds(0)) != std::future_status::ready ? share : all;
  };
}
ThreadCount all_once_done(const std::atomic<bool>& partner_done, int all, int share) {
  return [&partner_done, all, share] { return partner_done.load() ? all : share; };
}

void require_input(const Tensor& x, int64_t h, int64_t w, const char* what) {
  if (x.rank() != 3 || x.dim(0) != h || x.dim(1) != w || x.dim(2) != 3)
    throw Error(std::string(what) + ": expected a network input [" + std::to_string(h) + ", " + std::to_string(w) +
                ", 3], got " + shape_string(x.shape()));
}

// Throws when x holds a NaN or Inf, naming the first one as (h, w, c) for
// rank 3. One vectorisable pass; the search for the index only on failure.
void require_finite(const float* p, int64_t n, const Shape& shape, const std::string& what) {
  int bad = 0;
  for (int64_t i = 0; i < n; ++i) bad |= !(std::fabs(p[i]) <= std::numeric_limits<float>::max());
  if (!bad) return;
  const int64_t i = std::find_if(p, p + n, [](float v) { return !std::isfinite(v); }) - p;
  std::ostringstream s;
  s << what << " " << shape_string(shape) << " holds " << p[i] << " at ";
  if (shape.size() == 3)
    s << "(h=" << i / shape[2] / shape[1] << ", w=" << i / shape[2] % shape[1] << ", c=" << i % shape[2] << ")";
  else
    s << "index " << i;
  throw Error(s.str());
}
void require_finite(const Tensor& x, const std::string& what) { require_finite(x.data(), x.size(), x.shape(), what); }

// The last level (deconv1 -> 512 x 512 x 16 -> 3x3 16 -> 16, ReLU -> 3x3 to
// the 1 or 2 head outputs) by bands of 64 output rows, so its two 16 MB
// tensors never exist whole (peak RSS with both decoders side by side) and
// each band stays in cache between the three layers. A band's output rows
// [r0, r1) need the first conv's rows [r0 - 1, r1 + 1), so the deconv makes
// rows from r0 - 2 to r1 + 2 (rounded out to whole input rows, read in place
// by forward_rows); the rows at a band's cut edges, which saw zero padding in
// place of their neighbours, lie outside what is kept. Fixed bands: the
// result does not depend on threads. (The 256 x 256 level by bands as well
// was measured: no lower peak RSS, 1 % faster at 1 thread, none at 2.)
Tensor last_level_by_bands(const ConvTranspose2x2& up, const Conv2d& first, const Conv2d& second, const Tensor& in,
                           Context& ctx) {
  constexpr int64_t kBand = 64;
  const int64_t h = in.dim(0), w = in.dim(1), oh = 2 * h, ow = 2 * w;
  Tensor out = Tensor::uninitialized({oh, ow, second.cout()});
  const int64_t row = ow * second.cout();
  for (int64_t r0 = 0; r0 < oh; r0 += kBand) {
    const int64_t r1 = std::min(oh, r0 + kBand);
    const int64_t i0 = std::max<int64_t>(0, r0 - 2) / 2, i1 = std::min(h, (r1 + 3) / 2);  // input rows
    // [2 (i1 - i0), ow, outputs]: global rows from 2 i0
    const Tensor y = second.forward(first.forward(up.forward_rows(in, i0, i1, nullptr, ctx), ctx), ctx);
    std::copy_n(y.data() + (r0 - 2 * i0) * row, (r1 - r0) * row, out.data() + r0 * row);
  }
  return out;
}

}  // namespace

Model Model::load(const std::string& path) {
  Model m(load_model_file(path));
  m.reserve_activation_pool();
  return m;
}

// The tensor pool's peak in one estimate at 2 threads is 68-70 MiB for every
// family with a 512 x 512 aerial image (44 MiB at 1 thread; `ccvpe bench`
// reports it), mostly the two decoders' 256 x 256 levels side by side; it
// scales with the aerial image's pixels. Faulted in at load in one call, so
// the first estimate takes no fresh pages: those cost a page fault each, and
// on a VM about 50 ms an estimate's worth.
void Model::reserve_activation_pool() const {
  const std::size_t side = static_cast<std::size_t>(config_.aerial_size);
  reserve_tensor_pool(side * side * (std::size_t{72} << 20) / (512 * 512));
}

Model::Model(const ModelFile& file) : config_(file.config) {
  const WeightFile& w = file.weights;
  const PadMode ground_mode = config_.ground_circular ? PadMode::CircularW : PadMode::Zero;
  // release_pages() after each encoder (and conv3x3/deconv after each decoder
  // tensor): the file's pages and the repacked weights are then not resident
  // together (peak RSS).
  ground_encoder_ = EfficientNetB0(w, "grd_efficientnet", ground_mode);
  w.release_pages();
  aerial_encoder_ = EfficientNetB0(w, "sat_efficientnet", PadMode::Zero);
  w.release_pages();
  const int hf = config_.ground_feature_height;
  for (int k = 0; k < 6; ++k) {
    const std::string p = "grd_feature_to_descriptor" + std::to_string(k + 1);
    const int ck = config_.descriptor_channels[k];
    ground_channels_[k] = Conv2d(w.get(p + ".0.weight", {ck, 1280, 1, 1}), w.get(p + ".0.bias", {ck}), 1280, ck, 1,
                                 1, 1, Padding{}, 1, PadMode::Zero, Activation::None);
    const float* mix = w.get(p + ".2.weight", {1, hf, 1, 1});
    ground_row_mix_[k].assign(mix, mix + hf);
    ground_row_bias_[k] = *w.get(p + ".2.bias", {1});
  }
  const int d = config_.aerial_descriptor_length;
  aerial_projector_ = Linear(w.get("sat_feature_to_descriptors.1.weight", {d, 5120}),
                             w.get("sat_feature_to_descriptors.1.bias", {d}), 5120, d);
  for (int l = 0; l < 6; ++l) {
    const std::string n = std::to_string(6 - l);
    loc_[l] = Level{deconv(w, "deconv" + n), {conv3x3(w, "conv" + n + ".0", Activation::ReLU),
                                               conv3x3(w, "conv" + n + ".2", Activation::None)}};
    ori_[l] = Level{deconv(w, "deconv" + n + "_ori"), {conv3x3(w, "conv" + n + "_ori.0", Activation::ReLU),
                                                        conv3x3(w, "conv" + n + "_ori.2", Activation::None)}};
    // Winograd at every level (conv_winograd.cpp streams conv6's weights
    // once, making U per panel). The heads (16 -> 1 or 2) stay implicit
    // GEMM: with one or two outputs Winograd's transforms cost more than they
    // save.
    for (Conv2d* c : {&loc_[l].conv.first, &loc_[l].conv.second, &ori_[l].conv.first, &ori_[l].conv.second})
      if (c->cout() >= 16) c->use_winograd();
  }
}

int ground_roll_columns(double roll_deg, int width) {
  // The reference: torch.round(tensor(deg / 360) * W), float64, halves to even.
  const double columns = std::nearbyint(roll_deg / 360.0 * width);
  if (!std::isfinite(columns)) throw Error("options: ground_roll_deg " + std::to_string(roll_deg) + " is too large");
  return static_cast<int>(std::fmod(columns, width));
}

double Model::fov_of(const EstimateOptions& o) const {
  if (o.fov_deg != 0 && o.crop_fov_deg != 0) throw Error("options: give either fov or crop_fov, not both");
  const double f = o.fov_deg != 0 ? o.fov_deg : o.crop_fov_deg;
  if (!std::isfinite(o.ground_roll_deg)) throw Error("options: ground_roll_deg is not finite");
  if (o.ground_roll_deg != 0 && config_.family != Family::Vigor)
    throw Error("options: a panorama roll (ground_roll_deg) applies to the VIGOR family only; this model is " +
                config_.family_name);
  if (o.ground_roll_deg != 0 && o.fov_deg != 0 && o.fov_deg != 360)
    throw Error("options: a panorama roll (ground_roll_deg) needs full panoramas, not fov_deg images");
  if (f == 0 || f == 360) return 360.0;
  if (config_.family != Family::Vigor)
    throw Error("options: a field of view applies to the VIGOR family only; this model is " + config_.family_name);
  if (!(f > 0 && f < 360)) throw Error("options: field of view must be in (0, 360] degrees, got " + std::to_string(f));
  if (config_.ground_circular)
    throw Error("options: a limited field of view needs a zero-padding VIGOR model (convert with --no-circular); "
                "this one pads circularly for 360 deg panoramas");
  const int cols = static_cast<int>(config_.ground_width * f / 360.0);
  if (cols < 32) throw Error("options: field of view " + std::to_string(f) + " deg keeps " + std::to_string(cols) +
                             " columns, fewer than the encoder's 32");
  return f;
}

Tensor Model::ground_input(const ImageView& ground, const EstimateOptions& o) const {
  const double fov = fov_of(o);
  const int h = config_.ground_height, full = config_.ground_width;
  const int cols = static_cast<int>(full * fov / 360.0);
  if (o.fov_deg != 0 && fov < 360.0)
    return preprocess(ground, h, cols, config_.normalize_mean, config_.normalize_std);
  Tensor x = preprocess(ground, h, full, config_.normalize_mean, config_.normalize_std);
  if (const int k = ground_roll_columns(o.ground_roll_deg, full); k != 0) {
    // [h, W, 3]: column c takes column (c - k) mod W, as torch.roll(x, k, dims=2)
    Tensor rolled({h, full, 3});
    for (int y = 0; y < h; ++y)
      for (int c = 0; c < full; ++c)
        std::copy_n(x.data() + (static_cast<int64_t>(y) * full + ((c - k) % full + full) % full) * 3, 3,
                    rolled.data() + (static_cast<int64_t>(y) * full + c) * 3);
    x = std::move(rolled);
  }
  if (cols == full) return x;
  // Reference evaluation crop: the first `cols` columns of the resized panorama.
  Tensor crop({h, cols, 3});
  for (int y = 0; y < h; ++y) std::copy_n(x.data() + y * full * 3, cols * 3, crop.data() + y * cols * 3);
  return crop;
}

Tensor Model::aerial_input(const ImageView& aerial) const {
  return preprocess(aerial, config_.aerial_size, config_.aerial_size, config_.normalize_mean, config_.normalize_std);
}

GroundEncoding Model::encode_ground(const Tensor& x, int threads) const {
  Context ctx(threads);
  return encode_ground(x, ctx);
}

GroundEncoding Model::encode_ground(const Tensor& x, Context& ctx) const {
  const int64_t full = config_.ground_width;
  const bool narrower_ok = config_.family == Family::Vigor && !config_.ground_circular;
  if (x.rank() != 3 || x.dim(0) != config_.ground_height || x.dim(2) != 3 || x.dim(1) > full ||
      (x.dim(1) != full && !narrower_ok))
    throw Error("encode_ground: expected a network input [" + std::to_string(config_.ground_height) + ", " +
                std::to_string(full) + ", 3]" + (narrower_ok ? " (or narrower)" : "") + ", got " +
                shape_string(x.shape()));
  require_finite(x, "encode_ground: input");
  GroundEncoding g;
  g.features = ground_encoder_.forward(x, ctx);
  // Finite input, non-finite output: the input's magnitude overflowed float.
  require_finite(g.features, "encode_ground: the encoder overflowed (input values too large?): features");
  const int64_t hf = g.features.dim(0), wf = g.features.dim(1);
  if (hf != config_.ground_feature_height)
    throw Error("encode_ground: feature volume " + shape_string(g.features.shape()) + " has " + std::to_string(hf) +
                " rows, the model mixes " + std::to_string(config_.ground_feature_height));
  for (int k = 0; k < 6; ++k) {
    const Tensor y = ground_channels_[k].forward(g.features, ctx);  // [H', W', C_k]
    const int64_t ck = y.dim(2);
    std::vector<float>& d = g.descriptors[k];
    d.assign(static_cast<std::size_t>(wf * ck), ground_row_bias_[k]);
    for (int64_t r = 0; r < hf; ++r)
      for (int64_t i = 0; i < wf * ck; ++i) d[i] += ground_row_mix_[k][r] * y[r * wf * ck + i];
    require_finite(d.data(), static_cast<int64_t>(d.size()), {static_cast<int64_t>(d.size())},
                   "encode_ground: overflow in descriptor G_" + std::to_string(k + 1));
  }
  return g;
}

AerialEncoding Model::encode_aerial(const Tensor& x, int threads) const {
  Context ctx(threads);
  return encode_aerial(x, ctx);
}

AerialEncoding Model::encode_aerial(const Tensor& x, Context& ctx) const {
  require_input(x, config_.aerial_size, config_.aerial_size, "encode_aerial");
  require_finite(x, "encode_aerial: input");
  AerialEncoding a;
  a.features = aerial_encoder_.forward(x, ctx, &a.taps);  // [16, 16, 1280]
  // A non-finite tap would flow into the features, so they are the one check
  // (decode() checks the taps of encodings given to it).
  require_finite(a.features, "encode_aerial: the encoder overflowed (input values too large?): features");
  const int64_t n = a.features.dim(0) / 2, c = a.features.dim(2);
  // 2x2 cells flattened as (channel, dy, dx) -> Linear -> A_1 [8, 8, D]
  Tensor cells = Tensor::uninitialized({n * n, 4 * c});
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j)
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx)
          for (int64_t k = 0; k < c; ++k)
            cells[(i * n + j) * 4 * c + k * 4 + dy * 2 + dx] = a.features.at(2 * i + dy, 2 * j + dx, k);
  a.descriptor_map = Tensor::uninitialized({n, n, aerial_projector_.out()});
  aerial_projector_.apply_rows(cells.data(), n * n, a.descriptor_map.data(), ctx);
  require_finite(a.descriptor_map, "encode_aerial: overflow in descriptor map A_1");
  return a;
}

DecoderOutput Model::decode(const GroundEncoding& g, const AerialEncoding& a, const std::vector<int>& prior,
                            int threads, DecoderTrace* trace) const {
  Context ctx(threads);
  return decode(g, a, prior, ctx, trace);
}

DecoderOutput Model::decode(const GroundEncoding& g, const AerialEncoding& a, const std::vector<int>& prior,
                            Context& ctx, DecoderTrace* trace) const {
  using Clock = std::chrono::steady_clock;
  auto seconds_since = [](Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  if (a.taps.size() != 5) throw Error("decode: the aerial encoding lacks its five encoder taps");
  // Encodings may be made by hand: NaN would spread (or vanish in a max) silently.
  for (int k = 0; k < 6; ++k)
    require_finite(g.descriptors[k].data(), static_cast<int64_t>(g.descriptors[k].size()),
                   {static_cast<int64_t>(g.descriptors[k].size())}, "decode: ground descriptor G_" + std::to_string(k + 1));
  require_finite(a.descriptor_map, "decode: aerial descriptor map A_1");
  for (const Tensor& t : a.taps) require_finite(t, "decode: aerial encoder tap");
  DecoderOutput out;
  const Tensor* skips[5] = {&a.taps[4], &a.taps[3], &a.taps[2], &a.taps[1], &a.taps[0]};  // 15, 10, 4, 2, 0
  // Takes its input by value and drops each tensor as soon as the next one
  // exists: the 512 x 512 levels are 16 MB a tensor (peak RSS).
  auto run_level = [&](const Level& level, Tensor in, int l, Context& c) {
    if (l == 5) return last_level_by_bands(level.up, level.conv.first, level.conv.second, in, c);
    Tensor x = level.up.forward(in, *skips[l], c);  // cat(up(in), skip)
    in = Tensor();
    x = level.conv.first.forward(x, c);
    return level.conv.second.forward(x, c);
  };
  auto match = [&](const Tensor& map, int l, Context& c) {
    const std::vector<float>& gk = g.descriptors[l];
    return match_descriptor(map, gk.data(), static_cast<int64_t>(gk.size()), config_.orientations,
                            config_.roll_steps[l], config_.window, c, &out.zero_windows[l]);
  };
  const int threads = ctx.threads();
  auto t0 = Clock::now();
  Tensor scores1 = match(a.descriptor_map, 0, ctx);
  double matching_s = seconds_since(t0), localization_s = 0;

  // Orientation: cat(M_1 with all R channels, l2norm(A_1)), then up without
  // matching. It needs only M_1, so with two threads or more it runs beside
  // the localisation decoder, each with half the threads.
  auto orientation = [&](Context& c) {
    const auto t_ori = Clock::now();
    const Tensor norm1 = l2_normalize_channels(a.descriptor_map, c);
    Tensor y = concat_channels({&scores1, &norm1});
    Tensor* ori_trace[3] = {nullptr, nullptr, nullptr};
    if (trace) ori_trace[0] = &trace->conv6_ori, ori_trace[1] = &trace->conv5_ori, ori_trace[2] = &trace->conv4_ori;
    for (int l = 0; l < 6; ++l) {
      y = run_level(ori_[l], std::move(y), l, c);
      if (l < 3 && ori_trace[l]) *ori_trace[l] = y;
    }
    Tensor field = l2_normalize_channels(y, c);
    c.add_time("orientation_decoder", seconds_since(t_ori));
    return field;
  };
  const int ori_threads = threads / 2;
  std::atomic<bool> localization_done{false};  // outlives the orientation stage (its future waits on destruction)
  Context ori_ctx = ctx.beside(all_once_done(localization_done, threads, ori_threads));
  std::future<Tensor> concurrent;
  if (threads >= 2) concurrent = std::async(std::launch::async, orientation, std::ref(ori_ctx));
  // Whichever decoder ends first leaves all threads to the other (with two
  // threads side by side they slow each other down, so either may be last).
  // Every kernel splits its work independently of the thread count, so the
  // result does not depend on when that happens.
  Context loc_ctx = ctx.beside(all_once_done(concurrent, threads, threads - ori_threads));

  // Localisation: at every level, match, then cat(max_r M_k, l2norm(A_k)).
  Tensor* loc_trace[3] = {nullptr, nullptr, nullptr};
  if (trace) loc_trace[0] = &trace->conv6, loc_trace[1] = &trace->conv5, loc_trace[2] = &trace->conv4;
  Tensor x = a.descriptor_map;
  for (int l = 0; l < 6; ++l) {
    t0 = Clock::now();
    Tensor input;  // cat(max_r M_k, l2norm(A_k)); the matching volume and A_k are dropped before the convs
    {
      Tensor m = l == 0 ? scores1 : match(x, l, loc_ctx);
      input = localization_input(m, prior, x, loc_ctx);
      if (trace) trace->scores[l] = std::move(m);
    }
    x = Tensor();
    matching_s += seconds_since(t0);
    t0 = Clock::now();
    x = run_level(loc_[l], std::move(input), l, loc_ctx);
    localization_s += seconds_since(t0);
    if (l < 3 && loc_trace[l]) *loc_trace[l] = x;
  }
  out.logits = std::move(x);
  localization_done = true;
  ctx.add_time("matching", matching_s);
  ctx.add_time("localization_decoder", localization_s);
  out.orientation = concurrent.valid() ? concurrent.get() : orientation(ctx);
  // Finite inputs, non-finite outputs: overflow (encodings of huge magnitude).
  require_finite(out.logits, "decode: overflow in the logits");
  require_finite(out.orientation, "decode: overflow in the orientation field");
  return out;
}

Estimate Model::estimate(const ImageView& ground, const ImageView& aerial, const EstimateOptions& o) const {
  Context ctx(o.threads);
  return estimate(ground, aerial, o, ctx);
}

double Model::aerial_turn_deg(double heading_deg) const {
  const std::optional<double> aligned = family_spec(config_.family).aligned_heading_deg;
  if (!aligned)
    throw Error("options: aerial_heading_deg: the " + config_.family_name +
                " family was trained on north-up aerial images; there is nothing to turn them to");
  if (!std::isfinite(heading_deg)) throw Error("options: aerial_heading_deg is not finite");
  return heading_deg - *aligned;
}

Estimate Model::estimate(const ImageView& ground, const ImageView& aerial, const EstimateOptions& o,
                         Context& ctx) const {
  if (o.aerial_heading_deg) {
    // Turn the aerial image, estimate on it, and give the pose back in the original frame.
    const double turn = aerial_turn_deg(*o.aerial_heading_deg);
    const RgbImage turned = rotate_pil(to_rgb(aerial), turn);  // to_rgb validates
    EstimateOptions inner = o;
    inner.aerial_heading_deg.reset();
    if (o.heading_prior_deg) inner.heading_prior_deg = *o.heading_prior_deg - turn;
    Estimate e = estimate(ground, view_of(turned), inner, ctx);
    const std::array<double, 2> p = rotation_pil(turn, aerial.width, aerial.height).to_source(e.u, e.v);
    e.u = p[0], e.v = p[1];
    e.heading_deg = wrap360(e.heading_deg + turn);
    e.aerial_turn_deg = turn;
    return e;
  }
  using Clock = std::chrono::steady_clock;
  auto seconds_since = [](Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  fov_of(o);  // reject bad options before anything runs
  const int threads = ctx.threads();
  // The encoders side by side: the ground one (the smaller in every family;
  // Oxford's input is a tenth of its aerial one) on half the threads, the
  // aerial one on the rest, and whichever ends first leaves all of them to
  // the other.
  // Whole encoders side by side waste less than each layer split over two
  // threads.
  const int ground_threads = threads / 2;
  GroundEncoding g;
  AerialEncoding a;
  {  // the encoders' contexts, and so their scratch, end before the decoders start (peak RSS)
    std::atomic<bool> aerial_done{false};
    Context ground_ctx = ctx.beside(all_once_done(aerial_done, threads, ground_threads));
    auto ground_encoding = [&] {
      const auto t0 = Clock::now();
      GroundEncoding e = encode_ground(ground_input(ground, o), ground_ctx);
      ground_ctx.add_time("ground_encoder", seconds_since(t0));
      return e;
    };
    std::future<GroundEncoding> ground_future;
    if (threads >= 2) ground_future = std::async(std::launch::async, ground_encoding);
    Context aerial_ctx = ctx.beside(all_once_done(ground_future, threads, threads - ground_threads));
    const auto t0 = Clock::now();
    a = encode_aerial(aerial_input(aerial), aerial_ctx);
    aerial_done = true;
    ctx.add_time("aerial_encoder", seconds_since(t0));
    g = ground_future.valid() ? ground_future.get() : ground_encoding();
  }
  return finish(g, a, aerial.width, aerial.height, o, ctx);
}

Estimate Model::estimate(const ImageView& ground, const AerialEncoding& a, int aerial_width, int aerial_height,
                         const EstimateOptions& o) const {
  fov_of(o);
  if (o.aerial_heading_deg)
    throw Error("options: aerial_heading_deg needs the aerial image (an encoding is of one image, turned or not)");
  Context ctx(o.threads);
  return finish(encode_ground(ground_input(ground, o), ctx), a, aerial_width, aerial_height, o, ctx);
}

Estimate Model::finish(const GroundEncoding& g, const AerialEncoding& a, int aerial_width, int aerial_height,
                       const EstimateOptions& o, Context& ctx) const {
  if (aerial_width <= 0 || aerial_height <= 0)
    throw Error("estimate: aerial image size " + std::to_string(aerial_width) + "x" + std::to_string(aerial_height) +
                " is not positive");
  const double fov = fov_of(o);
  std::vector<int> prior;
  if (o.heading_prior_deg) prior = prior_channels(config_, *o.heading_prior_deg, o.prior_halfwidth_deg, fov);
  DecoderTrace trace;
  DecoderOutput d = decode(g, a, prior, ctx, o.keep_scores ? &trace : nullptr);

  Estimate e;
  auto flag = [&e](EstimateFlag f, const std::string& text) {
    e.flags |= f;
    e.warnings.push_back(text);
  };
  for (int k = 0; k < 6; ++k) {
    if (d.zero_windows[k] == 0) continue;
    const bool g_zero = std::all_of(g.descriptors[k].begin(), g.descriptors[k].end(), [](float v) { return v == 0; });
    flag(kZeroNormMatching, std::string(g_zero ? "ground descriptor" : "aerial descriptor") + " norm is zero (or its square overflows) in " +
                                std::to_string(d.zero_windows[k]) + " level-" + std::to_string(k + 1) +
                                " matching windows (cell, orientation); cosine similarity taken as 0 there "
                                "(the reference gives NaN)");
  }
  // decode() returns finite logits, so the softmax's sum is >= exp(0) = 1:
  // the heatmap always has mass; what can degenerate is its shape.
  const float top = *std::max_element(d.logits.data(), d.logits.data() + d.logits.size());
  const int64_t tied = std::count(d.logits.data(), d.logits.data() + d.logits.size(), top);
  if (tied > 1)
    flag(kTiedMaximum, std::to_string(tied) + " cells share the top logit " + std::to_string(top) +
                           (tied == d.logits.size() ? " (the heatmap is flat)" : "") +
                           "; the first in row-major order is reported");
  Tensor heatmap = d.logits;
  softmax_all_inplace(heatmap, ctx);
  const int64_t best = std::max_element(heatmap.data(), heatmap.data() + heatmap.size()) - heatmap.data();
  const int64_t grid = heatmap.dim(1);
  if (heatmap[best] == 1.0f)
    flag(kSaturatedHeatmap, "heatmap saturated: one cell holds all the probability (the other logits are far "
                            "below the top one); confidence and spread say nothing");
  e.row = static_cast<int>(best / grid);
  e.col = static_cast<int>(best % grid);
  e.probability = heatmap[best];
  e.u = (e.col + 0.5) * aerial_width / static_cast<double>(grid);
  e.v = (e.row + 0.5) * aerial_height / static_cast<double>(heatmap.dim(0));
  e.native_angle_deg = native_angle_deg(d.orientation[best * 2], d.orientation[best * 2 + 1]);
  e.heading_deg = heading_from_native(config_, e.native_angle_deg, fov);
  if (o.keep_maps) {
    e.logits = std::move(d.logits);
    e.heatmap = std::move(heatmap);
    e.orientation = std::move(d.orientation);
  }
  if (o.keep_scores) e.scores.assign(std::make_move_iterator(trace.scores.begin()),
                                     std::make_move_iterator(trace.scores.end()));
  return e;
}

}  // namespace ccvpe

// layer_bench: every distinct layer shape of the three families (VIGOR, KITTI,
// Oxford RobotCar), timed on this project's kernels and on oneDNN's fastest
// primitive for the same shape, at 1 and 2 threads, and the two outputs
// compared (docs/layer-bench.md). Built only with -DCCVPE_BENCH_ONEDNN=ON.
//
//   layer_bench [--runs N] [--threads 1,2] [--family vigor|kitti|oxford|all]
//               [--kind 3x3,1x1,depthwise,1x1+dw,deconv,matching] [--out FILE]
//
// --out writes the markdown to FILE, keeping what FILE holds from a line
// "<!-- findings -->" on (the notes docs/layer-bench.md has under its tables).
//
// The shapes come from the family tables (efficientnet_b0(), family_spec())
// the way src/model/efficientnet.cpp and model.cpp build the layers; each
// shape is one row with how often an estimate runs it. Not covered: the
// squeeze-excitations, the aerial projector (Linear), residual adds and the
// L2 normalisations.
#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include <dnnl.hpp>

#include "ccvpe/family.hpp"
#include "ccvpe/isa.hpp"
#include "ccvpe/layers.hpp"
#include "ccvpe/matching.hpp"

#ifndef CCVPE_BUILD_TYPE
#define CCVPE_BUILD_TYPE "unknown"
#endif

namespace {

using namespace ccvpe;
using dnnl::memory;
using Tag = memory::format_tag;
using Args = std::unordered_map<int, memory>;
constexpr memory::data_type f32 = memory::data_type::f32;

enum class Kind { Conv3x3, Conv1x1, Depthwise, ExpandDw, Deconv, Matching };
const char* const kKinds[] = {"3x3", "1x1", "depthwise", "1x1+dw", "deconv", "matching"};
const char* kind_name(Kind k) { return kKinds[static_cast<int>(k)]; }

// One layer as the model runs it. Convs: [h, w, cin] -> cout channels.
// ExpandDw (Conv2d::forward_expanded): a 1x1 cin -> cout, swish, then the
// k x k depthwise conv on cout channels, swish. Deconv: [h, w, cin] ->
// [2h, 2w, cout], written beside `skip` channels of an encoder tap.
// Matching: map [h, w, cin], descriptor of g_len, cout = R orientations.
struct Spec {
  Kind kind;
  int h, w, cin, cout;
  int k = 1, stride = 1, groups = 1;
  Padding pad{};
  PadMode mode = PadMode::Zero;
  Activation act = Activation::None;
  bool winograd = false;
  int skip = 0, g_len = 0, step = 0;
  MatchingWindow window = MatchingWindow::Front;

  int ho() const { return extent(h, pad.top, pad.bottom); }
  int wo() const { return extent(w, pad.left, pad.right); }
  int extent(int n, int before, int after) const {
    if (kind == Kind::Deconv) return 2 * n;
    if (kind == Kind::Matching) return n;
    return static_cast<int>(conv_output_size(n, k, stride, before, after));
  }
  int out_channels() const { return cout + skip; }
  std::string text() const {
    std::ostringstream s;
    s << h << "x" << w << "x" << cin;
    const char* act_text = act == Activation::Swish ? " swish" : act == Activation::ReLU ? " relu" : "";
    const std::string kk =
        std::to_string(k) + "x" + std::to_string(k) + (stride > 1 ? "/" + std::to_string(stride) : "");
    switch (kind) {
      case Kind::Conv3x3:
      case Kind::Conv1x1: s << " → " << cout << ", " << kk; break;
      case Kind::Depthwise: s << ", " << kk << " dw"; break;
      case Kind::ExpandDw: s << " → " << cout << " 1x1 swish, " << kk << " dw"; break;
      case Kind::Deconv:
        s << " → " << 2 * h << "x" << 2 * w << "x" << cout;
        if (skip) s << " + " << skip << " skip";
        break;
      case Kind::Matching:
        s << ", g " << g_len << ", R " << cout << " step " << step << ", " << window_name(window);
        break;
    }
    s << act_text << (mode == PadMode::CircularW ? " circ" : "");
    return s.str();
  }
  std::string key() const { return std::string(kind_name(kind)) + " " + text() + (winograd ? " W" : ""); }
};

struct Site {
  Spec spec;
  Family family;
  std::string name;
};

Spec conv_spec(Kind kind, int h, int w, int cin, int cout, int k, int stride, int groups, PadMode mode,
               Activation act) {
  Spec s{kind, h, w, cin, cout};
  s.k = k, s.stride = stride, s.groups = groups, s.act = act;
  s.pad = static_same_padding(k, stride);
  s.mode = k == 1 ? PadMode::Zero : mode;  // nothing to pad: VIGOR's 1x1s are the same shapes as the others'
  return s;
}

// src/model/efficientnet.cpp: a block whose expanded map has this many floats runs Conv2d::forward_expanded.
constexpr int64_t kExpandedBandFloats = int64_t{2} << 20;

// One EfficientNet-B0 (efficientnet.cpp); returns the head's output size.
std::pair<int, int> encoder(std::vector<Site>& out, Family f, const std::string& e, int h, int w, PadMode mode) {
  const EfficientNetB0Table& b0 = efficientnet_b0();
  const Spec stem = conv_spec(Kind::Conv3x3, h, w, 3, b0.stem_channels, 3, 2, 1, mode, Activation::Swish);
  out.push_back({stem, f, e + ".stem"});
  h = stem.ho(), w = stem.wo();
  int index = 0;
  for (const B0Stage& st : b0.stages)
    for (int r = 0; r < st.repeats; ++r, ++index) {
      const int in = r == 0 ? st.in : st.out, stride = r == 0 ? st.stride : 1, c = in * st.expand;
      const std::string b = e + ".b" + std::to_string(index);
      const Spec dw = conv_spec(Kind::Depthwise, h, w, c, c, st.kernel, stride, c, mode, Activation::Swish);
      if (st.expand != 1 && int64_t{h} * w * c >= kExpandedBandFloats) {
        Spec fused = dw;
        fused.kind = Kind::ExpandDw, fused.cin = in;
        out.push_back({fused, f, b + ".expand+dw"});
      } else {
        if (st.expand != 1)
          out.push_back({conv_spec(Kind::Conv1x1, h, w, in, c, 1, 1, 1, mode, Activation::Swish), f, b + ".expand"});
        out.push_back({dw, f, b + ".dw"});
      }
      h = dw.ho(), w = dw.wo();
      out.push_back({conv_spec(Kind::Conv1x1, h, w, c, st.out, 1, 1, 1, mode, Activation::None), f, b + ".project"});
    }
  out.push_back(
      {conv_spec(Kind::Conv1x1, h, w, b0.stages.back().out, b0.head_channels, 1, 1, 1, mode, Activation::Swish), f,
       e + ".head"});
  return {h, w};
}

// Every layer of one estimate of family f (model.cpp), in order.
std::vector<Site> family_layers(Family f) {
  const FamilySpec& s = family_spec(f);
  const EfficientNetB0Table& b0 = efficientnet_b0();
  std::vector<Site> out;
  const auto [hf, wf] =
      encoder(out, f, "G", s.ground_height, s.ground_width, s.ground_circular ? PadMode::CircularW : PadMode::Zero);
  for (int k = 0; k < 6; ++k)
    out.push_back({conv_spec(Kind::Conv1x1, hf, wf, b0.head_channels, s.descriptor_channels[k], 1, 1, 1, PadMode::Zero,
                             Activation::None),
                   f, "G.desc" + std::to_string(k + 1)});
  encoder(out, f, "A", aerial_input_size(), aerial_input_size(), PadMode::Zero);
  std::vector<int> block_out;
  for (const B0Stage& st : b0.stages) block_out.insert(block_out.end(), static_cast<size_t>(st.repeats), st.out);
  const int D = s.descriptor_length, R = s.orientations;
  for (int l = 0; l < 6; ++l) {  // the localisation decoder's matching at each level
    Spec m{Kind::Matching, 8 << l, 8 << l, l == 0 ? D : s.loc_decoder[l - 1].second, R};
    m.g_len = wf * s.descriptor_channels[l], m.step = s.roll_steps[l], m.window = s.window;
    out.push_back({m, f, "match" + std::to_string(l + 1)});
  }
  for (int ori = 0; ori < 2; ++ori) {
    const auto& widths = ori ? s.ori_decoder : s.loc_decoder;
    const std::string sfx = ori ? "_ori" : "";
    int in = ori ? D + R : D + 1;  // level 1: all R scores, or their max, beside A_1
    for (int l = 0; l < 6; ++l) {
      const int n = 8 << l, up = l < 5 ? widths[l].first : 16, o = l < 5 ? widths[l].second : 16;
      const int skip = l < 5 ? block_out[static_cast<size_t>(b0.skip_blocks[l])] : 0;
      const std::string k = std::to_string(6 - l);
      Spec d{Kind::Deconv, n, n, in, up};
      d.skip = skip;
      out.push_back({d, f, "deconv" + k + sfx});
      Spec c1{Kind::Conv3x3, 2 * n, 2 * n, up + skip, o};
      c1.k = 3, c1.pad = Padding{1, 1, 1, 1}, c1.act = Activation::ReLU, c1.winograd = true;
      Spec c2 = c1;
      c2.cin = o, c2.cout = l < 5 ? o : ori ? 2 : 1, c2.act = Activation::None, c2.winograd = c2.cout >= 16;
      out.push_back({c1, f, "conv" + k + sfx + ".0"});
      out.push_back({c2, f, "conv" + k + sfx + ".2"});
      in = ori ? o : o + 1;
    }
  }
  return out;
}

struct Result {
  double ours_ms = 0, dnnl_ms = 0, diff = 0;
  std::string ours_alg, dnnl_impl;
  bool disturbed = false;  // other processes took CPU time in every try
};

struct Row {
  Spec spec;
  std::map<Family, int> count;
  std::vector<std::string> sites;
  std::map<int, Result> at;  // by thread count
};

// ---------------------------------------------------------------- timing

std::string fixed(double v, int digits);

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
double once_ms(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return ms_since(t0);
}
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// Medians of `runs` samples of a and b, interleaved (the VM drifts), after
// two warm-up calls each; a sample is the mean of enough calls to take >= 5 ms.
std::pair<double, double> time_pair(const std::function<void()>& a, const std::function<void()>& b, int runs) {
  const double wa = std::min(once_ms(a), once_ms(a)), wb = std::min(once_ms(b), once_ms(b));
  auto calls = [](double w) { return std::clamp(static_cast<int>(std::ceil(5.0 / std::max(w, 1e-3))), 1, 200); };
  auto sample = [](const std::function<void()>& f, int n) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) f();
    return ms_since(t0) / n;
  };
  const int na = calls(wa), nb = calls(wb);
  std::vector<double> va, vb;
  for (int r = 0; r < runs; ++r) va.push_back(sample(a, na)), vb.push_back(sample(b, nb));
  return {median(va), median(vb)};
}

// CPU seconds the whole machine and this process have run (/proc/stat, /proc/self/stat; steal
// time counts as the machine's: the VM's host ran something else).
std::pair<double, double> cpu_seconds() {
  const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
  std::ifstream stat("/proc/stat");
  std::string cpu;
  double user = 0, nice = 0, system = 0, idle = 0, iowait = 0, irq = 0, softirq = 0, steal = 0;
  stat >> cpu >> user >> nice >> system >> idle >> iowait >> irq >> softirq >> steal;
  std::ifstream self("/proc/self/stat");
  std::string line;
  std::getline(self, line);
  std::istringstream fields(line.substr(line.rfind(')') + 2));  // after "pid (comm) "
  std::string field;
  double mine = 0;
  for (int i = 3; i <= 15 && fields >> field; ++i)
    if (i >= 14) mine += std::atof(field.c_str());  // utime, stime
  return {(user + nice + system + irq + softirq + steal) / tick, mine / tick};
}

// ---------------------------------------------------------------- data

struct Data {
  Tensor x, skip;
  std::vector<float> w, b, w2, b2, g;  // ExpandDw: w, b the 1x1's, w2, b2 the depthwise conv's
};

std::vector<float> uniform(std::mt19937& rng, int64_t n, float a) {
  std::uniform_real_distribution<float> u(-a, a);
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = u(rng);
  return v;
}
Tensor uniform_tensor(std::mt19937& rng, Shape shape) {
  Tensor t(shape);
  const std::vector<float> v = uniform(rng, t.size(), 1.0f);
  std::copy(v.begin(), v.end(), t.data());
  return t;
}

Data make_data(const Spec& s, unsigned seed) {
  std::mt19937 rng(seed);
  Data d;
  d.x = uniform_tensor(rng, {s.h, s.w, s.cin});
  auto weights = [&](int64_t n, int64_t fan_in) {
    return uniform(rng, n, std::sqrt(3.0f / static_cast<float>(fan_in)));
  };
  switch (s.kind) {
    case Kind::ExpandDw:
      d.w = weights(int64_t{s.cout} * s.cin, s.cin), d.b = uniform(rng, s.cout, 0.1f);
      d.w2 = weights(int64_t{s.cout} * s.k * s.k, s.k * s.k), d.b2 = uniform(rng, s.cout, 0.1f);
      break;
    case Kind::Deconv:
      d.w = weights(int64_t{s.cin} * s.cout * 4, s.cin), d.b = uniform(rng, s.cout, 0.1f);
      if (s.skip) d.skip = uniform_tensor(rng, {2 * s.h, 2 * s.w, s.skip});
      break;
    case Kind::Matching: d.g = uniform(rng, s.g_len, 1.0f); break;
    default: {
      const int64_t fan_in = int64_t{s.cin} / s.groups * s.k * s.k;
      d.w = weights(s.cout * fan_in, fan_in), d.b = uniform(rng, s.cout, 0.1f);
    }
  }
  return d;
}

// ---------------------------------------------------------------- our side

// The layer built as the model builds it; run() is one forward.
std::function<Tensor(Context&)> ours(const Spec& s, const Data& d) {
  switch (s.kind) {
    case Kind::Conv3x3:
    case Kind::Conv1x1:
    case Kind::Depthwise: {
      auto c = std::make_shared<Conv2d>(d.w.data(), d.b.data(), s.cin, s.cout, s.k, s.k, s.stride, s.pad, s.groups,
                                        s.mode, s.act);
      if (s.winograd) c->use_winograd();
      return [c, &d](Context& ctx) { return c->forward(d.x, ctx); };
    }
    case Kind::ExpandDw: {
      auto e = std::make_shared<Conv2d>(d.w.data(), d.b.data(), s.cin, s.cout, 1, 1, 1, Padding{}, 1, s.mode,
                                        Activation::Swish);
      auto dw = std::make_shared<Conv2d>(d.w2.data(), d.b2.data(), s.cout, s.cout, s.k, s.k, s.stride, s.pad, s.cout,
                                         s.mode, Activation::Swish);
      return [e, dw, &d](Context& ctx) { return dw->forward_expanded(*e, d.x, ctx); };
    }
    case Kind::Deconv: {
      auto up = std::make_shared<ConvTranspose2x2>(d.w.data(), d.b.data(), s.cin, s.cout);
      return [up, &d](Context& ctx) { return d.skip.empty() ? up->forward(d.x, ctx) : up->forward(d.x, d.skip, ctx); };
    }
    case Kind::Matching:
      return
          [&s, &d](Context& ctx) { return match_descriptor(d.x, d.g.data(), s.g_len, s.cout, s.step, s.window, ctx); };
  }
  return {};
}

// The algorithm our layer runs, from the context's layer timings ("conv.winograd" -> "winograd").
std::string our_algorithm(const std::function<Tensor(Context&)>& f) {
  Context probe(1);
  probe.record_layers(true);
  f(probe);
  std::string names;
  for (const auto& [name, seconds] : probe.timings()) {
    const std::string n = name.rfind("conv.", 0) == 0 ? name.substr(5) : name;
    names += (names.empty() ? "" : "+") + n;
  }
  return names;
}

// ---------------------------------------------------------------- oneDNN side

struct Dnn {
  dnnl::engine eng{dnnl::engine::kind::cpu, 0};
  dnnl::stream strm{eng};
  memory user(const memory::desc& md, const float* p) { return memory(md, eng, const_cast<float*>(p)); }
  // m in the layout `want` (a reorder, untimed, when it is not).
  memory into(const memory::desc& want, memory m) {
    if (m.get_desc() == want) return m;
    memory r(want, eng);
    dnnl::reorder(m, r).execute(strm, m, r);
    strm.wait();
    return r;
  }
};

// The primitives that compute one layer, their arguments bound.
struct Candidate {
  std::vector<std::pair<dnnl::primitive, Args>> steps;
  memory out;
  std::string impl;
  std::vector<std::shared_ptr<std::vector<float>>> keep;  // user buffers that memories wrap
  void run(dnnl::stream& s) {
    for (auto& [p, a] : steps) p.execute(s, a);
    s.wait();
  }
  void add(dnnl::primitive p, Args a, const char* impl_name) {
    steps.emplace_back(std::move(p), std::move(a));
    impl += (impl.empty() ? "" : " + ") + std::string(impl_name);
  }
};

dnnl::primitive_attr attr_with(Activation act, dnnl::post_ops po = {}) {
  if (act == Activation::Swish) po.append_eltwise(1.0f, dnnl::algorithm::eltwise_swish, 1.0f, 0.0f);
  if (act == Activation::ReLU) po.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
  dnnl::primitive_attr a;
  a.set_post_ops(po);
  return a;
}

memory::dims conv_weight_dims(int cin, int cout, int k, int groups) {
  return groups > 1 ? memory::dims{groups, cout / groups, cin / groups, k, k} : memory::dims{cout, cin, k, k};
}

// Appends conv(src) to c: src [1, cin, h, w] (the user's nhwc, or a previous
// step's output in its layout), weights OIHW as the project takes them.
memory add_conv(Dnn& d, Candidate& c, memory src, bool from_user, int h, int w, int cin, int cout, int k, int stride,
                int groups, Padding pad, int ho, int wo, Activation act, const float* wt, const float* bias,
                dnnl::algorithm alg) {
  const memory::dims wdims = conv_weight_dims(cin, cout, k, groups);
  const memory::desc src_md = from_user ? memory::desc({1, cin, h, w}, f32, Tag::any) : src.get_desc();
  const dnnl::convolution_forward::desc cd(dnnl::prop_kind::forward_inference, alg, src_md,
                                           memory::desc(wdims, f32, Tag::any), memory::desc({cout}, f32, Tag::any),
                                           memory::desc({1, cout, ho, wo}, f32, Tag::any), {stride, stride},
                                           {pad.top, pad.left}, {pad.bottom, pad.right});
  const dnnl::convolution_forward::primitive_desc pd(cd, attr_with(act), d.eng);
  memory s = d.into(pd.src_desc(), src);
  memory wm = d.into(pd.weights_desc(), d.user(memory::desc(wdims, f32, groups > 1 ? Tag::goihw : Tag::oihw), wt));
  memory bm = d.into(pd.bias_desc(), d.user(memory::desc({cout}, f32, Tag::x), bias));
  memory dst(pd.dst_desc(), d.eng);
  c.add(dnnl::convolution_forward(pd),
        {{DNNL_ARG_SRC, s}, {DNNL_ARG_WEIGHTS, wm}, {DNNL_ARG_BIAS, bm}, {DNNL_ARG_DST, dst}}, pd.impl_info_str());
  return dst;
}

// x [h, w, c] with its W borders wrapped (CircularW), so that oneDNN, which
// has no circular padding, pads W by nothing.
std::vector<float> wrap_w(const Tensor& x, int left, int right) {
  const int64_t h = x.dim(0), w = x.dim(1), c = x.dim(2), wp = w + left + right;
  std::vector<float> out(static_cast<size_t>(h * wp * c));
  for (int64_t y = 0; y < h; ++y)
    for (int64_t j = 0; j < wp; ++j)
      std::copy_n(x.data() + (y * w + ((j - left) % w + w) % w) * c, c, out.data() + (y * wp + j) * c);
  return out;
}

// The ways oneDNN computes layer s (each of which the caller times).
std::vector<Candidate> onednn(Dnn& d, const Spec& s, const Data& data, std::vector<float>& wrapped) {
  std::vector<Candidate> out;
  auto nhwc = [](int c, int h, int w) { return memory::desc({1, c, h, w}, f32, Tag::nhwc); };
  const bool circ = s.mode == PadMode::CircularW && s.k > 1;
  Padding pad = s.pad;
  int w_in = s.w;
  const float* x = data.x.data();
  if (circ) {
    wrapped = wrap_w(data.x, pad.left, pad.right);
    x = wrapped.data(), w_in += pad.left + pad.right, pad.left = pad.right = 0;
  }
  auto attempt = [&](const std::function<void(Candidate&)>& build) {
    try {
      Candidate c;
      build(c);
      out.push_back(std::move(c));
    } catch (const dnnl::error&) {  // this primitive does not take the shape
    }
  };
  switch (s.kind) {
    case Kind::Conv3x3:
    case Kind::Conv1x1:
    case Kind::Depthwise: {
      std::vector<dnnl::algorithm> algs{dnnl::algorithm::convolution_auto};
      if (s.k == 3 && s.stride == 1 && s.groups == 1) algs.push_back(dnnl::algorithm::convolution_winograd);
      for (const dnnl::algorithm alg : algs)
        attempt([&](Candidate& c) {
          c.out = add_conv(d, c, d.user(nhwc(s.cin, s.h, w_in), x), true, s.h, w_in, s.cin, s.cout, s.k, s.stride,
                           s.groups, pad, s.ho(), s.wo(), s.act, data.w.data(), data.b.data(), alg);
        });
      break;
    }
    case Kind::ExpandDw: {
      // The 1x1 (on the wrapped input when circular: it is pointwise) and the depthwise conv, two primitives...
      attempt([&](Candidate& c) {
        const memory e =
            add_conv(d, c, d.user(nhwc(s.cin, s.h, w_in), x), true, s.h, w_in, s.cin, s.cout, 1, 1, 1, Padding{}, s.h,
                     w_in, Activation::Swish, data.w.data(), data.b.data(), dnnl::algorithm::convolution_auto);
        c.out = add_conv(d, c, e, false, s.h, w_in, s.cout, s.cout, s.k, s.stride, s.cout, pad, s.ho(), s.wo(),
                         Activation::Swish, data.w2.data(), data.b2.data(), dnnl::algorithm::convolution_auto);
      });
      // ... or one: the 1x1 with the depthwise conv as its post-op (oneDNN: 3x3, padding 1 only).
      if (!circ && s.k == 3 && pad.top == 1 && pad.left == 1)
        attempt([&](Candidate& c) {
          dnnl::post_ops po;
          po.append_eltwise(1.0f, dnnl::algorithm::eltwise_swish, 1.0f, 0.0f);
          po.append_dw(f32, f32, f32, s.k, s.stride, 1, 0, {});
          const dnnl::convolution_forward::desc cd(
              dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_auto,
              memory::desc({1, s.cin, s.h, s.w}, f32, Tag::any), memory::desc({s.cout, s.cin, 1, 1}, f32, Tag::any),
              memory::desc({s.cout}, f32, Tag::any), memory::desc({1, s.cout, s.h, s.w}, f32, Tag::any), {1, 1}, {0, 0},
              {0, 0});
          const dnnl::convolution_forward::primitive_desc pd(cd, attr_with(Activation::Swish, po), d.eng);
          auto arg_md = [&](int arg) { return pd.query_md(dnnl::query::exec_arg_md, arg); };
          const int dw_w = DNNL_ARG_ATTR_POST_OP_DW | DNNL_ARG_WEIGHTS, dw_b = DNNL_ARG_ATTR_POST_OP_DW | DNNL_ARG_BIAS;
          Args a{{DNNL_ARG_SRC, d.into(pd.src_desc(), d.user(nhwc(s.cin, s.h, s.w), x))},
                 {DNNL_ARG_WEIGHTS, d.into(pd.weights_desc(),
                                           d.user(memory::desc({s.cout, s.cin, 1, 1}, f32, Tag::oihw), data.w.data()))},
                 {DNNL_ARG_BIAS, d.into(pd.bias_desc(), d.user(memory::desc({s.cout}, f32, Tag::x), data.b.data()))},
                 {dw_w, d.into(arg_md(dw_w),
                               d.user(memory::desc(conv_weight_dims(s.cout, s.cout, s.k, s.cout), f32, Tag::goihw),
                                      data.w2.data()))},
                 {dw_b, d.into(arg_md(dw_b), d.user(memory::desc({s.cout}, f32, Tag::x), data.b2.data()))}};
          c.out = memory(pd.dst_desc(), d.eng);
          a[DNNL_ARG_DST] = c.out;
          c.add(dnnl::convolution_forward(pd), std::move(a), pd.impl_info_str());
          c.impl += " (dw post-op)";
        });
      break;
    }
    case Kind::Deconv:
      attempt([&](Candidate& c) {
        const dnnl::deconvolution_forward::desc dd(
            dnnl::prop_kind::forward_inference, dnnl::algorithm::deconvolution_direct,
            memory::desc({1, s.cin, s.h, s.w}, f32, Tag::any), memory::desc({s.cout, s.cin, 2, 2}, f32, Tag::any),
            memory::desc({s.cout}, f32, Tag::any), memory::desc({1, s.cout, 2 * s.h, 2 * s.w}, f32, Tag::any), {2, 2},
            {0, 0}, {0, 0});
        const dnnl::deconvolution_forward::primitive_desc pd(dd, d.eng);
        memory dst(pd.dst_desc(), d.eng);
        c.add(dnnl::deconvolution_forward(pd),
              {{DNNL_ARG_SRC, d.into(pd.src_desc(), d.user(nhwc(s.cin, s.h, s.w), x))},
               {DNNL_ARG_WEIGHTS,
                d.into(pd.weights_desc(), d.user(memory::desc({s.cout, s.cin, 2, 2}, f32, Tag::iohw), data.w.data()))},
               {DNNL_ARG_BIAS, d.into(pd.bias_desc(), d.user(memory::desc({s.cout}, f32, Tag::x), data.b.data()))},
               {DNNL_ARG_DST, dst}},
              pd.impl_info_str());
        c.out = dst;
        if (!s.skip) return;
        // cat(deconv, skip) along channels by a concat primitive, the skip in the deconv output's layout.
        Tag layout = Tag::nhwc;
        for (const Tag t : {Tag::nChw16c, Tag::nChw8c, Tag::nchw, Tag::nhwc})
          if (memory::desc({1, s.cout, 2 * s.h, 2 * s.w}, f32, t) == pd.dst_desc()) layout = t;
        const memory skip = d.into(memory::desc({1, s.skip, 2 * s.h, 2 * s.w}, f32, layout),
                                   d.user(nhwc(s.skip, 2 * s.h, 2 * s.w), data.skip.data()));
        const dnnl::concat::primitive_desc cat(1, {dst.get_desc(), skip.get_desc()}, d.eng);
        c.out = memory(cat.dst_desc(), d.eng);
        c.add(dnnl::concat(cat),
              {{DNNL_ARG_MULTIPLE_SRC, dst}, {DNNL_ARG_MULTIPLE_SRC + 1, skip}, {DNNL_ARG_DST, c.out}},
              cat.impl_info_str());
      });
      break;
    case Kind::Matching:
      attempt([&](Candidate& c) {
        // X [P, C] the map's pixels; Gr [C, R] puts g at each window's channels, Mask [C, R] (one column
        // when the windows span all C) marks them (as matching.cpp). squares = X.^2 (eltwise),
        // norms = |g|^-1 (squares x Mask)^-1/2 (matmul + pow post-op), scores = (X x Gr) * norms
        // (matmul + binary-multiply post-op, or a binary primitive when the windows share a norm).
        const int64_t P = int64_t{s.h} * s.w, C = s.cin, R = s.cout;
        const bool whole = s.g_len == C;
        const int64_t nr = whole ? 1 : R;
        const int64_t start = s.window == MatchingWindow::Front ? 0 : static_cast<int64_t>(C / 2.0 - s.g_len / 2.0);
        auto gr = std::make_shared<std::vector<float>>(static_cast<size_t>(C * R), 0.0f);
        auto mask = std::make_shared<std::vector<float>>(static_cast<size_t>(C * nr), whole ? 1.0f : 0.0f);
        double g2 = 0;
        for (int k = 0; k < s.g_len; ++k) g2 += double{data.g[k]} * data.g[k];
        for (int64_t r = 0; r < R; ++r)
          for (int64_t k = 0; k < s.g_len; ++k) {
            const int64_t ch = (start + k + r * s.step) % C;
            (*gr)[ch * R + r] = data.g[k];
            if (!whole) (*mask)[ch * R + r] = 1.0f;
          }
        const float inv_g = static_cast<float>(1.0 / std::sqrt(g2));
        c.keep = {gr, mask};
        const memory::desc xd({P, C}, f32, Tag::ab), nd({P, nr}, f32, Tag::ab), sd({P, R}, f32, Tag::ab);
        const memory xm = d.user(xd, x), sq(xd, d.eng), norms(nd, d.eng);
        const dnnl::eltwise_forward::primitive_desc square(
            dnnl::eltwise_forward::desc(dnnl::prop_kind::forward_inference, dnnl::algorithm::eltwise_square, xd, 0, 0),
            d.eng);
        c.add(dnnl::eltwise_forward(square), {{DNNL_ARG_SRC, xm}, {DNNL_ARG_DST, sq}}, square.impl_info_str());
        dnnl::post_ops pow;
        pow.append_eltwise(1.0f, dnnl::algorithm::eltwise_pow, inv_g, -0.5f);
        dnnl::primitive_attr pow_attr;
        pow_attr.set_post_ops(pow);
        const dnnl::matmul::primitive_desc mm1(dnnl::matmul::desc(xd, memory::desc({C, nr}, f32, Tag::any), nd),
                                               pow_attr, d.eng);
        c.add(
            dnnl::matmul(mm1),
            {{DNNL_ARG_SRC, sq},
             {DNNL_ARG_WEIGHTS, d.into(mm1.weights_desc(), d.user(memory::desc({C, nr}, f32, Tag::ab), mask->data()))},
             {DNNL_ARG_DST, norms}},
            mm1.impl_info_str());
        c.out = memory(sd, d.eng);
        const dnnl::matmul::desc md2(xd, memory::desc({C, R}, f32, Tag::any), sd);
        dnnl::post_ops mul;
        mul.append_binary(dnnl::algorithm::binary_mul, nd);
        dnnl::primitive_attr mul_attr;
        mul_attr.set_post_ops(mul);
        // The post-op only where norms has the scores' shape: oneDNN 2.6 takes a [P, 1] one too, but
        // in its reference matmul, and that gives wrong scores.
        bool fused = !whole;
        dnnl::matmul::primitive_desc mm2;
        try {
          if (fused) mm2 = dnnl::matmul::primitive_desc(md2, mul_attr, d.eng);
        } catch (const dnnl::error&) {
          fused = false;
        }
        if (!fused) mm2 = dnnl::matmul::primitive_desc(md2, d.eng);
        Args a{{DNNL_ARG_SRC, xm},
               {DNNL_ARG_WEIGHTS, d.into(mm2.weights_desc(), d.user(memory::desc({C, R}, f32, Tag::ab), gr->data()))},
               {DNNL_ARG_DST, c.out}};
        if (fused) a[DNNL_ARG_ATTR_MULTIPLE_POST_OP(0) | DNNL_ARG_SRC_1] = norms;
        c.add(dnnl::matmul(mm2), std::move(a), mm2.impl_info_str());
        if (!fused) {
          const dnnl::binary::primitive_desc b(dnnl::binary::desc(dnnl::algorithm::binary_mul, sd, nd, sd), d.eng);
          c.add(dnnl::binary(b), {{DNNL_ARG_SRC_0, c.out}, {DNNL_ARG_SRC_1, norms}, {DNNL_ARG_DST, c.out}},
                b.impl_info_str());
        }
      });
      break;
  }
  return out;
}

// max |a - b| / max |b|, a ours [H, W, C], b oneDNN's output read back as nhwc (or [P, R]).
double compare(Dnn& d, const Tensor& ours_out, Candidate& c, const Spec& s) {
  const int ch = s.kind == Kind::Matching ? s.cout : s.out_channels();
  const memory::desc plain = s.kind == Kind::Matching ? memory::desc({int64_t{s.h} * s.w, ch}, f32, Tag::ab)
                                                      : memory::desc({1, ch, s.ho(), s.wo()}, f32, Tag::nhwc);
  const memory m = d.into(plain, c.out);
  const float* b = static_cast<const float*>(m.get_data_handle());
  if (ours_out.size() != static_cast<int64_t>(plain.get_size() / sizeof(float))) return INFINITY;
  double diff = 0, top = 0;
  for (int64_t i = 0; i < ours_out.size(); ++i) {
    diff = std::max(diff, std::fabs(double{ours_out[i]} - b[i]));
    top = std::max(top, std::fabs(double{b[i]}));
  }
  return top > 0 ? diff / top : diff;
}

// ---------------------------------------------------------------- table

std::string fixed(double v, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}
std::string ms(double v) { return fixed(v, v < 1 ? 3 : v < 10 ? 2 : 1); }
std::string ratio(double ours_ms, double dnnl_ms) {
  const double r = ours_ms / dnnl_ms;
  return r > 1.05 ? "**" + fixed(r, 2) + "**" : fixed(r, 2);
}
std::string sci(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1e", v);
  return buf;
}

const char* short_family(Family f) { return f == Family::Vigor ? "V" : f == Family::Kitti ? "K" : "O"; }

std::string count_text(const Row& r) {
  const int first = r.count.begin()->second;
  if (std::all_of(r.count.begin(), r.count.end(), [&](const auto& c) { return c.second == first; }))
    return std::to_string(first);
  std::string t;
  for (const auto& [f, n] : r.count) t += (t.empty() ? "" : " ") + std::string(short_family(f)) + std::to_string(n);
  return t;
}

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line, model = "unknown", flags;
  int cpus = 0;
  while (std::getline(in, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string key = line.substr(0, line.find_first_of(" \t")), value = line.substr(colon + 1);
    if (key == "processor") ++cpus;
    if (line.rfind("model name", 0) == 0 && model == "unknown") model = value.substr(value.find_first_not_of(' '));
    if (key == "flags" && flags.empty()) flags = value + " ";
  }
  std::string isa = flags.find(" avx512f ") != std::string::npos ? "AVX-512"
                    : flags.find(" avx2 ") != std::string::npos  ? "AVX2"
                                                                 : "";
  return model + " (" + std::to_string(cpus) + " logical CPUs" + (isa.empty() ? "" : ", " + isa) + ")";
}

const char* dnnl_isa_name(dnnl::cpu_isa isa) {
  switch (isa) {
    case dnnl::cpu_isa::sse41: return "sse41";
    case dnnl::cpu_isa::avx: return "avx";
    case dnnl::cpu_isa::avx2: return "avx2";
    case dnnl::cpu_isa::avx2_vnni: return "avx2_vnni";
    case dnnl::cpu_isa::avx512_core: return "avx512_core";
    case dnnl::cpu_isa::avx512_core_vnni: return "avx512_core_vnni";
    case dnnl::cpu_isa::avx512_core_bf16: return "avx512_core_bf16";
    case dnnl::cpu_isa::avx512_core_amx: return "avx512_core_amx";
    default: return "other";
  }
}

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');) out.push_back(item);
  return out;
}

int usage(const char* why) {
  std::cerr << "layer_bench: " << why << "\n"
            << "usage: layer_bench [--runs N] [--threads 1,2] [--family vigor|kitti|oxford|all]\n"
               "                   [--kind 3x3,1x1,depthwise,1x1+dw,deconv,matching] [--out FILE]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 5;
  std::vector<int> threads{1, 2};
  std::vector<Family> families = all_families();
  std::vector<std::string> kinds;
  std::string out_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") return usage("each layer shape on this project's kernels and on oneDNN's"), 0;
    if (i + 1 >= argc) return usage(("missing value after " + a).c_str());
    const std::string v = argv[++i];
    if (a == "--runs") {
      runs = std::atoi(v.c_str());
      if (runs < 1) return usage("--runs must be >= 1");
    } else if (a == "--threads") {
      threads.clear();
      for (const std::string& t : split(v)) threads.push_back(std::atoi(t.c_str()));
      if (threads.empty() || *std::min_element(threads.begin(), threads.end()) < 1) return usage("bad --threads");
    } else if (a == "--family") {
      Family f;
      if (v != "all" && !family_from_name(v, f)) return usage(("unknown family " + v).c_str());
      if (v != "all") families = {f};
    } else if (a == "--kind") {
      kinds = split(v);
      for (const std::string& k : kinds)
        if (std::find(std::begin(kKinds), std::end(kKinds), k) == std::end(kKinds))
          return usage(("unknown kind " + k).c_str());
    } else if (a == "--out") {
      out_path = v;
    } else {
      return usage(("unknown option " + a).c_str());
    }
  }

  // The distinct shapes, in the order an estimate first meets them.
  std::vector<Row> rows;
  std::map<std::string, size_t> index;
  for (const Family f : families)
    for (const Site& site : family_layers(f)) {
      if (!kinds.empty() && std::find(kinds.begin(), kinds.end(), kind_name(site.spec.kind)) == kinds.end()) continue;
      const auto [it, fresh] = index.emplace(site.spec.key(), rows.size());
      if (fresh) rows.push_back(Row{site.spec, {}, {}, {}});
      Row& r = rows[it->second];
      ++r.count[f];
      if (std::find(r.sites.begin(), r.sites.end(), site.name) == r.sites.end()) r.sites.push_back(site.name);
    }

  Dnn d;
  int disturbed = 0;  // timings still disturbed by other processes after three tries
  const int cpus = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  std::map<int, std::unique_ptr<Context>> contexts;
  for (const int t : threads) contexts[t] = std::make_unique<Context>(t);
  for (size_t i = 0; i < rows.size(); ++i) {
    Row& row = rows[i];
    const Spec& s = row.spec;
    const Data data = make_data(s, static_cast<unsigned>(1000 + i));
    const auto layer = ours(s, data);
    const std::string alg = our_algorithm(layer);
    std::vector<float> wrapped;
    for (const int t : threads) {
      omp_set_num_threads(t);  // oneDNN's OpenMP; our Context takes its own count
      std::vector<Candidate> cands = onednn(d, s, data, wrapped);
      if (cands.empty()) {
        std::cerr << "oneDNN has no primitive for " << s.key() << "\n";
        continue;
      }
      size_t best = 0;  // with several ways, the fastest on a short timing
      if (cands.size() > 1) {
        double best_ms = INFINITY;
        for (size_t c = 0; c < cands.size(); ++c) {
          const double m = time_pair([&] { cands[c].run(d.strm); }, [] {}, 3).first;
          if (m < best_ms) best_ms = m, best = c;
        }
      }
      Candidate& c = cands[best];
      Context& ctx = *contexts[t];
      Tensor y;
      // The machine is shared: a timing during which other processes took more than the CPUs this one
      // leaves free plus a tenth of one (or 30 ms) is taken again half a second later, up to three
      // times, the least disturbed one kept.
      Result res;
      double least = INFINITY;
      for (int attempt = 0; attempt < 3 && least > 0; ++attempt) {
        const auto [all0, mine0] = cpu_seconds();
        const auto t0 = std::chrono::steady_clock::now();
        const auto [ours_ms, dnnl_ms] = time_pair([&] { y = layer(ctx); }, [&] { c.run(d.strm); }, runs);
        const double wall = ms_since(t0) / 1000;
        const auto [all1, mine1] = cpu_seconds();
        const double others = std::max(0.0, (all1 - all0) - (mine1 - mine0) - std::max(0, cpus - t) * wall);
        if (others < least) least = others, res = Result{ours_ms, dnnl_ms, compare(d, y, c, s), alg, c.impl};
        if (others <= std::max(0.1 * wall, 0.03))
          least = 0;
        else {
          std::cerr << "  other processes took " << fixed(others, 2) << " CPU s more than the free CPUs in "
                    << fixed(wall, 2) << " s: again\n";
          std::this_thread::sleep_for(std::chrono::milliseconds(500));  // a burst may pass
        }
      }
      res.disturbed = least > 0;
      disturbed += res.disturbed;
      row.at[t] = res;
      std::cerr << "[" << i + 1 << "/" << rows.size() << "] " << s.key() << " t" << t << ": ours " << ms(res.ours_ms)
                << " ms (" << alg << "), oneDNN " << ms(res.dnnl_ms) << " ms (" << c.impl << "), diff "
                << sci(row.at[t].diff) << "\n";
    }
  }

  // The markdown.
  std::ostringstream md;
  const std::time_t now = std::time(nullptr);
  char date[64];
  std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  const dnnl_version_t* v = dnnl_version();
  std::string fams;
  for (const Family f : families) fams += (fams.empty() ? "" : ", ") + std::string(family_name(f));
  md << "# Layer shapes: this project's kernels against oneDNN\n\n"
     << "Written by `tools/layer_bench` (`--runs " << runs << "`), " << date << ", " << cpu_model() << "; build "
     << CCVPE_BUILD_TYPE << ", our kernels " << isa_name(active_isa()) << ", oneDNN " << v->major << "." << v->minor
     << "." << v->patch << " (" << dnnl_isa_name(dnnl::get_effective_cpu_isa()) << ", OpenMP); families " << fams
     << ".\n\n"
     << "Each row is one distinct layer shape with how often one estimate runs it (V/K/O: VIGOR, KITTI, Oxford "
        "where they differ; `circ`: W padded circularly); ms per call, the median of "
     << runs
     << " interleaved samples after two warm-up calls; ratio = ours / oneDNN (**bold**: ours slower by more than "
        "5 %). oneDNN: `convolution_auto` (and `convolution_winograd` for 3x3 stride 1, the faster kept), "
        "layouts `any`, bias and ReLU / swish fused as post-ops; deconvolutions `deconvolution_forward` plus a "
        "`concat` with the skip (ours writes the skip beside in one pass); a 1x1 + depthwise pair as two convs (or, "
        "for 3x3 padding 1, the 1x1 with a depthwise post-op, the faster kept); circular padding by a wrapped "
        "copy of the input made beforehand; the matching as `eltwise_square` + `matmul` (X^2 x Mask, pow -1/2 "
        "post-op) + `matmul` (X x Gr, binary-multiply post-op; a `binary` primitive after it where all windows "
        "share one norm). Ours: the layer's `forward` as the model calls it, its output allocated per call. "
        "oneDNN: only the primitives' execution is timed: the "
        "reorders of inputs and weights into oneDNN's layouts, and of the output back, are not. diff = max |ours - "
        "oneDNN| / max |oneDNN| over the thread counts. A timing during which other processes "
        "took more than the CPUs it leaves free plus a tenth of one is taken again (up to three times, the least "
        "disturbed kept); "
     << disturbed << " of the table's timings stayed disturbed, marked (d).\n\n";
  md << "| kind | fam | layers | shape | n";
  for (const int t : threads) md << " | ours " << t << "t | oneDNN " << t << "t | ratio " << t << "t";
  md << " | ours: algorithm | oneDNN: impl | diff |\n|---|---|---|---|--:";
  for (size_t t = 0; t < threads.size(); ++t) md << "|--:|--:|--:";
  md << "|---|---|--:|\n";
  for (const Row& r : rows) {
    if (r.at.empty()) continue;
    std::string fam, sites, impl;
    for (const auto& [f, n] : r.count) fam += short_family(f);
    if (r.count.size() == all_families().size()) fam = "all";
    for (size_t k = 0; k < r.sites.size() && k < 2; ++k) sites += (k ? ", " : "") + r.sites[k];
    if (r.sites.size() > 2) sites += " +" + std::to_string(r.sites.size() - 2);
    double diff = 0;
    md << "| " << kind_name(r.spec.kind) << " | " << fam << " | " << sites << " | " << r.spec.text() << " | "
       << count_text(r);
    for (const int t : threads) {
      const auto it = r.at.find(t);
      if (it == r.at.end()) {
        md << " | | | ";
        continue;
      }
      const Result& x = it->second;
      md << " | " << ms(x.ours_ms) << " | " << ms(x.dnnl_ms) << " | " << ratio(x.ours_ms, x.dnnl_ms)
         << (x.disturbed ? " (d)" : "");
      diff = std::max(diff, x.diff);
      if (impl.empty())
        impl = x.dnnl_impl;
      else if (impl != x.dnnl_impl)
        impl += " / " + x.dnnl_impl;
    }
    md << " | " << r.at.begin()->second.ours_alg << " | " << impl << " | " << sci(diff) << " |\n";
  }
  // Per family and kind, ms per estimate: sum of count x ms.
  md << "\n## Per estimate, by kind (sum of n x ms)\n\n| family | kind";
  for (const int t : threads) md << " | ours " << t << "t | oneDNN " << t << "t | ratio " << t << "t";
  md << " |\n|---|---";
  for (size_t t = 0; t < threads.size(); ++t) md << "|--:|--:|--:";
  md << "|\n";
  for (const Family f : families) {
    std::map<std::string, std::map<int, std::pair<double, double>>> sums;
    for (const Row& r : rows) {
      const auto n = r.count.find(f);
      if (n == r.count.end()) continue;
      for (const auto& [t, x] : r.at)
        for (const std::string& k : {std::string(kind_name(r.spec.kind)), std::string("all")}) {
          sums[k][t].first += n->second * x.ours_ms;
          sums[k][t].second += n->second * x.dnnl_ms;
        }
    }
    std::vector<std::string> order(std::begin(kKinds), std::end(kKinds));
    order.push_back("all");
    for (const std::string& k : order) {
      if (!sums.count(k)) continue;
      md << "| " << family_name(f) << " | " << (k == "all" ? "**all**" : k);
      for (const int t : threads) {
        const auto [o, n] = sums[k][t];
        md << " | " << ms(o) << " | " << ms(n) << " | " << (n > 0 ? ratio(o, n) : "");
      }
      md << " |\n";
    }
  }
  std::cout << md.str();
  if (!out_path.empty()) {
    // What an existing file holds from the line "<!-- findings -->" on (notes written by hand) stays.
    std::string kept, line;
    bool keep = false;
    for (std::ifstream old(out_path); std::getline(old, line);)
      if (keep |= line == "<!-- findings -->") kept += line + "\n";
    std::ofstream f(out_path);
    f << md.str() << (kept.empty() ? "" : "\n") << kept;
    if (!f) {
      std::cerr << "layer_bench: cannot write " << out_path << "\n";
      return 1;
    }
  }
  return 0;
}

// ccvpe: estimate a camera's 3-DoF pose from a ground image and an aerial
// image, print a model file's metadata, or benchmark the forward pass.
#include <sys/resource.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "ccvpe/error.hpp"
#include "ccvpe/flops.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/npy.hpp"
#include "ccvpe/pose.hpp"
#include "ccvpe/preprocess.hpp"

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;  // Linux reports KiB
}

// Writes text to `path` ("-" = stdout) through a temporary file and a rename.
void write_text_atomically(const std::string& path, const std::string& text) {
  if (path == "-") {
    std::cout << text;
    return;
  }
  const std::string tmp = path + ".tmp." + std::to_string(getpid());
  {
    std::ofstream f(tmp, std::ios::binary);
    f << text;
    f.close();
    if (!f) {
      std::remove(tmp.c_str());
      throw ccvpe::Error(path + ": cannot write");
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw ccvpe::Error(path + ": cannot write: " + ec.message());
  }
}

// [H, W, C] -> .npy [1, C, H, W], the goldens' layout.
void dump_map(const fs::path& dir, const std::string& name, const ccvpe::Tensor& hwc) {
  const ccvpe::Tensor chw = ccvpe::to_chw(hwc);
  ccvpe::write_npy((dir / (name + ".npy")).string(), chw.data(), {1, chw.dim(0), chw.dim(1), chw.dim(2)});
}

// All dumps go to a staging folder inside DIR first and are moved into DIR
// only when every one was written, so a failure leaves none behind.
void write_dumps(const std::string& dir, const ccvpe::Estimate& e) {
  fs::create_directories(dir);
  const fs::path staging = fs::path(dir) / (".ccvpe-dump." + std::to_string(getpid()));
  fs::create_directories(staging);
  std::vector<std::string> names;
  try {
    dump_map(staging, "logits", e.logits);
    dump_map(staging, "heatmap", e.heatmap);
    dump_map(staging, "orientation", e.orientation);
    names = {"logits", "heatmap", "orientation"};
    for (std::size_t k = 0; k < e.scores.size(); ++k) {
      const std::string n = "scores" + std::to_string(k + 1);
      dump_map(staging, n, e.scores[k]);
      names.push_back(n);
    }
    for (const std::string& n : names) fs::rename(staging / (n + ".npy"), fs::path(dir) / (n + ".npy"));
  } catch (...) {
    fs::remove_all(staging);
    throw;
  }
  fs::remove_all(staging);
}

json config_json(const ccvpe::ModelConfig& c) {
  return json{{"family", c.family_name},
              {"ground_input", {c.ground_height, c.ground_width}},
              {"aerial_input", {c.aerial_size, c.aerial_size}},
              {"ground_padding", c.ground_circular ? "circular" : "zero"},
              {"orientations", c.orientations},
              {"roll_steps", c.roll_steps},
              {"descriptor_channels", c.descriptor_channels},
              {"aerial_descriptor_length", c.aerial_descriptor_length},
              {"ground_feature_size", {c.ground_feature_height, c.ground_feature_width}},
              {"matching_window", ccvpe::window_name(c.window)},
              {"angle_convention", ccvpe::angle_convention_name(c.angle_convention)},
              {"orientation_channel_sign", c.orientation_channel_sign},
              {"normalize_mean", c.normalize_mean},
              {"normalize_std", c.normalize_std},
              {"metres_per_pixel", c.metres_per_pixel},
              {"converter", c.converter},
              {"source", c.source}};
}

struct EstimateArgs {
  std::string model, ground, aerial, json_out, dump_dir;
  double fov = 0, crop_fov = 0, prior = 0, halfwidth = 0;
  bool has_prior = false;
  int threads = 1;
  int runs = 5;
};

ccvpe::EstimateOptions options_of(const EstimateArgs& a, CLI::Option* prior_opt) {
  ccvpe::EstimateOptions o;
  o.fov_deg = a.fov;
  o.crop_fov_deg = a.crop_fov;
  if (prior_opt->count()) {
    o.heading_prior_deg = a.prior;
    o.prior_halfwidth_deg = a.halfwidth;
  }
  o.threads = a.threads;
  return o;
}

int run_estimate(const EstimateArgs& a, CLI::Option* prior_opt) {
  const ccvpe::Model model = ccvpe::Model::load(a.model);
  const cv::Mat ground = ccvpe::read_image(a.ground);
  const cv::Mat aerial = ccvpe::read_image(a.aerial);
  ccvpe::EstimateOptions o = options_of(a, prior_opt);
  o.keep_maps = o.keep_scores = !a.dump_dir.empty();
  const ccvpe::Estimate e = model.estimate(ground, aerial, o);

  const double mpp = model.config().metres_per_pixel;
  json j{{"model", a.model},
         {"family", model.config().family_name},
         {"ground", a.ground},
         {"aerial", a.aerial},
         {"aerial_size", {{"width", aerial.cols}, {"height", aerial.rows}}},
         {"map_cell", {{"row", e.row}, {"col", e.col}}},
         {"pixel", {{"u", e.u}, {"v", e.v}}},
         {"heading_deg", e.heading_deg},
         {"native_angle_deg", e.native_angle_deg},
         {"probability", e.probability},
         {"metres_per_cell", mpp}};
  if (o.heading_prior_deg) j["heading_prior"] = {{"heading_deg", a.prior}, {"halfwidth_deg", a.halfwidth}};
  if (a.fov) j["fov_deg"] = a.fov;
  if (a.crop_fov) j["crop_fov_deg"] = a.crop_fov;

  if (!a.dump_dir.empty()) write_dumps(a.dump_dir, e);
  if (!a.json_out.empty()) write_text_atomically(a.json_out, j.dump(2) + "\n");
  if (a.json_out != "-") {
    std::printf("%s model, aerial %dx%d px\n", model.config().family_name.c_str(), aerial.cols, aerial.rows);
    std::printf("  position: cell (row %d, col %d) of 512x512 -> aerial pixel (u %.1f, v %.1f)\n", e.row, e.col,
                e.u, e.v);
    std::printf("  heading:  %.1f deg clockwise from aerial up (native angle %.1f deg)\n", e.heading_deg,
                e.native_angle_deg);
    std::printf("  probability at the cell: %.3g\n", e.probability);
  }
  return 0;
}

int run_info(const std::string& path) {
  const ccvpe::WeightFile w = ccvpe::WeightFile::load(path);
  json j = config_json(w.config());
  j["tensors"] = w.size();
  std::cout << j.dump(2) << "\n";
  return 0;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Stages are timed one after another, each with all threads; "estimate" is
// one Model::estimate call from decoded images, where the two encoders, and
// then the two decoders, run side by side when there are two threads or more.
int run_bench(const EstimateArgs& a, CLI::Option* prior_opt) {
  auto t0 = Clock::now();
  const ccvpe::Model model = ccvpe::Model::load(a.model);
  const double load_s = seconds_since(t0);
  const cv::Mat ground_img = ccvpe::read_image(a.ground);
  const cv::Mat aerial_img = ccvpe::read_image(a.aerial);
  const ccvpe::ImageView ground = ccvpe::view_of(ground_img), aerial = ccvpe::view_of(aerial_img);
  const ccvpe::EstimateOptions o = options_of(a, prior_opt);
  std::vector<int> prior;
  if (o.heading_prior_deg) prior = ccvpe::prior_channels(model.config(), *o.heading_prior_deg, o.prior_halfwidth_deg);

  enum { kPre, kGround, kAerial, kMatch, kLoc, kOri, kEstimate, kReuse, kCount };
  const char* names[kCount] = {"preprocess", "ground_encoder", "aerial_encoder", "matching", "localization_decoder",
                               "orientation_decoder", "estimate", "estimate_aerial_reused"};
  std::vector<std::vector<double>> times(kCount);
  int64_t flops = 0;
  for (int run = -1; run < a.runs; ++run) {  // run -1 warms up
    double v[kCount];
    t0 = Clock::now();
    const ccvpe::Tensor gi = model.ground_input(ground, o);
    const ccvpe::Tensor ai = model.aerial_input(aerial);
    v[kPre] = seconds_since(t0);
    t0 = Clock::now();
    const ccvpe::GroundEncoding g = model.encode_ground(gi, o.threads);
    v[kGround] = seconds_since(t0);
    t0 = Clock::now();
    const ccvpe::AerialEncoding ae = model.encode_aerial(ai, o.threads);
    v[kAerial] = seconds_since(t0);
    ccvpe::DecodeTimings dt;
    model.decode(g, ae, prior, o.threads, nullptr, &dt);
    v[kMatch] = dt.matching, v[kLoc] = dt.localization, v[kOri] = dt.orientation;

    const int64_t f0 = ccvpe::flops_counted();
    t0 = Clock::now();
    model.estimate(ground, aerial, o);
    v[kEstimate] = seconds_since(t0);
    flops = ccvpe::flops_counted() - f0;
    t0 = Clock::now();
    model.estimate(ground, ae, aerial.width, aerial.height, o);
    v[kReuse] = seconds_since(t0);
    if (run >= 0)
      for (int k = 0; k < kCount; ++k) times[k].push_back(v[k]);
  }
  json j{{"model", a.model}, {"family", model.config().family_name}, {"threads", a.threads}, {"runs", a.runs},
         {"load_s", load_s}};
  std::printf("%s model, %d thread(s), median of %d runs after a warm-up (load %.2f s)\n",
              model.config().family_name.c_str(), a.threads, a.runs, load_s);
  const char* notes[kCount] = {"", "", "", "", "", a.threads > 1 ? "(beside the localisation decoder)" : "",
                               "(whole call, from decoded images)", "(Model::encode_aerial done once)"};
  for (int k = 0; k < kCount; ++k) {
    const double m = median(times[k]);
    j["median_s"][names[k]] = m;
    std::printf("  %-24s %8.1f ms %s\n", names[k], m * 1e3, notes[k]);
  }
  const double total = median(times[kEstimate]);
  j["gflop"] = flops / 1e9;
  j["gflops_per_s"] = flops / 1e9 / total;
  j["peak_rss_mb"] = peak_rss_mb();
  std::printf("  %.1f GFLOP per pair, %.1f GFLOP/s, peak RSS %.0f MB\n", flops / 1e9, flops / 1e9 / total,
              peak_rss_mb());
  if (!a.json_out.empty()) write_text_atomically(a.json_out, j.dump(2) + "\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ccvpe: cross-view camera pose estimation (CCVPE, Xia et al., T-PAMI 2023)"};
  app.require_subcommand(1);
  EstimateArgs a;
  std::string info_model;

  auto add_common = [&](CLI::App* s) {
    s->add_option("--model", a.model, "converted weight file (tools/ccvpe-convert)")->required();
    s->add_option("--ground", a.ground, "ground image (any size; resized as in training)")->required();
    s->add_option("--aerial", a.aerial, "aerial image (any size; resized to 512x512)")->required();
    auto fov = s->add_option("--fov", a.fov, "VIGOR: the ground image shows only F degrees")->check(
        CLI::Range(1.0, 360.0));
    s->add_option("--crop-fov", a.crop_fov, "VIGOR: crop a panorama to its first F degrees (reference evaluation)")
        ->check(CLI::Range(1.0, 360.0))
        ->excludes(fov);
    auto prior = s->add_option("--heading-prior", a.prior, "known heading, degrees clockwise from aerial up");
    s->add_option("--prior-halfwidth", a.halfwidth, "half-width of the heading prior, degrees")
        ->check(CLI::Range(0.0, 180.0))
        ->needs(prior);
    s->add_option("--threads", a.threads, "threads for one estimate")->check(CLI::Range(1, 256));
    return prior;
  };
  CLI::App* est = app.add_subcommand("estimate", "estimate the pose of a ground image in an aerial image");
  CLI::Option* est_prior = add_common(est);
  est->add_option("--json", a.json_out, "write the result as JSON to this file ('-' = stdout)");
  est->add_option("--dump", a.dump_dir, "write logits, heatmap, orientation and scores1..6 as .npy here");

  CLI::App* info = app.add_subcommand("info", "print a weight file's family, sizes and conventions");
  info->add_option("--model", info_model, "converted weight file")->required();

  CLI::App* bench = app.add_subcommand("bench", "time every stage of the forward pass");
  CLI::Option* bench_prior = add_common(bench);
  bench->add_option("--runs", a.runs, "timed runs after one warm-up")->check(CLI::Range(1, 1000));
  bench->add_option("--json", a.json_out, "write the figures as JSON to this file");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // --help is 0; every usage error is 2
  }
  try {
    if (*est) return run_estimate(a, est_prior);
    if (*info) return run_info(info_model);
    if (*bench) return run_bench(a, bench_prior);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ccvpe: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

// ccvpe: estimate a camera's 3-DoF pose from a ground image and an aerial
// image, print a model file's metadata, or benchmark the forward pass.
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <future>
#include <iostream>
#include <optional>
#include <nlohmann/json.hpp>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/enu.hpp"
#include "ccvpe/isa.hpp"
#include "ccvpe/geo.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/map_source.hpp"
#include "ccvpe/report.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/npy.hpp"
#include "ccvpe/pose.hpp"
#include "ccvpe/viz.hpp"
#include "ccvpe/image_io.hpp"
#include "common.hpp"
#include "map_args.hpp"

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using namespace ccvpe::cli;

namespace {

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
              {"aligned_heading_deg", ccvpe::family_spec(c.family).aligned_heading_deg
                                          ? json(*ccvpe::family_spec(c.family).aligned_heading_deg)
                                          : json(nullptr)},
              {"converter", c.converter},
              {"source", c.source}};
}

struct EstimateArgs {
  std::string model, ground, aerial, json_out, dump_dir;
  double fov = 0, crop_fov = 0, prior = 0, halfwidth = 0;
  std::optional<double> aerial_heading;
  int threads = 1;
  int runs = 5;
  bool layers = false;  // bench --layers
  std::string weight_cache;  // --weight-cache
  int one_shot = 3;           // bench --one-shot
  // geo-reference, map crop
  MapArgs map;  // --map (path), --geo-tile, --world-file, --utm-zone, --map-crs
  std::string gnss, enu_origin;
  // hypotheses, confidence, pictures
  int top_k = 3;
  double nms_radius_m = 5, confidence_radius_m = 3, min_confidence = 0;
  bool refine = false;
  std::string viz_out, heatmap_out;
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
  o.aerial_heading_deg = a.aerial_heading;
  return o;
}

// The files estimate and bench read.
std::vector<std::string> inputs_of(const EstimateArgs& a) {
  return {a.model, a.ground, a.aerial, a.map.path, a.map.world_file};
}

int run_estimate(const EstimateArgs& a, CLI::Option* prior_opt) {
  const std::vector<std::string> inputs = inputs_of(a);
  ccvpe::refuse_output_onto_inputs("--json", a.json_out, inputs);
  ccvpe::refuse_output_onto_inputs("--viz", a.viz_out, inputs);
  ccvpe::refuse_output_onto_inputs("--heatmap", a.heatmap_out, inputs);
  if (!a.dump_dir.empty())
    for (const char* name : {"logits", "heatmap", "orientation", "scores1", "scores2", "scores3", "scores4", "scores5",
                             "scores6"})
      ccvpe::refuse_output_onto_inputs("--dump", (fs::path(a.dump_dir) / (std::string(name) + ".npy")).string(),
                                       inputs);
  // The model loads while the images decode (a 2048 x 1024 PNG takes 60-70
  // ms, a cached model 30-80): a one-shot call's wall time. Errors keep
  // their order: the model's first, then the images'.
  std::future<ccvpe::Model> loading =
      std::async(std::launch::async, [&a] { return load_model(a.model, a.weight_cache); });
  cv::Mat ground, given_aerial;
  std::exception_ptr image_error;
  try {
    ground = ccvpe::read_image(a.ground);
    if (a.map.path.empty()) given_aerial = ccvpe::read_image(a.aerial);
  } catch (...) {
    image_error = std::current_exception();
  }
  const ccvpe::Model model = loading.get();
  if (image_error) std::rethrow_exception(image_error);
  const ccvpe::ModelConfig& cfg = model.config();
  ccvpe::ReportOptions ro;
  ro.top_k = a.top_k, ro.nms_radius_m = a.nms_radius_m, ro.confidence_radius_m = a.confidence_radius_m;
  ro.min_confidence = a.min_confidence, ro.refine = a.refine;
  if (!a.enu_origin.empty()) ro.enu_origin = ccvpe::parse_enu_origin_arg(a.enu_origin);

  // The aerial image: given (placed on Earth or not), or cut from a map around a GNSS fix.
  std::optional<ccvpe::MapSource> map;
  std::optional<ccvpe::MapSourceCrop> crop;
  cv::Mat aerial;
  const ccvpe::MapSourceOptions mo = a.map.options(static_cast<int>(cfg.aerial_size));
  if (!a.map.path.empty()) {
    map = ccvpe::MapSource::open(a.map.path, mo);
    const auto [lat, lon] = ccvpe::parse_lat_lon_arg(a.gnss);
    crop = map->crop_around(lat, lon, ccvpe::training_extent_m(cfg.family));
    aerial = crop->image;
  } else {
    aerial = given_aerial;
    if (a.map.placed()) {
      map = ccvpe::MapSource::from_image(aerial, mo);
      crop = map->whole();
    }
  }

  ccvpe::EstimateOptions o = options_of(a, prior_opt);
  o.keep_maps = true;
  o.keep_scores = !a.dump_dir.empty();
  const ccvpe::Estimate e = model.estimate(ccvpe::view_of(ground), ccvpe::view_of(aerial), o);
  const ccvpe::EstimateReport r = ccvpe::make_report(cfg, e, o, ro, aerial.cols, aerial.rows,
                                                     map ? &*map : nullptr, crop ? &*crop : nullptr);
  json j{{"model", a.model}, {"ground", a.ground}, {"aerial", a.map.path.empty() ? a.aerial : a.map.path}};
  j.update(ccvpe::to_json(r));
  for (const std::string& w : r.warnings) std::fprintf(stderr, "ccvpe: warning: %s\n", w.c_str());

  if (!a.dump_dir.empty()) write_dumps(a.dump_dir, e);
  if (!a.viz_out.empty()) {
    const double fov = a.fov ? a.fov : a.crop_fov ? a.crop_fov : 360.0;
    auto to_heading = [&](double native) { return ccvpe::heading_from_native(cfg, native, fov); };
    std::vector<ccvpe::Mode> modes;
    std::vector<double> headings;
    for (const ccvpe::ReportMode& m : r.modes) {
      ccvpe::Mode k;
      k.row = m.row, k.col = m.col, k.probability = m.probability, k.mass = m.mass;
      k.native_angle_deg = m.native_angle_deg, k.sub_row = m.sub_row, k.sub_col = m.sub_col;
      modes.push_back(k);
      headings.push_back(m.heading_deg);
    }
    ccvpe::write_png_atomically(a.viz_out, ccvpe::render_overview(aerial, ground, e.heatmap, e.orientation, modes,
                                                                  headings, to_heading));
  }
  if (!a.heatmap_out.empty()) ccvpe::write_png_atomically(a.heatmap_out, ccvpe::render_heatmap(e.heatmap));
  if (!a.json_out.empty()) write_text_atomically(a.json_out, j.dump(2) + "\n");
  if (a.json_out != "-") {
    std::printf("%s model, aerial %dx%d px\n", cfg.family_name.c_str(), aerial.cols, aerial.rows);
    std::printf("  position: cell (row %d, col %d) of 512x512 -> aerial pixel (u %.1f, v %.1f)\n", e.row, e.col,
                e.u, e.v);
    std::printf("  heading:  %.1f deg clockwise from aerial up (native angle %.1f deg)\n", e.heading_deg,
                e.native_angle_deg);
    std::printf("  probability at the cell: %.3g, confidence (mass within %.1f m): %.3g\n", e.probability,
                a.confidence_radius_m, r.confidence);
    if (r.point) {
      const ccvpe::GeoPose& g = r.point->geo;
      std::printf("  geo: %.7f, %.7f (UTM %d%s %.2f E %.2f N), heading %.1f deg from true north\n", g.lat, g.lon,
                  g.utm_zone, g.northern ? "N" : "S", g.easting, g.northing, g.heading_true_deg);
    }
  }
  if (!r.accepted) {
    std::fprintf(stderr, "ccvpe: rejected: confidence %.3g is below --min-confidence %.3g\n", r.confidence,
                 a.min_confidence);
    return 3;
  }
  return 0;
}

// Without a model: the kernels' ISA levels only.
int run_info(const std::string& path) {
  json j;
  if (!path.empty()) {
    const ccvpe::ModelFile f = ccvpe::load_model_file(path);
    j = config_json(f.config);
    j["tensors"] = f.weights.size();
  }
  j["isa"] = ccvpe::isa_name(ccvpe::active_isa());  // the level in use (CCVPE_ISA can lower it)
  j["isa_available"] = json::array();
  for (ccvpe::Isa l : ccvpe::available_isas()) j["isa_available"].push_back(ccvpe::isa_name(l));
  std::cout << j.dump(2) << "\n";
  return 0;
}


// Wall time of one `ccvpe estimate` process on bench's pair, threads and
// cache, its output to /dev/null: what a shell loop over pairs pays per pair.
double one_shot_seconds(const EstimateArgs& a) {
  std::vector<std::string> args = {"ccvpe", "estimate", "--model", a.model, "--ground", a.ground, "--aerial", a.aerial,
                                   "--threads", std::to_string(a.threads), "--weight-cache", a.weight_cache};
  if (a.fov) args.insert(args.end(), {"--fov", std::to_string(a.fov)});
  if (a.crop_fov) args.insert(args.end(), {"--crop-fov", std::to_string(a.crop_fov)});
  std::vector<char*> argv;
  for (std::string& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t io;
  posix_spawn_file_actions_init(&io);
  posix_spawn_file_actions_addopen(&io, 1, "/dev/null", O_WRONLY, 0);
  const auto t0 = Clock::now();
  pid_t pid;
  const int err = posix_spawn(&pid, "/proc/self/exe", &io, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&io);
  if (err != 0) throw ccvpe::Error(std::string("bench --one-shot: cannot start /proc/self/exe: ") + std::strerror(err));
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  const double s = seconds_since(t0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw ccvpe::Error("bench --one-shot: `ccvpe estimate` on the pair failed (status " + std::to_string(status) + ")");
  return s;
}

// Stages are timed one after another, each with all threads; "estimate" is
// one Model::estimate call from decoded images, where the two encoders, and
// then the two decoders, run side by side when there are two threads or more.
int run_bench(const EstimateArgs& a, CLI::Option* prior_opt) {
  ccvpe::refuse_output_onto_inputs("--json", a.json_out, inputs_of(a));
  auto t0 = Clock::now();
  ccvpe::LoadInfo load_info;
  const ccvpe::Model model = load_model(a.model, a.weight_cache, &load_info);
  const double load_s = seconds_since(t0);
  const cv::Mat ground_img = ccvpe::read_image(a.ground);
  const cv::Mat aerial_img = ccvpe::read_image(a.aerial);
  const ccvpe::ImageView ground = ccvpe::view_of(ground_img), aerial = ccvpe::view_of(aerial_img);
  const ccvpe::EstimateOptions o = options_of(a, prior_opt);
  std::vector<int> prior;
  if (o.heading_prior_deg) prior = ccvpe::prior_channels(model.config(), *o.heading_prior_deg, o.prior_halfwidth_deg);
  t0 = Clock::now();  // the process's first estimate: fresh activation pages, cold caches
  model.estimate(ground, aerial, o);
  const double first_estimate_s = seconds_since(t0);
  model.estimate(ground, aerial, o);
  // The load and whole estimates only: the stage runs below keep more alive at once.
  const double estimate_peak_rss = peak_rss_bytes();

  enum { kPre, kGround, kAerial, kMatch, kLoc, kOri, kEstimate, kReuse, kCount };
  const char* names[kCount] = {"preprocess", "ground_encoder", "aerial_encoder", "matching", "localization_decoder",
                               "orientation_decoder", "estimate", "estimate_aerial_reused"};
  std::vector<std::vector<double>> times(kCount);
  std::map<std::string, std::vector<double>> layers;  // per layer algorithm, within estimate
  std::map<std::string, std::vector<double>> shapes;  // per algorithm and layer shape
  int64_t flops = 0;
  for (int run = -1; run < a.runs; ++run) {  // run -1 warms up
    double v[kCount];
    // The whole call first, with nothing else alive.
    ccvpe::Context ctx(o.threads);
    t0 = Clock::now();
    model.estimate(ground, aerial, o, ctx);
    v[kEstimate] = seconds_since(t0);
    flops = ctx.flops();
    if (a.layers) {  // one more estimate with each layer timed (two clock reads per layer)
      ccvpe::Context lctx(o.threads);
      lctx.record_layers(true);
      model.estimate(ground, aerial, o, lctx);
      if (run >= 0)
        for (const auto& [name, sec] : lctx.timings())
          if (name.find(' ') != std::string::npos)
            shapes[name].push_back(sec);
          else if (name.find('.') != std::string::npos)
            layers[name].push_back(sec);
    }

    ccvpe::GroundEncoding g;
    ccvpe::AerialEncoding ae;
    {
      t0 = Clock::now();
      const ccvpe::Tensor gi = model.ground_input(ground, o);
      const ccvpe::Tensor ai = model.aerial_input(aerial);
      v[kPre] = seconds_since(t0);
      t0 = Clock::now();
      g = model.encode_ground(gi, o.threads);
      v[kGround] = seconds_since(t0);
      t0 = Clock::now();
      ae = model.encode_aerial(ai, o.threads);
      v[kAerial] = seconds_since(t0);
    }
    {
      ccvpe::Context decode_ctx(o.threads);
      model.decode(g, ae, prior, decode_ctx);
      const auto dt = decode_ctx.timings();
      v[kMatch] = dt.at("matching"), v[kLoc] = dt.at("localization_decoder"), v[kOri] = dt.at("orientation_decoder");
    }
    g = ccvpe::GroundEncoding();
    t0 = Clock::now();
    model.estimate(ground, ae, aerial.width, aerial.height, o);
    v[kReuse] = seconds_since(t0);
    if (run >= 0)
      for (int k = 0; k < kCount; ++k) times[k].push_back(v[k]);
  }
  const char* isa = ccvpe::isa_name(ccvpe::active_isa());
  json j{{"model", a.model}, {"family", model.config().family_name}, {"threads", a.threads}, {"runs", a.runs},
         {"load_s", load_s}, {"weight_cache", load_info.cache}, {"first_estimate_s", first_estimate_s}, {"isa", isa}};
  std::printf("%s model, %d thread(s), %s kernels, median of %d runs after a warm-up (load %.3f s, cache %s; first estimate %.3f s)\n",
              model.config().family_name.c_str(), a.threads, isa, a.runs, load_s, load_info.cache.c_str(), first_estimate_s);
  const char* notes[kCount] = {"", "", "", "", "", a.threads > 1 ? "(beside the localisation decoder)" : "",
                               "(whole call, from decoded images)", "(Model::encode_aerial done once)"};
  for (int k = 0; k < kCount; ++k) {
    const double m = ccvpe::median_of(times[k]);
    j["median_s"][names[k]] = m;
    std::printf("  %-24s %8.1f ms %s\n", names[k], m * 1e3, notes[k]);
  }
  if (a.layers) {
    std::printf("  layers within estimate (each algorithm's calls summed; with two threads they overlap):\n");
    for (const auto& [name, v] : layers) {
      const double m = ccvpe::median_of(v);
      j["layers_median_s"][name] = m;
      std::printf("    %-24s %8.1f ms\n", name.c_str(), m * 1e3);
    }
    // Per shape (all of a shape's calls summed), the costliest first.
    std::vector<std::pair<double, std::string>> by_time;
    for (const auto& [name, v] : shapes) {
      const double m = ccvpe::median_of(v);
      j["layer_shapes_median_s"][name] = m;
      by_time.push_back({m, name});
    }
    std::sort(by_time.rbegin(), by_time.rend());
    std::printf("  costliest layer shapes (all in --json):\n");
    for (std::size_t i = 0; i < by_time.size() && i < 12; ++i)
      std::printf("    %-52s %8.1f ms\n", by_time[i].second.c_str(), by_time[i].first * 1e3);
  }
  if (a.one_shot > 0 && !a.aerial.empty()) {
    std::vector<double> walls;
    for (int i = 0; i < a.one_shot; ++i) walls.push_back(one_shot_seconds(a));
    const double m = ccvpe::median_of(walls);
    j["one_shot_s"] = m;
    j["one_shot_runs"] = a.one_shot;
    std::printf("  %-24s %8.1f ms (median of %d `ccvpe estimate` processes, wall clock)\n", "one_shot", m * 1e3,
                a.one_shot);
  }
  const double total = ccvpe::median_of(times[kEstimate]);
  j["gflop"] = flops / 1e9;
  j["gflops_per_s"] = flops / 1e9 / total;
  const double bench_peak_rss = peak_rss_bytes();
  j["estimate_peak_rss_bytes"] = estimate_peak_rss;
  j["peak_rss_bytes"] = bench_peak_rss;
  j["peak_rss_mb"] = bench_peak_rss / (1 << 20);  // MiB despite its name, as before
  std::printf("  %.1f GFLOP per pair, %.1f GFLOP/s, peak RSS %.0f MiB (%.0f MB) in estimates, %.0f MiB with the "
              "stage runs\n",
              flops / 1e9, flops / 1e9 / total, estimate_peak_rss / (1 << 20), estimate_peak_rss / 1e6,
              bench_peak_rss / (1 << 20));
  if (!a.json_out.empty()) write_text_atomically(a.json_out, j.dump(2) + "\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  ccvpe::remove_temporaries_on_signals();  // SIGINT / SIGTERM: no OUT.tmp.PID.N left, status 130 / 143
  CLI::App app{"ccvpe: cross-view camera pose estimation (CCVPE, Xia et al., T-PAMI 2023)"};
  app.require_subcommand(1);
  EstimateArgs a;
  std::string info_model;

  auto add_common = [&](CLI::App* s) {
    s->add_option("--model", a.model, "converted weight file (tools/ccvpe-convert)")->required();
    s->add_option("--ground", a.ground, "ground image (any size; resized as in training)")->required();
    s->add_option("--aerial", a.aerial, "aerial image (any size; resized to 512x512)");
    auto fov = s->add_option("--fov", a.fov, "VIGOR: the ground image shows only F degrees")->check(finite_number())->check(
        CLI::Range(1.0, 360.0));
    s->add_option("--crop-fov", a.crop_fov, "VIGOR: crop a panorama to its first F degrees (reference evaluation)")->check(finite_number())
        ->check(CLI::Range(1.0, 360.0))
        ->excludes(fov);
    auto prior = s->add_option("--heading-prior", a.prior, "known heading, degrees clockwise from aerial up")->check(finite_number());
    s->add_option("--prior-halfwidth", a.halfwidth, "half-width of the heading prior, degrees")->check(finite_number())
        ->check(CLI::Range(0.0, 180.0))
        ->needs(prior);
    s->add_option("--aerial-heading", a.aerial_heading,
                  "KITTI: the expected heading H, degrees clockwise from aerial up: the aerial image is turned so "
                  "that H points east, as the model's training images (results stay in the image's frame)")
        ->check(finite_number());
    s->add_option("--threads", a.threads, "threads for one estimate")->check(CLI::Range(1, 256));
    add_weight_cache_option(s, a.weight_cache);
    return prior;
  };
  CLI::App* est = app.add_subcommand("estimate", "estimate the pose of a ground image in an aerial image");
  CLI::Option* est_prior = add_common(est);
  est->add_option("--json", a.json_out, "write the result as JSON to this file ('-' = stdout)")->check(output_path());
  est->add_option("--dump", a.dump_dir, "write logits, heatmap, orientation and scores1..6 as .npy here")->check(output_path());
  auto map = est->add_option("--map", a.map.path,
                             "cut the aerial patch from this map around --gnss: with --world-file or --geo-tile an "
                             "image, else any GDAL raster with a geotransform and a CRS (GeoTIFF, VRT, MBTiles...)");
  add_geo_reference_options(est, a.map, "the aerial image (or --map)").crs->needs(map);
  est->add_option("--enu-origin", a.enu_origin,
                  "the enu block's frame: a local tangent plane at LAT,LON[,H] (default: the estimate's UTM zone)");
  auto gnss = est->add_option("--gnss", a.gnss, "coarse GNSS fix LAT,LON for --map");
  map->needs(gnss);
  gnss->needs(map);
  est->add_option("--top-k", a.top_k, "report this many hypotheses (modes of the heatmap)")->check(CLI::Range(1, 100));
  est->add_option("--nms-radius-m", a.nms_radius_m, "hypotheses are at least this far apart, metres")->check(finite_number())
      ->check(CLI::PositiveNumber);
  est->add_option("--confidence-radius-m", a.confidence_radius_m, "confidence = probability mass within this radius")->check(finite_number())
      ->check(CLI::PositiveNumber);
  est->add_option("--min-confidence", a.min_confidence, "exit with status 3 when the confidence is below this")->check(finite_number())
      ->check(CLI::Range(0.0, 1.0));
  est->add_flag("--refine", a.refine, "sub-cell refinement of the positions (quadratic fit of the log-probability)");
  est->add_option("--viz", a.viz_out, "write a picture: aerial image, probability, orientation, hypotheses, ground")->check(output_path());
  est->add_option("--heatmap", a.heatmap_out, "write the bare probability map as a picture")->check(output_path());

  CLI::App* info = app.add_subcommand("info", "print a weight file's family, sizes and conventions");
  info->add_option("--model", info_model, "converted weight file (without: only the CPU's kernel levels)");

  CLI::App* bench = app.add_subcommand("bench", "time every stage of the forward pass");
  CLI::Option* bench_prior = add_common(bench);
  bench->add_option("--runs", a.runs, "timed runs after one warm-up")->check(CLI::Range(1, 1000));
  bench->add_option("--json", a.json_out, "write the figures as JSON to this file")->check(output_path());
  bench->add_flag("--layers", a.layers, "also time each layer algorithm within estimate (one more estimate per run)");
  bench->add_option("--one-shot", a.one_shot, "also time this many whole `ccvpe estimate` processes on the pair (wall clock)")
      ->check(CLI::Range(0, 100))
      ->capture_default_str();

  Commands commands;
  add_track_command(app, commands);
  add_eval_commands(app, commands);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // --help is 0; every usage error is 2
  }
  if ((*est || *bench) && a.aerial.empty() == a.map.path.empty()) {
    std::fprintf(stderr, "ccvpe: error: give the aerial image with --aerial%s\n",
                 *est ? ", or a map to cut it from with --map (one of them)" : "");
    return 2;
  }
  try {
    if (*est) return run_estimate(a, est_prior);
    if (*info) return run_info(info_model);
    if (*bench) return run_bench(a, bench_prior);
    for (const Command& c : commands)
      if (*c.app) return c.run();
  } catch (const ccvpe::MissingGeoreference& e) {
    std::fprintf(stderr, "ccvpe: error: %s (or place an image with --world-file and --utm-zone, or --geo-tile)\n",
                 e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ccvpe: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

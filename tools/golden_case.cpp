// ccvpe-golden-case: one case in the golden layout (tests/data/golden/README.md)
// run from its network inputs with a weight file, and compared with the
// golden tolerances of tests/test_golden.cpp. No image I/O, so it runs in the
// OpenCV-free build (tools/test-aarch64.sh runs it under qemu-aarch64).
//
//   ccvpe-golden-case --case DIR --model M.ccvpe [--threads N]
//
// DIR holds case.json (variant, circular_padding, fov_deg,
// orientation_prior_halfwidth_deg, reference_decode.row/col),
// ground_input.npy, aerial_input.npy, logits.npy, orientation.npy and
// optionally scores1.npy. Prints one line with the figures; exit status 0
// when every comparison passes, 1 when one fails, 2 on bad input.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "../tests/compare.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/model.hpp"

using namespace ccvpe;
using namespace ccvpe::test;

namespace {

struct Case {
  std::string name, variant;
  bool circular = false;
  double fov_deg = 0;        // 0: the full panorama
  double prior_halfwidth = -1;  // < 0: no prior
  int64_t ref_row = 0, ref_col = 0;
};

Case read_case(const std::string& dir) {
  const std::string path = dir + "/case.json";
  std::ifstream f(path);
  if (!f) throw Error(path + ": cannot open");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(f);
    Case c;
    c.name = std::filesystem::path(dir).filename().string();
    if (c.name.empty()) c.name = std::filesystem::path(dir).parent_path().filename().string();
    c.variant = j.at("variant").get<std::string>();
    c.circular = j.at("circular_padding").get<bool>();
    if (j.contains("fov_deg") && !j["fov_deg"].is_null()) c.fov_deg = j["fov_deg"].get<double>();
    if (j.contains("orientation_prior_halfwidth_deg") && !j["orientation_prior_halfwidth_deg"].is_null())
      c.prior_halfwidth = j["orientation_prior_halfwidth_deg"].get<double>();
    c.ref_row = j.at("reference_decode").at("row").get<int64_t>();
    c.ref_col = j.at("reference_decode").at("col").get<int64_t>();
    if (!(c.prior_halfwidth < 0 || std::isfinite(c.prior_halfwidth)) || !(c.fov_deg >= 0 && c.fov_deg <= 360))
      throw Error("fov_deg or orientation_prior_halfwidth_deg out of range");
    return c;
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": " + e.what());
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
}

// The spec's prior centred at channel 0, as the reference evaluates it:
// channels -n..n mod R, n = int(halfwidth / (360 / R)).
std::vector<int> prior_around_zero(int r, double halfwidth) {
  std::vector<int> out;
  if (halfwidth < 0) return out;
  const int n = std::min(static_cast<int>(halfwidth / (360.0 / r)), r / 2);
  for (int d = -n; d <= n; ++d) out.push_back(((d % r) + r) % r);
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

int run(const std::string& dir, const std::string& model_path, int threads) {
  const Case c = read_case(dir);
  const Model model = Model::load(model_path);
  const ModelConfig& cfg = model.config();
  if (cfg.family_name != c.variant || cfg.ground_circular != c.circular)
    throw Error(model_path + ": a " + cfg.family_name + (cfg.ground_circular ? " circular" : " zero-padding") +
                " model, but " + dir + "/case.json asks for " + c.variant +
                (c.circular ? " circular" : " zero-padding"));
  const Tensor ground = npy_tensor(dir + "/ground_input.npy");
  const Tensor aerial = npy_tensor(dir + "/aerial_input.npy");
  if (c.fov_deg > 0 && c.fov_deg < 360) {
    const int64_t cols = static_cast<int64_t>(cfg.ground_width * c.fov_deg / 360.0);
    if (ground.rank() != 3 || ground.dim(1) != cols)
      throw Error(dir + "/ground_input.npy: fov_deg " + std::to_string(c.fov_deg) + " keeps " + std::to_string(cols) +
                  " columns, the input has shape " + shape_string(ground.shape()));
  }
  const std::vector<int> prior = prior_around_zero(cfg.orientations, c.prior_halfwidth);

  const auto t0 = std::chrono::steady_clock::now();
  Context ctx(threads);
  const GroundEncoding g = model.encode_ground(ground, ctx);
  const AerialEncoding a = model.encode_aerial(aerial, ctx);
  DecoderTrace trace;
  const DecoderOutput d = model.decode(g, a, prior, ctx, &trace);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  bool ok = true;
  std::string line = c.name + " (" + c.variant + (prior.empty() ? "" : ", prior +-" + std::to_string(int(c.prior_halfwidth))) + "):";
  char buf[256];
  const Comparison logits = compare(d.logits, npy_tensor(dir + "/logits.npy"), 0, 1e-3);
  ok &= logits.ok;
  std::snprintf(buf, sizeof buf, " logits max|diff| %.3g (abs 1e-3)%s;", logits.max_abs, logits.ok ? "" : " FAIL");
  line += buf;
  if (!logits.ok) line += " [" + logits.message + "]";
  if (std::filesystem::exists(dir + "/scores1.npy")) {
    const Comparison s1 = compare(trace.scores[0], npy_tensor(dir + "/scores1.npy"), 0, 1e-4);
    ok &= s1.ok;
    std::snprintf(buf, sizeof buf, " scores1 max|diff| %.3g (abs 1e-4)%s;", s1.max_abs, s1.ok ? "" : " FAIL");
    line += buf;
    if (!s1.ok) line += " [" + s1.message + "]";
  }
  const Tensor want_ori = npy_tensor(dir + "/orientation.npy");
  const OrientationCheck o =
      check_orientation_field(d.orientation, want_ori, c.ref_row * (want_ori.rank() == 3 ? want_ori.dim(1) : 0) + c.ref_col);
  ok &= o.ok;
  line += " orientation " + o.message + (o.ok ? ";" : " FAIL;");
  int64_t best = 0;
  for (int64_t i = 1; i < d.logits.size(); ++i)
    if (d.logits[i] > d.logits[best]) best = i;
  std::snprintf(buf, sizeof buf, " arg-max (%lld, %lld), reference (%lld, %lld); %.1f s; %s",
                static_cast<long long>(best / d.logits.dim(1)), static_cast<long long>(best % d.logits.dim(1)),
                static_cast<long long>(c.ref_row), static_cast<long long>(c.ref_col), seconds, ok ? "ok" : "FAILED");
  line += buf;
  std::printf("%s\n", line.c_str());
  return ok ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  std::string dir, model;
  int threads = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if ((arg == "--case" || arg == "--model" || arg == "--threads") && i + 1 < argc) {
      const std::string value = argv[++i];
      if (arg == "--case") dir = value;
      else if (arg == "--model") model = value;
      else threads = std::atoi(value.c_str());
    } else {
      std::fprintf(stderr, "ccvpe-golden-case: unknown or incomplete argument %s\n", arg.c_str());
      return 2;
    }
  }
  if (dir.empty() || model.empty() || threads < 1) {
    std::fprintf(stderr, "usage: ccvpe-golden-case --case DIR --model M.ccvpe [--threads N >= 1]\n");
    return 2;
  }
  try {
    return run(dir, model, threads);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ccvpe-golden-case: %s\n", e.what());
    return 2;
  }
}

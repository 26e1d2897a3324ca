// ccvpe eval: estimate every pair of a list with known ground truth and write
// one JSON line per pair; ccvpe eval-report: merge such files (the shards of
// a job array) and print the paper's metrics (include/ccvpe/evaluation.hpp).
#include <unistd.h>

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <nlohmann/json.hpp>

#include "ccvpe/csv.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/viz.hpp"
#include "common.hpp"

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace ccvpe::cli {
namespace {

constexpr int kResultsFormat = 1;  // "ccvpe_eval_results" in the header line

struct Shard {
  int64_t index = 0, count = 1;
};

// "I/N" with 0 <= I < N; nullopt for anything else.
std::optional<Shard> parse_shard(const std::string& s) {
  Shard sh;
  char slash = 0, extra = 0;
  std::istringstream in(s);
  if (!(in >> sh.index >> slash >> sh.count) || slash != '/' || (in >> extra) || sh.count < 1 || sh.index < 0 ||
      sh.index >= sh.count)
    return std::nullopt;
  return sh;
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// FNV-1a, 64 bits: identifies the pair list a shard was made from.
std::string fnv1a64_hex(const std::string& bytes) {
  uint64_t h = 14695981039346656037ull;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}

struct Window {
  int x = 0, y = 0, size = 0;
  bool operator==(const Window& o) const { return x == o.x && y == o.y && size == o.size; }
};

struct PairSpec {
  int64_t index = 0;
  std::string location;  // PATH:LINE
  int line = 0;
  std::string id, ground, aerial;  // paths as written in the list
  fs::path ground_path, aerial_path;  // resolved against the list's folder
  double gt_u = 0, gt_v = 0, gt_heading = 0, mpp = 0;
  std::optional<double> prior;
  double halfwidth = 0;
  std::optional<Window> window;
};

int whole_number(const CsvTable& t, std::size_t r, const std::string& col, int min) {
  const double v = t.number(r, col);
  if (v != std::floor(v) || v < min || v > kMaxImageSide)
    throw Error(t.location(r) + ": column '" + col + "': " + t.text(r, col) + " is not a whole number in [" +
                std::to_string(min) + ", " + std::to_string(kMaxImageSide) + "]");
  return static_cast<int>(v);
}

// Every row is checked before the first estimate, so a bad list fails at once.
std::vector<PairSpec> read_pairs(const std::string& path) {
  const CsvTable t = read_csv(path);
  t.require_columns({"ground", "aerial", "gt_u", "gt_v", "gt_heading_deg", "metres_per_pixel"});
  const bool has_window = t.has_column("aerial_x") || t.has_column("aerial_y") || t.has_column("aerial_size");
  if (has_window) t.require_columns({"aerial_x", "aerial_y", "aerial_size"});
  if (t.has_column("heading_prior_deg") != t.has_column("prior_halfwidth_deg"))
    throw Error(path + ": columns 'heading_prior_deg' and 'prior_halfwidth_deg' go together");
  if (t.rows() == 0) throw Error(path + ": no pairs");
  const fs::path dir = fs::path(path).parent_path();
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? fs::path(p) : dir / p; };

  std::vector<PairSpec> pairs;
  for (std::size_t r = 0; r < t.rows(); ++r) {
    PairSpec p;
    p.index = static_cast<int64_t>(r);
    p.location = t.location(r);
    p.line = t.line(r);
    p.id = t.optional_text(r, "id");
    p.ground = t.text(r, "ground");
    p.aerial = t.text(r, "aerial");
    if (p.ground.empty()) throw Error(p.location + ": column 'ground' is empty");
    if (p.aerial.empty()) throw Error(p.location + ": column 'aerial' is empty");
    p.ground_path = resolve(p.ground);
    p.aerial_path = resolve(p.aerial);
    p.gt_u = t.number(r, "gt_u");
    p.gt_v = t.number(r, "gt_v");
    p.gt_heading = t.number(r, "gt_heading_deg");
    p.mpp = t.number(r, "metres_per_pixel");
    if (p.gt_u < 0 || p.gt_v < 0) throw Error(p.location + ": gt_u and gt_v must not be negative");
    if (!(p.mpp > 0)) throw Error(p.location + ": column 'metres_per_pixel' must be positive");
    const auto prior = t.optional_number(r, "heading_prior_deg");
    const auto halfwidth = t.optional_number(r, "prior_halfwidth_deg");
    if (prior.has_value() != halfwidth.has_value())
      throw Error(p.location + ": give both 'heading_prior_deg' and 'prior_halfwidth_deg', or neither");
    if (prior) {
      if (*halfwidth < 0 || *halfwidth > 180)
        throw Error(p.location + ": column 'prior_halfwidth_deg' must lie in [0, 180]");
      p.prior = *prior;
      p.halfwidth = *halfwidth;
    }
    if (has_window) {
      const bool any = !t.text(r, "aerial_x").empty() || !t.text(r, "aerial_y").empty() ||
                       !t.text(r, "aerial_size").empty();
      if (any) {
        p.window = Window{whole_number(t, r, "aerial_x", 0), whole_number(t, r, "aerial_y", 0),
                          whole_number(t, r, "aerial_size", 1)};
        if (p.gt_u >= p.window->size || p.gt_v >= p.window->size)
          throw Error(p.location + ": the ground truth lies outside the " + std::to_string(p.window->size) +
                      "-pixel aerial window");
      }
    }
    pairs.push_back(std::move(p));
  }
  return pairs;
}

struct EvalArgs {
  std::string model, pairs, out, shard = "0/1";
  double fov = 0, crop_fov = 0, prior = 0, halfwidth = 0;
  int threads = 1;
};

json options_json(const EvalArgs& a, bool cli_prior) {
  json o{{"fov_deg", a.fov}, {"crop_fov_deg", a.crop_fov}, {"heading_prior", nullptr}};
  if (cli_prior) o["heading_prior"] = {{"heading_deg", a.prior}, {"halfwidth_deg", a.halfwidth}};
  return o;
}

int run_eval(const EvalArgs& a, bool cli_prior) {
  const Shard shard = parse_shard(a.shard).value();  // checked by the option's validator
  const std::vector<PairSpec> all = read_pairs(a.pairs);
  const ccvpe::Model model = ccvpe::Model::load(a.model);
  const auto t0 = Clock::now();

  std::vector<const PairSpec*> mine;
  for (const PairSpec& p : all)
    if (p.index % shard.count == shard.index) mine.push_back(&p);

  const json header{{"ccvpe_eval_results", kResultsFormat},
                    {"pairs", a.pairs},
                    {"pairs_rows", all.size()},
                    {"pairs_fnv1a64", fnv1a64_hex(read_bytes(a.pairs))},
                    {"model", a.model},
                    {"model_name", fs::path(a.model).filename().string()},
                    {"model_bytes", fs::file_size(a.model)},
                    {"family", model.config().family_name},
                    {"options", options_json(a, cli_prior)},
                    {"shard", {{"index", shard.index}, {"count", shard.count}}},
                    {"shard_pairs", mine.size()}};
  AtomicFile out(a.out);
  out.write(header.dump() + "\n");

  // The last decoded aerial image, and the encoding of the last (image, window).
  fs::path cached_path;
  cv::Mat cached_image;
  std::optional<std::pair<fs::path, std::optional<Window>>> encoded_key;
  ccvpe::AerialEncoding encoding;
  int encoded_w = 0, encoded_h = 0;
  int64_t encodings = 0;

  ProgressBar progress("eval", "pairs", mine.size());
  progress.step(0);
  for (std::size_t k = 0; k < mine.size(); ++k) {
    const PairSpec& p = *mine[k];
    const auto tp = Clock::now();
    try {
      if (!encoded_key || encoded_key->first != p.aerial_path || !(encoded_key->second == p.window)) {
        if (cached_path != p.aerial_path || cached_image.empty()) {
          cached_image = ccvpe::read_image(p.aerial_path.string());
          cached_path = p.aerial_path;
        }
        cv::Mat aerial = cached_image;
        if (p.window) {
          const Window& w = *p.window;
          if (w.x + w.size > aerial.cols || w.y + w.size > aerial.rows)
            throw Error("aerial window x " + std::to_string(w.x) + ", y " + std::to_string(w.y) + ", size " +
                        std::to_string(w.size) + " does not fit in " + p.aerial + " (" +
                        std::to_string(aerial.cols) + " x " + std::to_string(aerial.rows) + " pixels)");
          aerial = cached_image(cv::Rect(w.x, w.y, w.size, w.size)).clone();
        }
        encoding = model.encode_aerial(model.aerial_input(ccvpe::view_of(aerial)), a.threads);
        encoded_w = aerial.cols;
        encoded_h = aerial.rows;
        encoded_key = std::make_pair(p.aerial_path, p.window);
        ++encodings;
      }
      const cv::Mat ground = ccvpe::read_image(p.ground_path.string());

      ccvpe::EstimateOptions o;
      o.fov_deg = a.fov;
      o.crop_fov_deg = a.crop_fov;
      o.threads = a.threads;
      o.keep_maps = true;
      if (p.prior) {
        o.heading_prior_deg = p.prior;
        o.prior_halfwidth_deg = p.halfwidth;
      } else if (cli_prior) {
        o.heading_prior_deg = a.prior;
        o.prior_halfwidth_deg = a.halfwidth;
      }
      const ccvpe::Estimate e = model.estimate(ccvpe::view_of(ground), encoding, encoded_w, encoded_h, o);

      const ccvpe::GridCell gt = ccvpe::grid_cell_at(p.gt_u, p.gt_v, encoded_w, encoded_h,
                                                     static_cast<int>(e.heatmap.dim(0)),
                                                     static_cast<int>(e.heatmap.dim(1)));
      const ccvpe::PoseErrors err =
          ccvpe::pose_errors(e.u, e.v, e.heading_deg, p.gt_u, p.gt_v, p.gt_heading, p.mpp);
      json line{{"index", p.index},
                {"id", p.id},
                {"line", p.line},
                {"ground", p.ground},
                {"aerial", p.aerial},
                {"window", nullptr},
                {"aerial_size", {{"width", encoded_w}, {"height", encoded_h}}},
                {"metres_per_pixel", p.mpp},
                {"heading_prior", nullptr},
                {"prediction", {{"u", e.u}, {"v", e.v}, {"heading_deg", e.heading_deg}, {"row", e.row},
                                {"col", e.col}}},
                {"gt", {{"u", p.gt_u}, {"v", p.gt_v}, {"heading_deg", p.gt_heading}, {"row", gt.row},
                        {"col", gt.col}}},
                {"errors", {{"localization_m", err.localization_m}, {"lateral_m", err.lateral_m},
                            {"longitudinal_m", err.longitudinal_m}, {"orientation_deg", err.orientation_deg}}},
                {"probability_at_gt", e.heatmap.at(gt.row, gt.col, 0)},
                {"confidence", e.probability},
                {"warnings", e.warnings},
                {"seconds", seconds_since(tp)}};
      if (p.window) line["window"] = {{"x", p.window->x}, {"y", p.window->y}, {"size", p.window->size}};
      if (o.heading_prior_deg)
        line["heading_prior"] = {{"heading_deg", *o.heading_prior_deg}, {"halfwidth_deg", o.prior_halfwidth_deg}};
      out.write(line.dump() + "\n");
    } catch (const std::exception& ex) {
      throw Error(p.location + ": " + ex.what());
    }
    progress.step(k + 1);
  }
  out.commit();
  const double s = seconds_since(t0);
  std::printf("%zu of %zu pairs (shard %" PRId64 "/%" PRId64 "), %" PRId64
              " aerial encodings, %.1f s (%.2f pairs/s) -> %s\n",
              mine.size(), all.size(), shard.index, shard.count, encodings, s, mine.size() / std::max(s, 1e-9),
              a.out.c_str());
  return 0;
}

// ---- eval-report ----

struct ResultFile {
  std::string path;
  json header;
};

// A member of a JSON object, of the wanted kind, or an Error naming the place.
const json& member(const json& j, const std::string& key, const std::string& where) {
  if (!j.is_object() || !j.contains(key)) throw Error(where + ": no field '" + key + "'");
  return j.at(key);
}
double number_at(const json& j, const std::string& key, const std::string& where) {
  const json& v = member(j, key, where);
  if (!v.is_number() || !std::isfinite(v.get<double>()))
    throw Error(where + ": field '" + key + "' is not a finite number");
  return v.get<double>();
}

// Shards of one evaluation share the pair list, the model and the options:
// the first header field that differs and what it identifies, or nullopt.
std::optional<std::pair<std::string, std::string>> identity_mismatch(const json& a, const json& b) {
  const std::pair<const char*, const char*> fields[] = {
      {"pairs_fnv1a64", "pair list"}, {"pairs_rows", "pair list"}, {"model_name", "model"},
      {"model_bytes", "model"},       {"family", "model"},         {"options", "set of options"}};
  for (const auto& [key, what] : fields)
    if (a.value(key, json()) != b.value(key, json())) return std::make_pair(key, what);
  return std::nullopt;
}

std::string percent(double share) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%6.2f%%", 100 * share);
  return buf;
}

std::string format_report(const std::vector<ResultFile>& files, const ccvpe::Metrics& m,
                          const std::vector<int64_t>& missing, int64_t rows) {
  std::ostringstream o;
  char buf[256];
  const json& h = files.front().header;
  std::snprintf(buf, sizeof buf, "pairs: %zu of %" PRId64 " in %zu result file(s); pair list %s (fnv1a64 %s)\n",
                m.pairs, rows, files.size(), h.at("pairs").get<std::string>().c_str(),
                h.at("pairs_fnv1a64").get<std::string>().c_str());
  o << buf;
  std::snprintf(buf, sizeof buf, "model: %s (%s)\n", h.at("model_name").get<std::string>().c_str(),
                h.at("family").get<std::string>().c_str());
  o << buf;
  if (missing.empty()) {
    o << "missing: none\n";
  } else {
    o << "missing: " << missing.size() << " pair(s), index";
    const std::size_t shown = std::min<std::size_t>(missing.size(), 20);
    for (std::size_t k = 0; k < shown; ++k) o << (k ? ", " : " ") << missing[k];
    if (shown < missing.size()) o << ", ...";
    o << "\n";
  }
  o << "\n";
  auto row = [&](const char* name, const ccvpe::ErrorStats& s) {
    std::snprintf(buf, sizeof buf, "%-19s %9.3f %9.3f %9s %9s %9s\n", name, s.mean, s.median,
                  percent(s.share_below[0]).c_str(), percent(s.share_below[1]).c_str(),
                  percent(s.share_below[2]).c_str());
    o << buf;
  };
  std::snprintf(buf, sizeof buf, "%-19s %9s %9s %9s %9s %9s\n", "", "mean", "median", "< 1 m", "< 3 m", "< 5 m");
  o << buf;
  row("localization (m)", m.localization);
  row("lateral (m)", m.lateral);
  row("longitudinal (m)", m.longitudinal);
  std::snprintf(buf, sizeof buf, "%-19s %9s %9s %9s %9s %9s\n", "", "mean", "median", "< 1 deg", "< 3 deg",
                "< 5 deg");
  o << buf;
  row("orientation (deg)", m.orientation);
  std::snprintf(buf, sizeof buf, "%-19s %9.3e %9.3e\n", "probability at GT", m.probability_at_gt_mean,
                m.probability_at_gt_median);
  o << buf;
  o << "\nerror vs confidence (Fig. 8): pairs ranked by confidence (heatmap maximum), most confident first\n";
  std::snprintf(buf, sizeof buf, "%6s %6s %12s %12s %12s %12s\n", "kept", "pairs", "loc mean m", "loc median m",
                "ori mean deg", "ori med deg");
  o << buf;
  for (const ccvpe::RankingRow& r : m.ranking) {
    std::snprintf(buf, sizeof buf, "%5d%% %6zu %12.3f %12.3f %12.3f %12.3f\n", r.percent, r.count,
                  r.localization_mean_m, r.localization_median_m, r.orientation_mean_deg, r.orientation_median_deg);
    o << buf;
  }
  return o.str();
}

json stats_json(const ccvpe::ErrorStats& s, const std::array<double, 3>& thresholds, const char* unit) {
  json shares = json::object();
  for (std::size_t k = 0; k < s.share_below.size(); ++k)
    shares[std::to_string(static_cast<int>(thresholds[k])) + unit] = s.share_below[k];
  return json{{"mean", s.mean}, {"median", s.median}, {"share_below", shares}};
}

struct ReportArgs {
  std::vector<std::string> inputs;
  std::string json_out, plot_out;
};

int run_report(const ReportArgs& a) {
  std::vector<ResultFile> files;
  std::vector<ccvpe::PairResult> results;
  std::map<int64_t, std::string> seen;  // pair index -> FILE:LINE
  for (const std::string& path : a.inputs) {
    std::ifstream in(path);
    if (!in) throw Error(path + ": cannot open");
    ResultFile f{path, json()};
    std::string text;
    int line_no = 0;
    while (std::getline(in, text)) {
      ++line_no;
      const std::string where = path + ":" + std::to_string(line_no);
      if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
      json j;
      try {
        j = json::parse(text);
      } catch (const json::parse_error& e) {
        throw Error(where + ": not JSON (" + e.what() + ")");
      }
      if (f.header.is_null()) {
        if (!j.is_object() || !j.contains("ccvpe_eval_results"))
          throw Error(where + ": not a ccvpe eval results file (no header line)");
        if (j.at("ccvpe_eval_results") != kResultsFormat)
          throw Error(where + ": results format " + j.at("ccvpe_eval_results").dump() + ", this ccvpe reads " +
                      std::to_string(kResultsFormat));
        if (!member(j, "pairs_rows", where).is_number_unsigned())
          throw Error(where + ": field 'pairs_rows' is not a row count");
        for (const char* key : {"pairs", "pairs_fnv1a64", "model_name", "family"})
          if (!member(j, key, where).is_string()) throw Error(where + ": field '" + key + "' is not a string");
        if (!files.empty()) {
          if (const auto bad = identity_mismatch(files.front().header, j)) {
            const std::string& key = bad->first;
            throw Error(path + ": results of another " + bad->second + " than " + files.front().path + " ('" + key +
                        "' differs: " + j.value(key, json()).dump() + " vs " +
                        files.front().header.value(key, json()).dump() + ")");
          }
        }
        f.header = j;
        continue;
      }
      ccvpe::PairResult r;
      const double index = number_at(j, "index", where);
      const double rows = static_cast<double>(f.header.at("pairs_rows").get<uint64_t>());
      if (index != std::floor(index) || index < 0 || index >= rows)
        throw Error(where + ": pair index " + member(j, "index", where).dump() + " is not a row of the " +
                    std::to_string(static_cast<int64_t>(rows)) + "-row pair list");
      r.index = static_cast<int64_t>(index);
      const json& shard = member(f.header, "shard", path + ": header");
      const int64_t shard_index = shard.value("index", int64_t{0}), shard_count = shard.value("count", int64_t{1});
      if (shard_count < 1 || r.index % shard_count != shard_index)
        throw Error(where + ": pair " + std::to_string(r.index) + " does not belong to shard " +
                    std::to_string(shard_index) + "/" + std::to_string(shard_count) + " of the header");
      const auto [it, fresh] = seen.emplace(r.index, where);
      if (!fresh)
        throw Error(where + ": pair " + std::to_string(r.index) + " is also in " + it->second +
                    " (overlapping shards?)");
      const json& e = member(j, "errors", where);
      r.errors.localization_m = number_at(e, "localization_m", where);
      r.errors.lateral_m = number_at(e, "lateral_m", where);
      r.errors.longitudinal_m = number_at(e, "longitudinal_m", where);
      r.errors.orientation_deg = number_at(e, "orientation_deg", where);
      r.probability_at_gt = number_at(j, "probability_at_gt", where);
      r.confidence = number_at(j, "confidence", where);
      results.push_back(r);
    }
    if (in.bad()) throw Error(path + ": read error");
    if (f.header.is_null()) throw Error(path + ": empty, not a ccvpe eval results file");
    files.push_back(std::move(f));
  }
  const int64_t rows = files.front().header.at("pairs_rows").get<int64_t>();
  if (results.empty()) throw Error("no pair results in " + std::to_string(files.size()) + " file(s)");
  std::vector<int64_t> missing;
  for (int64_t i = 0; i < rows; ++i)
    if (!seen.count(i)) missing.push_back(i);

  const ccvpe::Metrics m = ccvpe::summarize(results);
  const std::string text = format_report(files, m, missing, rows);

  if (!a.json_out.empty()) {
    const json& h = files.front().header;
    json j{{"pairs", m.pairs},
           {"pairs_rows", rows},
           {"missing", missing},
           {"pair_list", h.at("pairs")},
           {"pairs_fnv1a64", h.at("pairs_fnv1a64")},
           {"model", h.at("model_name")},
           {"family", h.at("family")},
           {"options", h.value("options", json())},
           {"inputs", a.inputs},
           {"localization_m", stats_json(m.localization, ccvpe::kMetreThresholds, "m")},
           {"lateral_m", stats_json(m.lateral, ccvpe::kMetreThresholds, "m")},
           {"longitudinal_m", stats_json(m.longitudinal, ccvpe::kMetreThresholds, "m")},
           {"orientation_deg", stats_json(m.orientation, ccvpe::kDegreeThresholds, "deg")},
           {"probability_at_gt", {{"mean", m.probability_at_gt_mean}, {"median", m.probability_at_gt_median}}},
           {"confidence", "heatmap maximum (probability of the arg-max cell)"}};
    json ranking = json::array();
    for (const ccvpe::RankingRow& r : m.ranking)
      ranking.push_back({{"percent", r.percent}, {"pairs", r.count}, {"localization_mean_m", r.localization_mean_m},
                         {"localization_median_m", r.localization_median_m},
                         {"orientation_mean_deg", r.orientation_mean_deg},
                         {"orientation_median_deg", r.orientation_median_deg}});
    j["ranking"] = ranking;
    write_text_atomically(a.json_out, j.dump(2) + "\n");
  }
  if (!a.plot_out.empty()) ccvpe::write_png_atomically(a.plot_out, ccvpe::render_ranking_plot(m.ranking));
  if (a.json_out != "-") std::cout << text;
  return 0;
}

}  // namespace

void add_eval_commands(CLI::App& app, Commands& commands) {
  auto ea = std::make_shared<EvalArgs>();
  CLI::App* ev = app.add_subcommand("eval", "estimate every pair of a list with known ground truth (JSON lines)");
  ev->add_option("--model", ea->model, "converted weight file")->required();
  ev->add_option("--pairs", ea->pairs, "CSV: ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel[,...]")
      ->required();
  ev->add_option("--out", ea->out, "results, one JSON object per line (written when all pairs are done)")
      ->required();
  auto fov = ev->add_option("--fov", ea->fov, "VIGOR: the ground images show only F degrees")
                 ->check(CLI::Range(1.0, 360.0));
  ev->add_option("--crop-fov", ea->crop_fov, "VIGOR: crop panoramas to their first F degrees (reference evaluation)")
      ->check(CLI::Range(1.0, 360.0))
      ->excludes(fov);
  auto prior = ev->add_option("--heading-prior", ea->prior,
                              "known heading, degrees clockwise from aerial up (a pair's own columns win)");
  ev->add_option("--prior-halfwidth", ea->halfwidth, "half-width of the heading prior, degrees")
      ->check(CLI::Range(0.0, 180.0))
      ->needs(prior);
  ev->add_option("--threads", ea->threads, "threads for one estimate")->check(CLI::Range(1, 256));
  ev->add_option("--shard", ea->shard, "I/N: evaluate only the rows with index % N == I (0-based)")
      ->check(CLI::Validator(
          [](std::string& s) {
            return parse_shard(s) ? std::string() : "expected I/N with 0 <= I < N, e.g. 0/4, not '" + s + "'";
          },
          "I/N"));
  commands.push_back({ev, [ea, prior] { return run_eval(*ea, prior->count() > 0); }});

  auto ra = std::make_shared<ReportArgs>();
  CLI::App* rep = app.add_subcommand("eval-report", "merge eval results (shards) and print the paper's metrics");
  rep->add_option("results", ra->inputs, "results files of ccvpe eval (the shards of one pair list)")->required();
  rep->add_option("--json", ra->json_out, "write the metrics as JSON to this file ('-' = stdout)");
  rep->add_option("--plot", ra->plot_out, "write the error-vs-confidence plot (Fig. 8) as PNG");
  commands.push_back({rep, [ra] { return run_report(*ra); }});
}

}  // namespace ccvpe::cli

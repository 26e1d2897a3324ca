// ccvpe eval: estimate every pair of a list with known ground truth
// (eval_pairs.hpp) and write one JSON line per pair (eval_record.hpp); and
// the registration of eval and eval-report (eval_report.hpp).
#include <cinttypes>
#include <cstdio>
#include <filesystem>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <optional>

#include <unistd.h>

#include "ccvpe/csv.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/files.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/image_transform.hpp"
#include "ccvpe/model.hpp"
#include "common.hpp"
#include "eval_pairs.hpp"
#include "eval_record.hpp"
#include "eval_report.hpp"

namespace fs = std::filesystem;

namespace ccvpe::cli {
namespace {

struct EvalArgs {
  std::string model, pairs, out, shard = "0/1", weight_cache;
  double fov = 0, crop_fov = 0, prior = 0, halfwidth = 0;
  int threads = 1;
  bool resume = false, keep_going = false;
};

json options_json(const EvalArgs& a, bool cli_prior) {
  json o{{"fov_deg", a.fov}, {"crop_fov_deg", a.crop_fov}, {"heading_prior", nullptr}};
  if (cli_prior) o["heading_prior"] = {{"heading_deg", a.prior}, {"halfwidth_deg", a.halfwidth}};
  return o;
}

// Marks the pairs a partial results file of an earlier run already holds,
// after checking that it is the same evaluation; a last line cut
// short (the run was killed while writing it) is dropped from the file.
void resume_from(const std::string& partial, const ResultsHeader& header, std::vector<bool>& done) {
  std::ifstream in(partial, std::ios::binary);
  if (!in) throw Error(partial + ": cannot open to resume");
  std::string text;
  uint64_t good_bytes = 0;
  int line_no = 0;
  while (std::getline(in, text)) {
    ++line_no;
    const std::string where = partial + ":" + std::to_string(line_no);
    const bool complete = !in.eof();  // ended by a newline
    json j;
    try {
      j = json::parse(text);
    } catch (const json::parse_error&) {
      if (complete) throw Error(where + ": not JSON: not a partial results file of ccvpe eval");
      break;  // the cut-off last line
    }
    if (!complete) break;
    if (line_no == 1) {
      const ResultsHeader h = results_header_from_json(j, where);
      if (const auto bad = identity_mismatch(header, h))
        throw Error(partial + ": the partial results of another " + bad->second + " ('" + bad->first +
                    "' differs): remove it, or run without --resume to start again");
    } else if (j.contains("error")) {
      // a pair --keep-going gave up on: tried again
    } else {
      done[static_cast<std::size_t>(pair_result_from_json(j, header.pairs_rows, where).index)] = true;
    }
    good_bytes += text.size() + 1;
  }
  if (line_no == 0 || good_bytes == 0) throw Error(partial + ": empty, not a partial results file of ccvpe eval");
  in.close();
  fs::resize_file(partial, good_bytes);
}

int run_eval(const EvalArgs& a, bool cli_prior) {
  const Shard shard = parse_shard(a.shard).value();  // checked by the option's validator
  const std::string partial = a.out + ".partial";
  const OutputGuard out_guard("--out", a.out), partial_guard("--out", partial);
  for (const std::string& f : {a.model, a.pairs}) out_guard.check(f), partial_guard.check(f);
  // One pass over the list before the model loads, in memory bounded by a
  // row: every row parsed, and what each pair's image headers tell checked
  // (a bad last row costs seconds, not the run), and no output onto an image.
  ImageHeaderCache headers;
  uint64_t mine_count = 0;
  const int64_t rows = for_each_pair(a.pairs, [&](const PairSpec& p) {
    for (const fs::path* f : {&p.ground_path, &p.aerial_path}) out_guard.check(f->string()), partial_guard.check(f->string());
    check_pair_image(p, headers);
    mine_count += p.index % shard.count == shard.index;
  });
  const ccvpe::Model model = load_model(a.model, a.weight_cache);
  const PairListColumns protocol = pair_list_columns(a.pairs);
  const std::string& family = model.config().family_name;
  auto refuse = [&](const std::string& columns, const std::string& wanted) {
    throw Error(a.pairs + ": its " + columns + " columns are for " + wanted + " models; " + a.model + " is a " +
                family + " model");
  };
  if (protocol.ground_roll && model.config().family != ccvpe::Family::Vigor) refuse("ground_roll_deg", "VIGOR");
  if (protocol.kitti && model.config().family != ccvpe::Family::Kitti) refuse("kitti_*", "KITTI");
  const auto t0 = Clock::now();

  ResultsHeader header;
  header.pairs = a.pairs;
  header.pairs_rows = static_cast<uint64_t>(rows);
  header.pairs_fnv1a64 = fnv1a64_file_hex(a.pairs);
  header.model = a.model;
  header.model_name = fs::path(a.model).filename().string();
  header.model_bytes = fs::file_size(a.model);
  header.family = model.config().family_name;
  header.options = options_json(a, cli_prior);
  header.options["protocol_columns"] = {{"ground_roll_deg", protocol.ground_roll},
                                        {"kitti_test_aerial", protocol.kitti},
                                        {"reference", protocol.reference}};
  header.shard = shard;
  header.shard_pairs = mine_count;

  // Every pair's line goes to OUT.partial as it is done (flushed), which is
  // renamed to OUT at the end: a run stopped by a bad pair, a signal or a
  // crash keeps what it did, and --resume goes on from there.
  std::vector<bool> done(static_cast<std::size_t>(rows), false);
  const bool resuming = a.resume && fs::exists(partial);
  if (resuming) resume_from(partial, header, done);
  std::FILE* out = std::fopen(partial.c_str(), resuming ? "ab" : "wb");
  if (!out) throw Error(partial + ": cannot open for writing: " + std::strerror(errno));
  auto write_line = [&](const std::string& line) {
    if (std::fputs((line + "\n").c_str(), out) < 0 || std::fflush(out) != 0)
      throw Error(partial + ": write failed: " + std::strerror(errno));
  };
  if (!resuming) write_line(to_json(header).dump());

  // The last decoded aerial image, and the encoding of the last (image, window).
  fs::path cached_path;
  cv::Mat cached_image;
  std::optional<std::pair<fs::path, std::optional<Window>>> encoded_key;
  ccvpe::AerialEncoding encoding;
  int encoded_w = 0, encoded_h = 0;
  int64_t encodings = 0, failed = 0, resumed = 0;

  ProgressBar progress("eval", "pairs", mine_count);
  progress.step(0);
  std::size_t k = 0;  // pairs of this shard so far
  for_each_pair(a.pairs, [&](const PairSpec& p) {  // the list again, a row at a time
    if (p.index % shard.count != shard.index) return;
    ++k;
    if (done[static_cast<std::size_t>(p.index)]) {
      ++resumed;
      return;
    }
    const auto tp = Clock::now();
    std::string line;
    try {
      if (p.kitti || !encoded_key || encoded_key->first != p.aerial_path || !(encoded_key->second == p.window)) {
        encoded_key.reset();
        if (cached_path != p.aerial_path || cached_image.empty()) {
          cached_path.clear();
          cached_image = ccvpe::read_image(p.aerial_path.string());
          cached_path = p.aerial_path;
        }
        cv::Mat aerial = cached_image;
        if (p.window) aerial = cached_image(cv::Rect(p.window->x, p.window->y, p.window->size, p.window->size)).clone();
        ccvpe::ImageView view = ccvpe::view_of(aerial);
        ccvpe::RgbImage turned;  // the KITTI test aerial, made from the satmap
        if (p.kitti) view = ccvpe::view_of(turned = ccvpe::kitti_test_aerial(view, *p.kitti));
        encoding = model.encode_aerial(model.aerial_input(view), a.threads);
        encoded_w = view.width;
        encoded_h = view.height;
        encoded_key = std::make_pair(p.aerial_path, p.window);
        ++encodings;
      }
      const cv::Mat ground = ccvpe::read_image(p.ground_path.string());

      ccvpe::EstimateOptions o;
      o.fov_deg = a.fov;
      o.crop_fov_deg = a.crop_fov;
      o.threads = a.threads;
      o.keep_maps = true;
      o.ground_roll_deg = p.ground_roll_deg;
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
      PairRecord r;
      r.result.index = p.index;
      r.result.errors = err;
      r.result.probability_at_gt = e.heatmap.at(gt.row, gt.col, 0);
      r.result.confidence = e.probability;
      r.id = p.id;
      r.line = p.line;
      r.ground = p.ground;
      r.aerial = p.aerial;
      r.window = p.window;
      r.aerial_width = encoded_w;
      r.aerial_height = encoded_h;
      r.metres_per_pixel = p.mpp;
      if (o.heading_prior_deg) r.heading_prior = std::make_pair(*o.heading_prior_deg, o.prior_halfwidth_deg);
      r.prediction = {e.u, e.v, e.heading_deg, e.row, e.col};
      r.gt = {p.gt_u, p.gt_v, p.gt_heading, gt.row, gt.col};
      r.warnings = e.warnings;
      const int64_t best = static_cast<int64_t>(e.row) * e.orientation.dim(1) + e.col;
      r.prediction_vector = {e.orientation[best * 2], e.orientation[best * 2 + 1]};
      r.grid_rows = static_cast<int>(e.heatmap.dim(0));
      r.grid_cols = static_cast<int>(e.heatmap.dim(1));
      r.reference = p.reference;
      if (p.reference) {
        const ccvpe::GridCell c =
            ccvpe::reference_label_peak(p.reference->label_x0, p.reference->label_y0, r.grid_rows, r.grid_cols);
        r.reference_probability_at_gt = e.heatmap.at(c.row, c.col, 0);
      }
      r.seconds = seconds_since(tp);
      line = to_json(r).dump();
    } catch (const std::exception& ex) {
      const std::string why = p.location + ": " + ex.what();
      if (!a.keep_going) {
        progress.end_line();
        std::fclose(out);
        throw Error(why + " (" + std::to_string(k - 1 - failed) + " pairs done are in " + partial +
                    ": --resume goes on from there)");
      }
      std::fprintf(stderr, "%sccvpe: warning: %s (kept going)\n", isatty(STDERR_FILENO) ? "\n" : "", why.c_str());
      line = json{{"index", p.index}, {"id", p.id}, {"line", p.line}, {"error", ex.what()}}.dump();
      ++failed;
    }
    write_line(line);
    progress.step(k);
  });
  if (std::fclose(out) != 0) throw Error(partial + ": write failed: " + std::strerror(errno));
  if (std::rename(partial.c_str(), a.out.c_str()) != 0)
    throw Error(a.out + ": cannot rename " + partial + " into place: " + std::strerror(errno));
  const double s = seconds_since(t0);
  std::printf("%zu of %zu pairs (shard %" PRId64 "/%" PRId64 "), %" PRId64
              " aerial encodings, %.1f s (%.2f pairs/s) -> %s",
              static_cast<std::size_t>(mine_count), static_cast<std::size_t>(rows), shard.index, shard.count, encodings,
              s, mine_count / std::max(s, 1e-9),
              a.out.c_str());
  if (resumed) std::printf("; %" PRId64 " resumed from %s", resumed, partial.c_str());
  if (failed) std::printf("; %" PRId64 " failed (their errors are in the file)", failed);
  std::printf("\n");
  return 0;
}

}  // namespace

void add_eval_commands(CLI::App& app, Commands& commands) {
  auto ea = std::make_shared<EvalArgs>();
  CLI::App* ev = app.add_subcommand("eval", "estimate every pair of a list with known ground truth (JSON lines)");
  ev->add_option("--model", ea->model, "converted weight file")->required();
  add_weight_cache_option(ev, ea->weight_cache);
  ev->add_option("--pairs", ea->pairs, "CSV: ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel[,...]")
      ->required();
  ev->add_option("--out", ea->out,
                 "results, one JSON object per line (OUT.partial while running, flushed per pair; OUT when all are "
                 "done)")->check(output_path())
      ->required();
  auto fov = ev->add_option("--fov", ea->fov, "VIGOR: the ground images show only F degrees")->check(finite_number())
                 ->check(CLI::Range(1.0, 360.0));
  ev->add_option("--crop-fov", ea->crop_fov, "VIGOR: crop panoramas to their first F degrees (reference evaluation)")->check(finite_number())
      ->check(CLI::Range(1.0, 360.0))
      ->excludes(fov);
  auto prior = ev->add_option("--heading-prior", ea->prior,
                              "known heading, degrees clockwise from aerial up (a pair's own columns win)")->check(finite_number());
  ev->add_option("--prior-halfwidth", ea->halfwidth, "half-width of the heading prior, degrees")->check(finite_number())
      ->check(CLI::Range(0.0, 180.0))
      ->needs(prior);
  ev->add_flag("--resume", ea->resume,
              "go on from OUT.partial of an earlier run of the same evaluation (its pairs are not estimated again)");
  ev->add_flag("--keep-going", ea->keep_going,
               "a pair that fails (a corrupt image body) gets its error in the results, and the run goes on");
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
  rep->add_option("--json", ra->json_out, "write the metrics as JSON to this file ('-' = stdout)")->check(output_path());
  auto plot = rep->add_option("--plot", ra->plot_out, "write the error-vs-confidence plot (Fig. 8) as PNG")->check(output_path());
  rep->add_option("--protocol", ra->protocol,
                  "project: this project's metrics (default); reference: the authors' test loops' (train_VIGOR.py, "
                  "train_KITTI.py), for the paper's tables")
      ->check(CLI::IsMember({"project", "reference"}))
      ->excludes(plot);
  commands.push_back({rep, [ra] { return run_report(*ra); }});
}

}  // namespace ccvpe::cli

// ccvpe eval-report: merge the results files of ccvpe eval (the shards of a
// job array) and print the paper's metrics (include/ccvpe/evaluation.hpp).
#include "eval_report.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/viz.hpp"
#include "common.hpp"
#include "eval_record.hpp"

namespace ccvpe::cli {
namespace {

struct ResultFile {
  std::string path;
  std::optional<ResultsHeader> header;
};

std::string percent(double share) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%6.2f%%", 100 * share);
  return buf;
}

std::string format_report(const std::vector<ResultFile>& files, const ccvpe::Metrics& m,
                          const std::vector<int64_t>& missing, const std::vector<int64_t>& failed, int64_t rows) {
  std::ostringstream o;
  char buf[256];
  const ResultsHeader& h = *files.front().header;
  std::snprintf(buf, sizeof buf, "pairs: %zu of %" PRId64 " in %zu result file(s); pair list %s (fnv1a64 %s)\n",
                m.pairs, rows, files.size(), h.pairs.c_str(), h.pairs_fnv1a64.c_str());
  o << buf;
  std::snprintf(buf, sizeof buf, "model: %s (%s)\n", h.model_name.c_str(), h.family.c_str());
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
  if (!failed.empty()) {
    o << "failed in eval (--keep-going): " << failed.size() << " pair(s), index";
    const std::size_t shown = std::min<std::size_t>(failed.size(), 20);
    for (std::size_t k = 0; k < shown; ++k) o << (k ? ", " : " ") << failed[k];
    if (shown < failed.size()) o << ", ...";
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

}  // namespace

int run_report(const ReportArgs& a) {
  refuse_output_onto_inputs("--json", a.json_out, a.inputs);
  refuse_output_onto_inputs("--plot", a.plot_out, a.inputs);
  std::vector<ResultFile> files;
  std::vector<ccvpe::PairResult> results;
  std::map<int64_t, std::string> seen;  // pair index -> FILE:LINE
  std::vector<int64_t> failed;          // pairs eval --keep-going gave up on
  for (const std::string& path : a.inputs) {
    std::ifstream in(path);
    if (!in) throw Error(path + ": cannot open");
    ResultFile f{path, std::nullopt};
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
      if (!f.header) {
        f.header = results_header_from_json(j, where);
        if (!files.empty()) {
          if (const auto bad = identity_mismatch(*files.front().header, *f.header)) {
            const std::string& key = bad->first;
            throw Error(path + ": results of another " + bad->second + " than " + files.front().path + " ('" + key +
                        "' differs: " + to_json(*f.header).at(key).dump() + " vs " +
                        to_json(*files.front().header).at(key).dump() + ")");
          }
        }
        continue;
      }
      if (j.is_object() && j.contains("error")) {  // a pair eval --keep-going could not estimate
        const json index = j.value("index", json());
        if (!index.is_number_integer() || index.get<int64_t>() < 0 ||
            index.get<uint64_t>() >= f.header->pairs_rows)
          throw Error(where + ": an error line without a pair index of the list");
        const auto [it, fresh] = seen.emplace(index.get<int64_t>(), where);
        if (!fresh) throw Error(where + ": pair " + index.dump() + " is also in " + it->second);
        failed.push_back(index.get<int64_t>());
        continue;
      }
      const ccvpe::PairResult r = pair_result_from_json(j, f.header->pairs_rows, where);
      const Shard& shard = f.header->shard;
      if (shard.count < 1 || r.index % shard.count != shard.index)
        throw Error(where + ": pair " + std::to_string(r.index) + " does not belong to shard " +
                    std::to_string(shard.index) + "/" + std::to_string(shard.count) + " of the header");
      const auto [it, fresh] = seen.emplace(r.index, where);
      if (!fresh)
        throw Error(where + ": pair " + std::to_string(r.index) + " is also in " + it->second +
                    " (overlapping shards?)");
      results.push_back(r);
    }
    if (in.bad()) throw Error(path + ": read error");
    if (!f.header) throw Error(path + ": empty, not a ccvpe eval results file");
    files.push_back(std::move(f));
  }
  const int64_t rows = static_cast<int64_t>(files.front().header->pairs_rows);
  if (results.empty()) throw Error("no pair results in " + std::to_string(files.size()) + " file(s)");
  std::vector<int64_t> missing;
  for (int64_t i = 0; i < rows; ++i)
    if (!seen.count(i)) missing.push_back(i);

  const ccvpe::Metrics m = ccvpe::summarize(results);
  std::sort(failed.begin(), failed.end());
  const std::string text = format_report(files, m, missing, failed, rows);

  if (!a.json_out.empty()) {
    const ResultsHeader& h = *files.front().header;
    json j{{"pairs", m.pairs},
           {"pairs_rows", rows},
           {"missing", missing},
           {"failed", failed},
           {"pair_list", h.pairs},
           {"pairs_fnv1a64", h.pairs_fnv1a64},
           {"model", h.model_name},
           {"family", h.family},
           {"options", h.options},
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

}  // namespace ccvpe::cli

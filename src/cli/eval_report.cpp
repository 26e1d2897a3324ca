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
                          const std::vector<int64_t>& missing, const std::vector<int64_t>& failed, int64_t rows,
                          bool along_across = true) {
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
  if (along_across) {
    row("lateral (m)", m.lateral);
    row("longitudinal (m)", m.longitudinal);
  }
  std::snprintf(buf, sizeof buf, "%-19s %9s %9s %9s %9s %9s\n", "", "mean", "median", "< 1 deg", "< 3 deg",
                "< 5 deg");
  o << buf;
  row("orientation (deg)", m.orientation);
  std::snprintf(buf, sizeof buf, "%-19s %9.3e %9.3e\n", "probability at GT", m.probability_at_gt_mean,
                m.probability_at_gt_median);
  o << buf;
  if (m.ranking.empty()) return o.str();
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

// The authors' test loop over the pairs, in pair-index order.
struct ReferenceSummary {
  ccvpe::ReferenceProtocol protocol;
  std::vector<std::pair<int64_t, ReferenceRecord>> records;  // (index, record), sorted
  std::vector<ccvpe::ReferencePair> pairs;
  ccvpe::ErrorStats localization, lateral, longitudinal, orientation;
  double probability_at_gt_mean = 0, probability_at_gt_median = 0;
};

ccvpe::ErrorStats stats_of(const std::vector<double>& v, const std::array<double, 3>& thresholds) {
  ccvpe::ErrorStats s;
  s.mean = ccvpe::mean_of(v);
  s.median = ccvpe::median_of(v);
  for (std::size_t k = 0; k < thresholds.size(); ++k) s.share_below[k] = ccvpe::share_below(v, thresholds[k]);
  return s;
}

ReferenceSummary reference_summary(const std::string& family,
                                   std::vector<std::pair<int64_t, ReferenceRecord>> records) {
  ReferenceSummary r;
  if (family == "vigor") r.protocol = ccvpe::ReferenceProtocol::Vigor;
  else if (family == "kitti") r.protocol = ccvpe::ReferenceProtocol::Kitti;
  else if (family == "oxford") r.protocol = ccvpe::ReferenceProtocol::Oxford;
  else throw Error("--protocol reference: no test loop of the authors for the family " + family);
  std::sort(records.begin(), records.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  std::vector<double> loc, lat, lon, ori, prob;
  for (const auto& [index, rec] : records) {
    const ccvpe::GridCell gt =
        ccvpe::reference_label_peak(rec.reference.label_x0, rec.reference.label_y0, rec.grid_rows, rec.grid_cols);
    const ccvpe::ReferencePair p =
        ccvpe::reference_pair(r.protocol, gt, rec.pred, rec.reference.metres_per_pixel, rec.reference.angle_deg,
                              rec.prediction_vector[0], rec.prediction_vector[1]);
    loc.push_back(p.localization_m);
    lat.push_back(p.lateral_m);
    lon.push_back(p.longitudinal_m);
    if (p.orientation_deg) ori.push_back(*p.orientation_deg);
    prob.push_back(rec.probability_at_gt);
    r.pairs.push_back(p);
  }
  r.records = std::move(records);
  r.localization = stats_of(loc, ccvpe::kMetreThresholds);
  r.lateral = stats_of(lat, ccvpe::kMetreThresholds);
  r.longitudinal = stats_of(lon, ccvpe::kMetreThresholds);
  r.orientation = stats_of(ori, ccvpe::kDegreeThresholds);
  r.probability_at_gt_mean = ccvpe::mean_of(prob);
  r.probability_at_gt_median = ccvpe::median_of(prob);
  return r;
}

}  // namespace

int run_report(const ReportArgs& a) {
  refuse_output_onto_inputs("--json", a.json_out, a.inputs);
  refuse_output_onto_inputs("--plot", a.plot_out, a.inputs);
  std::vector<ResultFile> files;
  std::vector<ccvpe::PairResult> results;
  std::map<int64_t, std::string> seen;  // pair index -> FILE:LINE
  std::vector<int64_t> failed;          // pairs eval --keep-going gave up on
  std::vector<std::pair<int64_t, ReferenceRecord>> reference_records;  // --protocol reference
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
      if (a.protocol == "reference") reference_records.emplace_back(r.index, reference_record_from_json(j, where));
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

  ccvpe::Metrics m = ccvpe::summarize(results);
  std::sort(failed.begin(), failed.end());
  std::optional<ReferenceSummary> ref;
  if (a.protocol == "reference") {
    ref = reference_summary(files.front().header->family, std::move(reference_records));
    const bool kitti = ref->protocol != ccvpe::ReferenceProtocol::Vigor;  // along / across: KITTI, Oxford
    m.localization = ref->localization;
    m.lateral = kitti ? ref->lateral : ccvpe::ErrorStats{};
    m.longitudinal = kitti ? ref->longitudinal : ccvpe::ErrorStats{};
    m.orientation = ref->orientation;
    m.probability_at_gt_mean = ref->probability_at_gt_mean;
    m.probability_at_gt_median = ref->probability_at_gt_median;
    m.ranking.clear();
  }
  std::string text = format_report(files, m, missing, failed, rows,
                                   !ref || ref->protocol != ccvpe::ReferenceProtocol::Vigor);
  if (ref) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "protocol: reference (the authors' %s test loop: their ground-truth cells and metres per cell; "
                  "%zu of %zu pairs with an orientation)\n",
                  ref->protocol == ccvpe::ReferenceProtocol::Vigor  ? "train_VIGOR.py"
                  : ref->protocol == ccvpe::ReferenceProtocol::Kitti ? "train_KITTI.py"
                                                                     : "train_OxfordRobotCar.py",
                  static_cast<std::size_t>(std::count_if(ref->pairs.begin(), ref->pairs.end(),
                                                         [](const auto& p) { return p.orientation_deg.has_value(); })),
                  ref->pairs.size());
    text = buf + text;
  }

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
    j["protocol"] = a.protocol;
    if (ref) {
      j["ranking"] = nullptr;  // Fig. 8 is the project protocol's
      if (ref->protocol == ccvpe::ReferenceProtocol::Vigor) j["lateral_m"] = j["longitudinal_m"] = nullptr;
      json pairs = json::array();
      for (std::size_t k = 0; k < ref->pairs.size(); ++k) {
        const ccvpe::ReferencePair& p = ref->pairs[k];
        pairs.push_back({{"index", ref->records[k].first},
                         {"id", ref->records[k].second.id},
                         {"gt_cell", {p.gt.row, p.gt.col}},
                         {"pred_cell", {p.pred.row, p.pred.col}},
                         {"localization_m", p.localization_m},
                         {"orientation_deg", p.orientation_deg ? json(*p.orientation_deg) : json(nullptr)}});
      }
      j["pairs_count"] = m.pairs;
      j["pairs"] = pairs;  // with --protocol reference, the pairs themselves
    }
    write_text_atomically(a.json_out, j.dump(2) + "\n");
  }
  if (!a.plot_out.empty()) ccvpe::write_png_atomically(a.plot_out, ccvpe::render_ranking_plot(m.ranking));
  if (a.json_out != "-") std::cout << text;
  return 0;
}

}  // namespace ccvpe::cli

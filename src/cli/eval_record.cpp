#include "eval_record.hpp"

#include <cmath>

#include "ccvpe/error.hpp"

namespace ccvpe::cli {
namespace {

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
std::string string_at(const json& j, const std::string& key, const std::string& where) {
  const json& v = member(j, key, where);
  if (!v.is_string()) throw Error(where + ": field '" + key + "' is not a string");
  return v.get<std::string>();
}

// The error fields of a line, in the order written ("errors": {...}).
struct ErrorField {
  const char* key;
  double ccvpe::PoseErrors::*value;
};
constexpr ErrorField kErrorFields[] = {{"localization_m", &ccvpe::PoseErrors::localization_m},
                                       {"lateral_m", &ccvpe::PoseErrors::lateral_m},
                                       {"longitudinal_m", &ccvpe::PoseErrors::longitudinal_m},
                                       {"orientation_deg", &ccvpe::PoseErrors::orientation_deg}};

// Header fields that identify an evaluation, and what each identifies.
constexpr std::pair<const char*, const char*> kIdentity[] = {
    {"pairs_fnv1a64", "pair list"}, {"pairs_rows", "pair list"}, {"model_name", "model"},
    {"model_bytes", "model"},       {"family", "model"},         {"options", "set of options"}};

json pose_json(const PairRecord::Pose& p) {
  return {{"u", p.u}, {"v", p.v}, {"heading_deg", p.heading_deg}, {"row", p.row}, {"col", p.col}};
}

}  // namespace

json to_json(const ResultsHeader& h) {
  return {{"ccvpe_eval_results", kResultsFormat},
          {"pairs", h.pairs},
          {"pairs_rows", h.pairs_rows},
          {"pairs_fnv1a64", h.pairs_fnv1a64},
          {"model", h.model},
          {"model_name", h.model_name},
          {"model_bytes", h.model_bytes},
          {"family", h.family},
          {"options", h.options},
          {"shard", {{"index", h.shard.index}, {"count", h.shard.count}}},
          {"shard_pairs", h.shard_pairs}};
}

ResultsHeader results_header_from_json(const json& j, const std::string& where) {
  if (!j.is_object() || !j.contains("ccvpe_eval_results"))
    throw Error(where + ": not a ccvpe eval results file (no header line)");
  if (j.at("ccvpe_eval_results") != kResultsFormat)
    throw Error(where + ": results format " + j.at("ccvpe_eval_results").dump() + ", this ccvpe reads " +
                std::to_string(kResultsFormat));
  ResultsHeader h;
  if (!member(j, "pairs_rows", where).is_number_unsigned())
    throw Error(where + ": field 'pairs_rows' is not a row count");
  h.pairs_rows = j.at("pairs_rows").get<uint64_t>();
  h.pairs = string_at(j, "pairs", where);
  h.pairs_fnv1a64 = string_at(j, "pairs_fnv1a64", where);
  h.model_name = string_at(j, "model_name", where);
  h.family = string_at(j, "family", where);
  h.model = j.value("model", std::string());
  h.model_bytes = j.value("model_bytes", uint64_t{0});
  h.options = j.value("options", json());
  const json& shard = member(j, "shard", where);
  h.shard.index = shard.value("index", int64_t{0});
  h.shard.count = shard.value("count", int64_t{1});
  h.shard_pairs = j.value("shard_pairs", uint64_t{0});
  return h;
}

std::optional<std::pair<std::string, std::string>> identity_mismatch(const ResultsHeader& a, const ResultsHeader& b) {
  const json ja = to_json(a), jb = to_json(b);
  for (const auto& [key, what] : kIdentity)
    if (ja.at(key) != jb.at(key)) return std::make_pair(key, what);
  return std::nullopt;
}

json to_json(const PairRecord& r) {
  json errors = json::object();
  for (const ErrorField& f : kErrorFields) errors[f.key] = r.result.errors.*f.value;
  json line{{"index", r.result.index},
            {"id", r.id},
            {"line", r.line},
            {"ground", r.ground},
            {"aerial", r.aerial},
            {"window", nullptr},
            {"aerial_size", {{"width", r.aerial_width}, {"height", r.aerial_height}}},
            {"metres_per_pixel", r.metres_per_pixel},
            {"heading_prior", nullptr},
            {"prediction", pose_json(r.prediction)},
            {"gt", pose_json(r.gt)},
            {"errors", errors},
            {"probability_at_gt", r.result.probability_at_gt},
            {"confidence", r.result.confidence},
            {"warnings", r.warnings},
            {"seconds", r.seconds}};
  if (r.window) line["window"] = {{"x", r.window->x}, {"y", r.window->y}, {"size", r.window->size}};
  if (r.heading_prior)
    line["heading_prior"] = {{"heading_deg", r.heading_prior->first}, {"halfwidth_deg", r.heading_prior->second}};
  return line;
}

ccvpe::PairResult pair_result_from_json(const json& j, uint64_t rows, const std::string& where) {
  ccvpe::PairResult r;
  const double index = number_at(j, "index", where);
  if (index != std::floor(index) || index < 0 || index >= static_cast<double>(rows))
    throw Error(where + ": pair index " + member(j, "index", where).dump() + " is not a row of the " +
                std::to_string(rows) + "-row pair list");
  r.index = static_cast<int64_t>(index);
  const json& e = member(j, "errors", where);
  for (const ErrorField& f : kErrorFields) r.errors.*f.value = number_at(e, f.key, where);
  r.probability_at_gt = number_at(j, "probability_at_gt", where);
  r.confidence = number_at(j, "confidence", where);
  return r;
}

}  // namespace ccvpe::cli

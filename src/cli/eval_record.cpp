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
  line["prediction"]["vector"] = {r.prediction_vector[0], r.prediction_vector[1]};
  line["grid"] = {{"rows", r.grid_rows}, {"cols", r.grid_cols}};
  if (r.reference)
    line["reference"] = {{"label_x0", r.reference->label_x0},
                         {"label_y0", r.reference->label_y0},
                         {"angle_deg", r.reference->angle_deg},
                         {"metres_per_pixel", r.reference->metres_per_pixel},
                         {"probability_at_gt", r.reference_probability_at_gt}};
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

ReferenceRecord reference_record_from_json(const json& j, const std::string& where) {
  if (!j.contains("reference"))
    throw Error(where + ": no 'reference' block: the pair list had no ref_* columns (ccvpe-lists vigor "
                "--orientation-test, or kitti with its test file, writes them)");
  ReferenceRecord r;
  r.id = j.value("id", std::string());
  const json& pred = member(j, "prediction", where);
  const json& grid = member(j, "grid", where);
  const json& vec = member(pred, "vector", where);
  if (!vec.is_array() || vec.size() != 2 || !vec[0].is_number() || !vec[1].is_number())
    throw Error(where + ": 'prediction.vector' is not [cos, sin]");
  r.prediction_vector = {vec[0].get<float>(), vec[1].get<float>()};
  r.grid_rows = static_cast<int>(number_at(grid, "rows", where));
  r.grid_cols = static_cast<int>(number_at(grid, "cols", where));
  r.pred.row = static_cast<int>(number_at(pred, "row", where));
  r.pred.col = static_cast<int>(number_at(pred, "col", where));
  if (r.grid_rows < 1 || r.grid_cols < 1 || r.pred.row < 0 || r.pred.row >= r.grid_rows || r.pred.col < 0 ||
      r.pred.col >= r.grid_cols)
    throw Error(where + ": the predicted cell is not in its grid");
  const json& ref = member(j, "reference", where);
  r.reference.label_x0 = number_at(ref, "label_x0", where);
  r.reference.label_y0 = number_at(ref, "label_y0", where);
  r.reference.angle_deg = number_at(ref, "angle_deg", where);
  r.reference.metres_per_pixel = number_at(ref, "metres_per_pixel", where);
  r.probability_at_gt = number_at(ref, "probability_at_gt", where);
  return r;
}

}  // namespace ccvpe::cli

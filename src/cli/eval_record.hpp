// The results file of ccvpe eval (docs/evaluation.md): a header
// line, then one JSON object per pair. One definition of both, used by eval
// to write them and by eval-report to read them back.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "ccvpe/evaluation.hpp"
#include "eval_pairs.hpp"

namespace ccvpe::cli {

using json = nlohmann::ordered_json;

constexpr int kResultsFormat = 1;  // "ccvpe_eval_results" in the header line

// The header line: what was evaluated, with which model and options, and
// which shard of the pair list the file holds.
struct ResultsHeader {
  std::string pairs;  // the pair list, as given
  uint64_t pairs_rows = 0;
  std::string pairs_fnv1a64;
  std::string model;  // the weight file, as given
  std::string model_name;
  uint64_t model_bytes = 0;
  std::string family;
  json options;  // what the estimates were run with
  Shard shard;
  uint64_t shard_pairs = 0;
};
json to_json(const ResultsHeader& h);
// Throws ccvpe::Error naming `where` (PATH:LINE) and the field at fault.
ResultsHeader results_header_from_json(const json& j, const std::string& where);
// Shards of one evaluation share the pair list, the model and the options:
// the first header field that differs and what it identifies, or nullopt.
std::optional<std::pair<std::string, std::string>> identity_mismatch(const ResultsHeader& a, const ResultsHeader& b);

// One pair's line. `result` holds what eval-report reads back (the index,
// the errors, the probability at the truth, the confidence); the rest is for
// people and other tools.
struct PairRecord {
  struct Pose {
    double u = 0, v = 0, heading_deg = 0;
    int row = 0, col = 0;
  };
  ccvpe::PairResult result;
  std::string id;
  int line = 0;
  std::string ground, aerial;
  std::optional<Window> window;
  int aerial_width = 0, aerial_height = 0;
  double metres_per_pixel = 0;
  std::optional<std::pair<double, double>> heading_prior;  // heading, half-width, degrees
  Pose prediction, gt;
  std::array<float, 2> prediction_vector{};  // the orientation field (cos, sin) at the predicted cell
  int grid_rows = 0, grid_cols = 0;           // of the heatmap
  std::optional<PairSpec::Reference> reference;  // the list's ref_* columns
  double reference_probability_at_gt = 0;        // heatmap at the reference's ground-truth cell
  std::vector<std::string> warnings;
  double seconds = 0;
};
json to_json(const PairRecord& r);
// The `result` part of a line of a file whose pair list has `rows` rows;
// throws ccvpe::Error naming `where`.
ccvpe::PairResult pair_result_from_json(const json& j, uint64_t rows, const std::string& where);

// What eval-report --protocol reference reads of a line: the pair's id, its
// cells and the inputs of the reference's metrics. ccvpe::Error naming
// `where` when the line has no "reference" block (a list without ref_*).
struct ReferenceRecord {
  std::string id;
  ccvpe::GridCell pred;
  int grid_rows = 0, grid_cols = 0;
  std::array<float, 2> prediction_vector{};
  PairSpec::Reference reference;
  double probability_at_gt = 0;  // at the reference's ground-truth cell
};
ReferenceRecord reference_record_from_json(const json& j, const std::string& where);

}  // namespace ccvpe::cli

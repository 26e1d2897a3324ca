// ccvpe eval-report (docs/evaluation.md).
#pragma once

#include <string>
#include <vector>

namespace ccvpe::cli {

struct ReportArgs {
  std::vector<std::string> inputs;  // results files of ccvpe eval
  std::string json_out, plot_out;   // "" = none; json "-" = stdout
  // "project": this project's metrics (evaluation.hpp); "reference": the
  // authors' test loops', quirks included (evaluation.hpp, reference_*).
  std::string protocol = "project";
};
// Prints the report (unless the JSON goes to stdout); 0, or throws ccvpe::Error.
int run_report(const ReportArgs& a);

}  // namespace ccvpe::cli

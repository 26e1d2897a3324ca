// Evaluation metrics of the paper (Xia et al., T-PAMI 2023, section 5.2
// "Evaluation metrics", Tables 2-4 and Fig. 8), for a list of estimates
// with known ground truth.
//
// Conventions: positions are aerial-image pixels, u right, v down (as
// Estimate::u, v); headings are degrees clockwise from aerial-image up of
// the ground image's centre (as Estimate::heading_deg).
//   * localization error: Euclidean distance between the predicted and the
//     true position, metres;
//   * longitudinal / lateral error: the absolute components of that offset
//     along / across the true heading (the "driving direction");
//   * orientation error: the smallest angle between the two headings, [0, 180];
//   * shares "under t": strictly below t (the reference evaluation's `err < t`);
//   * median: of an even count, the mean of the two middle values (numpy's median).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

namespace ccvpe {

// Smallest difference of two angles, degrees, in [0, 180].
double angle_difference_deg(double a_deg, double b_deg);

struct PoseErrors {
  double localization_m = 0;  // |pred - gt|
  double lateral_m = 0;       // |component across the true heading|
  double longitudinal_m = 0;  // |component along the true heading|
  double orientation_deg = 0; // angle_difference_deg(pred heading, true heading)
};
// Errors of a predicted pose against the truth; metres_per_pixel of the
// aerial image's pixels (> 0, else ccvpe::Error).
PoseErrors pose_errors(double pred_u, double pred_v, double pred_heading_deg, double gt_u, double gt_v,
                       double gt_heading_deg, double metres_per_pixel);

// The cell of a rows x cols grid laid over a width x height image (as the
// 512 grid over the aerial image) that contains pixel position (u, v):
// col = floor(u * cols / width), row = floor(v * rows / height). A position
// outside [0, width) x [0, height) throws ccvpe::Error.
struct GridCell {
  int row = 0, col = 0;
};
GridCell grid_cell_at(double u, double v, int width, int height, int rows, int cols);

// ---- The reference's own test loops (CCVPE train_VIGOR.py, train_KITTI.py,
// train_OxfordRobotCar.py),
// quirks included, for reproducing the paper's tables (eval-report
// --protocol reference; docs/reproducing.md).
//
// The ground-truth cell is the arg-max of the reference's Gaussian label
// exp(-d^2 / 32) (float32) over np.meshgrid(np.linspace(x0, x0 + cols, cols),
// np.linspace(y0, y0 + rows, rows)), the first of equal maxima in row-major
// order; (x0, y0) come from the loader (ccvpe-lists writes them as the
// ref_label_x0, ref_label_y0 columns).
GridCell reference_label_peak(double x0, double y0, int rows, int cols);

// The loops' angle of an orientation vector: acos(cos), negated mod 360 when
// sin < 0, degrees; nullopt when |cos| > 1 or |sin| > 1 (they skip the pair's
// orientation then). The vector's components are float32, as theirs.
std::optional<double> reference_angle_deg(float cos_value, float sin_value);

enum class ReferenceProtocol { Vigor, Kitti, Oxford };
struct ReferencePair {
  GridCell gt, pred;
  double localization_m = 0;
  // Only when the predicted vector passes the filter (reference_angle_deg).
  std::optional<double> orientation_deg;
  // KITTI and Oxford: |cos|, |sin| of the angle between the true heading and
  // the cell offset (as arctan2(|dcol|, |drow|)) times the distance.
  double lateral_m = 0, longitudinal_m = 0;
};
// One pair's errors as the loop computes them: the distance in cells times
// metres_per_pixel (VIGOR: the city's metres per 640-px pixel, then / 512 *
// 640; KITTI: the satmap's; Oxford: the map's, then / 512 * 800); the orientation between the predicted vector
// and the label's (cos, sin of gt_angle_deg in float32, the loader's
// orientation_angle, in the model's own angle convention).
ReferencePair reference_pair(ReferenceProtocol protocol, GridCell gt, GridCell pred, double metres_per_pixel,
                             double gt_angle_deg, float pred_cos, float pred_sin);

// One evaluated pair, what the summary needs.
struct PairResult {
  int64_t index = 0;             // row of the pair list (0-based); ties in the ranking go by it
  PoseErrors errors;
  double probability_at_gt = 0;  // heatmap value at the grid cell of the true position
  double confidence = 0;         // what the ranking sorts by: the heatmap's maximum (Estimate::probability)
};

// Thresholds of the shares: 1, 3, 5 m and 1, 3, 5 degrees (Table 3).
constexpr std::array<double, 3> kMetreThresholds = {1, 3, 5};
constexpr std::array<double, 3> kDegreeThresholds = {1, 3, 5};

struct ErrorStats {
  double mean = 0, median = 0;
  std::array<double, 3> share_below{};  // fractions in [0, 1] strictly below the thresholds
};

// Fig. 8: the pairs sorted by confidence, highest first; the errors of the
// most confident `percent` % of them.
struct RankingRow {
  int percent = 0;        // 10, 20, ..., 100
  std::size_t count = 0;  // ceil(percent * n / 100), at least 1
  double localization_mean_m = 0, localization_median_m = 0;
  double orientation_mean_deg = 0, orientation_median_deg = 0;
};

struct Metrics {
  std::size_t pairs = 0;
  ErrorStats localization, lateral, longitudinal;  // metres, shares below kMetreThresholds
  ErrorStats orientation;                          // degrees, shares below kDegreeThresholds
  double probability_at_gt_mean = 0, probability_at_gt_median = 0;
  std::vector<RankingRow> ranking;                 // confidence_ranking(results, 10)
};

double mean_of(const std::vector<double>& values);    // 0 for none
double median_of(std::vector<double> values);         // 0 for none
// Fraction of values strictly below t (0 for none).
double share_below(const std::vector<double>& values, double t);

// Ranking of Fig. 8 in `steps` equal steps of the share (10: 10 %, 20 %, ...,
// 100 %). Sorted by confidence descending, equal confidences by index.
// Throws ccvpe::Error for no results or steps < 1.
std::vector<RankingRow> confidence_ranking(const std::vector<PairResult>& results, int steps = 10);

// All metrics. Throws ccvpe::Error for no results.
Metrics summarize(const std::vector<PairResult>& results);

// Fig. 8 as a picture (8-bit BGR, width x height): the mean and the median
// localization error (left panel) and orientation error (right panel)
// against the share of most confident pairs kept. Throws for an empty ranking.
cv::Mat render_ranking_plot(const std::vector<RankingRow>& ranking, int width = 960, int height = 400);

}  // namespace ccvpe

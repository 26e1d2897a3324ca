// Pose hypotheses from the decoder's maps: the modes of the probability map,
// the mass around them (what a stack gates on), the spread of the map and a
// sub-cell position of a mode.
//
// Conventions (all functions here):
//   * heatmap is [N, M, 1] (Estimate::heatmap: [512, 512, 1], probabilities
//     summing to 1); orientation is [N, M, 2] (cos, sin) or empty.
//   * Cells are (row, col), row down, col right, as Estimate::row / col.
//     Continuous positions are in cell units with the centre of cell (i, j)
//     at (i + 0.5, j + 0.5) and (0, 0) the top-left corner of the map, so a
//     pixel of an aerial image of W x H pixels is u = col_pos * W / M,
//     v = row_pos * H / N (the same rule as Estimate::u, v).
//   * Distances are between cell centres, Euclidean, in cells; "within r"
//     means distance <= r (r = 0: the cell alone). Metres -> cells is the
//     caller's: r_cells = r_metres / metres_per_cell.
//   * Degenerate maps: cells that are NaN, infinite or negative count as 0
//     probability everywhere (so every result stays finite); nothing here
//     throws for the map's contents. check_heatmap() says whether the map is
//     usable, and Spread::valid carries its verdict. Shapes and arguments
//     that make no sense (wrong rank/channels, a cell outside the map, a
//     negative radius, max_modes < 1) throw ccvpe::Error.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "ccvpe/tensor.hpp"

namespace ccvpe {

// What check_heatmap() found.
struct HeatmapCheck {
  bool ok = false;          // finite, non-negative, not all zero, sum within tolerance of 1
  double total = 0;         // sum of the finite non-negative cells
  int64_t non_finite = 0;   // NaN / inf cells
  int64_t negative = 0;     // cells < 0
  std::string problem;      // empty when ok, else e.g. "heatmap: 3 NaN or infinite cells"
};
// Throws ccvpe::Error only for a shape other than [N, M, 1].
HeatmapCheck check_heatmap(const Tensor& heatmap, double sum_tolerance = 1e-3);

// Sub-cell refinement of a mode's position.
enum class Refinement {
  None,       // the cell centre (row + 0.5, col + 0.5)
  Quadratic,  // least-squares fit of a 2-D quadratic (cross term included) to the
              // log-probabilities (= logits + a constant) of the (2k + 1)^2 window around
              // the mode, k = half_window >= 1, cells with p > 0 only; its vertex. Exact for a
              // Gaussian blob of any covariance; k > 1 averages noise of the logits. Falls back
              // to per-axis parabolas through the mode's neighbours where the fit has too few
              // cells or no maximum, and to no shift on an axis without both neighbours
  Centroid,   // soft-argmax: probability-weighted mean of the cell centres in the
              // (2k + 1)^2 window, k = half_window >= 0 (biased towards the cell centre when
              // the window cuts the blob: prefer Quadratic)
};
// Either way the result is clamped to the window: rows [max(0, row - k) + 0.5,
// min(N - 1, row + k) + 0.5], columns likewise.

struct SubCell {
  double row = 0, col = 0;  // cell units, centre of cell (i, j) = (i + 0.5, j + 0.5)
};
SubCell refine_peak(const Tensor& heatmap, int row, int col, Refinement method = Refinement::Quadratic,
                    int half_window = 2);

struct Mode {
  int row = 0, col = 0;         // the cell, as Estimate::row / col
  double probability = 0;       // heatmap value at the cell
  double mass = 0;              // probability within the NMS radius of the cell, each cell of the
                                // map given to at most one mode: the first (highest) mode claims
                                // its disc, later modes only the cells of theirs left unclaimed.
                                // modes[0].mass == confidence(heatmap, row, col, nms_radius_cells).
  double native_angle_deg = 0;  // native_angle_deg(cos, sin) of the orientation at the cell, [0, 360);
                                // 0 when no orientation field is given
  double sub_row = 0, sub_col = 0;  // refined position (refine_peak), cell units
};

struct ModeOptions {
  Refinement refinement = Refinement::Quadratic;
  int half_window = 2;  // the refinement window's k: (2k + 1)^2 cells
};

// The modes of the heatmap, at most max_modes, sorted by peak probability,
// highest first; equal peaks in row-major order. modes[0] is the arg-max
// cell with the same tie rule as Model::estimate (the first maximum in
// row-major order), so it agrees with Estimate::row / col.
//
// A candidate is a local maximum over its 8 neighbours with a positive
// value: >= every neighbour, and > those before it in row-major order, so
// a flat plateau gives one candidate (its first cell in row-major order).
// Greedy non-maximum suppression: take the highest remaining candidate,
// drop every candidate within nms_radius_cells of it, repeat. An all-zero
// (or all non-finite) map has no modes: the result is empty.
std::vector<Mode> find_modes(const Tensor& heatmap, const Tensor& orientation, int max_modes,
                             double nms_radius_cells, const ModeOptions& options = {});

// Probability mass within radius_cells of cell (row, col): the plain sum of
// the cells (not renormalised by the map's total).
double confidence(const Tensor& heatmap, int row, int col, double radius_cells);

struct Spread {
  // Second moments of the map around the cell (row, col), cells^2:
  // sum p (i - row)^2 / sum p, sum p (i - row)(j - col) / sum p, sum p (j - col)^2 / sum p
  // (around the mode, not the mean: a second mode far away makes them large).
  double cov_rr = 0, cov_rc = 0, cov_cc = 0;
  // Smallest distance r from the cell such that the cells within r hold at
  // least 95% of the map's total mass (a cell-centre distance: sqrt of an integer).
  double radius95_cells = 0;
  bool valid = false;  // check_heatmap(heatmap).ok; all values are 0 when the map has no mass
};
// with_radius95 false: radius95_cells stays 0, and the pass over the map
// skips its histogram of squared distances (a 4 MB scatter, most of the cost).
Spread spread_around(const Tensor& heatmap, int row, int col, bool with_radius95 = true);

// Variance of the heading at the estimate, rad^2, from the orientation field
// around it (what EnuPose's yaw variance is). Method: the cells within
// radius_cells of (row, col), each weighted by its probability p and its
// orientation taken as the unit vector (cos, sin) / |(cos, sin)|, give the
// weighted mean resultant length R = |sum p u| / sum p; the variance is that
// of a wrapped normal with this R, -2 ln R, capped at pi^2 / 3 (a uniform
// heading). Spread is invariant under the native-angle -> heading mapping (a
// reflection and a shift), so the field is used as the decoder gives it.
// Cells with p == 0 (or non-finite) or a zero / non-finite vector are skipped;
// when none is left, the cap. orientation must be [N, M, 2] like heatmap.
double orientation_variance(const Tensor& heatmap, const Tensor& orientation, int row, int col, double radius_cells);

}  // namespace ccvpe

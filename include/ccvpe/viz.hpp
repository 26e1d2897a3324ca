// Pictures of an estimate (OpenCV): an overview of the aerial image with the
// probability map, orientation field and hypotheses drawn on it under the
// ground image, the bare probability map, and an atomic PNG writer.
//
// Images are 8-bit BGR (OpenCV's order). Grid positions follow
// hypotheses.hpp: the centre of cell (i, j) is (i + 0.5, j + 0.5) in cell
// units; on an image of W x H pixels that is x = col_pos * W / M,
// y = row_pos * H / N (x right, y down, (0, 0) the top-left pixel's corner).
// Headings are degrees clockwise from aerial-image up.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ccvpe/hypotheses.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe {

struct OverviewOptions {
  int width = 768;             // width of the picture; the aerial image keeps its aspect ratio
  double gamma = 0.4;          // overlay alpha = max_alpha * (p / max p)^gamma: < 1 keeps low mass visible
  double max_alpha = 0.8;      // opacity of the red overlay at the map's maximum
  int arrow_step_cells = 32;   // orientation arrows every this many cells (0 = none)
  int max_ground_height = 0;   // cap on the ground strip's height, pixels (0 = the width's aspect ratio)
  bool caption = true;         // a line of text under the aerial image with the best hypothesis
};

// Where the parts of the overview lie, pixels.
struct OverviewLayout {
  int width = 0, height = 0;          // the whole picture
  int ground_height = 0;              // the ground strip: rows [0, ground_height) (0 = no ground image)
  int aerial_top = 0;                 // the aerial image: rows [aerial_top, aerial_top + aerial_height)
  int aerial_height = 0;
  int caption_height = 0;             // the caption bar below it
  int grid_rows = 0, grid_cols = 0;   // the map's N, M
  // Centre of a continuous grid position (cell units) in the picture, pixels.
  cv::Point2d to_pixel(double row_pos, double col_pos) const;
};
OverviewLayout overview_layout(const cv::Mat& aerial_bgr, const cv::Mat& ground_bgr, int grid_rows, int grid_cols,
                               const OverviewOptions& options = {});

// The overview, CV_8UC3, of overview_layout()'s size: on top the ground image
// resized to the width with its centre column (the heading's direction)
// marked, below it the aerial image (colours muted) with
//   - the probability overlaid in red, alpha ~ (p / max p)^gamma;
//   - small arrows on a coarse grid: the orientation field's heading,
//     to_heading(native_angle_deg(cos, sin)) (none when to_heading is empty
//     or the orientation is empty);
//   - modes[0] as a yellow star with a long heading arrow, the other modes
//     as cyan circles with shorter arrows and their rank (2, 3, ...),
//     at their sub-cell positions (Mode::sub_row, sub_col), headings from
//     mode_headings_deg (one per mode, or empty: no mode arrows).
// aerial_bgr: CV_8UC3 (CV_8UC1 / CV_8UC4 are converted); ground_bgr the same
// or empty (no strip). heatmap [N, M, 1], orientation [N, M, 2] or empty.
// Throws ccvpe::Error for other types, shapes, or a heading count that is
// neither 0 nor modes.size().
cv::Mat render_overview(const cv::Mat& aerial_bgr, const cv::Mat& ground_bgr, const Tensor& heatmap,
                        const Tensor& orientation, const std::vector<Mode>& modes,
                        const std::vector<double>& mode_headings_deg,
                        const std::function<double(double native_deg)>& to_heading,
                        const OverviewOptions& options = {});

// The bare probability map, N x M CV_8UC3 (one pixel per cell): (p / max p)^gamma
// through the inferno colour map (black = 0, pale yellow = the maximum).
// gamma 1 is linear; the default 0.5 keeps broad, low-density modes visible.
// NaN, inf and negative cells show as 0; an all-zero map is black.
cv::Mat render_heatmap(const Tensor& heatmap, double gamma = 0.5);

// Encodes the image as PNG and writes it to a temporary file beside path,
// then renames it onto path: a failure throws ccvpe::Error naming the path
// and leaves neither the temporary file nor a partial path behind.
void write_png_atomically(const std::string& path, const cv::Mat& image);

}  // namespace ccvpe

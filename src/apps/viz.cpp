// Overview pictures, the bare heatmap and the atomic PNG writer; see include/ccvpe/viz.hpp.
#include "ccvpe/viz.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/pose.hpp"

namespace ccvpe {
namespace {

constexpr int kShift = 4;  // sub-pixel bits of OpenCV's drawing calls
constexpr int kSeparator = 4;
constexpr int kCaptionHeight = 26;

const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kYellow(0, 255, 255);  // the best estimate
const cv::Scalar kCyan(255, 255, 0);    // the other modes
const cv::Scalar kRed(0, 0, 255);

cv::Point fixed(cv::Point2d p) {
  return {static_cast<int>(std::lround(p.x * (1 << kShift))), static_cast<int>(std::lround(p.y * (1 << kShift)))};
}

// Direction of a heading (clockwise from up) in image coordinates (y down).
cv::Point2d direction(double heading_deg) {
  const double a = heading_deg * kPi / 180.0;
  return {std::sin(a), -std::cos(a)};
}

void arrow(cv::Mat& img, cv::Point2d from, double heading_deg, double length, const cv::Scalar& colour,
           int thickness) {
  const cv::Point2d to = from + direction(heading_deg) * length;
  const double tip = std::min(0.4, 9.0 / std::max(length, 1.0)) + 0.1;
  cv::arrowedLine(img, fixed(from), fixed(to), kBlack, thickness + 2, cv::LINE_AA, kShift, tip);
  cv::arrowedLine(img, fixed(from), fixed(to), colour, thickness, cv::LINE_AA, kShift, tip);
}

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale, const cv::Scalar& colour) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, kBlack, 3, cv::LINE_AA);
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

void star(cv::Mat& img, cv::Point2d centre, double outer, const cv::Scalar& colour) {
  std::vector<cv::Point> pts;
  for (int k = 0; k < 10; ++k) {
    const double r = (k % 2 == 0) ? outer : outer * 0.45;
    const double a = k * kPi / 5.0;
    pts.push_back(fixed(centre + cv::Point2d(std::sin(a), -std::cos(a)) * r));
  }
  const std::vector<std::vector<cv::Point>> polys{pts};
  cv::fillPoly(img, polys, colour, cv::LINE_AA, kShift);
  cv::polylines(img, polys, true, kBlack, 1, cv::LINE_AA, kShift);
}

cv::Mat as_bgr(const cv::Mat& image, const char* what) {
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3 && image.channels() != 4))
    throw Error(std::string("render_overview: ") + what + " image must be 8-bit with 1, 3 or 4 channels");
  if (image.channels() == 3) return image;
  cv::Mat out;
  cv::cvtColor(image, out, image.channels() == 1 ? cv::COLOR_GRAY2BGR : cv::COLOR_BGRA2BGR);
  return out;
}

void require_heatmap(const Tensor& heatmap, const char* what) {
  if (heatmap.rank() != 3 || heatmap.dim(2) != 1 || heatmap.dim(0) < 1 || heatmap.dim(1) < 1)
    throw Error(std::string(what) + ": heatmap must be [N, M, 1], got " + shape_string(heatmap.shape()));
}

// (p / max p)^gamma as an N x M CV_32F image, cleaned of NaN / inf / negatives.
cv::Mat normalised(const Tensor& heatmap, double gamma) {
  const int h = static_cast<int>(heatmap.dim(0)), w = static_cast<int>(heatmap.dim(1));
  cv::Mat m(h, w, CV_32F);
  float peak = 0;
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      const float v = heatmap.at(i, j, 0);
      const float c = (std::isfinite(v) && v > 0) ? v : 0.0f;
      m.at<float>(i, j) = c;
      peak = std::max(peak, c);
    }
  if (peak > 0) {
    m /= peak;
    if (gamma != 1.0) cv::pow(m, gamma, m);
  }
  return m;
}

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

cv::Point2d OverviewLayout::to_pixel(double row_pos, double col_pos) const {
  return {col_pos * width / grid_cols, aerial_top + row_pos * aerial_height / grid_rows};
}

OverviewLayout overview_layout(const cv::Mat& aerial_bgr, const cv::Mat& ground_bgr, int grid_rows, int grid_cols,
                               const OverviewOptions& options) {
  if (aerial_bgr.empty()) throw Error("render_overview: the aerial image is empty");
  if (options.width < 16 || options.width > 16384)
    throw Error("render_overview: width must lie in [16, 16384], got " + std::to_string(options.width));
  if (grid_rows < 1 || grid_cols < 1) throw Error("render_overview: empty grid");
  OverviewLayout l;
  l.width = options.width;
  l.grid_rows = grid_rows;
  l.grid_cols = grid_cols;
  if (!ground_bgr.empty()) {
    l.ground_height = std::max(1, static_cast<int>(std::lround(double(l.width) * ground_bgr.rows / ground_bgr.cols)));
    if (options.max_ground_height > 0) l.ground_height = std::min(l.ground_height, options.max_ground_height);
    l.aerial_top = l.ground_height + kSeparator;
  }
  l.aerial_height = std::max(1, static_cast<int>(std::lround(double(l.width) * aerial_bgr.rows / aerial_bgr.cols)));
  l.caption_height = options.caption ? kCaptionHeight : 0;
  l.height = l.aerial_top + l.aerial_height + l.caption_height;
  return l;
}

cv::Mat render_overview(const cv::Mat& aerial_bgr, const cv::Mat& ground_bgr, const Tensor& heatmap,
                        const Tensor& orientation, const std::vector<Mode>& modes,
                        const std::vector<double>& mode_headings_deg,
                        const std::function<double(double native_deg)>& to_heading,
                        const OverviewOptions& options) {
  require_heatmap(heatmap, "render_overview");
  const int n = static_cast<int>(heatmap.dim(0)), m = static_cast<int>(heatmap.dim(1));
  if (!orientation.empty() &&
      (orientation.rank() != 3 || orientation.dim(0) != n || orientation.dim(1) != m || orientation.dim(2) != 2))
    throw Error("render_overview: orientation must be [" + std::to_string(n) + ", " + std::to_string(m) +
                ", 2], got " + shape_string(orientation.shape()));
  if (!mode_headings_deg.empty() && mode_headings_deg.size() != modes.size())
    throw Error("render_overview: " + std::to_string(mode_headings_deg.size()) + " headings for " +
                std::to_string(modes.size()) + " modes");
  if (!(options.gamma > 0) || !(options.max_alpha >= 0 && options.max_alpha <= 1))
    throw Error("render_overview: gamma must be > 0 and max_alpha in [0, 1]");
  if (aerial_bgr.empty()) throw Error("render_overview: the aerial image is empty");
  const cv::Mat aerial = as_bgr(aerial_bgr, "aerial");
  const cv::Mat ground = ground_bgr.empty() ? cv::Mat() : as_bgr(ground_bgr, "ground");
  const OverviewLayout l = overview_layout(aerial, ground, n, m, options);
  const double scale = std::sqrt(double(l.width) * l.aerial_height) / 768.0;  // sizes are tuned for 768 px

  cv::Mat out(l.height, l.width, CV_8UC3, cv::Scalar(40, 40, 40));

  // Ground strip with its centre column.
  if (!ground.empty()) {
    cv::Mat strip = out(cv::Rect(0, 0, l.width, l.ground_height));
    cv::resize(ground, strip, strip.size(), 0, 0, cv::INTER_AREA);
    const double x = l.width / 2.0;
    cv::line(strip, fixed({x, 0}), fixed({x, double(l.ground_height)}), kBlack, 3, cv::LINE_AA, kShift);
    cv::line(strip, fixed({x, 0}), fixed({x, double(l.ground_height)}), kYellow, 1, cv::LINE_AA, kShift);
    text(strip, "centre = heading", {static_cast<int>(x) + 6, 16}, 0.45, kYellow);
  }

  // Aerial image with the probability in red.
  cv::Mat area = out(cv::Rect(0, l.aerial_top, l.width, l.aerial_height));
  cv::resize(aerial, area, area.size(), 0, 0, cv::INTER_AREA);
  {
    // Muted colours (60% saturation, 85% brightness) so that the red stands out.
    cv::Mat grey, grey3;
    cv::cvtColor(area, grey, cv::COLOR_BGR2GRAY);
    cv::cvtColor(grey, grey3, cv::COLOR_GRAY2BGR);
    cv::addWeighted(area, 0.6 * 0.85, grey3, 0.4 * 0.85, 0.0, area);
    cv::Mat alpha = normalised(heatmap, options.gamma) * options.max_alpha;
    cv::Mat big;
    cv::resize(alpha, big, area.size(), 0, 0, cv::INTER_LINEAR);
    for (int y = 0; y < area.rows; ++y) {
      cv::Vec3b* px = area.ptr<cv::Vec3b>(y);
      const float* a = big.ptr<float>(y);
      for (int x = 0; x < area.cols; ++x) {
        const float t = std::clamp(a[x], 0.0f, 1.0f);
        for (int c = 0; c < 3; ++c) {
          const float red = (c == 2) ? 255.0f : 0.0f;
          px[x][c] = cv::saturate_cast<uchar>(px[x][c] * (1 - t) + red * t);
        }
      }
    }
  }

  // Orientation field on a coarse grid.
  if (to_heading && !orientation.empty() && options.arrow_step_cells > 0) {
    const int step = options.arrow_step_cells;
    const double length = 0.36 * step * std::min(double(l.width) / m, double(l.aerial_height) / n);
    // Drawn on a copy and blended in at 60%, so that they do not hide the map.
    const cv::Mat before = area.clone();
    for (int i = step / 2; i < n; i += step)
      for (int j = step / 2; j < m; j += step) {
        const float cs = orientation.at(i, j, 0), sn = orientation.at(i, j, 1);
        if (!std::isfinite(cs) || !std::isfinite(sn) || std::hypot(cs, sn) < 1e-6) continue;
        const double h = to_heading(native_angle_deg(cs, sn));
        if (!std::isfinite(h)) continue;
        const cv::Point2d c = l.to_pixel(i + 0.5, j + 0.5);
        const cv::Point2d back = c - direction(h) * (length / 2);  // centred on the cell
        const double tip = std::min(0.45, 6.0 / std::max(length, 1.0));
        const cv::Point from = fixed(back), to = fixed(back + direction(h) * length);
        cv::arrowedLine(out, from, to, kBlack, 2, cv::LINE_AA, kShift, tip);
        cv::arrowedLine(out, from, to, kWhite, 1, cv::LINE_AA, kShift, tip);
      }
    cv::addWeighted(area, 0.6, before, 0.4, 0.0, area);
  }

  // Hypotheses, lowest rank first so the best ends on top.
  for (std::size_t k = modes.size(); k-- > 0;) {
    const Mode& md = modes[k];
    const cv::Point2d c = l.to_pixel(md.sub_row, md.sub_col);
    const bool best = k == 0;
    if (!mode_headings_deg.empty() && std::isfinite(mode_headings_deg[k]))
      arrow(out, c, mode_headings_deg[k], (best ? 70 : 40) * scale, best ? kYellow : kCyan, 2);
    if (best) {
      star(out, c, 15 * scale, kYellow);
    } else {
      const int r = static_cast<int>(std::lround(11 * scale * (1 << kShift)));
      cv::circle(out, fixed(c), r, kBlack, 4, cv::LINE_AA, kShift);
      cv::circle(out, fixed(c), r, kCyan, 2, cv::LINE_AA, kShift);
      text(out, std::to_string(k + 1), {static_cast<int>(c.x + 12 * scale), static_cast<int>(c.y - 12 * scale)}, 0.65,
           kCyan);
    }
  }

  // Caption.
  if (l.caption_height > 0) {
    std::string s;
    if (modes.empty()) {
      s = "no modes";
    } else {
      const Mode& b = modes[0];
      s = "best: cell (" + std::to_string(b.row) + ", " + std::to_string(b.col) + ")";
      if (!mode_headings_deg.empty()) s += "  heading " + fmt("%.1f", mode_headings_deg[0]) + " deg";
      s += "  p " + fmt("%.3g", b.probability) + "  mass " + fmt("%.3f", b.mass);
      s += "   " + std::to_string(modes.size()) + (modes.size() == 1 ? " mode" : " modes");
    }
    cv::putText(out, s, {8, l.aerial_top + l.aerial_height + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kWhite, 1,
                cv::LINE_AA);
  }
  return out;
}

cv::Mat render_heatmap(const Tensor& heatmap, double gamma) {
  require_heatmap(heatmap, "render_heatmap");
  if (!(gamma > 0)) throw Error("render_heatmap: gamma must be > 0");
  cv::Mat grey;
  normalised(heatmap, gamma).convertTo(grey, CV_8U, 255.0);
  cv::Mat out;
  cv::applyColorMap(grey, out, cv::COLORMAP_INFERNO);
  return out;
}

void write_png_atomically(const std::string& path, const cv::Mat& image) {
  if (image.empty()) throw Error(path + ": cannot write PNG: the image is empty");
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", image, bytes)) throw Error(path + ": cannot write PNG: encoding failed");
  } catch (const cv::Exception& e) {
    throw Error(path + ": cannot write PNG: " + e.what());
  }
  AtomicFile out(path);
  out.write(bytes.data(), bytes.size());
  out.commit();
}

}  // namespace ccvpe

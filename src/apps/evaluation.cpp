#include "ccvpe/evaluation.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>

#include <opencv2/imgproc.hpp>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"

namespace ccvpe {
namespace {


ErrorStats stats_of(const std::vector<double>& values, const std::array<double, 3>& thresholds) {
  ErrorStats s;
  s.mean = mean_of(values);
  s.median = median_of(values);
  for (std::size_t k = 0; k < thresholds.size(); ++k) s.share_below[k] = share_below(values, thresholds[k]);
  return s;
}

// A step of 1, 2 or 5 times a power of ten giving about `ticks` intervals up to top.
double nice_step(double top, int ticks) {
  const double raw = top / ticks;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

std::string tick_label(double v, double step) {
  char buf[32];
  const int decimals = step >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

// One panel: mean and median of an error against the kept share.
void draw_panel(cv::Mat& img, const cv::Rect& area, const std::vector<RankingRow>& ranking,
                const std::vector<double>& means, const std::vector<double>& medians, const std::string& title,
                const std::string& unit) {
  const cv::Scalar black(0, 0, 0), grid(220, 220, 220), blue(180, 100, 30), orange(20, 130, 240);
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Rect plot(area.x + 70, area.y + 40, area.width - 90, area.height - 100);

  double top = 0;
  for (std::size_t k = 0; k < means.size(); ++k) top = std::max({top, means[k], medians[k]});
  if (!(top > 0) || !std::isfinite(top)) top = 1;
  const double step = nice_step(top, 5);
  top = std::ceil(top / step - 1e-9) * step;
  const double x_min = 0, x_max = 100;
  auto to_px = [&](double share, double value) {
    return cv::Point(plot.x + static_cast<int>(std::lround((share - x_min) / (x_max - x_min) * plot.width)),
                     plot.y + plot.height - static_cast<int>(std::lround(value / top * plot.height)));
  };

  for (double y = 0; y <= top + step * 1e-6; y += step) {
    const cv::Point a = to_px(x_min, y), b = to_px(x_max, y);
    cv::line(img, a, b, grid, 1);
    const std::string label = tick_label(y, step);
    int base = 0;
    const cv::Size sz = cv::getTextSize(label, font, 0.45, 1, &base);
    cv::putText(img, label, {a.x - sz.width - 6, a.y + sz.height / 2}, font, 0.45, black, 1, cv::LINE_AA);
  }
  for (int x = 0; x <= 100; x += 10) {
    const cv::Point a = to_px(x, 0), b = to_px(x, top);
    cv::line(img, a, b, grid, 1);
    const std::string label = std::to_string(x);
    int base = 0;
    const cv::Size sz = cv::getTextSize(label, font, 0.45, 1, &base);
    cv::putText(img, label, {a.x - sz.width / 2, a.y + sz.height + 8}, font, 0.45, black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, plot, black, 1);

  auto curve = [&](const std::vector<double>& values, const cv::Scalar& colour) {
    std::vector<cv::Point> pts;
    for (std::size_t k = 0; k < ranking.size(); ++k) pts.push_back(to_px(ranking[k].percent, values[k]));
    cv::polylines(img, pts, false, colour, 2, cv::LINE_AA);
    for (const cv::Point& p : pts) cv::circle(img, p, 4, colour, cv::FILLED, cv::LINE_AA);
  };
  curve(means, blue);
  curve(medians, orange);

  cv::putText(img, title, {plot.x, area.y + 25}, font, 0.6, black, 1, cv::LINE_AA);
  cv::putText(img, "most confident pairs kept (%)", {plot.x + plot.width / 2 - 120, plot.y + plot.height + 45},
              font, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, unit, {area.x + 8, plot.y - 10}, font, 0.45, black, 1, cv::LINE_AA);
  // legend, top left inside the plot
  const cv::Point l(plot.x + 12, plot.y + 18);
  cv::line(img, l, l + cv::Point(24, 0), blue, 2, cv::LINE_AA);
  cv::putText(img, "mean", l + cv::Point(30, 5), font, 0.45, black, 1, cv::LINE_AA);
  cv::line(img, l + cv::Point(0, 20), l + cv::Point(24, 20), orange, 2, cv::LINE_AA);
  cv::putText(img, "median", l + cv::Point(30, 25), font, 0.45, black, 1, cv::LINE_AA);
}

}  // namespace

double angle_difference_deg(double a_deg, double b_deg) {
  const double d = std::fmod(std::fabs(a_deg - b_deg), 360.0);
  return std::min(d, 360.0 - d);
}

PoseErrors pose_errors(double pred_u, double pred_v, double pred_heading_deg, double gt_u, double gt_v,
                       double gt_heading_deg, double metres_per_pixel) {
  if (!(metres_per_pixel > 0) || !std::isfinite(metres_per_pixel))
    throw Error("metres per pixel must be a positive number, not " + std::to_string(metres_per_pixel));
  const double du = (pred_u - gt_u) * metres_per_pixel, dv = (pred_v - gt_v) * metres_per_pixel;
  // Unit vector of the true heading in image axes (u right, v down): clockwise from up.
  const double h = gt_heading_deg * kPi / 180.0;
  const double fu = std::sin(h), fv = -std::cos(h);
  PoseErrors e;
  e.localization_m = std::hypot(du, dv);
  e.longitudinal_m = std::fabs(du * fu + dv * fv);
  e.lateral_m = std::fabs(du * fv - dv * fu);
  e.orientation_deg = angle_difference_deg(pred_heading_deg, gt_heading_deg);
  return e;
}

GridCell grid_cell_at(double u, double v, int width, int height, int rows, int cols) {
  if (width < 1 || height < 1 || rows < 1 || cols < 1)
    throw Error("grid_cell_at: sizes must be positive");
  if (!(u >= 0 && u < width && v >= 0 && v < height)) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "position (%g, %g) is outside the %d x %d pixel image", u, v, width, height);
    throw Error(buf);
  }
  GridCell c;
  c.col = std::min(cols - 1, static_cast<int>(std::floor(u * cols / width)));
  c.row = std::min(rows - 1, static_cast<int>(std::floor(v * rows / height)));
  return c;
}

namespace {

// np.linspace(start, start + n, n): i * step + start, the last exactly the stop.
std::vector<double> reference_linspace(double start, int n) {
  std::vector<double> v(static_cast<std::size_t>(n));
  const double stop = start + n;
  const double step = n > 1 ? (stop - start) / (n - 1) : 0.0;
  for (int i = 0; i < n; ++i) v[static_cast<std::size_t>(i)] = i * step + start;
  if (n > 1) v.back() = stop;
  return v;
}

std::size_t index_of_smallest_magnitude(const std::vector<double>& v) {
  std::size_t best = 0;
  for (std::size_t i = 1; i < v.size(); ++i)
    if (std::fabs(v[i]) < std::fabs(v[best])) best = i;
  return best;
}

}  // namespace

GridCell reference_label_peak(double x0, double y0, int rows, int cols) {
  if (rows < 1 || cols < 1) throw Error("reference_label_peak: the grid must not be empty");
  if (!std::isfinite(x0) || !std::isfinite(y0)) throw Error("reference_label_peak: the label grid is not finite");
  const std::vector<double> xs = reference_linspace(x0, cols), ys = reference_linspace(y0, rows);
  // The label only falls with the distance, and float32 only merges values
  // within a cell or two of its centre, so the first maximum of the whole
  // grid lies next to the cell nearest the centre; far outside the grid
  // (every value 0 or denormal), the whole grid is searched.
  auto value = [&](int r, int c) {
    const double x = xs[static_cast<std::size_t>(c)], y = ys[static_cast<std::size_t>(r)];
    const double d = std::sqrt(x * x + y * y);
    return static_cast<float>(std::exp(-(d * d / 32.0)));
  };
  const int r0 = static_cast<int>(index_of_smallest_magnitude(ys)), c0 = static_cast<int>(index_of_smallest_magnitude(xs));
  const bool near = value(r0, c0) > 1e-30f;
  const int ra = near ? std::max(0, r0 - 3) : 0, rb = near ? std::min(rows - 1, r0 + 3) : rows - 1;
  const int ca = near ? std::max(0, c0 - 3) : 0, cb = near ? std::min(cols - 1, c0 + 3) : cols - 1;
  GridCell best{ra, ca};
  float top = -1;
  for (int r = ra; r <= rb; ++r)
    for (int c = ca; c <= cb; ++c)
      if (const float g = value(r, c); g > top) top = g, best = {r, c};
  return best;
}

std::optional<double> reference_angle_deg(float cos_value, float sin_value) {
  if (!(std::fabs(cos_value) <= 1 && std::fabs(sin_value) <= 1)) return std::nullopt;
  const double a = std::acos(static_cast<double>(cos_value));
  constexpr double kRadToDeg = 180.0 / kPi;  // math.degrees
  return sin_value < 0 ? python_mod(-a * kRadToDeg, 360.0) : a * kRadToDeg;
}

ReferencePair reference_pair(ReferenceProtocol protocol, GridCell gt, GridCell pred, double metres_per_pixel,
                             double gt_angle_deg, float pred_cos, float pred_sin) {
  ReferencePair p;
  p.gt = gt;
  p.pred = pred;
  const int dr = gt.row - pred.row, dc = gt.col - pred.col;
  const double cells = std::sqrt(static_cast<double>(dr * dr + dc * dc));
  // metres from cells, in each loop's order of operations
  auto metres = [&](double c) {
    switch (protocol) {
      case ReferenceProtocol::Vigor: return c * metres_per_pixel / 512 * 640;
      case ReferenceProtocol::Oxford: return c * metres_per_pixel / 512 * 800;
      case ReferenceProtocol::Kitti: break;
    }
    return c * metres_per_pixel;
  };
  p.localization_m = metres(cells);
  if (protocol != ReferenceProtocol::Vigor) {
    const double towards = std::atan2(std::abs(dc), std::abs(dr)) * 180 / kPi;
    const double diff = std::fabs(gt_angle_deg - towards);
    p.longitudinal_m = metres(std::fabs(std::cos(diff * kPi / 180) * cells));
    p.lateral_m = metres(std::fabs(std::sin(diff * kPi / 180) * cells));
  }
  const auto pred_angle = reference_angle_deg(pred_cos, pred_sin);
  if (pred_angle) {
    const double r = gt_angle_deg * kPi / 180;
    const double gt_angle = *reference_angle_deg(static_cast<float>(std::cos(r)), static_cast<float>(std::sin(r)));
    const double d = std::fabs(gt_angle - *pred_angle);
    p.orientation_deg = std::min(d, 360 - d);
  }
  return p;
}

double mean_of(const std::vector<double>& values) {
  if (values.empty()) return 0;
  return std::accumulate(values.begin(), values.end(), 0.0) / static_cast<double>(values.size());
}

double median_of(std::vector<double> values) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const std::size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

double share_below(const std::vector<double>& values, double t) {
  if (values.empty()) return 0;
  const auto below = std::count_if(values.begin(), values.end(), [t](double v) { return v < t; });
  return static_cast<double>(below) / static_cast<double>(values.size());
}

std::vector<RankingRow> confidence_ranking(const std::vector<PairResult>& results, int steps) {
  if (results.empty()) throw Error("confidence_ranking: no results");
  if (steps < 1) throw Error("confidence_ranking: steps must be at least 1");
  std::vector<const PairResult*> order;
  for (const PairResult& r : results) order.push_back(&r);
  std::sort(order.begin(), order.end(), [](const PairResult* a, const PairResult* b) {
    if (a->confidence != b->confidence) return a->confidence > b->confidence;
    return a->index < b->index;
  });
  const std::size_t n = results.size();
  std::vector<RankingRow> rows;
  for (int s = 1; s <= steps; ++s) {
    RankingRow row;
    row.percent = static_cast<int>(std::lround(100.0 * s / steps));
    // ceil(s * n / steps) in integers
    row.count = std::max<std::size_t>(1, (static_cast<std::size_t>(s) * n + steps - 1) / steps);
    std::vector<double> loc, ori;
    for (std::size_t k = 0; k < row.count; ++k) {
      loc.push_back(order[k]->errors.localization_m);
      ori.push_back(order[k]->errors.orientation_deg);
    }
    row.localization_mean_m = mean_of(loc);
    row.localization_median_m = median_of(loc);
    row.orientation_mean_deg = mean_of(ori);
    row.orientation_median_deg = median_of(ori);
    rows.push_back(row);
  }
  return rows;
}

Metrics summarize(const std::vector<PairResult>& results) {
  if (results.empty()) throw Error("summarize: no results");
  std::vector<double> loc, lat, lon, ori, pgt;
  for (const PairResult& r : results) {
    loc.push_back(r.errors.localization_m);
    lat.push_back(r.errors.lateral_m);
    lon.push_back(r.errors.longitudinal_m);
    ori.push_back(r.errors.orientation_deg);
    pgt.push_back(r.probability_at_gt);
  }
  Metrics m;
  m.pairs = results.size();
  m.localization = stats_of(loc, kMetreThresholds);
  m.lateral = stats_of(lat, kMetreThresholds);
  m.longitudinal = stats_of(lon, kMetreThresholds);
  m.orientation = stats_of(ori, kDegreeThresholds);
  m.probability_at_gt_mean = mean_of(pgt);
  m.probability_at_gt_median = median_of(pgt);
  m.ranking = confidence_ranking(results, 10);
  return m;
}

cv::Mat render_ranking_plot(const std::vector<RankingRow>& ranking, int width, int height) {
  if (ranking.empty()) throw Error("render_ranking_plot: empty ranking");
  if (width < 400 || height < 200) throw Error("render_ranking_plot: the picture must be at least 400 x 200");
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<double> lm, lmed, om, omed;
  for (const RankingRow& r : ranking) {
    lm.push_back(r.localization_mean_m);
    lmed.push_back(r.localization_median_m);
    om.push_back(r.orientation_mean_deg);
    omed.push_back(r.orientation_median_deg);
  }
  const int half = width / 2;
  draw_panel(img, {0, 0, half, height}, ranking, lm, lmed, "Localization error vs confidence", "m");
  draw_panel(img, {half, 0, width - half, height}, ranking, om, omed, "Orientation error vs confidence", "deg");
  return img;
}

}  // namespace ccvpe

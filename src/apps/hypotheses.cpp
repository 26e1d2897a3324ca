// Modes, confidence, spread and sub-cell refinement; see include/ccvpe/hypotheses.hpp.
#include "ccvpe/hypotheses.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <Eigen/Dense>

#include "ccvpe/error.hpp"
#include "ccvpe/pose.hpp"

namespace ccvpe {
namespace {

void require_heatmap(const Tensor& heatmap, const char* what) {
  if (heatmap.rank() != 3 || heatmap.dim(2) != 1 || heatmap.dim(0) < 1 || heatmap.dim(1) < 1)
    throw Error(std::string(what) + ": heatmap must be [N, M, 1], got " + shape_string(heatmap.shape()));
}

void require_cell(const Tensor& heatmap, int row, int col, const char* what) {
  if (row < 0 || col < 0 || row >= heatmap.dim(0) || col >= heatmap.dim(1))
    throw Error(std::string(what) + ": cell (" + std::to_string(row) + ", " + std::to_string(col) +
                ") outside the " + std::to_string(heatmap.dim(0)) + " x " + std::to_string(heatmap.dim(1)) + " map");
}

void require_radius(double radius, const char* what) {
  if (!(radius >= 0) || !std::isfinite(radius))
    throw Error(std::string(what) + ": radius must be finite and >= 0, got " + std::to_string(radius));
}

// A cell's value as a probability: NaN, inf and negative values count as 0.
inline double clean(float v) { return (std::isfinite(v) && v > 0) ? static_cast<double>(v) : 0.0; }

// Half-extent of the integer offsets within radius r: d^2 <= r^2 with d integer.
inline int reach(double r) { return static_cast<int>(std::min(std::floor(r + 1e-9), 1e9)); }
inline bool within(int64_t di, int64_t dj, double r) {
  return static_cast<double>(di * di + dj * dj) <= r * r + 1e-9;
}

// Offset of the vertex of the parabola through (-1, a), (0, b), (1, c), or 0
// when it opens upwards or is flat.
double parabola_offset(double a, double b, double c) {
  const double curvature = a - 2 * b + c;
  if (!(curvature < 0)) return 0;
  return std::clamp(0.5 * (a - c) / curvature, -1.0, 1.0);
}

}  // namespace

HeatmapCheck check_heatmap(const Tensor& heatmap, double sum_tolerance) {
  require_heatmap(heatmap, "check_heatmap");
  HeatmapCheck c;
  for (int64_t i = 0; i < heatmap.size(); ++i) {
    const float v = heatmap[i];
    if (!std::isfinite(v)) {
      ++c.non_finite;
    } else if (v < 0) {
      ++c.negative;
    } else {
      c.total += v;
    }
  }
  if (c.non_finite > 0) {
    c.problem = "heatmap: " + std::to_string(c.non_finite) + " NaN or infinite cells";
  } else if (c.negative > 0) {
    c.problem = "heatmap: " + std::to_string(c.negative) + " negative cells";
  } else if (c.total == 0) {
    c.problem = "heatmap: all cells are zero";
  } else if (!(std::abs(c.total - 1.0) <= sum_tolerance)) {
    c.problem = "heatmap: cells sum to " + std::to_string(c.total) + ", not 1";
  }
  c.ok = c.problem.empty();
  return c;
}

SubCell refine_peak(const Tensor& heatmap, int row, int col, Refinement method, int half_window) {
  require_heatmap(heatmap, "refine_peak");
  require_cell(heatmap, row, col, "refine_peak");
  const int64_t h = heatmap.dim(0), w = heatmap.dim(1);
  SubCell s{row + 0.5, col + 0.5};
  auto value = [&](int64_t i, int64_t j) { return clean(heatmap.at(i, j, 0)); };

  if (method == Refinement::None) return s;

  if (method == Refinement::Centroid) {
    if (half_window < 0) throw Error("refine_peak: half_window must be >= 0, got " + std::to_string(half_window));
    const int64_t i0 = std::max<int64_t>(0, row - int64_t{half_window}), i1 = std::min<int64_t>(h - 1, row + int64_t{half_window});
    const int64_t j0 = std::max<int64_t>(0, col - int64_t{half_window}), j1 = std::min<int64_t>(w - 1, col + int64_t{half_window});
    double sum = 0, si = 0, sj = 0;
    for (int64_t i = i0; i <= i1; ++i)
      for (int64_t j = j0; j <= j1; ++j) {
        const double p = value(i, j);
        sum += p;
        si += p * (i + 0.5);
        sj += p * (j + 0.5);
      }
    if (sum > 0) s = {si / sum, sj / sum};
    return s;
  }

  // Quadratic: least-squares fit of
  //   log p = a + g_r dr + g_c dc + h_rr dr^2 / 2 + h_rc dr dc + h_cc dc^2 / 2
  // over the cells of the window with p > 0; vertex = -H^-1 g.
  if (half_window < 1) throw Error("refine_peak: half_window must be >= 1 for Quadratic, got " + std::to_string(half_window));
  const int64_t i0 = std::max<int64_t>(0, row - int64_t{half_window}), i1 = std::min<int64_t>(h - 1, row + int64_t{half_window});
  const int64_t j0 = std::max<int64_t>(0, col - int64_t{half_window}), j1 = std::min<int64_t>(w - 1, col + int64_t{half_window});
  if (!(value(row, col) > 0)) return s;
  const double centre = std::log(value(row, col));
  Eigen::Matrix<double, 6, 6> ata = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> atb = Eigen::Matrix<double, 6, 1>::Zero();
  int used = 0;
  for (int64_t i = i0; i <= i1; ++i)
    for (int64_t j = j0; j <= j1; ++j) {
      const double p = value(i, j);
      if (!(p > 0)) continue;
      const double dr = static_cast<double>(i - row), dc = static_cast<double>(j - col);
      Eigen::Matrix<double, 6, 1> a;
      a << 1, dr, dc, 0.5 * dr * dr, dr * dc, 0.5 * dc * dc;
      ata += a * a.transpose();
      atb += a * (std::log(p) - centre);  // relative to the mode: better conditioned
      ++used;
    }
  if (used >= 6) {
    const Eigen::FullPivLU<Eigen::Matrix<double, 6, 6>> lu(ata);
    if (lu.rank() == 6) {
      const Eigen::Matrix<double, 6, 1> x = lu.solve(atb);
      const double gr = x[1], gc = x[2], hrr = x[3], hrc = x[4], hcc = x[5];
      const double det = hrr * hcc - hrc * hrc;
      if (hrr < 0 && hcc < 0 && det > 0) {  // negative definite: a true maximum
        const double dr = -(hcc * gr - hrc * gc) / det;
        const double dc = -(hrr * gc - hrc * gr) / det;
        if (std::isfinite(dr) && std::isfinite(dc)) {
          s.row = std::clamp(row + 0.5 + dr, i0 + 0.5, i1 + 0.5);
          s.col = std::clamp(col + 0.5 + dc, j0 + 0.5, j1 + 0.5);
          return s;
        }
      }
    }
  }
  // Per-axis parabolas through the cell and its two neighbours on that axis.
  auto logp = [&](int64_t i, int64_t j) {
    return (i >= 0 && j >= 0 && i < h && j < w && value(i, j) > 0) ? std::log(value(i, j)) : std::nan("");
  };
  const double up = logp(row - 1, col), down = logp(row + 1, col), left = logp(row, col - 1), right = logp(row, col + 1);
  if (std::isfinite(up) && std::isfinite(down)) s.row += parabola_offset(up, centre, down);
  if (std::isfinite(left) && std::isfinite(right)) s.col += parabola_offset(left, centre, right);
  return s;
}

std::vector<Mode> find_modes(const Tensor& heatmap, const Tensor& orientation, int max_modes,
                             double nms_radius_cells, const ModeOptions& options) {
  require_heatmap(heatmap, "find_modes");
  require_radius(nms_radius_cells, "find_modes");
  if (max_modes < 1) throw Error("find_modes: max_modes must be >= 1, got " + std::to_string(max_modes));
  const int64_t h = heatmap.dim(0), w = heatmap.dim(1);
  if (!orientation.empty() &&
      (orientation.rank() != 3 || orientation.dim(0) != h || orientation.dim(1) != w || orientation.dim(2) != 2))
    throw Error("find_modes: orientation must be [" + std::to_string(h) + ", " + std::to_string(w) + ", 2], got " +
                shape_string(orientation.shape()));
  if (options.half_window < (options.refinement == Refinement::Quadratic ? 1 : 0))
    throw Error("find_modes: half_window " + std::to_string(options.half_window) + " is too small for the refinement");

  std::vector<double> p(static_cast<std::size_t>(h * w));
  for (int64_t k = 0; k < h * w; ++k) p[k] = clean(heatmap[k]);

  // Local maxima: > the neighbours before, >= those after in row-major order.
  std::vector<int64_t> candidates;
  for (int64_t i = 0; i < h; ++i)
    for (int64_t j = 0; j < w; ++j) {
      const double v = p[i * w + j];
      if (!(v > 0)) continue;
      bool peak = true;
      for (int di = -1; di <= 1 && peak; ++di)
        for (int dj = -1; dj <= 1; ++dj) {
          if (di == 0 && dj == 0) continue;
          const int64_t y = i + di, x = j + dj;
          if (y < 0 || x < 0 || y >= h || x >= w) continue;
          const double n = p[y * w + x];
          const bool before = di < 0 || (di == 0 && dj < 0);
          if (before ? !(v > n) : !(v >= n)) {
            peak = false;
            break;
          }
        }
      if (peak) candidates.push_back(i * w + j);
    }
  std::stable_sort(candidates.begin(), candidates.end(), [&](int64_t a, int64_t b) { return p[a] > p[b]; });

  // Greedy suppression, in that order.
  std::vector<int64_t> chosen;
  for (const int64_t c : candidates) {
    if (static_cast<int>(chosen.size()) >= max_modes) break;
    const int64_t ci = c / w, cj = c % w;
    bool suppressed = false;
    for (const int64_t m : chosen)
      if (within(ci - m / w, cj - m % w, nms_radius_cells)) {
        suppressed = true;
        break;
      }
    if (!suppressed) chosen.push_back(c);
  }

  // Masses: each mode claims the unclaimed cells of its disc.
  std::vector<unsigned char> claimed(static_cast<std::size_t>(h * w), 0);
  const int r = reach(nms_radius_cells);
  std::vector<Mode> modes;
  modes.reserve(chosen.size());
  for (const int64_t c : chosen) {
    Mode m;
    m.row = static_cast<int>(c / w);
    m.col = static_cast<int>(c % w);
    m.probability = p[c];
    double mass = 0;
    for (int64_t i = std::max<int64_t>(0, m.row - r); i <= std::min<int64_t>(h - 1, m.row + r); ++i)
      for (int64_t j = std::max<int64_t>(0, m.col - r); j <= std::min<int64_t>(w - 1, m.col + r); ++j) {
        if (claimed[i * w + j] || !within(i - m.row, j - m.col, nms_radius_cells)) continue;
        claimed[i * w + j] = 1;
        mass += p[i * w + j];
      }
    m.mass = mass;
    if (!orientation.empty()) {
      const float cs = orientation.at(m.row, m.col, 0), sn = orientation.at(m.row, m.col, 1);
      m.native_angle_deg = (std::isfinite(cs) && std::isfinite(sn)) ? native_angle_deg(cs, sn) : 0.0;
    }
    const SubCell s = refine_peak(heatmap, m.row, m.col, options.refinement, options.half_window);
    m.sub_row = s.row;
    m.sub_col = s.col;
    modes.push_back(m);
  }
  return modes;
}

double confidence(const Tensor& heatmap, int row, int col, double radius_cells) {
  require_heatmap(heatmap, "confidence");
  require_cell(heatmap, row, col, "confidence");
  require_radius(radius_cells, "confidence");
  const int64_t h = heatmap.dim(0), w = heatmap.dim(1);
  const int r = reach(radius_cells);
  double mass = 0;
  for (int64_t i = std::max<int64_t>(0, row - r); i <= std::min<int64_t>(h - 1, row + r); ++i)
    for (int64_t j = std::max<int64_t>(0, col - r); j <= std::min<int64_t>(w - 1, col + r); ++j)
      if (within(i - row, j - col, radius_cells)) mass += clean(heatmap.at(i, j, 0));
  return mass;
}

Spread spread_around(const Tensor& heatmap, int row, int col, bool with_radius95) {
  require_heatmap(heatmap, "spread_around");
  require_cell(heatmap, row, col, "spread_around");
  const int64_t h = heatmap.dim(0), w = heatmap.dim(1);
  Spread s;
  // Mass per squared distance (an integer), for radius95.
  const int64_t max_di = std::max<int64_t>(row, h - 1 - row), max_dj = std::max<int64_t>(col, w - 1 - col);
  std::vector<double> by_d2(with_radius95 ? static_cast<std::size_t>(max_di * max_di + max_dj * max_dj + 1) : 0, 0.0);
  double total = 0, srr = 0, src = 0, scc = 0;
  int64_t bad = 0;  // NaN, infinite or negative cells (check_heatmap's test, in the same pass)
  for (int64_t i = 0; i < h; ++i) {
    const double di = static_cast<double>(i - row);
    const float* line = heatmap.data() + i * w;  // [H, W, 1]
    for (int64_t j = 0; j < w; ++j) {
      bad += !(line[j] >= 0 && line[j] <= std::numeric_limits<float>::max());
      const double p = clean(line[j]);
      if (p == 0) continue;
      const double dj = static_cast<double>(j - col);
      total += p;
      srr += p * di * di;
      src += p * di * dj;
      scc += p * dj * dj;
      if (with_radius95) by_d2[static_cast<std::size_t>((i - row) * (i - row) + (j - col) * (j - col))] += p;
    }
  }
  // check_heatmap(heatmap).ok: its total is this one (it adds the zeros too, which change no sum).
  s.valid = bad == 0 && total > 0 && std::abs(total - 1.0) <= 1e-3;
  if (!(total > 0)) return s;  // zeros
  s.cov_rr = srr / total;
  s.cov_rc = src / total;
  s.cov_cc = scc / total;
  const double target = 0.95 * total;
  double acc = 0;
  for (std::size_t d2 = 0; d2 < by_d2.size(); ++d2) {
    acc += by_d2[d2];
    // A relative slack for the rounding of the running sum.
    if (acc >= target * (1 - 1e-12)) {
      s.radius95_cells = std::sqrt(static_cast<double>(d2));
      break;
    }
  }
  return s;
}

}  // namespace ccvpe

namespace ccvpe {

double orientation_variance(const Tensor& heatmap, const Tensor& orientation, int row, int col, double radius_cells) {
  require_heatmap(heatmap, "orientation_variance");
  require_cell(heatmap, row, col, "orientation_variance");
  require_radius(radius_cells, "orientation_variance");
  const int64_t h = heatmap.dim(0), w = heatmap.dim(1);
  if (orientation.rank() != 3 || orientation.dim(0) != h || orientation.dim(1) != w || orientation.dim(2) != 2)
    throw Error("orientation_variance: orientation must be [" + std::to_string(h) + ", " + std::to_string(w) +
                ", 2], got " + shape_string(orientation.shape()));
  constexpr double kUniform = kPi * kPi / 3;
  const int k = reach(radius_cells);
  double total = 0, sc = 0, ss = 0;
  for (int64_t i = std::max<int64_t>(0, row - k); i <= std::min<int64_t>(h - 1, row + k); ++i)
    for (int64_t j = std::max<int64_t>(0, col - k); j <= std::min<int64_t>(w - 1, col + k); ++j) {
      if (!within(i - row, j - col, radius_cells)) continue;
      const double p = clean(heatmap.at(i, j, 0));
      const double c = orientation.at(i, j, 0), s = orientation.at(i, j, 1), n = std::hypot(c, s);
      if (p == 0 || !(n > 0) || !std::isfinite(n)) continue;
      total += p, sc += p * c / n, ss += p * s / n;
    }
  if (!(total > 0)) return kUniform;
  const double r = std::hypot(sc, ss) / total;
  if (!(r > 0)) return kUniform;
  return std::min(-2 * std::log(std::min(r, 1.0)), kUniform);
}

}  // namespace ccvpe

// Synthetic drives for the tracking benchmark (tools/track_bench.cpp) and
// tests (tests/test_tracking_recovery.cpp): a vehicle's true path, a noisy
// GNSS fix per frame, and per frame the probability map and orientation
// field a network would give on the crop cut around that fix (no CNN: the
// maps are drawn directly as Gaussian blobs).
//
// The path (integrated at 50 ms): cruise at a speed drawn in
// [min_speed, max_speed], changed every 10-30 s; stops at stop_rate_per_min
// (brake at accel_mps2 to 0, wait 2-8 s, accelerate at accel_mps2); yaw-rate
// segments of 3-10 s, 60 % straight, else +-[2, max_turn_dps] deg/s, the yaw
// rate following its target at 6 deg/s^2 (0 while stopped).
// A frame every dt_s. Its crop (grid x grid cells, crop_m metres square) is
// centred on the fix, the truth + N(0, gnss_sigma_m) per axis. Its map is one
// of (drawn independently per frame):
//   good       one blob of blob_sigma_m at the truth + N(0, blob_noise_m) per axis;
//   ambiguous  that blob and an equal one ambiguous_min_m..ambiguous_max_m away,
//              with the true heading (a parallel road: the heading does not tell);
//   wrong      one blob anywhere in the crop (3 sigma inside its edges), heading random.
// Each blob's heading is the truth's (or random) + N(0, heading_noise_deg);
// the maps are drawn by draw_blobs. Everything is a function of (params, seed) alone: frame k's
// map is drawn from its own generator, so frames can be drawn in any order.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "ccvpe/angles.hpp"
#include "ccvpe/tensor.hpp"
#include "ccvpe/tracking.hpp"

namespace ccvpe::sim {

constexpr double kDeg = kRadPerDeg;
const HeadingConvention kConvention{-1, 225};  // VIGOR-like: sign -1, a non-zero offset

struct DriveParams {
  int frames = 240;
  double dt_s = 1.0;
  double min_speed = 4, max_speed = 12;  // m/s
  double max_turn_dps = 9;
  double accel_mps2 = 2;        // braking and accelerating
  double stop_rate_per_min = 1;
  double gnss_sigma_m = 6;      // per axis
  double wrong_fraction = 0.20, ambiguous_fraction = 0.15;
  double blob_sigma_m = 1, blob_noise_m = 0.5, heading_noise_deg = 5;
  double ambiguous_min_m = 10, ambiguous_max_m = 25;
  int grid = 512;
  double crop_m = 72.5;         // VIGOR's training extent
};

enum class MapKind { Good, Ambiguous, Wrong };

struct Blob {
  double x = 0, y = 0, sigma_m = 1, heading_deg = 0;  // metres, clockwise from up
};

// heatmap [n, n, 1] (the blobs' sum, normalised to 1; a cell beyond 5 sigma
// of every blob is 0) and orientation [n, n, 2] (each cell: the native angle
// of kConvention for the heading of the blob nearest in its own sigmas) on
// the grid g. The tensors are reused when they have the shape.
inline void draw_blobs(const std::vector<Blob>& blobs, const GridPlacement& g, int n, Tensor& heatmap,
                       Tensor& orientation) {
  if (heatmap.rank() != 3 || heatmap.dim(0) != n || heatmap.dim(1) != n) heatmap = Tensor({n, n, 1});
  if (orientation.rank() != 3 || orientation.dim(0) != n || orientation.dim(1) != n) orientation = Tensor({n, n, 2});
  std::vector<double> c(blobs.size()), sn(blobs.size());
  for (std::size_t b = 0; b < blobs.size(); ++b) {
    const double native = (blobs[b].heading_deg - kConvention.offset_deg) / kConvention.sign * kDeg;
    c[b] = std::cos(native), sn[b] = std::sin(native);
  }
  double total = 0;
  for (int r = 0; r < n; ++r)
    for (int col = 0; col < n; ++col) {
      const double x = g.x0 + (col + 0.5) * g.cell_m, y = g.y0 + (r + 0.5) * g.cell_m;
      double sum = 0, nearest = 1e300;
      std::size_t which = 0;
      for (std::size_t b = 0; b < blobs.size(); ++b) {
        const double z2 = ((x - blobs[b].x) * (x - blobs[b].x) + (y - blobs[b].y) * (y - blobs[b].y)) /
                          (blobs[b].sigma_m * blobs[b].sigma_m);
        if (z2 < 25) sum += std::exp(-z2 / 2);
        if (z2 < nearest) nearest = z2, which = b;
      }
      heatmap.at(r, col, 0) = static_cast<float>(sum);
      total += sum;
      orientation.at(r, col, 0) = static_cast<float>(blobs.empty() ? 1.0 : c[which]);
      orientation.at(r, col, 1) = static_cast<float>(blobs.empty() ? 0.0 : sn[which]);
    }
  if (total > 0)
    for (int64_t i = 0; i < heatmap.size(); ++i) heatmap[i] = static_cast<float>(heatmap[i] / total);
}

struct DriveFrame {
  double t = 0, x = 0, y = 0, heading_deg = 0;  // truth: metres (x right, y down), clockwise from up
  double fix_x = 0, fix_y = 0;                  // GNSS fix, metres
  MapKind kind = MapKind::Good;
  GridPlacement grid;                           // the crop around the fix
};

// The vehicle's state on its path, hidden timers and targets included.
struct VehicleState {
  double x = 0, y = 0, heading_deg = 0, speed = 0, yaw_rate_dps = 0;  // metres, clockwise from up, m/s, deg/s
  double target_speed = 0, speed_change_in = 0;  // the cruise speed, and seconds until it is re-drawn
  bool stopping = false;                         // braking for a stop, or waiting in one
  double stop_wait = -1;                         // seconds still to wait once stopped
  double target_yaw_dps = 0, yaw_change_in = 0;  // the yaw-rate segment's target, and seconds until the next
};

// The path's segment lengths, seconds: lives drawn uniformly in [lo, hi].
struct Lives {
  double lo, hi;
};
constexpr Lives kCruiseLife{10, 30}, kYawSegmentLife{3, 10}, kStopWait{2, 8};

// A yaw-rate segment's target: 60 % straight, else +-[2, max_turn_dps] deg/s.
inline double draw_target_yaw(const DriveParams& p, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0, 1);
  return unit(rng) < 0.6 ? 0.0 : (unit(rng) < 0.5 ? -1 : 1) * (2 + (p.max_turn_dps - 2) * unit(rng));
}

// One integration step of h seconds of the path described above (random
// draws from rng).
inline void step_vehicle(VehicleState& s, const DriveParams& p, std::mt19937_64& rng, double h) {
  std::uniform_real_distribution<double> unit(0, 1);
  auto life = [&](Lives l) { return l.lo + (l.hi - l.lo) * unit(rng); };
  // speed: cruise, or a stop (brake, wait, accelerate back)
  if (!s.stopping && unit(rng) < p.stop_rate_per_min / 60 * h) s.stopping = true, s.stop_wait = life(kStopWait);
  if ((s.speed_change_in -= h) < 0)
    s.target_speed = p.min_speed + (p.max_speed - p.min_speed) * unit(rng), s.speed_change_in = life(kCruiseLife);
  double goal = s.target_speed;
  if (s.stopping) {
    goal = 0;
    if (s.speed <= 0 && (s.stop_wait -= h) < 0) s.stopping = false;
  }
  s.speed = goal > s.speed ? std::min(goal, s.speed + p.accel_mps2 * h) : std::max(goal, s.speed - p.accel_mps2 * h);
  // yaw rate: segments, followed at 6 deg/s^2, none while stopped
  if ((s.yaw_change_in -= h) < 0) {
    s.target_yaw_dps = draw_target_yaw(p, rng);
    s.yaw_change_in = life(kYawSegmentLife);
  }
  const double yaw_goal = s.speed > 0.5 ? s.target_yaw_dps : 0.0;
  s.yaw_rate_dps = yaw_goal > s.yaw_rate_dps ? std::min(yaw_goal, s.yaw_rate_dps + 6 * h)
                                             : std::max(yaw_goal, s.yaw_rate_dps - 6 * h);
  const double mid = (s.heading_deg + 0.5 * s.yaw_rate_dps * h) * kDeg;
  s.x += s.speed * h * std::sin(mid);
  s.y -= s.speed * h * std::cos(mid);
  s.heading_deg = std::fmod(s.heading_deg + s.yaw_rate_dps * h + 360, 360);
}

constexpr double kVehicleStepS = 0.05;  // the path's integration step

class SyntheticDrive {
 public:
  SyntheticDrive(const DriveParams& p, uint64_t seed) : p_(p), seed_(seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n01(0, 1);
    std::uniform_real_distribution<double> unit(0, 1);
    VehicleState s;
    s.heading_deg = 360 * unit(rng);
    s.target_speed = p.min_speed + (p.max_speed - p.min_speed) * unit(rng);
    s.speed_change_in = kCruiseLife.lo + (kCruiseLife.hi - kCruiseLife.lo) * unit(rng);
    s.speed = s.target_speed;
    double t = 0, next_frame = 0;
    while (static_cast<int>(frames_.size()) < p.frames) {
      if (t >= next_frame - 1e-9) {
        DriveFrame f;
        f.t = t, f.x = s.x, f.y = s.y, f.heading_deg = s.heading_deg;
        f.fix_x = s.x + p.gnss_sigma_m * n01(rng), f.fix_y = s.y + p.gnss_sigma_m * n01(rng);
        const double u = unit(rng);
        f.kind = u < p.wrong_fraction ? MapKind::Wrong
                 : u < p.wrong_fraction + p.ambiguous_fraction ? MapKind::Ambiguous
                                                               : MapKind::Good;
        const double cell = p.crop_m / p.grid;
        f.grid = GridPlacement{f.fix_x - p.crop_m / 2, f.fix_y - p.crop_m / 2, cell};
        frames_.push_back(f);
        states_.push_back(s);
        next_frame += p.dt_s;
      }
      step_vehicle(s, p, rng, kVehicleStepS);
      t += kVehicleStepS;
    }
  }

  const DriveParams& params() const { return p_; }
  const std::vector<DriveFrame>& frames() const { return frames_; }
  const std::vector<VehicleState>& states() const { return states_; }  // the vehicle at each frame

  // Frame k's heatmap [grid, grid, 1] (sum 1) and orientation [grid, grid, 2].
  void draw(int k, Tensor& heatmap, Tensor& orientation) const {
    const DriveFrame& f = frames_.at(static_cast<std::size_t>(k));
    std::mt19937_64 rng(seed_ * 1000003 + static_cast<uint64_t>(k) + 17);
    std::normal_distribution<double> n01(0, 1);
    std::uniform_real_distribution<double> unit(0, 1);
    const double s = p_.blob_sigma_m;
    auto heading = [&](double h) { return h + p_.heading_noise_deg * n01(rng); };
    std::vector<Blob> blobs;
    const Blob truth{f.x + p_.blob_noise_m * n01(rng), f.y + p_.blob_noise_m * n01(rng), s, heading(f.heading_deg)};
    if (f.kind != MapKind::Wrong) blobs.push_back(truth);
    if (f.kind == MapKind::Ambiguous) {
      const double r = p_.ambiguous_min_m + (p_.ambiguous_max_m - p_.ambiguous_min_m) * unit(rng);
      const double a = 2 * kPi * unit(rng);
      blobs.push_back(Blob{truth.x + r * std::cos(a), truth.y + r * std::sin(a), s, heading(f.heading_deg)});
    }
    if (f.kind == MapKind::Wrong) {
      const double m = 3 * s, w = p_.crop_m - 2 * m;
      blobs.push_back(Blob{f.grid.x0 + m + w * unit(rng), f.grid.y0 + m + w * unit(rng), s, 360 * unit(rng)});
    }
    draw_blobs(blobs, f.grid, p_.grid, heatmap, orientation);
  }

  // The single-frame estimate: the first arg-max cell's centre and the field's heading there.
  static void arg_max(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& g, double& x, double& y,
                      double& heading_deg) {
    const int64_t cols = heatmap.dim(1);
    const int64_t best = std::max_element(heatmap.data(), heatmap.data() + heatmap.size()) - heatmap.data();
    x = g.x0 + (static_cast<double>(best % cols) + 0.5) * g.cell_m;
    y = g.y0 + (static_cast<double>(best / cols) + 0.5) * g.cell_m;
    heading_deg = kConvention.sign * std::atan2(orientation[best * 2 + 1], orientation[best * 2]) / kDeg +
                  kConvention.offset_deg;
  }

 private:
  DriveParams p_;
  uint64_t seed_;
  std::vector<DriveFrame> frames_;
  std::vector<VehicleState> states_;
};

// A bound on the error inside runs of wrong maps (frames whose map says
// nothing true). For each run, an estimator is given the truth's position,
// heading, speed and yaw rate at the frame before it exactly, and whether the
// speed and yaw rate were changing then and which way, but not the targets
// they were changing to nor the timers (re-drawn from their law: a target
// beyond the current value on that side; a slowing vehicle stopping, with the
// share of stops among the events that slow it, to drive on at its speed;
// the timers' residual lives).
// It samples the generator forward `samples` times, weighs each path by the
// run's fixes (the true Gaussian of gnss_sigma_m) and takes the weighted
// geometric median at each frame: about the Bayes estimate of the distance
// error from more than any filter knows there, so no filter beats it on
// average over such frames. Returns the error per frame (NaN outside runs,
// and in a run from frame 0).
inline std::vector<double> gap_bound_errors(const SyntheticDrive& drive, int samples, uint64_t seed) {
  const DriveParams& p = drive.params();
  const auto& frames = drive.frames();
  const auto& states = drive.states();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0, 1);
  auto residual_life = [&](Lives l) {  // of a renewal process with lives U(lo, hi)
    for (;;) {
      const double r = l.hi * unit(rng);
      if (unit(rng) < (r < l.lo ? 1.0 : (l.hi - r) / (l.hi - l.lo))) return r;
    }
  };
  std::vector<double> errors(frames.size(), std::nan(""));
  std::vector<VehicleState> paths(static_cast<std::size_t>(samples));
  std::vector<double> log_w(paths.size()), w(paths.size());
  for (std::size_t a = 1; a < frames.size(); ++a) {
    if (frames[a].kind != MapKind::Wrong || frames[a - 1].kind == MapKind::Wrong) continue;
    std::size_t b = a;
    while (b + 1 < frames.size() && frames[b + 1].kind == MapKind::Wrong) ++b;
    const VehicleState& s0 = states[a - 1];
    const double goal = s0.stopping ? 0.0 : s0.target_speed;
    for (VehicleState& s : paths) {
      s = s0;
      s.speed_change_in = residual_life(kCruiseLife), s.yaw_change_in = residual_life(kYawSegmentLife);
      if (s0.stopping && s0.speed <= 0) {  // waiting: the wait left hidden
        s.stop_wait = residual_life(kStopWait);
      } else if (goal > s0.speed) {  // speeding up, to a target above the speed
        const double lo = std::max(s0.speed, p.min_speed);
        s.stopping = false, s.target_speed = lo + (p.max_speed - lo) * unit(rng);
      } else if (goal < s0.speed) {  // slowing: a stop, or a new cruise below the speed
        const double stops = p.stop_rate_per_min / 60;
        const double lower = p.max_speed > p.min_speed  // cruise changes that slow, per second
                                 ? std::clamp((s0.speed - p.min_speed) / (p.max_speed - p.min_speed), 0.0, 1.0) /
                                       ((kCruiseLife.lo + kCruiseLife.hi) / 2)
                                 : 0.0;
        s.stopping = unit(rng) * (stops + lower) < stops;
        s.stop_wait = kStopWait.lo + (kStopWait.hi - kStopWait.lo) * unit(rng);
        s.target_speed = s.stopping ? s0.speed : p.min_speed + (s0.speed - p.min_speed) * unit(rng);
      }
      if (s0.speed > 0.5 && s0.target_yaw_dps != s0.yaw_rate_dps)  // turning in or out: a target on that side
        for (;;) {
          const double t = draw_target_yaw(p, rng);
          if ((t - s0.yaw_rate_dps) * (s0.target_yaw_dps - s0.yaw_rate_dps) > 0) {
            s.target_yaw_dps = t;
            break;
          }
        }
    }
    std::fill(log_w.begin(), log_w.end(), 0.0);
    for (std::size_t k = a; k <= b; ++k) {
      const int steps = static_cast<int>(std::lround((frames[k].t - frames[k - 1].t) / kVehicleStepS));
      const double inv2s2 = 1 / (2 * p.gnss_sigma_m * p.gnss_sigma_m);
      for (std::size_t i = 0; i < paths.size(); ++i) {
        for (int j = 0; j < steps; ++j) step_vehicle(paths[i], p, rng, kVehicleStepS);
        const double dx = paths[i].x - frames[k].fix_x, dy = paths[i].y - frames[k].fix_y;
        log_w[i] -= (dx * dx + dy * dy) * inv2s2;
      }
      const double top = *std::max_element(log_w.begin(), log_w.end());
      double total = 0, mx = 0, my = 0;
      for (std::size_t i = 0; i < paths.size(); ++i) total += w[i] = std::exp(log_w[i] - top);
      for (std::size_t i = 0; i < paths.size(); ++i) mx += w[i] / total * paths[i].x, my += w[i] / total * paths[i].y;
      for (int it = 0; it < 100; ++it) {  // Weiszfeld
        double sx = 0, sy = 0, sw = 0;
        for (std::size_t i = 0; i < paths.size(); ++i) {
          const double d = std::max(1e-6, std::hypot(paths[i].x - mx, paths[i].y - my));
          sx += w[i] * paths[i].x / d, sy += w[i] * paths[i].y / d, sw += w[i] / d;
        }
        const double step = std::hypot(sx / sw - mx, sy / sw - my);
        mx = sx / sw, my = sy / sw;
        if (step < 0.002) break;
      }
      errors[k] = std::hypot(mx - frames[k].x, my - frames[k].y);
    }
    a = b;
  }
  return errors;
}

}  // namespace ccvpe::sim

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
// centred on the fix, the truth + N(0, gnss_sigma_m) per axis, moved
// gnss_outlier_m in a random direction in a share gnss_outlier_fraction of
// the frames (an outlier). Its map is one
// of (drawn independently per frame):
//   good       one blob of blob_sigma_m at the truth + N(0, blob_noise_m) per axis;
//   ambiguous  that blob and an equal one ambiguous_min_m..ambiguous_max_m away,
//              with the true heading (a parallel road: the heading does not tell);
//   wrong      one blob anywhere in the crop (3 sigma inside its edges), heading random.
// Each blob's heading is the truth's (or random) + N(0, heading_noise_deg);
// the maps are drawn by draw_blobs. odometry(k) is the motion since frame k-1
// as wheel odometry and a gyro would give it. Everything is a function of
// (params, seed) alone: frame k's map and odometry are drawn from their own
// generators, so frames can be drawn in any order.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <utility>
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
  double gnss_outlier_fraction = 0, gnss_outlier_m = 40;  // a share of the fixes moved that far, any direction
  double wrong_fraction = 0.20, ambiguous_fraction = 0.15;
  double blob_sigma_m = 1, blob_noise_m = 0.5, heading_noise_deg = 5;
  double ambiguous_min_m = 10, ambiguous_max_m = 25;
  double odometry_fraction = 0.02;     // odometry(): distance noise, a share of the distance per axis
  double odometry_yaw_noise_deg = 0.3; // odometry(): yaw noise per frame, plus odometry_fraction of the yaw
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
    std::mt19937_64 outliers(seed * 1000037 + 41);  // its own stream: the drives without outliers stay as they were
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
        const double outlier = unit(outliers), direction = 2 * kPi * unit(outliers);
        if (outlier < p.gnss_outlier_fraction)
          f.fix_x += p.gnss_outlier_m * std::cos(direction), f.fix_y += p.gnss_outlier_m * std::sin(direction);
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

  // The motion from frame k-1 to frame k (k >= 1) in frame k-1's vehicle frame, as wheel odometry
  // and a gyro would give it: the true displacement and yaw with noise of odometry_fraction of
  // the distance per axis (and 2 cm) and odometry_yaw_noise_deg + odometry_fraction |yaw|, drawn
  // from frame k's own generator (the drive and its maps do not depend on it).
  Odometry odometry(int k) const {
    const DriveFrame& a = frames_.at(static_cast<std::size_t>(k) - 1);
    const DriveFrame& b = frames_.at(static_cast<std::size_t>(k));
    std::mt19937_64 rng(seed_ * 1000033 + static_cast<uint64_t>(k) + 29);
    std::normal_distribution<double> n01(0, 1);
    const double h = a.heading_deg * kDeg, dx = b.x - a.x, dy = b.y - a.y;
    const double noise = 0.02 + p_.odometry_fraction * std::hypot(dx, dy);
    double yaw = std::fmod(b.heading_deg - a.heading_deg + 540, 360) - 180;
    yaw += (p_.odometry_yaw_noise_deg + p_.odometry_fraction * std::abs(yaw)) * n01(rng);
    // forward = (sin h, -cos h), right = (cos h, sin h): heading clockwise from up, y down
    return Odometry{dx * std::sin(h) - dy * std::cos(h) + noise * n01(rng),
                    dx * std::cos(h) + dy * std::sin(h) + noise * n01(rng), yaw};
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

// The drive's hidden modes (the segments' targets and timers, stops) given
// its observable state (speed and yaw rate), sampled from a long drive of the
// same law: the records of one state a second, binned by speed (0.5 m/s; a
// standstill its own bin) and yaw rate (1 deg/s). draw() gives a state with
// the query's position, heading, speed and yaw rate and the hidden parts of a
// record from the query's bin (the targets as offsets from the speed and yaw
// rate), or from the nearest bin that has one.
class ModeTable {
 public:
  ModeTable(const DriveParams& p, uint64_t seed, double seconds = 100000) {
    std::mt19937_64 rng(seed);
    VehicleState s;
    s.target_speed = s.speed = (p.min_speed + p.max_speed) / 2;
    const int per_record = static_cast<int>(std::lround(1.0 / kVehicleStepS));
    for (long i = 0; i < static_cast<long>(seconds); ++i) {
      for (int j = 0; j < per_record; ++j) step_vehicle(s, p, rng, kVehicleStepS);
      VehicleState r = s;  // the targets as offsets, x, y and heading unused
      r.target_speed -= s.speed, r.target_yaw_dps -= s.yaw_rate_dps;
      bins_[key(s)].push_back(r);
    }
  }

  VehicleState draw(const VehicleState& q, std::mt19937_64& rng) const {
    const auto [speed_bin, yaw_bin] = key(q);
    for (int ring = 0; ring < 64; ++ring)  // the nearest non-empty bin, ring by ring
      for (int ds = -ring; ds <= ring; ++ds)
        for (int dy = -ring; dy <= ring; ++dy) {
          if (std::max(std::abs(ds), std::abs(dy)) != ring) continue;
          const auto it = bins_.find({speed_bin + ds, yaw_bin + dy});
          if (it == bins_.end() || ((speed_bin < 0) != (speed_bin + ds < 0))) continue;
          const auto& v = it->second;
          VehicleState s = v[std::uniform_int_distribution<std::size_t>(0, v.size() - 1)(rng)];
          s.x = q.x, s.y = q.y, s.heading_deg = q.heading_deg, s.speed = q.speed, s.yaw_rate_dps = q.yaw_rate_dps;
          s.target_speed += q.speed, s.target_yaw_dps += q.yaw_rate_dps;
          return s;
        }
    return q;
  }

 private:
  static std::pair<int, int> key(const VehicleState& s) {
    return {s.speed <= 0 ? -1 : static_cast<int>(s.speed / 0.5), static_cast<int>(std::floor(s.yaw_rate_dps))};
  }
  std::map<std::pair<int, int>, std::vector<VehicleState>> bins_;
};

// Bounds on the error inside runs of wrong maps (frames whose map says
// nothing true). For each run, an estimator is given the truth's position,
// heading, speed and yaw rate at the frame before it exactly. With modes
// null it is also given whether the speed and yaw rate were changing then and
// which way, but not the targets they were changing to nor the timers
// (re-drawn from their law: a target beyond the current value on that side; a
// slowing vehicle stopping, with the share of stops among the events that
// slow it, to drive on at its speed; the timers' residual lives); with a
// ModeTable, the hidden parts come from it, given the speed and yaw rate
// alone (still more than any filter knows: it never has the exact state).
// It samples the generator forward `samples` times, weighs each path by the
// run's fixes (the true Gaussian of gnss_sigma_m) and takes the weighted
// geometric median at each frame: about the Bayes estimate of the distance
// error from what it is given, so no filter beats it on average over such
// frames.
struct GapBound {
  std::vector<double> error;  // the median's error per frame (NaN outside runs, and in a run from frame 0)
  // Per frame, at most the least chance that any point estimate made from the
  // same knowledge errs by more than radius_m: 1 - the most weight of the paths
  // that a disc of radius_m + 0.71 m (the half diagonal of the 1 m grid of
  // centres tried, within 2 radius_m of the median) holds, 0 where the paths
  // beyond radius_m of the median weigh under 1e-4. So their sum is at most
  // the expected count of frames over radius_m of the best such estimator,
  // and of any filter (which knows less).
  std::vector<double> miss;
};

inline GapBound gap_bound(const SyntheticDrive& drive, int samples, uint64_t seed, const ModeTable* modes = nullptr,
                          double radius_m = 10) {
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
  GapBound out{std::vector<double>(frames.size(), std::nan("")), std::vector<double>(frames.size(), std::nan(""))};
  std::vector<VehicleState> paths(static_cast<std::size_t>(samples));
  std::vector<double> log_w(paths.size()), w(paths.size());
  for (std::size_t a = 1; a < frames.size(); ++a) {
    if (frames[a].kind != MapKind::Wrong || frames[a - 1].kind == MapKind::Wrong) continue;
    std::size_t b = a;
    while (b + 1 < frames.size() && frames[b + 1].kind == MapKind::Wrong) ++b;
    const VehicleState& s0 = states[a - 1];
    const double goal = s0.stopping ? 0.0 : s0.target_speed;
    for (VehicleState& s : paths) {
      if (modes) {
        s = modes->draw(s0, rng);
        continue;
      }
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
      for (std::size_t i = 0; i < paths.size(); ++i) w[i] /= total, mx += w[i] * paths[i].x, my += w[i] * paths[i].y;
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
      out.error[k] = std::hypot(mx - frames[k].x, my - frames[k].y);
      double beyond = 0;
      for (std::size_t i = 0; i < paths.size(); ++i)
        if (std::hypot(paths[i].x - mx, paths[i].y - my) > radius_m) beyond += w[i];
      double best = 1 - beyond;  // the most weight a disc holds: centres on a 1 m grid over the paths
      if (beyond >= 1e-4) {
        // the paths that weigh >= 1e-7; the rest counted as held by every disc
        std::vector<std::size_t> heavy;
        double light = 0, x0 = mx, x1 = mx, y0 = my, y1 = my;
        for (std::size_t i = 0; i < paths.size(); ++i)
          if (w[i] >= 1e-7)
            heavy.push_back(i), x0 = std::min(x0, paths[i].x), x1 = std::max(x1, paths[i].x),
                                y0 = std::min(y0, paths[i].y), y1 = std::max(y1, paths[i].y);
          else
            light += w[i];
        const double r2 = (radius_m + 0.71) * (radius_m + 0.71);
        for (double cx = std::floor(x0); cx <= x1 + 1; cx += 1)
          for (double cy = std::floor(y0); cy <= y1 + 1; cy += 1) {
            double held = light;
            for (std::size_t i : heavy)
              if ((paths[i].x - cx) * (paths[i].x - cx) + (paths[i].y - cy) * (paths[i].y - cy) <= r2) held += w[i];
            best = std::max(best, held);
          }
      }
      out.miss[k] = beyond < 1e-4 ? 0.0 : std::max(0.0, 1 - best);
    }
    a = b;
  }
  return out;
}

}  // namespace ccvpe::sim

// ccvpe-track-bench: ccvpe::PoseTracker on families of synthetic drives
// (tools/synthetic_drive.hpp), single-frame arg-max against filtered, through
// the public API only (predict, update, update_fix, state).
//
//   ccvpe-track-bench [--regime easy|issue|harsh|drive] [--seeds 20] [--filter-seeds K] [--frames F] [--dt S]
//                     [--wrong F] [--ambiguous F] [--gnss-sigma M] [--gnss-outliers F] [--gnss-outlier-m M]
//                     [--stops-per-min R]
//                     [--min-speed V] [--max-speed V] [--max-turn-dps D] [--particles N] [--skip K]
//                     [--no-recovery] [--no-fix] [--oracle] [--fix-sigma M] [--trace SEED] [--seed-offset K]
//                     [--filter-seed-offset K] [--pull-away-accel A] [--pull-away-rate R]
//                     [--inject-max F] [--inject-weight W] [--accel-std A]
//                     [--inject-speed-std V] [--fix-dof D] [--manoeuvre-share F] [--cruise-noise F]
//                     [--manoeuvre-accel A] [--manoeuvre-rate R] [--yaw-accel-std D] [--heading-floor F]
//                     [--heading-sigma D] [--reset-after N] [--estimate median|mode] [--bound S]
//                     [--bound-modes known|hidden] [--odometry] [--odometry-fraction F]
//                     [--odometry-yaw-noise D] [--tracker-option NAME=VALUE ...]
//
// Regimes (then overridden by the options given):
//   easy   5 % wrong, 5 % ambiguous, 3 m GNSS
//   issue  20 % wrong, 15 % ambiguous, 6 m GNSS (issue 17's drive)
//   harsh  30 % wrong, 15 % ambiguous, 10 m GNSS
// these three: 240 frames at 1 s, 4-12 m/s, turns up to 9 deg/s, one stop a minute at 2 m/s^2;
//   drive  issue 30's drives: 350 frames at 0.5 s, 5-14 m/s, turns up to 12 deg/s, one stop a
//          minute, 25 % wrong, 15 % ambiguous, 8 m GNSS with 3 % outliers 40 m off.
// --gnss-outliers F, --gnss-outlier-m M: that share of the fixes moved M metres (default 40);
// --filter-seeds K: K filters per drive, on the same maps, seeded seed + offset + 1000 j
// (j = 0 .. K-1: the --filter-seed-offset 0, 1000, 2000 runs in one pass).
// --no-recovery: TrackerOptions::recovery off (the filter as before issue 17);
// --no-fix: update_fix is not called; --oracle: the filter is told which maps
// are wrong (it is not given them, but for a first frame's, which starts it) and
// the ambiguous frames come as good ones (the true blob alone), on the same
// drives: what the motion model and the fixes leave when no map misleads (a
// bound on what telling maps apart can gain); --fix-sigma: the sigma given to
// update_fix (default: the regime's GNSS sigma); --seed-offset K: run seeds
// K+1 .. K+N (a check on seeds no option was picked on); --filter-seed-offset K:
// the filter's own random draws from TrackerOptions::seed = seed + K instead of
// seed, same drives (the max over 20 seeds moves by 1-2 m with them alone, so
// a change to the max is worth as much as it holds over several K); --trace: print every
// frame of that seed's run; --inject-max, --inject-weight, --accel-std,
// --inject-speed-std, --fix-dof, --manoeuvre-share, --cruise-noise, --manoeuvre-accel,
// --manoeuvre-rate, --pull-away-accel, --pull-away-rate, --yaw-accel-std, --heading-floor, --heading-sigma (heading_sigma_deg), --reset-after: those TrackerOptions
// (default: TrackerOptions' defaults; --manoeuvre-share 1 --cruise-noise 1 --manoeuvre-accel 0
// --pull-away-rate 0 --reset-after 5 is the motion model and vote before the two-model motion;
// --pull-away-rate 0 alone the filter before pull-aways); --estimate:
// TrackerOptions::estimate (median, the default, or mode, the main mode: the estimate before);
// --tracker-option NAME=VALUE: any TrackerOptions field by name (set_tracker_option), in order
// with the options above;
// --bound S: also the error of sim::gap_bound (S sampled paths) on the
// frames inside runs of wrong maps, beside the filter's on the same frames
// (what the fixes and the drive's own law leave there, from the truth's state
// before each run), and the sum of its miss (at least the expected count of
// frames there over 10 m of the best estimator with that knowledge);
// --bound-modes: whether the bound is also told which way the speed and yaw
// rate were changing (known, the default) or draws that from the law given the
// speed and yaw rate (hidden: sim::ModeTable);
// --odometry: predict(dt, odometry) with the drive's odometry
// (sim::SyntheticDrive::odometry: noise of --odometry-fraction of the distance
// per axis, default 0.02, plus 2 cm, and --odometry-yaw-noise deg, default
// 0.3, plus that fraction of the yaw) instead of predict(dt).
// Prints, over all seeds' frames after the first K (--skip, default 10):
// median, mean, p95, max error and the share of frames over 5 m, for the
// single-frame arg-max and the filter; the range of p95 and max over seeds;
// the filter's frames over 8 and over 10 m; with --trace, each frame's error
// also along and across the true heading;
// the share of frames whose truth lies within 2 std_m of the estimate; the
// share of frames per status, their errors and that share (coverage); p95 and max per block of 20
// seeds; the 3-DoF NEES (squared Mahalanobis distance of the truth) of TrackState::covariance per
// status and over all frames, its position and heading parts on "tracking" frames, the NEES of
// diag(std_m^2, std_m^2, heading_std^2) (the covariance before issue 30) on the same frames, and
// the single-frame estimate's 2-DoF position NEES under its heatmap's spread (spread_around): each
// as mean, median and the shares over the chi-square 95 % and 99 % points; and the median and p99
// time of one filter step (predict + update + update_fix + state).
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/tracking.hpp"
#include "synthetic_drive.hpp"

namespace {

using namespace ccvpe;

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "ccvpe-track-bench: %s\nusage: ccvpe-track-bench [--regime easy|issue|harsh|drive] [--seeds N] "
               "[--filter-seeds K] [--frames F] [--dt S] [--wrong F] [--ambiguous F] [--gnss-sigma M] "
               "[--gnss-outliers F] [--gnss-outlier-m M] [--stops-per-min R] "
               "[--min-speed V] [--max-speed V] [--max-turn-dps D] [--particles N] [--skip K] [--no-recovery] [--no-fix] [--oracle] [--fix-sigma M] [--trace SEED] [--seed-offset K] [--filter-seed-offset K] [--inject-max F] [--inject-weight W] [--accel-std A] [--inject-speed-std V] [--fix-dof D] "
               "[--manoeuvre-share F] [--cruise-noise F] [--manoeuvre-accel A] [--manoeuvre-rate R] [--pull-away-accel A] [--pull-away-rate R] [--yaw-accel-std D] "
               "[--heading-floor F] [--heading-sigma D] [--reset-after N] [--estimate median|mode] [--bound S] "
               "[--bound-modes known|hidden] [--odometry] [--odometry-fraction F] [--odometry-yaw-noise D] "
               "[--tracker-option NAME=VALUE]\n",
               why.c_str());
  std::exit(2);
}

double quantile(std::vector<double> v, double q) {  // linear interpolation (numpy's default)
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const std::size_t i = static_cast<std::size_t>(pos);
  return i + 1 < v.size() ? v[i] + (pos - static_cast<double>(i)) * (v[i + 1] - v[i]) : v[i];
}

struct Summary {
  double median = 0, mean = 0, p95 = 0, max = 0, over5 = 0;  // over5: the share of errors over 5 m
  long over8 = 0, over10 = 0;                                 // how many errors are over 8 and 10 m
};

Summary summarize(const std::vector<double>& e) {
  Summary s;
  if (e.empty()) return s;
  for (double v : e) s.mean += v, s.max = std::max(s.max, v), s.over5 += v > 5, s.over8 += v > 8, s.over10 += v > 10;
  s.mean /= static_cast<double>(e.size());
  s.over5 /= static_cast<double>(e.size());
  s.median = quantile(e, 0.5);
  s.p95 = quantile(e, 0.95);
  return s;
}

void print_row(const char* name, const Summary& s) {
  std::printf("| %-22s | %7.2f | %7.2f | %7.2f | %7.2f | %6.1f %% |\n", name, s.median, s.mean, s.p95, s.max,
              100 * s.over5);
}

// e^T C^-1 e for the row-major 3x3 covariance C (or its leading 2x2 when dims is 2);
// infinity when C is not positive definite.
double nees(const std::array<double, 9>& c, const double* e, int dims) {
  double a[3][4];
  for (int i = 0; i < dims; ++i) {
    for (int j = 0; j < dims; ++j) a[i][j] = c[static_cast<std::size_t>(i * 3 + j)];
    a[i][dims] = e[i];
  }
  for (int k = 0; k < dims; ++k) {  // Gaussian elimination; the pivots of an SPD matrix are positive
    if (!(a[k][k] > 0)) return INFINITY;
    for (int i = k + 1; i < dims; ++i) {
      const double f = a[i][k] / a[k][k];
      for (int j = k; j <= dims; ++j) a[i][j] -= f * a[k][j];
    }
  }
  double z[3], out = 0;
  for (int i = dims - 1; i >= 0; --i) {
    double v = a[i][dims];
    for (int j = i + 1; j < dims; ++j) v -= a[i][j] * z[j];
    z[i] = v / a[i][i];
  }
  for (int i = 0; i < dims; ++i) out += e[i] * z[i];
  return out;
}

// The chi-square 95 % and 99 % points for 1, 2 and 3 degrees of freedom.
constexpr double kChi2_95[4] = {0, 3.841, 5.991, 7.815}, kChi2_99[4] = {0, 6.635, 9.210, 11.345};

void print_nees(const char* name, const std::vector<double>& v, int dims, std::size_t of) {
  if (v.empty()) {
    std::printf("| %-34s | %6s | %7s | %7s | %7s | %7s |\n", name, "0 %", "-", "-", "-", "-");
    return;
  }
  double mean = 0, over95 = 0, over99 = 0, finite = 0;  // the mean over the frames that have a covariance
  for (double x : v) {
    if (std::isfinite(x)) mean += x, ++finite;
    over95 += x > kChi2_95[dims], over99 += x > kChi2_99[dims];
  }
  const double n = static_cast<double>(v.size());
  std::printf("| %-34s | %5.1f %% | %7.2f | %7.2f | %6.1f %% | %6.1f %% |", name, 100 * n / static_cast<double>(of),
              mean / finite, quantile(v, 0.5), 100 * over95 / n, 100 * over99 / n);
  if (finite < n) std::printf(" (%.0f without a covariance: out of the mean, over both points)", n - finite);
  std::printf("\n");
}

}  // namespace

int main(int argc, char** argv) {
  sim::DriveParams p;
  std::string regime = "issue";
  int seeds = 20, skip = 10, particles = 4096;
  bool recovery = true, use_fix = true, oracle = false, odometry = false;
  double fix_sigma = -1;
  int trace_seed = 0, seed_offset = 0, bound_samples = 0;
  bool hidden_modes = false;
  uint64_t filter_seed_offset = 0;
  int filter_seeds = 1;
  TrackerOptions base;
  // The regime first, so that the other options override it.
  for (int i = 1; i + 1 < argc; ++i)
    if (std::string(argv[i]) == "--regime") regime = argv[i + 1];
  if (regime == "easy") {
    p.wrong_fraction = 0.05, p.ambiguous_fraction = 0.05, p.gnss_sigma_m = 3;
  } else if (regime == "harsh") {
    p.wrong_fraction = 0.30, p.ambiguous_fraction = 0.15, p.gnss_sigma_m = 10;
  } else if (regime == "drive") {
    p.frames = 350, p.dt_s = 0.5, p.min_speed = 5, p.max_speed = 14, p.max_turn_dps = 12;
    p.wrong_fraction = 0.25, p.ambiguous_fraction = 0.15, p.gnss_sigma_m = 8;
    p.gnss_outlier_fraction = 0.03, p.gnss_outlier_m = 40;
  } else if (regime != "issue") {
    usage("--regime: expected easy, issue, harsh or drive, got " + regime);
  }
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--no-recovery") { recovery = false; continue; }
    if (a == "--no-fix") { use_fix = false; continue; }
    if (a == "--oracle") { oracle = true; continue; }
    if (a == "--odometry") { odometry = true; continue; }
    if (i + 1 >= argc) usage("missing value after " + a);
    const char* v = argv[++i];
    auto number = [&](double lo, double hi) {
      char* end = nullptr;
      const double x = std::strtod(v, &end);
      if (end == v || *end || !(x >= lo && x <= hi))
        usage(a + ": expected a number in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + v);
      return x;
    };
    if (a == "--regime") continue;
    else if (a == "--seeds") seeds = static_cast<int>(number(1, 1e6));
    else if (a == "--frames") p.frames = static_cast<int>(number(2, 1e6));
    else if (a == "--dt") p.dt_s = number(0.05, 60);
    else if (a == "--wrong") p.wrong_fraction = number(0, 1);
    else if (a == "--ambiguous") p.ambiguous_fraction = number(0, 1);
    else if (a == "--gnss-sigma") p.gnss_sigma_m = number(0, 30);
    else if (a == "--gnss-outliers") p.gnss_outlier_fraction = number(0, 1);
    else if (a == "--gnss-outlier-m") p.gnss_outlier_m = number(0, 1000);
    else if (a == "--filter-seeds") filter_seeds = static_cast<int>(number(1, 100));
    else if (a == "--odometry-fraction") p.odometry_fraction = number(0, 1);
    else if (a == "--odometry-yaw-noise") p.odometry_yaw_noise_deg = number(0, 90);
    else if (a == "--stops-per-min") p.stop_rate_per_min = number(0, 60);
    else if (a == "--max-turn-dps") p.max_turn_dps = number(2, 90);
    else if (a == "--min-speed") p.min_speed = number(0, 60);
    else if (a == "--max-speed") p.max_speed = number(0, 60);
    else if (a == "--particles") particles = static_cast<int>(number(1, 1e7));
    else if (a == "--skip") skip = static_cast<int>(number(0, 1e6));
    else if (a == "--fix-sigma") fix_sigma = number(0, 1e3);
    else if (a == "--inject-max") base.inject_max = number(0, 1);
    else if (a == "--accel-std") base.accel_std = number(0, 100);
    else if (a == "--inject-speed-std") base.inject_speed_std = number(0, 100);
    else if (a == "--fix-dof") base.fix_dof = number(1e-3, 1e6);
    else if (a == "--manoeuvre-accel") base.manoeuvre_accel = number(0, 10);
    else if (a == "--manoeuvre-rate") base.manoeuvre_rate = number(0, 10);
    else if (a == "--pull-away-accel") base.pull_away_accel = number(0, 10);
    else if (a == "--pull-away-rate") base.pull_away_rate = number(0, 10);
    else if (a == "--heading-floor") base.heading_floor = number(0, 1);
    else if (a == "--heading-sigma") base.heading_sigma_deg = number(0.1, 180);
    else if (a == "--estimate") {
      const std::string e = v;
      if (e != "median" && e != "mode") usage("--estimate: expected median or mode, got " + e);
      base.estimate = e == "mode" ? TrackerOptions::Estimate::Mode : TrackerOptions::Estimate::Median;
    }
    else if (a == "--tracker-option") {
      const std::string nv = v;
      const std::size_t eq = nv.find('=');
      if (eq == std::string::npos) usage("--tracker-option: expected NAME=VALUE, got " + nv);
      try {
        set_tracker_option(base, nv.substr(0, eq), nv.substr(eq + 1));
      } catch (const Error& e) {
        usage(std::string("--tracker-option: ") + e.what());
      }
    }
    else if (a == "--bound") bound_samples = static_cast<int>(number(1, 1e7));
    else if (a == "--bound-modes") {
      const std::string m = v;
      if (m != "known" && m != "hidden") usage("--bound-modes: expected known or hidden, got " + m);
      hidden_modes = m == "hidden";
    }
    else if (a == "--reset-after") base.reset_after = static_cast<int>(number(0, 1e6));
    else if (a == "--manoeuvre-share") base.manoeuvre_share = number(0, 1);
    else if (a == "--cruise-noise") base.cruise_noise = number(0, 1);
    else if (a == "--yaw-accel-std") base.yaw_accel_std_deg = number(0, 100);
    else if (a == "--inject-weight") base.inject_weight = number(1e-6, 1);
    else if (a == "--trace") trace_seed = static_cast<int>(number(1, 1e6));
    else if (a == "--seed-offset") seed_offset = static_cast<int>(number(0, 1e6));
    else if (a == "--filter-seed-offset") filter_seed_offset = static_cast<uint64_t>(number(0, 1e9));
    else usage("unknown option " + a);
  }
  if (p.wrong_fraction + p.ambiguous_fraction > 1) usage("--wrong + --ambiguous exceed 1");
  if (p.min_speed > p.max_speed) usage("--min-speed exceeds --max-speed");
  if (fix_sigma < 0) fix_sigma = p.gnss_sigma_m;
  if (oracle) p.ambiguous_fraction = 0;  // the same drives; their ambiguous frames drawn with the true blob alone

  std::printf("regime %s: %d seeds x %d frames at %.2f s, %.0f %% wrong, %.0f %% ambiguous maps, GNSS %.1f m "
              "(%.0f %% outliers %.0f m off), %.0f-%.0f m/s, turns <= %.1f deg/s, %.1f stops/min at %.1f m/s^2; "
              "%d particles, %d filter seed(s), recovery %s, fix %s%s%s; the first %d frames not counted\n",
              regime.c_str(), seeds, p.frames, p.dt_s, 100 * p.wrong_fraction, 100 * p.ambiguous_fraction,
              p.gnss_sigma_m, 100 * p.gnss_outlier_fraction, p.gnss_outlier_m, p.min_speed, p.max_speed,
              p.max_turn_dps, p.stop_rate_per_min, p.accel_mps2, particles, filter_seeds, recovery ? "on" : "off",
              use_fix ? "on" : "off", oracle ? ", oracle maps" : "", odometry ? ", odometry" : "", skip);
  std::vector<double> single, filtered, step_ms, seed_mean, seed_p95, seed_max, seed_over5;
  std::vector<double> by_status[3], gap_filtered, gap_bound;
  // 3-DoF NEES of the filtered state: its covariance by status, and diag(std_m^2, std_m^2,
  // heading_std^2) (the covariance before TrackState::covariance) on the same frames; the
  // single-frame estimate's 2-DoF position NEES (spread_around; the synthetic field has no spread,
  // so its heading variance is 0), on every map and on good maps.
  std::vector<double> nees_position, nees_heading, nees_by_status[3], nees_all, diag_by_status[3], diag_all, single_nees, single_nees_good;
  constexpr int kBlock = 20;  // seeds per block
  std::vector<std::vector<double>> block_errors(static_cast<std::size_t>((seeds + kBlock - 1) / kBlock));
  double gap_miss = 0;  // the sum of GapBound::miss
  // --bound-modes hidden: the bound's hidden modes from a table of the same law (its own seed)
  const std::unique_ptr<const sim::ModeTable> modes =
      bound_samples > 0 && hidden_modes ? std::make_unique<const sim::ModeTable>(p, 424242) : nullptr;
  int covered = 0, covered_by_status[3] = {0, 0, 0};
  Tensor heatmap, orientation;
  for (int seed = seed_offset + 1; seed <= seed_offset + seeds; ++seed) {
    const sim::SyntheticDrive drive(p, static_cast<uint64_t>(seed));
    std::vector<PoseTracker> trackers;
    for (int j = 0; j < filter_seeds; ++j) {
      TrackerOptions o = base;
      o.particles = particles;
      o.seed = static_cast<uint64_t>(seed) + filter_seed_offset + 1000 * static_cast<uint64_t>(j);
      o.recovery = recovery;
      trackers.emplace_back(o);
    }
    std::vector<std::vector<double>> errors(static_cast<std::size_t>(filter_seeds));
    std::vector<double>& block = block_errors[static_cast<std::size_t>((seed - seed_offset - 1) / kBlock)];
    const sim::GapBound bound =
        bound_samples > 0
            ? sim::gap_bound(drive, bound_samples, static_cast<uint64_t>(seed) * 7919 + 1, modes.get())
            : sim::GapBound{std::vector<double>(static_cast<std::size_t>(p.frames), std::nan("")), {}};
    for (int k = 0; k < p.frames; ++k) {
      const sim::DriveFrame& f = drive.frames()[static_cast<std::size_t>(k)];
      drive.draw(k, heatmap, orientation);
      double sx = 0, sy = 0, sh = 0;
      if (k >= skip) {
        sim::SyntheticDrive::arg_max(heatmap, orientation, f.grid, sx, sy, sh);
        single.push_back(std::hypot(sx - f.x, sy - f.y));
        const int row = static_cast<int>(std::floor((sy - f.grid.y0) / f.grid.cell_m)),
                  col = static_cast<int>(std::floor((sx - f.grid.x0) / f.grid.cell_m));
        const Spread spread = spread_around(heatmap, row, col, false);
        const double m2 = f.grid.cell_m * f.grid.cell_m;
        const std::array<double, 9> c{spread.cov_cc * m2, spread.cov_rc * m2, 0, spread.cov_rc * m2,
                                      spread.cov_rr * m2, 0, 0, 0, 1};
        const double e[2] = {sx - f.x, sy - f.y};
        single_nees.push_back(nees(c, e, 2));
        if (f.kind == sim::MapKind::Good) single_nees_good.push_back(single_nees.back());
      }
      for (int j = 0; j < filter_seeds; ++j) {
        PoseTracker& tracker = trackers[static_cast<std::size_t>(j)];
        const auto t0 = std::chrono::steady_clock::now();
        if (k > 0) {
          const double dt = f.t - drive.frames()[static_cast<std::size_t>(k) - 1].t;
          if (odometry)
            tracker.predict(dt, drive.odometry(k));
          else
            tracker.predict(dt);
        }
        if (!(oracle && f.kind == sim::MapKind::Wrong && tracker.initialized()))
          tracker.update(heatmap, orientation, f.grid, sim::kConvention);
        if (use_fix) tracker.update_fix(f.fix_x, f.fix_y, fix_sigma);
        const TrackState s = tracker.state();
        step_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        if (k < skip) continue;
        const double ef = std::hypot(s.x - f.x, s.y - f.y);
        if (seed == trace_seed && j == 0)
          std::printf("frame %3d %-9s error %6.2f m (along %+6.2f, across %+6.2f), std %6.2f m, mass %.2f, evidence %8.3g, injected %.2f, %s, "
                      "speed %.1f m/s (true %.1f), fix off %.1f m, hypotheses %zu (own %d, weight %.2f)\n", k,
                      f.kind == sim::MapKind::Good ? "good" : f.kind == sim::MapKind::Wrong ? "wrong" : "ambiguous", ef,
                      (s.x - f.x) * std::sin(f.heading_deg * sim::kDeg) - (s.y - f.y) * std::cos(f.heading_deg * sim::kDeg),
                      (s.x - f.x) * std::cos(f.heading_deg * sim::kDeg) + (s.y - f.y) * std::sin(f.heading_deg * sim::kDeg),
                      s.std_m, s.mass, s.evidence, s.injected, status_name(s.status), std::hypot(s.vx, s.vy),
                      k > 0 ? std::hypot(f.x - drive.frames()[static_cast<std::size_t>(k) - 1].x,
                                         f.y - drive.frames()[static_cast<std::size_t>(k) - 1].y) /
                                  (f.t - drive.frames()[static_cast<std::size_t>(k) - 1].t)
                            : 0.0,
                      std::hypot(f.fix_x - f.x, f.fix_y - f.y), s.hypotheses.size(), s.hypothesis,
                      s.hypothesis >= 0 ? s.hypotheses[static_cast<std::size_t>(s.hypothesis)].weight : 0.0);
        filtered.push_back(ef);
        errors[static_cast<std::size_t>(j)].push_back(ef);
        block.push_back(ef);
        const int st = static_cast<int>(s.status);
        covered += ef <= 2 * s.std_m;
        covered_by_status[st] += ef <= 2 * s.std_m;
        by_status[st].push_back(ef);
        const double e[3] = {s.x - f.x, s.y - f.y, std::remainder(s.heading_deg - f.heading_deg, 360.0) * sim::kDeg};
        const double hs = s.heading_std_deg * sim::kDeg;
        const std::array<double, 9> diag{s.std_m * s.std_m, 0, 0, 0, s.std_m * s.std_m, 0, 0, 0, hs * hs};
        if (s.status == TrackStatus::Tracking) {
          const std::array<double, 9> heading_only{s.covariance[8], 0, 0, 0, 0, 0, 0, 0, 0};
          nees_position.push_back(nees(s.covariance, e, 2));
          nees_heading.push_back(nees(heading_only, e + 2, 1));
        }
        nees_all.push_back(nees(s.covariance, e, 3));
        nees_by_status[st].push_back(nees_all.back());
        diag_all.push_back(nees(diag, e, 3));
        diag_by_status[st].push_back(diag_all.back());
        if (j == 0 && std::isfinite(bound.error[static_cast<std::size_t>(k)]))
          gap_filtered.push_back(ef), gap_bound.push_back(bound.error[static_cast<std::size_t>(k)]),
              gap_miss += bound.miss[static_cast<std::size_t>(k)];
      }
    }
    for (const std::vector<double>& e : errors) {
      const Summary ss = summarize(e);
      seed_mean.push_back(ss.mean);
      seed_p95.push_back(ss.p95);
      seed_over5.push_back(100 * ss.over5);
      seed_max.push_back(ss.max);
    }
  }
  std::printf("\n| %-22s | %7s | %7s | %7s | %7s | %8s |\n|---|---:|---:|---:|---:|---:|\n", "error (m)", "median",
              "mean", "p95", "max", "> 5 m");
  print_row("single-frame arg-max", summarize(single));
  print_row("filtered", summarize(filtered));
  auto range = [](const char* name, const std::vector<double>& v, const char* unit) {
    std::printf(" %s %.2f .. %.2f%s", name, *std::min_element(v.begin(), v.end()), *std::max_element(v.begin(), v.end()),
                unit);
  };
  std::printf("\nfiltered, per seed:");
  range("mean", seed_mean, " m,");
  range("p95", seed_p95, " m,");
  range("max", seed_max, " m");
  std::printf(" (seed %d),", seed_offset + 1 +
                                 static_cast<int>(std::max_element(seed_max.begin(), seed_max.end()) - seed_max.begin()) /
                                     filter_seeds);
  range("> 5 m", seed_over5, " %\n");
  const Summary all = summarize(filtered);
  std::printf("filtered, frames over 8 m: %ld, over 10 m: %ld\n", all.over8, all.over10);
  if (bound_samples > 0) {
    const Summary f = summarize(gap_filtered), b = summarize(gap_bound);
    std::printf("inside runs of wrong maps (%zu frames): filtered median %.2f, p95 %.2f, max %.2f m, over 10 m %ld; "
                "bound (%d paths from the truth's state before each run, modes %s) median %.2f, p95 %.2f, max %.2f m, "
                "over 10 m %ld; expected frames over 10 m of the best estimator knowing that: at least %.2f\n",
                gap_filtered.size(), f.median, f.p95, f.max, f.over10, bound_samples, hidden_modes ? "hidden" : "known",
                b.median, b.p95, b.max, b.over10, gap_miss);
  }
  std::printf("truth within 2 std_m: %.1f %% of %zu frames\n", 100.0 * covered / filtered.size(), filtered.size());
  const char* names[3] = {"tracking", "uncertain", "lost"};
  for (int i = 0; i < 3; ++i) {
    const Summary s = summarize(by_status[i]);
    std::printf("status %-9s: %5.1f %% of frames, error median %.2f m, p95 %.2f m, max %.2f m, truth within 2 std_m "
                "%.1f %%\n", names[i], 100.0 * by_status[i].size() / filtered.size(), s.median, s.p95, s.max,
                by_status[i].empty() ? 100.0 : 100.0 * covered_by_status[i] / by_status[i].size());
  }
  for (std::size_t b = 0; b < block_errors.size(); ++b) {
    const Summary s = summarize(block_errors[b]);
    std::printf("filtered, seeds %d-%d: p95 %.2f m, max %.2f m\n", seed_offset + 1 + kBlock * static_cast<int>(b),
                std::min(seed_offset + seeds, seed_offset + kBlock * (static_cast<int>(b) + 1)), s.p95, s.max);
  }
  std::printf("\n| %-34s | %7s | %7s | %7s | %8s | %8s |\n|---|---:|---:|---:|---:|---:|\n", "NEES", "frames",
              "mean", "median", "> 95 %", "> 99 %");
  for (int i = 0; i < 3; ++i)
    print_nees((std::string("filtered, ") + names[i] + ", covariance").c_str(), nees_by_status[i], 3, filtered.size());
  print_nees("filtered, all, covariance", nees_all, 3, filtered.size());
  print_nees("filtered, tracking, position (2-DoF)", nees_position, 2, filtered.size());
  print_nees("filtered, tracking, heading (1-DoF)", nees_heading, 1, filtered.size());
  for (int i = 0; i < 3; ++i)
    print_nees((std::string("filtered, ") + names[i] + ", diag(std^2)").c_str(), diag_by_status[i], 3, filtered.size());
  print_nees("filtered, all, diag(std^2)", diag_all, 3, filtered.size());
  print_nees("single frame, all maps (2-DoF)", single_nees, 2, single.size());
  print_nees("single frame, good maps (2-DoF)", single_nees_good, 2, single.size());
  std::printf("filter step (predict + update + update_fix + state), %d particles: median %.3f ms, p99 %.3f ms\n",
              particles, quantile(step_ms, 0.5), quantile(step_ms, 0.99));
  return 0;
}

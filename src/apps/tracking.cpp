#include "ccvpe/tracking.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <string>
#include <tuple>
#include <unordered_map>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/pose.hpp"

namespace ccvpe {
namespace {

// Heading motion: a particle slower than this, forward or back, stands still (the cruise noise
// moves a stopped particle's speed by about 0.45 m/s a second).
constexpr double kStandstillMps = 0.5;

// The index along one axis of the square cell of side `side` holding v.
int64_t cell_index(double v, double side) { return static_cast<int64_t>(std::floor(v / side)); }

// The key of the cell (i, j) of a square grid in a hash map.
uint64_t key(int64_t i, int64_t j) { return (static_cast<uint64_t>(i) << 32) ^ static_cast<uint32_t>(j); }

constexpr double kChiSquare2Dof99 = 9.2103;  // the chi-square(2) 99 % point: a 2-D 99 % ellipse
constexpr double kChiSquare1Dof99 = 6.6349;  // the chi-square(1) 99 % point
// The means of chi-square(k) below its 99 % point c, k F_{k+2}(c) / F_k(c): what a consistent
// innovation inside the gate averages.
constexpr double kTruncatedMean2 = 1.9070, kTruncatedMean1 = 0.9248;
constexpr double kScaleMemory = 20;  // maps: the covariance scales average about this many

// A probability cell as the filter reads it: NaN, inf and negatives are 0.
double clean(float p) { return std::isfinite(p) && p > 0 ? static_cast<double>(p) : 0.0; }

void check_option(bool ok, const std::string& what) {
  if (!ok) throw Error("tracker options: " + what);
}

// Systematic sampling of `count` cells of a map by their clean probabilities
// (total: their sum > 0), in one raster pass: fn(i, cell) for i = 0 .. count-1.
template <class Fn>
void systematic_cells(const Tensor& heatmap, double total, std::size_t count, std::mt19937_64& rng, Fn fn) {
  if (count == 0) return;
  const double step = total / static_cast<double>(count);
  double pointer = std::uniform_real_distribution<double>(0.0, 1.0)(rng) * step, acc = 0;
  std::size_t i = 0;
  const int64_t n = heatmap.size();
  for (int64_t cell = 0; cell < n && i < count; ++cell) {
    acc += clean(heatmap[cell]);
    while (i < count && pointer < acc) fn(i++, cell), pointer += step;
  }
  for (int64_t cell = n - 1; i < count && cell >= 0; --cell)  // rounding left some: the last cell with mass
    if (clean(heatmap[cell]) > 0)
      while (i < count) fn(i++, cell);
}

}  // namespace

namespace {

// TrackerOptions' numeric fields by name (set_tracker_option).
template <class T>
struct Field {
  const char* name;
  T TrackerOptions::*field;
};
constexpr Field<double> kRealFields[] = {
    {"floor", &TrackerOptions::floor},
    {"heading_sigma_deg", &TrackerOptions::heading_sigma_deg},
    {"heading_floor", &TrackerOptions::heading_floor},
    {"resample_fraction", &TrackerOptions::resample_fraction},
    {"accel_std", &TrackerOptions::accel_std},
    {"position_noise_m", &TrackerOptions::position_noise_m},
    {"init_speed_std", &TrackerOptions::init_speed_std},
    {"heading_rate_std_deg", &TrackerOptions::heading_rate_std_deg},
    {"yaw_accel_std_deg", &TrackerOptions::yaw_accel_std_deg},
    {"init_yaw_rate_std_deg", &TrackerOptions::init_yaw_rate_std_deg},
    {"manoeuvre_share", &TrackerOptions::manoeuvre_share},
    {"cruise_noise", &TrackerOptions::cruise_noise},
    {"manoeuvre_accel", &TrackerOptions::manoeuvre_accel},
    {"manoeuvre_rate", &TrackerOptions::manoeuvre_rate},
    {"pull_away_accel", &TrackerOptions::pull_away_accel},
    {"pull_away_rate", &TrackerOptions::pull_away_rate},
    {"odom_noise_m", &TrackerOptions::odom_noise_m},
    {"odom_noise_fraction", &TrackerOptions::odom_noise_fraction},
    {"odom_yaw_noise_deg", &TrackerOptions::odom_yaw_noise_deg},
    {"odom_yaw_noise_fraction", &TrackerOptions::odom_yaw_noise_fraction},
    {"estimate_radius_m", &TrackerOptions::estimate_radius_m},
    {"median_tolerance_m", &TrackerOptions::median_tolerance_m},
    {"reset_evidence", &TrackerOptions::reset_evidence},
    {"recovery_fast", &TrackerOptions::recovery_fast},
    {"recovery_slow", &TrackerOptions::recovery_slow},
    {"inject_max", &TrackerOptions::inject_max},
    {"inject_weight", &TrackerOptions::inject_weight},
    {"inject_speed_std", &TrackerOptions::inject_speed_std},
    {"fix_dof", &TrackerOptions::fix_dof},
    {"tracking_mass", &TrackerOptions::tracking_mass},
    {"tracking_std_m", &TrackerOptions::tracking_std_m},
    {"lost_mass", &TrackerOptions::lost_mass},
    {"lost_std_m", &TrackerOptions::lost_std_m},
};
constexpr Field<int> kIntFields[] = {
    {"particles", &TrackerOptions::particles},
    {"median_iterations", &TrackerOptions::median_iterations},
    {"reset_after", &TrackerOptions::reset_after},
    {"lost_after", &TrackerOptions::lost_after},
    {"disagree_after", &TrackerOptions::disagree_after},
    {"max_hypotheses", &TrackerOptions::max_hypotheses},
    {"fix_gate", &TrackerOptions::fix_gate},
};

}  // namespace

std::vector<std::string> tracker_option_names() {
  std::vector<std::string> names;
  for (const auto& f : kRealFields) names.emplace_back(f.name);
  for (const auto& f : kIntFields) names.emplace_back(f.name);
  for (const char* n : {"seed", "recovery", "motion", "estimate"}) names.emplace_back(n);
  return names;
}

void set_tracker_option(TrackerOptions& o, const std::string& name, const std::string& value) {
  auto bad = [&](const std::string& expected) {
    return Error("tracker option " + name + ": expected " + expected + ", got '" + value + "'");
  };
  // the whole text as a T (locale-independent), or throw
  auto parse = [&](auto v, const std::string& expected) {
    const auto [end, err] = std::from_chars(value.data(), value.data() + value.size(), v);
    if (err == std::errc::result_out_of_range)
      throw Error("tracker option " + name + ": " + value + " is out of range (" + expected + " of " +
                  std::to_string(sizeof v * 8) + " bits)");
    if (err != std::errc() || end != value.data() + value.size()) throw bad(expected);
    return v;
  };
  for (const auto& f : kRealFields)
    if (name == f.name) {
      const double v = parse(0.0, "a finite number");
      if (!std::isfinite(v)) throw bad("a finite number");
      return void(o.*f.field = v);
    }
  for (const auto& f : kIntFields)
    if (name == f.name) return void(o.*f.field = parse(0, "an integer"));
  if (name == "seed") return void(o.seed = parse(uint64_t{0}, "an integer >= 0"));
  if (name == "recovery") {
    if (value != "true" && value != "false") throw bad("true or false");
    return void(o.recovery = value == "true");
  }
  if (name == "motion") {
    if (value == "heading") return void(o.motion = TrackerOptions::Motion::Heading);
    if (value == "planar") return void(o.motion = TrackerOptions::Motion::Planar);
    if (value == "random-walk") return void(o.motion = TrackerOptions::Motion::RandomWalk);
    throw bad("heading, planar or random-walk");
  }
  if (name == "estimate") {
    if (value == "median") return void(o.estimate = TrackerOptions::Estimate::Median);
    if (value == "mode") return void(o.estimate = TrackerOptions::Estimate::Mode);
    throw bad("median or mode");
  }
  std::string known;
  for (const std::string& n : tracker_option_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("unknown tracker option '" + name + "' (known: " + known + ")");
}

const char* status_name(TrackStatus status) {
  switch (status) {
    case TrackStatus::Tracking: return "tracking";
    case TrackStatus::Uncertain: return "uncertain";
    case TrackStatus::Lost: return "lost";
  }
  return "lost";
}

PoseTracker::PoseTracker(const TrackerOptions& o) : options_(o), rng_(o.seed) {
  auto nonneg = [](double v) { return std::isfinite(v) && v >= 0; };
  check_option(o.particles >= 1 && o.particles <= 10'000'000,
               "particles " + std::to_string(o.particles) + " is not in [1, 10000000]");
  check_option(o.floor >= 0 && o.floor < 1, "floor " + std::to_string(o.floor) + " is not in [0, 1)");
  check_option(o.heading_floor >= 0 && o.heading_floor <= 1,
               "heading_floor " + std::to_string(o.heading_floor) + " is not in [0, 1]");
  check_option(std::isfinite(o.heading_sigma_deg) && o.heading_sigma_deg > 0,
               "heading_sigma_deg " + std::to_string(o.heading_sigma_deg) + " is not positive");
  check_option(o.resample_fraction >= 0 && o.resample_fraction <= 1,
               "resample_fraction " + std::to_string(o.resample_fraction) + " is not in [0, 1]");
  check_option(nonneg(o.accel_std) && nonneg(o.position_noise_m) && nonneg(o.init_speed_std) &&
                   nonneg(o.heading_rate_std_deg) && nonneg(o.yaw_accel_std_deg) &&
                   nonneg(o.init_yaw_rate_std_deg) && nonneg(o.odom_noise_m) && nonneg(o.odom_noise_fraction) &&
                   nonneg(o.odom_yaw_noise_deg) && nonneg(o.odom_yaw_noise_fraction),
               "noise levels must be finite and >= 0");
  check_option(o.manoeuvre_share >= 0 && o.manoeuvre_share <= 1 && o.cruise_noise >= 0 && o.cruise_noise <= 1,
               "manoeuvre_share and cruise_noise must be in [0, 1]");
  check_option(nonneg(o.manoeuvre_accel) && nonneg(o.manoeuvre_rate),
               "manoeuvre_accel and manoeuvre_rate must be finite and >= 0");
  check_option(nonneg(o.pull_away_accel) && nonneg(o.pull_away_rate),
               "pull_away_accel and pull_away_rate must be finite and >= 0");
  check_option(nonneg(o.reset_evidence), "reset_evidence " + std::to_string(o.reset_evidence) + " is not >= 0");
  check_option(std::isfinite(o.estimate_radius_m) && o.estimate_radius_m > 0,
               "estimate_radius_m " + std::to_string(o.estimate_radius_m) + " is not positive");
  check_option(o.median_iterations >= 1, "median_iterations " + std::to_string(o.median_iterations) + " is not >= 1");
  check_option(std::isfinite(o.median_tolerance_m) && o.median_tolerance_m > 0,
               "median_tolerance_m " + std::to_string(o.median_tolerance_m) + " is not positive");
  check_option(o.reset_after >= 0, "reset_after " + std::to_string(o.reset_after) + " is negative");
  auto unit_open = [](double v) { return v > 0 && v <= 1; };  // (0, 1], NaN fails
  check_option(unit_open(o.recovery_fast) && unit_open(o.recovery_slow),
               "recovery_fast and recovery_slow must be in (0, 1]");
  check_option(o.inject_max >= 0 && o.inject_max <= 1, "inject_max " + std::to_string(o.inject_max) + " is not in [0, 1]");
  check_option(unit_open(o.inject_weight), "inject_weight " + std::to_string(o.inject_weight) + " is not in (0, 1]");
  check_option(nonneg(o.inject_speed_std), "inject_speed_std " + std::to_string(o.inject_speed_std) + " is not >= 0");
  check_option(std::isfinite(o.fix_dof) && o.fix_dof > 0, "fix_dof " + std::to_string(o.fix_dof) + " is not positive");
  check_option(o.tracking_mass >= 0 && o.tracking_mass <= 1 && o.lost_mass >= 0 && o.lost_mass <= 1,
               "tracking_mass and lost_mass must be in [0, 1]");
  check_option(nonneg(o.tracking_std_m) && nonneg(o.lost_std_m), "tracking_std_m and lost_std_m must be >= 0");
  check_option(o.lost_after >= 1, "lost_after " + std::to_string(o.lost_after) + " is not >= 1");
  check_option(o.disagree_after >= 1, "disagree_after " + std::to_string(o.disagree_after) + " is not >= 1");
  check_option(o.fix_gate >= 0, "fix_gate " + std::to_string(o.fix_gate) + " is negative");
  check_option(o.max_hypotheses >= 1, "max_hypotheses " + std::to_string(o.max_hypotheses) + " is not >= 1");
  particles_.resize(static_cast<std::size_t>(o.particles));
  fresh_.assign(particles_.size(), 0);
  scratch_.reserve(particles_.size());
}

namespace {
// Refused before anything moves (kMaxStepS, tracking.hpp).
void check_step(double dt) {
  if (!(dt >= 0 && dt <= kMaxStepS))
    throw Error("tracker predict: time step " + number_text(dt) + " s is not in [0, 86400] (a day)");
}
}  // namespace

void PoseTracker::predict(double dt) {
  check_step(dt);
  if (!initialized_) return;
  odometry_carried_ = false;
  std::normal_distribution<double> n01(0.0, 1.0);
  const double walk = options_.position_noise_m * std::sqrt(dt);
  const double turn = options_.heading_rate_std_deg * dt;
  const double yaw_noise = options_.yaw_accel_std_deg * dt;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double A = options_.manoeuvre_accel, switch_p = 1 - std::exp(-options_.manoeuvre_rate * dt);
  const double pull_away_p = 1 - std::exp(-options_.pull_away_rate * dt);
  for (Particle& p : particles_) {
    const double h0 = p.heading_deg;
    const double scale = unit(rng_) < options_.manoeuvre_share ? 1.0 : options_.cruise_noise;
    if (options_.motion == TrackerOptions::Motion::Heading) {
      p.yaw_rate_dps += scale * yaw_noise * n01(rng_);
      p.heading_deg = wrap360(h0 + p.yaw_rate_dps * dt);
    } else {
      p.heading_deg = wrap360(h0 + turn * n01(rng_));
    }
    switch (options_.motion) {
      case TrackerOptions::Motion::Heading: {
        // speed = the velocity's component along the old heading (forward = (sin h, -cos h))
        const double a0 = h0 * kRadPerDeg, a1 = p.heading_deg * kRadPerDeg;
        if (unit(rng_) < switch_p) {
          const double u = unit(rng_);
          p.accel = u < 1.0 / 3 ? -A : u < 2.0 / 3 ? 0.0 : A;
        }
        const double v0 = p.vx * std::sin(a0) - p.vy * std::cos(a0);
        // a vehicle at a standstill pulls away again (see Motion model)
        if (pull_away_p > 0 && p.accel <= 0 && std::abs(v0) < kStandstillMps && unit(rng_) < pull_away_p)
          p.accel = options_.pull_away_accel;
        double speed = v0 + p.accel * dt + scale * options_.accel_std * dt * n01(rng_);
        if (p.accel < 0 && speed < 0) speed = 0, p.accel = 0;  // braking ends at a standstill
        const double mid = std::atan2(std::sin(a0) + std::sin(a1), std::cos(a0) + std::cos(a1));
        p.x += speed * dt * std::sin(mid);
        p.y -= speed * dt * std::cos(mid);
        p.vx = speed * std::sin(a1);
        p.vy = -speed * std::cos(a1);
        break;
      }
      case TrackerOptions::Motion::Planar: {
        const double ax = options_.accel_std * n01(rng_), ay = options_.accel_std * n01(rng_);
        p.x += p.vx * dt + 0.5 * ax * dt * dt;
        p.y += p.vy * dt + 0.5 * ay * dt * dt;
        p.vx += ax * dt;
        p.vy += ay * dt;
        break;
      }
      case TrackerOptions::Motion::RandomWalk:
        p.vx = p.vy = 0;
        break;
    }
    p.x += walk * n01(rng_);
    p.y += walk * n01(rng_);
  }
}

void PoseTracker::predict(double dt, const Odometry& odo) {
  check_step(dt);
  if (!(std::fabs(odo.forward_m) <= kMaxOdometryM && std::fabs(odo.right_m) <= kMaxOdometryM &&
        std::fabs(odo.yaw_deg) <= kMaxOdometryYawDeg))
    throw Error("tracker predict: odometry (" + number_text(odo.forward_m) + ", " + number_text(odo.right_m) +
                ", " + number_text(odo.yaw_deg) + ") is not within 1000 m and 360 deg a step");
  if (!initialized_) return;
  odometry_carried_ = true;
  std::normal_distribution<double> n01(0.0, 1.0);
  const double sigma_xy = options_.odom_noise_m + options_.odom_noise_fraction * std::hypot(odo.forward_m, odo.right_m);
  const double sigma_yaw = options_.odom_yaw_noise_deg + options_.odom_yaw_noise_fraction * std::fabs(odo.yaw_deg);
  for (Particle& p : particles_) {
    const double f = odo.forward_m + sigma_xy * n01(rng_), r = odo.right_m + sigma_xy * n01(rng_);
    // Heading h clockwise from up, y down: forward = (sin h, -cos h), right = (cos h, sin h).
    const double h = p.heading_deg * kRadPerDeg;
    const double dx = f * std::sin(h) + r * std::cos(h), dy = -f * std::cos(h) + r * std::sin(h);
    p.x += dx;
    p.y += dy;
    const double yaw = odo.yaw_deg + sigma_yaw * n01(rng_);
    if (dt > 0) p.vx = dx / dt, p.vy = dy / dt, p.yaw_rate_dps = yaw / dt;
    p.heading_deg = wrap360(p.heading_deg + yaw);
  }
}

void PoseTracker::update(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                         const HeadingConvention& conv) {
  if (heatmap.rank() != 3 || heatmap.dim(2) != 1 || heatmap.dim(0) < 1 || heatmap.dim(1) < 1)
    throw Error("tracker update: heatmap is " + shape_string(heatmap.shape()) + ", expected [N, M, 1]");
  if (orientation.rank() != 3 || orientation.dim(0) != heatmap.dim(0) || orientation.dim(1) != heatmap.dim(1) ||
      orientation.dim(2) != 2)
    throw Error("tracker update: orientation is " + shape_string(orientation.shape()) + ", expected [" +
                std::to_string(heatmap.dim(0)) + ", " + std::to_string(heatmap.dim(1)) + ", 2]");
  if (!std::isfinite(where.x0) || !std::isfinite(where.y0) || !std::isfinite(where.cell_m) || !(where.cell_m > 0))
    throw Error("tracker update: grid placement (" + std::to_string(where.x0) + ", " + std::to_string(where.y0) +
                ", cell " + std::to_string(where.cell_m) + " m) is not finite with a positive cell");
  if (!std::isfinite(conv.sign) || !std::isfinite(conv.offset_deg))
    throw Error("tracker update: heading convention is not finite");
  double total_p = 0, peak_p = -1;
  int64_t peak = 0;
  for (int64_t i = 0; i < heatmap.size(); ++i) {
    const double v = clean(heatmap[i]);
    total_p += v;
    if (v > peak_p) peak_p = v, peak = i;
  }
  last_reinit_ = false;
  std::fill(fresh_.begin(), fresh_.end(), 0);
  if (!(total_p > 0) || !std::isfinite(total_p)) return;  // no information in this map
  if (!initialized_) {
    initialize_from(heatmap, orientation, where, conv);
    return;
  }
  learn_scale(heatmap, orientation, where, conv, peak);

  const int64_t rows = heatmap.dim(0), cols = heatmap.dim(1);
  const double floor = options_.floor, hfloor = options_.heading_floor;
  const double sigma = options_.heading_sigma_deg * kRadPerDeg;
  const double kappa = 1.0 / (sigma * sigma);
  scratch_.assign(particles_.size(), floor);
  double evidence = 0;
  for (std::size_t k = 0; k < particles_.size(); ++k) {
    const Particle& p = particles_[k];
    const double c = std::floor((p.x - where.x0) / where.cell_m), r = std::floor((p.y - where.y0) / where.cell_m);
    if (!(c >= 0 && c < cols && r >= 0 && r < rows)) continue;
    const int64_t cell = static_cast<int64_t>(r) * cols + static_cast<int64_t>(c);
    const double q = clean(heatmap[cell]) * static_cast<double>(rows * cols) / total_p;  // 1 = uniform
    if (q == 0) continue;
    evidence += p.weight * q;
    const double field =
        conv.sign * std::atan2(orientation[cell * 2 + 1], orientation[cell * 2]) + conv.offset_deg * kRadPerDeg;
    const double h = (1 - hfloor) * std::exp(kappa * (std::cos(p.heading_deg * kRadPerDeg - field) - 1)) + hfloor;
    scratch_[k] = (1 - floor) * q * h + floor;
  }
  last_evidence_ = evidence;
  last_injected_ = 0;
  if (evidence < options_.reset_evidence) {
    ++low_evidence_run_;
    if (options_.reset_after > 0 && low_evidence_run_ >= options_.reset_after) {
      initialize_from(heatmap, orientation, where, conv);
      return;
    }
  } else {
    low_evidence_run_ = 0;
  }

  double total = 0;
  for (std::size_t k = 0; k < particles_.size(); ++k) total += particles_[k].weight * scratch_[k];
  if (!(total > 0) || !std::isfinite(total)) return;  // floor 0 and no particle on the map: keep the prior
  // Recovery: the share to re-draw from this map, from the fast / slow likelihood averages.
  double share = 0;
  if (options_.recovery) {
    if (slow_likelihood_ > 0) {
      fast_likelihood_ += options_.recovery_fast * (total - fast_likelihood_);
      slow_likelihood_ += options_.recovery_slow * (total - slow_likelihood_);
      share = std::min(options_.inject_max, std::max(0.0, 1.0 - fast_likelihood_ / slow_likelihood_));
    } else {
      fast_likelihood_ = slow_likelihood_ = total;
    }
    // A map that sees almost none of its mass on the cloud, whatever the averages say
    // (right after a wrong first map, or once a long miss has dragged the slow average down).
    if (evidence < options_.reset_evidence) share = options_.inject_max;
  }
  reweight(total);
  if (share * static_cast<double>(particles_.size()) >= 1) inject(heatmap, orientation, where, conv, total_p, share);
}

void PoseTracker::learn_scale(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                              const HeadingConvention& conv, int64_t peak) {
  // The prediction: the particles within 2 R of the main mode, their mean, covariance and heading.
  const double R = options_.estimate_radius_m;
  double mx0 = 0, my0 = 0;
  std::tie(mx0, my0) = main_mode();
  double w = 0, mx = 0, my = 0, hc = 0, hs = 0;
  auto near = [&](const Particle& p) {
    return (p.x - mx0) * (p.x - mx0) + (p.y - my0) * (p.y - my0) <= 4 * R * R;
  };
  for (const Particle& p : particles_)
    if (near(p)) {
      const double a = p.heading_deg * kRadPerDeg;
      w += p.weight, mx += p.weight * p.x, my += p.weight * p.y, hc += p.weight * std::cos(a),
          hs += p.weight * std::sin(a);
    }
  if (!(w > 0)) return;
  mx /= w, my /= w;
  const double mh = std::atan2(hs, hc);
  double pxx = 0, pxy = 0, pyy = 0, phh = 0;
  for (const Particle& p : particles_)
    if (near(p)) {
      const double dh = std::remainder(p.heading_deg * kRadPerDeg - mh, 2 * kPi);
      pxx += p.weight * (p.x - mx) * (p.x - mx), pxy += p.weight * (p.x - mx) * (p.y - my),
          pyy += p.weight * (p.y - my) * (p.y - my), phh += p.weight * dh * dh;
    }
  pxx /= w, pxy /= w, pyy /= w, phh /= w;
  // The map's peak and its spread within R (the likelihood the update takes, cells as steps).
  const int64_t rows = heatmap.dim(0), cols = heatmap.dim(1), pr = peak / cols, pc = peak % cols;
  // (the window's half-width in cells, at most the map's: a tiny cell_m must not overflow the cast)
  const int64_t k = static_cast<int64_t>(std::min(std::ceil(R / where.cell_m), static_cast<double>(std::max(rows, cols))));
  double m = 0, rxx = 0, rxy = 0, ryy = 0;
  for (int64_t r = std::max<int64_t>(0, pr - k); r <= std::min(rows - 1, pr + k); ++r)
    for (int64_t c = std::max<int64_t>(0, pc - k); c <= std::min(cols - 1, pc + k); ++c) {
      const double v = clean(heatmap[r * cols + c]), dx = (c - pc) * where.cell_m, dy = (r - pr) * where.cell_m;
      if (dx * dx + dy * dy > R * R) continue;
      m += v, rxx += v * dx * dx, rxy += v * dx * dy, ryy += v * dy * dy;
    }
  const double step = where.cell_m * where.cell_m / 12;
  rxx = rxx / m + step, rxy /= m, ryy = ryy / m + step;
  // Innovation: the peak against the prediction, under S = P + R.
  const double ex = where.x0 + (pc + 0.5) * where.cell_m - mx, ey = where.y0 + (pr + 0.5) * where.cell_m - my;
  const double sxx = pxx + rxx, sxy = pxy + rxy, syy = pyy + ryy, det = sxx * syy - sxy * sxy;
  if (!(det > 0)) return;
  const double nis = (syy * ex * ex - 2 * sxy * ex * ey + sxx * ey * ey) / det;
  if (!(nis <= kChiSquare2Dof99 * position_scale_)) return;  // outside the gate: not this track's evidence
  const double rate = 1.0 / std::min(++scale_count_ + 1.0, kScaleMemory);
  position_scale_ += rate * (nis / kTruncatedMean2 - position_scale_);
  // The field's heading there: its error variance over heading_sigma^2, once the prediction's is taken off.
  const double field = conv.sign * std::atan2(orientation[peak * 2 + 1], orientation[peak * 2]) +
                       conv.offset_deg * kRadPerDeg;
  const double dh = std::remainder(field - mh, 2 * kPi), sigma2 = std::pow(options_.heading_sigma_deg * kRadPerDeg, 2);
  if (dh * dh <= kChiSquare1Dof99 * (phh + std::max(heading_noise_scale_, 0.01) * sigma2))
    heading_noise_scale_ += rate * ((dh * dh / kTruncatedMean1 - phh) / sigma2 - heading_noise_scale_);
}

void PoseTracker::update_fix(double x, double y, double sigma) {
  if (!std::isfinite(x) || !std::isfinite(y))
    throw Error("tracker fix: position (" + std::to_string(x) + ", " + std::to_string(y) + ") is not finite");
  if (!std::isfinite(sigma) || sigma < 0)
    throw Error("tracker fix: sigma " + std::to_string(sigma) + " m is not finite and >= 0");
  if (!initialized_ || sigma == 0) return;  // no track yet, or an unknown accuracy
  // Does the fix fall inside the predicted cloud's 99 % ellipse (its covariance + sigma^2 I)?
  double mx = 0, my = 0, cxx = 0, cxy = 0, cyy = 0;
  for (const Particle& p : particles_) mx += p.weight * p.x, my += p.weight * p.y;
  for (const Particle& p : particles_)
    cxx += p.weight * (p.x - mx) * (p.x - mx), cxy += p.weight * (p.x - mx) * (p.y - my),
        cyy += p.weight * (p.y - my) * (p.y - my);
  cxx += sigma * sigma, cyy += sigma * sigma;
  const double ex = x - mx, ey = y - my;
  const double d2 = (cyy * ex * ex - 2 * cxy * ex * ey + cxx * ey * ey) / (cxx * cyy - cxy * cxy);
  fix_disagreements_ = d2 > kChiSquare2Dof99 ? fix_disagreements_ + 1 : 0;
  // the first fix_gate fixes in a row outside the prediction are taken for outliers
  if (odometry_carried_ && fix_disagreements_ >= 1 && fix_disagreements_ <= options_.fix_gate) return;
  const double nu = options_.fix_dof, scale = 1.0 / (nu * sigma * sigma), power = -(nu + 2) / 2;
  const std::size_t n = particles_.size();
  scratch_.resize(n);
  // The particles the last map re-drew are not weighed by this fix (see GNSS fix): they get the
  // cloud's mean likelihood, which keeps their weight relative to the cloud.
  double total = 0, cloud = 0;
  for (std::size_t k = 0; k < n; ++k) {
    if (fresh_[k]) continue;
    const Particle& p = particles_[k];
    const double d2 = (p.x - x) * (p.x - x) + (p.y - y) * (p.y - y);
    scratch_[k] = std::pow(1 + d2 * scale, power);
    total += p.weight * scratch_[k], cloud += p.weight;
  }
  if (!(total > 0) || !std::isfinite(total)) return;  // underflow only beyond ~1e70 sigmas: keep the prior
  for (std::size_t k = 0; k < n; ++k)
    if (fresh_[k]) scratch_[k] = total / cloud, fresh_[k] = 0;
  reweight(total / cloud);
}

void PoseTracker::reweight(double total) {
  double sum_sq = 0;
  for (std::size_t k = 0; k < particles_.size(); ++k) {
    Particle& p = particles_[k];
    p.weight = p.weight * scratch_[k] / total;
    sum_sq += p.weight * p.weight;
  }
  last_ess_ = 1.0 / sum_sq;
  if (last_ess_ < options_.resample_fraction * static_cast<double>(particles_.size())) resample();
}

void PoseTracker::place_in_cell(Particle& p, int64_t cell, const Tensor& orientation, const GridPlacement& where,
                                const HeadingConvention& conv) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> n01(0.0, 1.0);
  const int64_t cols = orientation.dim(1), r = cell / cols, c = cell % cols;
  p.x = where.x0 + (static_cast<double>(c) + unit(rng_)) * where.cell_m;
  p.y = where.y0 + (static_cast<double>(r) + unit(rng_)) * where.cell_m;
  const double field =
      conv.sign * std::atan2(orientation[cell * 2 + 1], orientation[cell * 2]) / kRadPerDeg + conv.offset_deg;
  p.heading_deg = wrap360(field + options_.heading_sigma_deg * n01(rng_));
}

void PoseTracker::inject(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                         const HeadingConvention& conv, double total_p, double share) {
  resample();  // equal weights, so that the replaced particles are a fair sample of the cloud
  const std::size_t n = particles_.size();
  const std::size_t count = std::min(n, static_cast<std::size_t>(share * static_cast<double>(n)));
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double stride = static_cast<double>(n) / static_cast<double>(count), offset = unit(rng_) * stride;
  const double w = options_.inject_weight / static_cast<double>(n);
  systematic_cells(heatmap, total_p, count, rng_, [&](std::size_t i, int64_t cell) {
    Particle& p = particles_[std::min(n - 1, static_cast<std::size_t>(offset + static_cast<double>(i) * stride))];
    const double speed = options_.motion == TrackerOptions::Motion::RandomWalk
                             ? 0.0
                             : std::hypot(p.vx, p.vy) + options_.inject_speed_std * n01(rng_);
    place_in_cell(p, cell, orientation, where, conv);
    const double a = p.heading_deg * kRadPerDeg;
    p.vx = speed * std::sin(a);
    p.vy = -speed * std::cos(a);
    p.yaw_rate_dps += options_.init_yaw_rate_std_deg * n01(rng_);
    p.weight = w;
    fresh_[static_cast<std::size_t>(&p - particles_.data())] = 1;
  });
  double sum = 0;
  for (const Particle& p : particles_) sum += p.weight;
  for (Particle& p : particles_) p.weight /= sum;
  last_injected_ = static_cast<double>(count) / static_cast<double>(n);
}

void PoseTracker::initialize_from(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                                  const HeadingConvention& conv) {
  double total_p = 0;
  for (int64_t i = 0; i < heatmap.size(); ++i) total_p += clean(heatmap[i]);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double w = 1.0 / static_cast<double>(particles_.size());
  systematic_cells(heatmap, total_p, particles_.size(), rng_, [&](std::size_t i, int64_t cell) {
    Particle& p = particles_[i];
    place_in_cell(p, cell, orientation, where, conv);
    p.vx = options_.init_speed_std * n01(rng_);
    p.vy = options_.init_speed_std * n01(rng_);
    p.yaw_rate_dps = options_.init_yaw_rate_std_deg * n01(rng_);
    p.accel = 0;
    p.weight = w;
  });
  initialized_ = true;
  last_reinit_ = true;
  last_ess_ = static_cast<double>(particles_.size());
  last_evidence_ = 1;
  last_injected_ = 0;
  low_evidence_run_ = 0;
  fix_disagreements_ = 0;
  fast_likelihood_ = slow_likelihood_ = 0;
}

void PoseTracker::resample() {
  // Systematic resampling: one uniform offset, N evenly spaced pointers.
  const std::size_t n = particles_.size();
  std::vector<Particle>& next = spare_;
  next.clear();
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double step = 1.0 / static_cast<double>(n);
  double pointer = unit(rng_) * step, acc = particles_[0].weight;
  std::size_t k = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (pointer > acc && k + 1 < n) acc += particles_[++k].weight;
    next.push_back(particles_[k]);
    next.back().weight = step;
    pointer += step;
  }
  particles_.swap(next);
}

std::pair<double, double> PoseTracker::main_mode(std::unordered_map<uint64_t, double>* cells_out) const {
  // Weight per cell of side R, the heaviest 3 x 3 block, its weighted mean, two mean-shift steps.
  const double R = options_.estimate_radius_m;
  auto cell_of = [R](double v) { return cell_index(v, R); };
  std::unordered_map<uint64_t, double> local;
  std::unordered_map<uint64_t, double>& cells = cells_out ? *cells_out : local;
  cells.reserve(particles_.size());
  std::vector<std::pair<int64_t, int64_t>> occupied;  // in the order of their first particle
  for (const Particle& p : particles_) {
    const int64_t i = cell_of(p.x), j = cell_of(p.y);
    auto [it, added] = cells.emplace(key(i, j), 0.0);
    it->second += p.weight;
    if (added) occupied.emplace_back(i, j);
  }
  double best = -1;
  int64_t bi = 0, bj = 0;
  for (const auto& [i, j] : occupied) {
    double block = 0;
    for (int64_t di = -1; di <= 1; ++di)
      for (int64_t dj = -1; dj <= 1; ++dj) {
        const auto it = cells.find(key(i + di, j + dj));
        if (it != cells.end()) block += it->second;
      }
    if (block > best) best = block, bi = i, bj = j;
  }
  double cx = 0, cy = 0, w = 0;
  for (const Particle& p : particles_)
    if (std::llabs(cell_of(p.x) - bi) <= 1 && std::llabs(cell_of(p.y) - bj) <= 1)
      cx += p.weight * p.x, cy += p.weight * p.y, w += p.weight;
  cx /= w, cy /= w;
  for (int step = 0; step < 2; ++step) {
    double nx = 0, ny = 0, nw = 0;
    for (const Particle& p : particles_)
      if ((p.x - cx) * (p.x - cx) + (p.y - cy) * (p.y - cy) <= R * R)
        nx += p.weight * p.x, ny += p.weight * p.y, nw += p.weight;
    if (!(nw > 0)) break;  // the window lost every particle: keep the block's mean
    cx = nx / nw, cy = ny / nw;
  }
  return {cx, cy};
}

TrackState PoseTracker::state() const {
  TrackState s;
  s.initialized = initialized_;
  if (!initialized_) return s;
  double sc = 0, ss = 0;
  for (const Particle& p : particles_) {
    s.mean_x += p.weight * p.x;
    s.mean_y += p.weight * p.y;
    s.vx += p.weight * p.vx;
    s.vy += p.weight * p.vy;
    sc += p.weight * std::cos(p.heading_deg * kRadPerDeg);
    ss += p.weight * std::sin(p.heading_deg * kRadPerDeg);
  }
  const double resultant = std::min(1.0, std::hypot(sc, ss));
  s.heading_std_deg = resultant > 0 ? std::sqrt(-2.0 * std::log(resultant)) / kRadPerDeg : 180.0;

  const double R = options_.estimate_radius_m;
  auto cell_of = [R](double v) { return cell_index(v, R); };
  std::unordered_map<uint64_t, double> cells;
  double cx = 0, cy = 0;
  std::tie(cx, cy) = main_mode(&cells);
  auto within = [&](const Particle& p) { return (p.x - cx) * (p.x - cx) + (p.y - cy) * (p.y - cy) <= R * R; };
  if (options_.estimate == TrackerOptions::Estimate::Median) {
    // The weighted geometric median (see TrackState): Weiszfeld's iteration from the main mode. Each
    // step is the mean of the particles weighed by w / distance; it descends sum w |p - (x, y)|.
    for (int it = 0; it < options_.median_iterations; ++it) {
      double nx = 0, ny = 0, nw = 0;
      for (const Particle& p : particles_) {
        const double dx = p.x - cx, dy = p.y - cy;
        const double a = p.weight / std::max(1e-3, std::sqrt(dx * dx + dy * dy));
        nx += a * p.x, ny += a * p.y, nw += a;
      }
      if (!(nw > 0)) break;
      const double step = std::hypot(nx / nw - cx, ny / nw - cy);
      cx = nx / nw, cy = ny / nw;
      if (step < options_.median_tolerance_m) break;
    }
  }
  double hc = 0, hs = 0;  // the weight and heading of the particles within the radius of the estimate
  for (const Particle& p : particles_)
    if (within(p)) {
      s.mass += p.weight;
      hc += p.weight * std::cos(p.heading_deg * kRadPerDeg), hs += p.weight * std::sin(p.heading_deg * kRadPerDeg);
    }
  s.x = cx, s.y = cy;
  s.heading_deg = wrap360((s.mass > 0 ? std::atan2(hs, hc) : std::atan2(ss, sc)) / kRadPerDeg);
  double var = 0;
  for (const Particle& p : particles_) var += p.weight * ((p.x - s.x) * (p.x - s.x) + (p.y - s.y) * (p.y - s.y));
  s.std_m = std::sqrt(var);
  s.effective_particles = last_ess_;
  s.evidence = last_evidence_;
  s.reinitialized = last_reinit_;
  s.injected = last_injected_;

  // Hypotheses: the connected groups of occupied cells (8-neighbours), by a flood fill.
  std::unordered_map<uint64_t, int> group_of_cell;
  group_of_cell.reserve(cells.size());
  std::vector<std::pair<int64_t, int64_t>> stack;
  int groups = 0;
  for (const Particle& p : particles_) {
    const int64_t i0 = cell_of(p.x), j0 = cell_of(p.y);
    if (!group_of_cell.emplace(key(i0, j0), groups).second) continue;
    stack.assign(1, {i0, j0});
    while (!stack.empty()) {
      const auto [i, j] = stack.back();
      stack.pop_back();
      for (int64_t di = -1; di <= 1; ++di)
        for (int64_t dj = -1; dj <= 1; ++dj)
          if (cells.count(key(i + di, j + dj)) && group_of_cell.emplace(key(i + di, j + dj), groups).second)
            stack.push_back({i + di, j + dj});
    }
    ++groups;
  }
  struct Sums {
    double w = 0, x = 0, y = 0, c = 0, s = 0;
  };
  std::vector<Sums> sums(static_cast<std::size_t>(groups));
  std::vector<int> group(particles_.size());
  std::size_t nearest = 0;  // the particle nearest the estimate: its group is the estimate's
  double nearest_d2 = 1e300;
  for (std::size_t k = 0; k < particles_.size(); ++k) {
    const Particle& p = particles_[k];
    group[k] = group_of_cell.at(key(cell_of(p.x), cell_of(p.y)));
    Sums& g = sums[static_cast<std::size_t>(group[k])];
    const double a = p.heading_deg * kRadPerDeg;
    g.w += p.weight, g.x += p.weight * p.x, g.y += p.weight * p.y, g.c += p.weight * std::cos(a),
        g.s += p.weight * std::sin(a);
    const double d2 = (p.x - s.x) * (p.x - s.x) + (p.y - s.y) * (p.y - s.y);
    if (p.weight > 0 && d2 < nearest_d2) nearest_d2 = d2, nearest = k;
  }
  std::vector<int> order(static_cast<std::size_t>(groups));
  for (int g = 0; g < groups; ++g) order[static_cast<std::size_t>(g)] = g;
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return sums[static_cast<std::size_t>(a)].w > sums[static_cast<std::size_t>(b)].w;
  });
  // (a group of weightless particles, with floor 0, is no hypothesis)
  while (!order.empty() && !(sums[static_cast<std::size_t>(order.back())].w > 0)) order.pop_back();
  order.resize(std::min<std::size_t>(order.size(), static_cast<std::size_t>(options_.max_hypotheses)));
  const int own = group[nearest];
  std::vector<int> slot(static_cast<std::size_t>(groups), -1);  // group -> index in s.hypotheses
  for (std::size_t h = 0; h < order.size(); ++h) {
    const Sums& g = sums[static_cast<std::size_t>(order[h])];
    Hypothesis hy;
    hy.weight = g.w;
    hy.x = g.x / g.w, hy.y = g.y / g.w;
    hy.heading_deg = wrap360(std::atan2(g.s, g.c) / kRadPerDeg);
    s.hypotheses.push_back(hy);
    slot[static_cast<std::size_t>(order[h])] = static_cast<int>(h);
    if (order[h] == own) s.hypothesis = static_cast<int>(h);
  }
  // Second moments: each hypothesis about its mean, the estimate's group about the estimate.
  auto add_moment = [](std::array<double, 9>& c, double w, double dx, double dy, double dh) {
    const double d[3] = {dx, dy, dh};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) c[static_cast<std::size_t>(i * 3 + j)] += w * d[i] * d[j];
  };
  auto heading_offset = [](double h, double about) {  // radians in [-pi, pi]
    return std::remainder(h - about, 360.0) * kRadPerDeg;
  };
  for (std::size_t k = 0; k < particles_.size(); ++k) {
    const Particle& p = particles_[k];
    const int h = slot[static_cast<std::size_t>(group[k])];
    if (h >= 0) {
      Hypothesis& hy = s.hypotheses[static_cast<std::size_t>(h)];
      add_moment(hy.covariance, p.weight, p.x - hy.x, p.y - hy.y, heading_offset(p.heading_deg, hy.heading_deg));
    }
    if (group[k] == own)
      add_moment(s.covariance, p.weight, p.x - s.x, p.y - s.y, heading_offset(p.heading_deg, s.heading_deg));
  }
  // The particles' spread, scaled by what the innovations say of it (see Covariance).
  const double heading_scale = (1 + std::max(0.0, heading_noise_scale_)) / 2;
  const double d[3] = {std::sqrt(position_scale_), std::sqrt(position_scale_), std::sqrt(heading_scale)};
  auto finish = [&d](std::array<double, 9>& c, double weight) {
    for (std::size_t i = 0; i < 9; ++i) c[i] *= d[i / 3] * d[i % 3] / weight;
  };
  for (Hypothesis& hy : s.hypotheses) finish(hy.covariance, hy.weight);
  finish(s.covariance, sums[static_cast<std::size_t>(own)].w);

  const double position_std = std::sqrt(s.covariance[0] + s.covariance[4]);
  const bool consistent = s.hypothesis == 0 && s.hypotheses[0].weight >= options_.tracking_mass &&
                          position_std <= options_.tracking_std_m && low_evidence_run_ < options_.disagree_after &&
                          fix_disagreements_ < options_.disagree_after;
  if (s.mass < options_.lost_mass || s.std_m > options_.lost_std_m || low_evidence_run_ >= options_.lost_after)
    s.status = TrackStatus::Lost;
  else if (!consistent)
    s.status = TrackStatus::Uncertain;
  else
    s.status = TrackStatus::Tracking;
  return s;
}

}  // namespace ccvpe

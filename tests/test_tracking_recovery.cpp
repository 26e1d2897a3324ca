// PoseTracker's recovery (sensor resetting), GNSS fix measurement and status
// (issue 17), on scripted scenes and on short synthetic drives of
// tools/synthetic_drive.hpp (the generator of ccvpe-track-bench). Each
// figure is also checked with the filter before issue 17 (recovery off,
// accel_std 0.8, no fixes), which misses it, so the bounds are known to be
// able to fail.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/tracking.hpp"
#include "synthetic_drive.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;

namespace {

constexpr int kCells = 256;
constexpr double kCropM = 72.5, kCellM = kCropM / kCells;

GridPlacement crop_at(double x, double y) { return GridPlacement{x - kCropM / 2, y - kCropM / 2, kCellM}; }

// One frame of a scripted scene: the truth, and the blobs of its map (a crop centred on the truth).
struct Scene {
  double x, y, heading_deg;
  std::vector<sim::Blob> blobs;
};

// East at 10 m/s from x = 100 with a good map (a 1 m blob at the truth, heading 90) each frame, except
// frames [blank_from, blank_to] without a map (blank heatmaps, ignored) and frame `wrong` whose map is one
// sharp blob `ahead_m` ahead of the truth with heading `wrong_heading_deg`.
std::vector<Scene> east_drive(int frames, int blank_from, int blank_to, int wrong, double ahead_m,
                              double wrong_heading_deg) {
  std::vector<Scene> scenes;
  for (int k = 0; k < frames; ++k) {
    const double x = 100 + 10.0 * k;
    Scene s{x, 50, 90, {sim::Blob{x, 50, 1.0, 90}}};
    if (k >= blank_from && k <= blank_to) s.blobs.clear();
    if (k == wrong) s.blobs = {sim::Blob{x + ahead_m, 50, 1.0, wrong_heading_deg}};
    scenes.push_back(s);
  }
  return scenes;
}

// Errors of the estimate per frame (1 s apart), with fixes at the truth + fix_offset when fix_sigma > 0.
std::vector<double> run(const std::vector<Scene>& scenes, const TrackerOptions& o, std::vector<TrackStatus>* status = nullptr,
                        double fix_sigma = 0, const std::vector<double>& fix_offset_x = {}) {
  PoseTracker t(o);
  std::vector<double> errors;
  Tensor h, ori;
  for (std::size_t k = 0; k < scenes.size(); ++k) {
    const Scene& s = scenes[k];
    const GridPlacement g = crop_at(s.x, s.y);
    sim::draw_blobs(s.blobs, g, kCells, h, ori);
    if (k > 0) t.predict(1.0);
    t.update(h, ori, g, sim::kConvention);
    if (fix_sigma > 0) t.update_fix(s.x + (k < fix_offset_x.size() ? fix_offset_x[k] : 0.0), s.y, fix_sigma);
    const TrackState st = t.state();
    errors.push_back(std::hypot(st.x - s.x, st.y - s.y));
    if (status) status->push_back(st.status);
  }
  return errors;
}

// East at 10 m/s for frames 0-11 (good maps); frames 12-14 wrong maps (a blob 20 m north of the truth,
// heading random) while the vehicle brakes at 3.3 m/s^2 to a stop; from frame 15 parked, with good maps
// and, every third frame, an ambiguous one (a second blob 14 m ahead of the truth, as the cloud coasts).
std::vector<Scene> braking_behind_wrong_maps() {
  std::vector<Scene> out;
  double x = 100, v = 10;
  for (int k = 0; k < 30; ++k) {
    if (k > 0) {
      const double a = k >= 12 && k <= 15 ? -10.0 / 3 : 0;
      const double v1 = std::max(0.0, v + a);
      x += 0.5 * (v + v1);
      v = v1;
    }
    Scene s{x, 50, 90, {}};
    const sim::Blob truth{x, 50, 1.0, 90};
    if (k >= 12 && k <= 14)
      s.blobs = {sim::Blob{x, 30, 1.0, 200}};
    else if (k >= 15 && k % 3 == 0)
      s.blobs = {truth, sim::Blob{x + 14, 50, 1.0, 90}};
    else
      s.blobs = {truth};
    out.push_back(s);
  }
  return out;
}

TrackerOptions before_issue_17() {
  TrackerOptions o;
  o.recovery = false;
  o.accel_std = 0.8;
  o.heading_sigma_deg = 15;  // the default before the maps' headings were weighed at 10 deg
  o.reset_after = 5;
  o.manoeuvre_share = o.cruise_noise = 1;  // one white-noise motion model
  o.manoeuvre_accel = 0;
  o.pull_away_rate = 0;  // no pull-aways from a standstill
  o.estimate = TrackerOptions::Estimate::Mode;  // the point estimate before the geometric median
  return o;
}

}  // namespace

TEST_CASE("tracking recovery: back on the maps within two good frames after a run of wrong maps", "[tracking]") {
  const std::vector<Scene> scenes = braking_behind_wrong_maps();
  const std::vector<double> with = run(scenes, TrackerOptions{}), without = run(scenes, before_issue_17());
  std::string trace;
  for (int k = 10; k < 30; ++k) trace += " " + std::to_string(k) + ": " + std::to_string(with[k]) + "/" + std::to_string(without[k]);
  INFO("errors with / without recovery:" << trace);
  for (int k = 2; k < 12; ++k) CHECK(with[k] < 1.0);
  // The cloud coasts on at 10 m/s through the wrong maps: some metres off at the first good map (15).
  CHECK(without[15] > 5.0);
  // With recovery the track is back by the second good map after the run, and stays.
  for (int k = 17; k < 30; ++k) CHECK(with[k] < 1.5);
  // Without, the ambiguous frames keep resetting the vote: still far off frames later.
  CHECK(*std::max_element(without.begin() + 17, without.end()) > 5.0);
}

TEST_CASE("tracking recovery: a 50 m GNSS jump does not drag the track", "[tracking]") {
  // Parked at (100, 50) with good maps; fixes at the truth, except frames 10-19, 50 m east.
  std::vector<Scene> scenes(30, Scene{100, 50, 90, {sim::Blob{100, 50, 1.0, 90}}});
  std::vector<double> offset(30, 0.0);
  for (int k = 10; k < 20; ++k) offset[k] = 50;
  TrackerOptions o;
  o.motion = TrackerOptions::Motion::RandomWalk;
  std::vector<TrackStatus> status;
  const std::vector<double> heavy = run(scenes, o, &status, 6.0, offset);
  for (int k = 10; k < 20; ++k) CHECK(heavy[k] < 0.5);
  CHECK(status[10] == TrackStatus::Tracking);  // one fix outside the prediction is an outlier
  CHECK(status[11] != TrackStatus::Tracking);  // two in a row: the fixes disagree with the track
  for (int k = 20; k < 30; ++k) CHECK(status[k] == TrackStatus::Tracking);
  // The same fix with a near-Gaussian tail (fix_dof 1e6): the first jumped fix is gated out, the
  // second in a row is weighed and pulls the estimate towards the jump.
  o.fix_dof = 1e6;
  const std::vector<double> gaussian = run(scenes, o, nullptr, 6.0, offset);
  CHECK(gaussian[10] < 0.5);
  CHECK(*std::max_element(gaussian.begin() + 11, gaussian.begin() + 20) > 1.0);
}

TEST_CASE("tracking recovery: status goes tracking, uncertain or lost, and back", "[tracking]") {
  const std::vector<Scene> scenes = braking_behind_wrong_maps();
  std::vector<TrackStatus> s;
  run(scenes, TrackerOptions{}, &s);
  for (int k = 2; k < 12; ++k) CHECK(status_name(s[k]) == std::string("tracking"));
  CHECK(s[12] == TrackStatus::Tracking);  // the first wrong map (evidence under reset_evidence): one is allowed
  CHECK(s[13] != TrackStatus::Tracking);  // the second in a row (disagree_after = 2)
  CHECK(s[14] == TrackStatus::Lost);       // the third (lost_after = 3)
  CHECK(s[29] == TrackStatus::Tracking);
  CHECK(std::string(status_name(TrackStatus::Uncertain)) == "uncertain");
  PoseTracker t;
  CHECK(t.state().status == TrackStatus::Lost);  // before the first map
}

TEST_CASE("tracking recovery: a short drive of issue 17 stays within bounds that the old filter misses",
          "[tracking]") {
  // 8 seeds x 80 frames of the benchmark's issue regime (20 % wrong, 15 % ambiguous maps, 6 m GNSS),
  // on 256-cell maps; the first 10 frames not counted. Bounds: max under 12 m, at most 2 % of frames over
  // 5 m, the truth within 2 std_m in 95 % of frames (7.99 m, 0.54 %, 100 %); the old filter over 20 m
  // (74.8 m; 3.75 % of frames over 5 m); with the drive's odometry (predict(dt, odometry)) max under 5 m
  // (3.16 m; 7.99 m without it).
  sim::DriveParams p;
  p.frames = 80;
  p.grid = kCells;
  struct Result {
    std::vector<double> errors;
    int covered = 0;
  };
  auto drive = [&](const TrackerOptions& options, bool fix, bool odometry = false) {
    Result r;
    Tensor h, ori;
    for (uint64_t seed = 1; seed <= 8; ++seed) {
      const sim::SyntheticDrive d(p, seed);
      TrackerOptions o = options;
      o.seed = seed;
      PoseTracker t(o);
      for (int k = 0; k < p.frames; ++k) {
        const sim::DriveFrame& f = d.frames()[static_cast<std::size_t>(k)];
        d.draw(k, h, ori);
        if (k > 0 && odometry)
          t.predict(p.dt_s, d.odometry(k));
        else if (k > 0)
          t.predict(p.dt_s);
        t.update(h, ori, f.grid, sim::kConvention);
        if (fix) t.update_fix(f.fix_x, f.fix_y, p.gnss_sigma_m);
        const TrackState s = t.state();
        if (k < 10) continue;
        const double e = std::hypot(s.x - f.x, s.y - f.y);
        r.errors.push_back(e);
        r.covered += e <= 2 * s.std_m;
      }
    }
    return r;
  };
  auto over = [](const Result& r, double m) {
    return static_cast<double>(std::count_if(r.errors.begin(), r.errors.end(), [m](double e) { return e > m; })) /
           static_cast<double>(r.errors.size());
  };
  const Result now = drive(TrackerOptions{}, true), old = drive(before_issue_17(), false);
  const Result odo = drive(TrackerOptions{}, true, true);
  const double now_max = *std::max_element(now.errors.begin(), now.errors.end());
  const double old_max = *std::max_element(old.errors.begin(), old.errors.end());
  const double odo_max = *std::max_element(odo.errors.begin(), odo.errors.end());
  INFO("with recovery and fixes: max " << now_max << " m, " << 100 * over(now, 5) << " % over 5 m, truth within 2 std_m "
                                       << 100.0 * now.covered / now.errors.size() << " %; old filter: max " << old_max
                                       << " m, " << 100 * over(old, 5) << " % over 5 m; with odometry: max " << odo_max
                                       << " m, " << 100 * over(odo, 2) << " % over 2 m");
  CHECK(now_max < 12.0);
  CHECK(over(now, 5) <= 0.02);
  CHECK(now.covered >= 0.95 * now.errors.size());
  CHECK(old_max > 20.0);
  CHECK(odo_max < 5.0);
}

TEST_CASE("tracking recovery: a fix where the crop's false blob lies does not carry the track there", "[tracking]") {
  // Parked at (100, 50) with good maps and fixes at the truth (sigma 6 m); at frame 10 a wrong map
  // (a blob 20 m north, heading off) and a GNSS outlier at that blob, as when the crop cut around a
  // bad fix shows a false blob near its centre. The map re-draws particles there; a fix that weighed
  // them would multiply them by ~100 against the cloud 20 m away and move the estimate (before:
  // 20 m off at frame 10).
  std::vector<Scene> scenes(20, Scene{100, 50, 90, {sim::Blob{100, 50, 1.0, 90}}});
  scenes[10].blobs = {sim::Blob{100, 30, 1.0, 200}};
  std::vector<double> offset_y(20, 0.0);
  offset_y[10] = -20;
  PoseTracker t;
  Tensor h, ori;
  std::vector<double> errors;
  for (std::size_t k = 0; k < scenes.size(); ++k) {
    const GridPlacement g = crop_at(scenes[k].x, scenes[k].y);
    sim::draw_blobs(scenes[k].blobs, g, kCells, h, ori);
    if (k > 0) t.predict(1.0);
    t.update(h, ori, g, sim::kConvention);
    t.update_fix(scenes[k].x, scenes[k].y + offset_y[k], 6.0);
    errors.push_back(std::hypot(t.state().x - scenes[k].x, t.state().y - scenes[k].y));
  }
  std::string trace;
  for (int k = 8; k < 14; ++k) trace += " " + std::to_string(k) + ": " + std::to_string(errors[k]);
  INFO("errors:" << trace);
  for (int k = 2; k < 20; ++k) CHECK(errors[k] < 1.0);
}

TEST_CASE("tracking recovery: a false blob in the coasting cloud's tail does not carry the estimate", "[tracking]") {
  // East at 10 m/s with good maps for frames 0-11; frames 12-15 without a map (blank heatmaps, ignored),
  // so the cloud coasts and spreads along the road (held accelerations); frame 16 a wrong map: one sharp
  // blob 12 m ahead of the truth, its heading 110 deg off, in the cloud's tail; good maps from frame 17.
  // The blob takes a minority of the weight into one compact block, which the main mode (the estimate
  // before) jumps to, 11.7-12.0 m off (tracker seeds 1-3); the geometric median stays with the
  // majority (0.7-1.9 m).
  const std::vector<Scene> scenes = east_drive(22, 12, 15, 16, 12, 200);
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    TrackerOptions median, mode;
    median.seed = mode.seed = seed;
    mode.estimate = TrackerOptions::Estimate::Mode;
    std::vector<TrackStatus> status;
    const std::vector<double> e = run(scenes, median, &status), old = run(scenes, mode);
    std::string trace;
    for (int k = 10; k < 22; ++k) trace += " " + std::to_string(k) + ": " + std::to_string(e[k]) + "/" + std::to_string(old[k]);
    INFO("seed " << seed << ", errors, median / main mode:" << trace);
    for (int k = 2; k < 12; ++k) CHECK(e[k] < 1.0);
    CHECK(e[16] < 3.0);
    CHECK(old[16] > 8.0);
    CHECK(status[16] != TrackStatus::Tracking);  // the posterior is split: the status says so
    for (int k = 17; k < 22; ++k) CHECK(e[k] < 1.5);
  }
}

TEST_CASE("tracking recovery: bad fixes are errors, sigma 0 is ignored", "[tracking]") {
  PoseTracker t;
  CHECK_THROWS_WITH(t.update_fix(NAN, 0, 5), Contains("tracker fix: position"));
  CHECK_THROWS_WITH(t.update_fix(0, INFINITY, 5), Contains("not finite"));
  CHECK_THROWS_WITH(t.update_fix(0, 0, -1), Contains("sigma -1"));
  CHECK_THROWS_WITH(t.update_fix(0, 0, NAN), Contains("sigma nan"));
  t.update_fix(0, 0, 5);  // before the first map: nothing to weigh
  CHECK_FALSE(t.initialized());
  Tensor h, ori;
  const GridPlacement g = crop_at(100, 50);
  sim::draw_blobs({sim::Blob{100, 50, 1.0, 90}}, g, kCells, h, ori);
  t.update(h, ori, g, sim::kConvention);
  const std::vector<Particle> before = t.particles();
  t.update_fix(130, 50, 0);  // sigma 0: accuracy unknown, the fix is ignored
  for (std::size_t k = 0; k < before.size(); ++k) REQUIRE(t.particles()[k].weight == before[k].weight);
  t.update_fix(103, 50, 2);  // a fix weighs the particles: those towards it gain
  double east = 0;
  for (const Particle& p : t.particles()) east += p.weight * (p.x - 100);
  CHECK(east > 0.05);
  TrackerOptions o;
  o.fix_dof = 0;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("fix_dof"));
  o = TrackerOptions{};
  o.inject_weight = 0;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("inject_weight"));
  o = TrackerOptions{};
  o.median_iterations = 0;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("median_iterations"));
  o = TrackerOptions{};
  o.median_tolerance_m = 0;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("median_tolerance_m"));
}

TEST_CASE("tracking recovery: a false blob whose heading is 35 deg off the track's does not carry it", "[tracking]") {
  // East at 10 m/s with good maps for frames 0-11; frames 12-13 without a map (blank heatmaps, ignored),
  // so the cloud coasts and spreads along the road; frame 14 a wrong map: one sharp blob 10 m ahead of
  // the truth in the cloud's tail, its heading 35 deg off the track's (a side road); good maps from
  // frame 15. With heading_sigma_deg 15 (the default before) the field's heading there still weighs the
  // blob's particles at 0.12 of a matching one (against 0.05 at 10 deg, the heading floor), the blob takes
  // most of the weight and the estimate goes there (6.9-9.0 m off, tracker seeds 1-12); at 10 deg it
  // stays nearer the majority (2.4-6.8 m, median 3.7 m) and every seed errs less than with 15.
  const std::vector<Scene> scenes = east_drive(20, 12, 13, 14, 10, 125);
  std::vector<double> now, before;
  for (uint64_t seed = 1; seed <= 12; ++seed) {
    TrackerOptions o, old;
    o.seed = old.seed = seed;
    old.heading_sigma_deg = 15;
    const std::vector<double> e = run(scenes, o), eo = run(scenes, old);
    std::string trace;
    for (int k = 10; k < 20; ++k) trace += " " + std::to_string(k) + ": " + std::to_string(e[k]) + "/" + std::to_string(eo[k]);
    INFO("seed " << seed << ", errors, default / heading_sigma_deg 15:" << trace);
    for (int k = 2; k < 12; ++k) CHECK(e[k] < 1.0);
    CHECK(e[14] < eo[14]);
    for (int k = 17; k < 20; ++k) CHECK(e[k] < 1.5);
    now.push_back(e[14]), before.push_back(eo[14]);
  }
  std::sort(now.begin(), now.end()), std::sort(before.begin(), before.end());
  INFO("errors at frame 14, default: " << now[0] << " .. " << now[11] << ", 15 deg: " << before[0] << " .. " << before[11]);
  CHECK(0.5 * (now[5] + now[6]) < 5.0);     // the median over the seeds
  CHECK(0.5 * (before[5] + before[6]) > 7.0);
}

namespace {
// 60 frames of the benchmark's drive with only good and wrong maps (sim::gap_bound's runs).
sim::DriveParams runs_of_wrong_maps(double wrong_fraction, double gnss_sigma_m) {
  sim::DriveParams p;
  p.frames = 60;
  p.wrong_fraction = wrong_fraction, p.ambiguous_fraction = 0;
  p.gnss_sigma_m = gnss_sigma_m;
  return p;
}
}  // namespace

TEST_CASE("track bench: the bound of runs of wrong maps follows sharp fixes and is defined only in runs",
          "[tracking]") {
  // sim::gap_bound, which ccvpe-track-bench --bound prints, with the modes known and hidden: with 0.3 m
  // fixes the weighted paths must find the truth (0.50 m at worst here, modes known; sampling the law
  // alone, unweighted, errs by up to 6.1 m on these runs), its miss is 0, and both are defined exactly
  // on the wrong frames after the first map.
  const sim::DriveParams p = runs_of_wrong_maps(0.5, 0.3);
  const sim::SyntheticDrive d(p, 3);
  const sim::ModeTable table(p, 11, 20000);
  for (const sim::ModeTable* modes : {static_cast<const sim::ModeTable*>(nullptr), &table}) {
    INFO((modes ? "modes hidden" : "modes known"));
    const sim::GapBound b = sim::gap_bound(d, 4000, 1, modes);
    REQUIRE(b.error.size() == 60);
    REQUIRE(b.miss.size() == 60);
    bool seen_map = false;
    int in_runs = 0;
    double worst = 0;
    for (int k = 0; k < p.frames; ++k) {
      const std::size_t i = static_cast<std::size_t>(k);
      const bool wrong = d.frames()[i].kind == sim::MapKind::Wrong;
      seen_map = seen_map || !wrong;
      INFO("frame " << k);
      CHECK(std::isfinite(b.error[i]) == (wrong && seen_map));
      CHECK(std::isfinite(b.miss[i]) == (wrong && seen_map));
      if (!std::isfinite(b.error[i])) continue;
      ++in_runs, worst = std::max(worst, b.error[i]);
      CHECK(b.miss[i] == 0);
    }
    CHECK(in_runs >= 20);
    CHECK(worst < 2.0);
  }
}

TEST_CASE("track bench: the drive's odometry is its own motion in the previous vehicle frame", "[tracking]") {
  // sim::SyntheticDrive::odometry without its relative noise (2 cm a frame per axis left): each frame's
  // pose from the previous one's, forward along its heading (clockwise from up, y down), right across it.
  sim::DriveParams p;
  p.frames = 120;
  p.odometry_fraction = 0, p.odometry_yaw_noise_deg = 0;
  const sim::SyntheticDrive d(p, 5);
  double worst = 0, turned = 0, travelled = 0;
  for (int k = 1; k < p.frames; ++k) {
    const sim::DriveFrame &a = d.frames()[static_cast<std::size_t>(k) - 1], &b = d.frames()[static_cast<std::size_t>(k)];
    const Odometry o = d.odometry(k);
    const double h = a.heading_deg * sim::kDeg;
    const double x = a.x + o.forward_m * std::sin(h) + o.right_m * std::cos(h);
    const double y = a.y - o.forward_m * std::cos(h) + o.right_m * std::sin(h);
    INFO("frame " << k);
    worst = std::max(worst, std::hypot(x - b.x, y - b.y));
    CHECK(std::abs(wrap360(a.heading_deg + o.yaw_deg + 180) - 180 - (wrap360(b.heading_deg + 180) - 180)) < 1e-6);
    turned += std::abs(o.yaw_deg), travelled += o.forward_m;
  }
  CHECK(worst < 0.12);         // 5 sigma of the 2 cm per axis
  CHECK(turned > 30);          // the drive turns and moves forward, so the checks above mean something
  CHECK(travelled > 10 * 60);
}

TEST_CASE("track bench: the mode table keeps the observed state and draws the hidden modes of its bin",
          "[tracking]") {
  const sim::DriveParams p;
  const sim::ModeTable table(p, 7, 20000);
  std::mt19937_64 rng(3);
  sim::VehicleState stopped;  // at a standstill: a vehicle of this law waits in a stop
  stopped.x = 5, stopped.y = -7, stopped.heading_deg = 40, stopped.speed = 0;
  int cruising = 0, changing = 0, waiting = 0;
  for (int i = 0; i < 200; ++i) {
    const sim::VehicleState s = table.draw(stopped, rng);
    CHECK(s.x == 5);
    CHECK(s.y == -7);
    CHECK(s.heading_deg == 40);
    CHECK(s.speed == 0);
    waiting += s.stopping;  // (not at the step whose wait just ended)
    sim::VehicleState moving = stopped;
    moving.speed = 8, moving.yaw_rate_dps = 0.2;
    const sim::VehicleState m = table.draw(moving, rng);
    CHECK(m.speed == 8);
    CHECK(m.yaw_rate_dps == 0.2);
    (m.target_speed == 8 && !m.stopping ? cruising : changing) += 1;
  }
  CHECK(waiting > 180);
  // at 8 m/s going straight, most of the law's time is a cruise, some of it a change of speed
  CHECK(cruising > 100);
  CHECK(changing > 0);
}

TEST_CASE("track bench: the bound's miss is a chance, above 0 where vague fixes leave the paths spread",
          "[tracking]") {
  // Fixes of 25 m and long runs of wrong maps: some frames' paths spread beyond any 10 m disc.
  const sim::DriveParams p = runs_of_wrong_maps(0.9, 25);
  const sim::ModeTable table(p, 11, 20000);
  const sim::GapBound v = sim::gap_bound(sim::SyntheticDrive(p, 3), 4000, 1, &table);
  double most = 0;
  for (double m : v.miss)
    if (std::isfinite(m)) {
      CHECK(m >= 0);
      CHECK(m <= 1);
      most = std::max(most, m);
    }
  CHECK(most > 0.05);
}

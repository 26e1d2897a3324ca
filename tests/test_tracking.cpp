// The temporal filter (PoseTracker) on a synthetic traversal whose per-frame
// probability maps and orientation fields are drawn here (no CNN): a vehicle
// drives east, turns right at a crossroads and drives south across a
// procedurally laid out 1 km UTM map (its geo-reference and road layout: no
// picture is needed, the network's outputs are drawn directly); each frame's
// 512 x 512 map covers the crop ccvpe::crop_around cuts around a noisy GNSS
// fix and holds Gaussian blobs.
// Some frames are ambiguous (a second blob as high as the true one) and some
// wrong (no blob at the truth, a broad one 15-30 m away). The filter's error
// must beat the single-frame arg-max's by a wide margin and meet bounds that
// the same filter without its outlier floor, or without its motion model,
// misses (shown below, so the bounds are known to be able to fail).
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/geo.hpp"
#include "ccvpe/pose.hpp"
#include "ccvpe/tracking.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr int kGrid = 512;


struct Blob {
  double x, y, sigma, amplitude, heading_deg;
};

// heatmap [512, 512, 1] (sum 1) and orientation [512, 512, 2] on the grid
// `g`: the sum of the blobs; each cell's orientation is the heading of the
// blob that contributes most there, written as the native angle of `conv`.
void draw(const std::vector<Blob>& blobs, const GridPlacement& g, const HeadingConvention& conv, Tensor& heatmap,
          Tensor& orientation) {
  heatmap = Tensor({kGrid, kGrid, 1});
  orientation = Tensor({kGrid, kGrid, 2});
  double total = 0;
  for (int r = 0; r < kGrid; ++r)
    for (int c = 0; c < kGrid; ++c) {
      const double x = g.x0 + (c + 0.5) * g.cell_m, y = g.y0 + (r + 0.5) * g.cell_m;
      double sum = 0, best_score = 1e300;
      double heading = 0;
      for (const Blob& b : blobs) {
        const double d2 = (x - b.x) * (x - b.x) + (y - b.y) * (y - b.y);
        const double v = b.amplitude * std::exp(-d2 / (2 * b.sigma * b.sigma));
        sum += v;
        const double score = d2 / (b.sigma * b.sigma);  // nearest in its own sigmas
        if (score < best_score) best_score = score, heading = b.heading_deg;
      }
      heatmap.at(r, c, 0) = static_cast<float>(sum);
      total += sum;
      const double native = (heading - conv.offset_deg) / conv.sign * kDeg;
      orientation.at(r, c, 0) = static_cast<float>(std::cos(native));
      orientation.at(r, c, 1) = static_cast<float>(std::sin(native));
    }
  for (int64_t i = 0; i < heatmap.size(); ++i) heatmap[i] = static_cast<float>(heatmap[i] / total);
}

enum class Kind { Normal, Ambiguous, Wrong };

struct Frame {
  double x, y, heading_deg;  // truth, metres in the filter's frame (map pixels * 0.25 m)
  Kind kind;
  GridPlacement grid;
  Tensor heatmap, orientation;
  Odometry odometry;  // since the previous frame, noisy
};

// The procedural map: a 4000 x 4000 px UTM 30N orthophoto at 0.25 m (1 km
// square near Oxford) with an east-west road along v = 2000 and a
// north-south one along u = 1500 meeting at a crossroads; the vehicle drives
// the east-west road, turns right at the crossroads and drives south. The
// filter's frame is map pixels * 0.25 m (grid metres).
constexpr double kPixel = 0.25;
GeoReference procedural_map() {
  WorldFile w;
  w.a = kPixel;
  w.e = -kPixel;
  w.c = 620000 + kPixel / 2;
  w.f = 5735000 - kPixel / 2;
  return GeoReference::world_file(w, 30, true, 4000, 4000);
}

const HeadingConvention kConv{-1, 225};  // VIGOR-like (sign -1), a non-zero offset

std::vector<Frame> synthetic_sequence(int frames, uint64_t seed) {
  const GeoReference map = procedural_map();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> unit(0, 1);
  // Truth: 1 s steps at 7 m/s; heading 90 (east) until the crossroads, a
  // right turn at 18 deg/s over 5 s, then 180 (south).
  const double speed = 7, dt = 1;
  double x = (1500 - 30 * 7.0 / kPixel) * kPixel, y = 2000 * kPixel, h = 90;
  std::vector<Frame> out;
  for (int k = 0; k < frames; ++k) {
    if (k > 0) {
      const double h_next = k <= 30 ? 90.0 : std::min(180.0, 90.0 + 18.0 * (k - 30));
      const double h_mid = 0.5 * (h + h_next) * kDeg;
      const double dx = speed * dt * std::sin(h_mid), dy = -speed * dt * std::cos(h_mid);
      // Odometry in the previous vehicle frame (forward, right), 2 % and 0.5 deg noise.
      const double hp = h * kDeg;
      Odometry o;
      o.forward_m = (dx * std::sin(hp) - dy * std::cos(hp)) * (1 + 0.02 * n01(rng));
      o.right_m = dx * std::cos(hp) + dy * std::sin(hp) + 0.05 * n01(rng);
      o.yaw_deg = h_next - h + 0.5 * n01(rng);
      x += dx, y += dy, h = h_next;
      out.push_back(Frame{x, y, h, Kind::Normal, {}, {}, {}, o});
    } else {
      out.push_back(Frame{x, y, h, Kind::Normal, {}, {}, {}, {}});
    }
    Frame& f = out.back();
    if (k > 0 && k % 6 == 3) f.kind = Kind::Ambiguous;
    if ((k > 0 && k % 7 == 5) || k == 50 || k == 51) f.kind = Kind::Wrong;  // 47, 50, 51: three in four frames
    // The crop around a GNSS fix 3 m (std, per axis) off the truth.
    const double fu = (x + 3 * n01(rng)) / kPixel, fv = (y + 3 * n01(rng)) / kPixel;
    const GeoPose fix = map.pose_at(fu, fv, 0);
    const MapCrop crop = crop_around(map, fix.lat, fix.lon, 73.9);
    f.grid = GridPlacement{crop.roi.x * kPixel, crop.roi.y * kPixel, crop.roi.width * kPixel / kGrid};
    auto elsewhere = [&](double sigma, double amplitude) {  // 15-30 m from the truth, any heading
      const double r = 15 + 15 * unit(rng), a = 2 * kPi * unit(rng);
      return Blob{x + r * std::cos(a), y + r * std::sin(a), sigma, amplitude, 360 * unit(rng)};
    };
    const Blob truth{x + 0.6 * n01(rng), y + 0.6 * n01(rng), 1.5, 1.0, h + 5 * n01(rng)};
    std::vector<Blob> blobs;
    if (f.kind == Kind::Normal) blobs = {truth, elsewhere(2.0, 0.35)};
    if (f.kind == Kind::Ambiguous) blobs = {truth, elsewhere(1.5, 1.0)};
    if (f.kind == Kind::Wrong) blobs = {elsewhere(3.0, 1.0)};
    draw(blobs, f.grid, kConv, f.heatmap, f.orientation);
  }
  return out;
}

// The single-frame estimate: the first arg-max cell (as Model::estimate) and
// the field's heading there.
void single_frame(const Frame& f, double& x, double& y, double& heading) {
  const int64_t best = std::max_element(f.heatmap.data(), f.heatmap.data() + f.heatmap.size()) - f.heatmap.data();
  const int64_t r = best / kGrid, c = best % kGrid;
  x = f.grid.x0 + (c + 0.5) * f.grid.cell_m;
  y = f.grid.y0 + (r + 0.5) * f.grid.cell_m;
  heading = kConv.sign * std::atan2(f.orientation[best * 2 + 1], f.orientation[best * 2]) / kDeg + kConv.offset_deg;
}

struct Errors {
  double single_mean = 0, single_max = 0, filtered_mean = 0, filtered_max = 0;
  double single_heading_mean = 0, filtered_heading_mean = 0, filtered_heading_max = 0;
  double seconds_per_step = 0;
};

constexpr int kWarmUp = 2;  // frames before the errors count (velocity unknown at the start)

Errors run_filter(const std::vector<Frame>& seq, const TrackerOptions& options, bool odometry) {
  PoseTracker tracker(options);
  Errors e;
  int n = 0;
  double step_seconds = 0;
  for (std::size_t k = 0; k < seq.size(); ++k) {
    const Frame& f = seq[k];
    const auto t0 = std::chrono::steady_clock::now();
    if (k > 0) {
      if (odometry)
        tracker.predict(1.0, f.odometry);
      else
        tracker.predict(1.0);
    }
    tracker.update(f.heatmap, f.orientation, f.grid, kConv);
    const TrackState s = tracker.state();
    step_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (static_cast<int>(k) < kWarmUp) continue;
    double sx, sy, sh;
    single_frame(f, sx, sy, sh);
    const double es = std::hypot(sx - f.x, sy - f.y), ef = std::hypot(s.x - f.x, s.y - f.y);
    e.single_mean += es, e.filtered_mean += ef;
    e.single_max = std::max(e.single_max, es), e.filtered_max = std::max(e.filtered_max, ef);
    const double hs = angle_difference_deg(sh, f.heading_deg), hf = angle_difference_deg(s.heading_deg, f.heading_deg);
    e.single_heading_mean += hs, e.filtered_heading_mean += hf;
    e.filtered_heading_max = std::max(e.filtered_heading_max, hf);
    ++n;
  }
  e.single_mean /= n, e.filtered_mean /= n, e.single_heading_mean /= n, e.filtered_heading_mean /= n;
  e.seconds_per_step = step_seconds / static_cast<double>(seq.size());
  return e;
}

const std::vector<Frame>& sequence() {
  static const std::vector<Frame> seq = synthetic_sequence(80, 7);
  return seq;
}

// The bounds the working filter meets on the sequence (and the broken ones miss).
constexpr double kMeanBoundM = 1.0, kMaxBoundM = 5.0;

}  // namespace

TEST_CASE("tracking: the synthetic sequence has bad single frames", "[tracking]") {
  int ambiguous = 0, wrong = 0;
  for (const Frame& f : sequence()) ambiguous += f.kind == Kind::Ambiguous, wrong += f.kind == Kind::Wrong;
  CHECK(ambiguous >= 10);
  CHECK(wrong >= 12);
  const Errors e = run_filter(sequence(), TrackerOptions{}, false);
  INFO("single-frame error: mean " << e.single_mean << " m, max " << e.single_max << " m, heading mean "
                                   << e.single_heading_mean << " deg");
  CHECK(e.single_mean > 4.0);
  CHECK(e.single_max > 15.0);
}

TEST_CASE("tracking: the filter beats single-frame estimates on a synthetic sequence", "[tracking]") {
  const Errors e = run_filter(sequence(), TrackerOptions{}, false);
  INFO("single: mean " << e.single_mean << " m, max " << e.single_max << " m, heading mean "
                       << e.single_heading_mean << " deg");
  INFO("filtered (heading motion model): mean " << e.filtered_mean << " m, max " << e.filtered_max
                                             << " m, heading mean " << e.filtered_heading_mean << " deg, max "
                                             << e.filtered_heading_max << " deg; " << e.seconds_per_step * 1e3
                                             << " ms per predict + update + state");
  CHECK(e.filtered_mean < kMeanBoundM);
  CHECK(e.filtered_max < kMaxBoundM);
  CHECK(e.filtered_mean < e.single_mean / 4);
  CHECK(e.filtered_heading_mean < 5.0);
  CHECK(e.filtered_heading_max < 30.0);
  CHECK(e.filtered_heading_mean < e.single_heading_mean / 4);
}

TEST_CASE("tracking: odometry tightens the track", "[tracking]") {
  const Errors cv = run_filter(sequence(), TrackerOptions{}, false);
  const Errors odo = run_filter(sequence(), TrackerOptions{}, true);
  INFO("filtered with odometry: mean " << odo.filtered_mean << " m, max " << odo.filtered_max << " m, heading mean "
                                       << odo.filtered_heading_mean << " deg");
  CHECK(odo.filtered_mean < kMeanBoundM);
  CHECK(odo.filtered_max < kMaxBoundM);
  CHECK(odo.filtered_max < cv.filtered_max);
}

// The ablations below are of the filter without recovery (TrackerOptions::recovery,
// issue 17) and with its earlier smooth-driving accel_std and heading_sigma_deg: they show what the floor and
// the motion model do on their own; recovery re-draws particles from the maps, which
// would hide that.
TrackerOptions without_recovery() {
  TrackerOptions o;
  o.recovery = false;
  o.accel_std = 0.8;
  o.heading_sigma_deg = 15;  // the default before the maps' headings were weighed at 10 deg
  o.pull_away_rate = 0;      // no pull-aways from a standstill (they came after recovery)
  return o;
}

TEST_CASE("tracking: planar constant velocity loses the turn that the yaw rate follows", "[tracking]") {
  TrackerOptions o = without_recovery();
  o.motion = TrackerOptions::Motion::Planar;  // no yaw rate: the turn must come from the acceleration noise
  const Errors e = run_filter(sequence(), o, false);
  INFO("filtered with planar constant velocity: mean " << e.filtered_mean << " m, max " << e.filtered_max << " m");
  CHECK_FALSE(e.filtered_max < kMaxBoundM);
}

TEST_CASE("tracking: without the outlier floor wrong modes drag the track", "[tracking]") {
  TrackerOptions o = without_recovery();
  o.floor = 0;
  const Errors e = run_filter(sequence(), o, false);
  INFO("filtered without floor: mean " << e.filtered_mean << " m, max " << e.filtered_max << " m");
  CHECK_FALSE(e.filtered_max < kMaxBoundM);
}

TEST_CASE("tracking: without the motion model the track is lost", "[tracking]") {
  TrackerOptions o = without_recovery();
  o.motion = TrackerOptions::Motion::RandomWalk;  // 0.3 m per sqrt(s) behind a vehicle at 7 m/s
  const Errors e = run_filter(sequence(), o, false);
  INFO("filtered with a random walk only: mean " << e.filtered_mean << " m, max " << e.filtered_max << " m");
  CHECK_FALSE(e.filtered_mean < kMeanBoundM);
  CHECK_FALSE(e.filtered_max < kMaxBoundM);
}

namespace {
// A map whose whole mass is in cell (row, col), the field's native angle
// `native_deg` everywhere.
void one_cell(int rows, int cols, int row, int col, double native_deg, Tensor& heatmap, Tensor& orientation) {
  heatmap = Tensor({rows, cols, 1});
  orientation = Tensor({rows, cols, 2});
  heatmap.at(row, col, 0) = 1;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      orientation.at(r, c, 0) = static_cast<float>(std::cos(native_deg * kDeg));
      orientation.at(r, c, 1) = static_cast<float>(std::sin(native_deg * kDeg));
    }
}
}  // namespace

TEST_CASE("tracking: the first map places the particles, odometry moves them along their heading", "[tracking]") {
  TrackerOptions o;
  o.particles = 1000;
  o.heading_sigma_deg = 0.01;
  o.odom_noise_m = o.odom_noise_fraction = o.odom_yaw_noise_deg = o.odom_yaw_noise_fraction = 0;
  PoseTracker t(o);
  CHECK_FALSE(t.state().initialized);
  t.predict(1.0);  // nothing to move yet
  Tensor h, ori;
  one_cell(256, 300, 100, 200, 30, h, ori);
  // cell (100, 200) of 0.5 m cells from (10, 20): x in [110, 110.5], y in [70, 70.5];
  // heading = 1 * 30 + 60 = 90 (east).
  t.update(h, ori, GridPlacement{10, 20, 0.5}, HeadingConvention{1, 60});
  TrackState s = t.state();
  REQUIRE(s.initialized);
  CHECK(s.reinitialized);
  CHECK(s.x == Approx(110.25).margin(0.02));
  CHECK(s.y == Approx(70.25).margin(0.02));
  CHECK(s.heading_deg == Approx(90).margin(0.01));
  CHECK(s.std_m == Approx(std::sqrt(2 * 0.25 / 12)).margin(0.01));  // uniform over a 0.5 m square
  CHECK(s.mass == Approx(1));
  // 10 m forward (east) and 2 m to the right (south, +y), then 30 deg clockwise.
  t.predict(1.0, Odometry{10, 2, 30});
  s = t.state();
  CHECK(s.x == Approx(120.25).margin(0.02));
  CHECK(s.y == Approx(72.25).margin(0.02));
  CHECK(s.heading_deg == Approx(120).margin(0.01));
  CHECK(s.vx == Approx(10).margin(1e-3));
  CHECK(s.vy == Approx(2).margin(1e-3));
  // forward 4 m at heading 120: (4 sin 120, -4 cos 120) = (3.4641, 2)
  t.predict(2.0, Odometry{4, 0, 0});
  s = t.state();
  CHECK(s.x == Approx(120.25 + 3.4641016).margin(0.02));
  CHECK(s.y == Approx(72.25 + 2).margin(0.02));
  CHECK(t.particles().size() == 1000u);
}

TEST_CASE("tracking: heading conventions of the families", "[tracking]") {
  ModelConfig vigor, kitti;
  vigor.angle_convention = AngleConvention::CcwPanoCentre;
  kitti.angle_convention = AngleConvention::CwCamera;
  // VIGOR: h = -theta + F/2 - 180 (docs/reference.md section 7); KITTI / Oxford: h = theta.
  HeadingConvention c = heading_convention_of(vigor);
  CHECK(c.sign == -1);
  CHECK(c.offset_deg == Approx(0).margin(1e-9));
  c = heading_convention_of(vigor, 90);
  CHECK(c.sign == -1);
  CHECK(c.offset_deg == Approx(225));
  c = heading_convention_of(kitti);
  CHECK(c.sign == 1);
  CHECK(c.offset_deg == Approx(0).margin(1e-9));
}

TEST_CASE("tracking: a lost track is re-initialised after reset_after frames, or recovered", "[tracking]") {
  // A parked vehicle at A for 10 frames, then (a GNSS jump, a kidnapping) at B, 40 m east.
  const GridPlacement g{0, 0, 0.15};  // 76.8 m square
  const double ax = 20, bx = 60, y = 38;
  auto run = [&](int reset_after, bool recovery, std::vector<double>& errors) {
    TrackerOptions o;
    o.reset_after = reset_after;
    if (!recovery) o = without_recovery(), o.reset_after = reset_after;
    PoseTracker t(o);
    for (int k = 0; k < 25; ++k) {
      const double x = k < 10 ? ax : bx;
      Tensor h, ori;
      draw({Blob{x, y, 1.5, 1.0, 45}}, g, kConv, h, ori);
      if (k > 0) t.predict(1.0);
      t.update(h, ori, g, kConv);
      errors.push_back(std::hypot(t.state().x - x, t.state().y - y));
    }
  };
  std::vector<double> with_reset, without, recovered;
  run(5, false, with_reset);
  run(0, false, without);
  run(0, true, recovered);  // recovery (issue 17): no vote needed
  std::string trace;
  for (int k = 9; k < 25; ++k) trace += " " + std::to_string(with_reset[k]) + "/" + std::to_string(without[k]);
  INFO("errors with / without reset, frames 9..24:" << trace);
  CHECK(with_reset[9] < 1.0);
  CHECK(with_reset[10] > 30);  // the floor holds the track against the jump ...
  CHECK(with_reset[13] > 30);
  for (int k = 14; k < 25; ++k) CHECK(with_reset[k] < 1.0);  // ... until the 5th frame in a row re-draws it
  for (int k = 14; k < 21; ++k) CHECK(without[k] > 30);  // without, only the cloud's slow spread finds B
  CHECK(recovered[10] > 30);  // the first map at B re-draws a share of the particles there, at a low weight ...
  for (int k = 11; k < 25; ++k) CHECK(recovered[k] < 1.0);  // ... which the second map at B confirms
}

TEST_CASE("tracking: a stopped vehicle's cloud pulls away through frames without a map", "[tracking]") {
  // Parked at P, heading 45 deg (up-right), for 12 maps; then 3 s with none. With pull-aways
  // (0.3/s at 2 m/s^2) about 1 - exp(-0.6) = 45 % of the standing particles have started within
  // two seconds and are 6-12 m ahead; without, only the held +1 m/s^2 re-drawn at 0.2/3 per
  // second and the speed noise (1.5 m/s a step for 30 % of them) move them that far.
  const GridPlacement g{0, 0, 0.15};
  const double px = 38, py = 38, h = 45;
  auto share_ahead = [&](double pull_away_rate) {
    TrackerOptions o;
    o.pull_away_rate = pull_away_rate;
    PoseTracker t(o);
    Tensor heat, ori;
    draw({Blob{px, py, 1.0, 1.0, h}}, g, kConv, heat, ori);
    for (int k = 0; k < 12; ++k) {
      if (k > 0) t.predict(1.0);
      t.update(heat, ori, g, kConv);
    }
    for (int k = 0; k < 3; ++k) t.predict(1.0);
    double ahead = 0;  // weight more than 4 m ahead of P along the heading
    for (const Particle& q : t.particles())
      if ((q.x - px) * std::sin(h * kDeg) - (q.y - py) * std::cos(h * kDeg) > 4) ahead += q.weight;
    return ahead;
  };
  const double with = share_ahead(0.3), without = share_ahead(0);
  INFO("weight over 4 m ahead after 3 s: with pull-aways " << with << ", without " << without);
  CHECK(with > 0.35);
  CHECK(with < 0.6);
  CHECK(without < 0.3);
  CHECK(with > without + 0.15);
}

TEST_CASE("tracking: runs are reproducible from the seed", "[tracking]") {
  auto final_state = [](uint64_t seed) {
    TrackerOptions o;
    o.seed = seed;
    PoseTracker t(o);
    for (std::size_t k = 0; k < 20; ++k) {
      if (k > 0) t.predict(1.0);
      t.update(sequence()[k].heatmap, sequence()[k].orientation, sequence()[k].grid, kConv);
    }
    return t.state();
  };
  const TrackState a = final_state(3), b = final_state(3), c = final_state(4);
  CHECK(a.x == b.x);
  CHECK(a.y == b.y);
  CHECK(a.heading_deg == b.heading_deg);
  CHECK(a.x != c.x);
  CHECK(std::hypot(a.x - c.x, a.y - c.y) < 1.0);
}

TEST_CASE("tracking: bad input is an error naming it", "[tracking]") {
  PoseTracker t;
  Tensor h({64, 64, 1}), ori({64, 64, 2}), h2({64, 64, 2}), ori_small({32, 64, 2});
  h.at(3, 3, 0) = 1;
  const GridPlacement g{0, 0, 0.5};
  CHECK_THROWS_WITH(t.update(h2, ori, g, {}), Contains("heatmap is [64, 64, 2]"));
  CHECK_THROWS_WITH(t.update(h, ori_small, g, {}), Contains("orientation is [32, 64, 2], expected [64, 64, 2]"));
  CHECK_THROWS_WITH(t.update(h, ori, GridPlacement{0, 0, 0}, {}), Contains("grid placement"));
  CHECK_THROWS_WITH(t.predict(-1.0), Contains("time step"));
  CHECK_THROWS_WITH(t.predict(1.0, Odometry{NAN, 0, 0}), Contains("odometry"));
  TrackerOptions o;
  o.particles = 0;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("particles 0"));
  o = TrackerOptions{};
  o.floor = 1;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("floor"));
  o = TrackerOptions{};
  o.pull_away_rate = -0.1;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("pull_away_accel and pull_away_rate"));
  o = TrackerOptions{};
  o.pull_away_accel = NAN;
  CHECK_THROWS_WITH(PoseTracker(o), Contains("pull_away_accel and pull_away_rate"));
  // A map without a positive cell carries no information: ignored.
  t.update(Tensor({64, 64, 1}), ori, g, {});
  CHECK_FALSE(t.initialized());
}

TEST_CASE("tracking: options are set by name from text, and bad names and values are refused", "[tracking]") {
  TrackerOptions o;
  set_tracker_option(o, "manoeuvre_rate", "0.125");
  CHECK(o.manoeuvre_rate == 0.125);
  set_tracker_option(o, "heading_sigma_deg", "-3e1");  // parsed; the range is the constructor's
  CHECK(o.heading_sigma_deg == -30);
  CHECK_THROWS_WITH(PoseTracker(o), Catch::Contains("heading_sigma_deg"));
  set_tracker_option(o, "particles", "512");
  set_tracker_option(o, "seed", "18446744073709551615");
  set_tracker_option(o, "recovery", "false");
  set_tracker_option(o, "motion", "random-walk");
  set_tracker_option(o, "estimate", "mode");
  CHECK(o.particles == 512);
  CHECK(o.seed == 18446744073709551615ull);
  CHECK(!o.recovery);
  CHECK(o.motion == TrackerOptions::Motion::RandomWalk);
  CHECK(o.estimate == TrackerOptions::Estimate::Mode);
  // every listed name takes a value of its kind, and the field of that name changes, no other
  // (the fields read here by hand, from the header, not from the library's table)
  auto fields = [](const TrackerOptions& t) {
    return std::map<std::string, double>{
        {"particles", t.particles}, {"seed", static_cast<double>(t.seed)}, {"floor", t.floor},
        {"heading_sigma_deg", t.heading_sigma_deg}, {"heading_floor", t.heading_floor},
        {"resample_fraction", t.resample_fraction}, {"motion", static_cast<double>(t.motion)},
        {"accel_std", t.accel_std}, {"position_noise_m", t.position_noise_m}, {"init_speed_std", t.init_speed_std},
        {"heading_rate_std_deg", t.heading_rate_std_deg}, {"yaw_accel_std_deg", t.yaw_accel_std_deg},
        {"init_yaw_rate_std_deg", t.init_yaw_rate_std_deg}, {"manoeuvre_share", t.manoeuvre_share},
        {"cruise_noise", t.cruise_noise}, {"manoeuvre_accel", t.manoeuvre_accel},
        {"manoeuvre_rate", t.manoeuvre_rate}, {"pull_away_accel", t.pull_away_accel},
        {"pull_away_rate", t.pull_away_rate}, {"odom_noise_m", t.odom_noise_m},
        {"odom_noise_fraction", t.odom_noise_fraction}, {"odom_yaw_noise_deg", t.odom_yaw_noise_deg},
        {"odom_yaw_noise_fraction", t.odom_yaw_noise_fraction}, {"estimate_radius_m", t.estimate_radius_m},
        {"estimate", static_cast<double>(t.estimate)}, {"median_iterations", t.median_iterations},
        {"median_tolerance_m", t.median_tolerance_m}, {"reset_evidence", t.reset_evidence},
        {"reset_after", t.reset_after}, {"recovery", t.recovery}, {"recovery_fast", t.recovery_fast},
        {"recovery_slow", t.recovery_slow}, {"inject_max", t.inject_max}, {"inject_weight", t.inject_weight},
        {"inject_speed_std", t.inject_speed_std}, {"fix_dof", t.fix_dof}, {"tracking_mass", t.tracking_mass},
        {"tracking_std_m", t.tracking_std_m}, {"lost_mass", t.lost_mass}, {"lost_std_m", t.lost_std_m},
        {"lost_after", t.lost_after}, {"disagree_after", t.disagree_after}, {"max_hypotheses", t.max_hypotheses},
        {"fix_gate", t.fix_gate}};
  };
  const std::vector<std::string> names = tracker_option_names();
  const std::map<std::string, double> defaults = fields(TrackerOptions{});
  CHECK(names.size() == defaults.size());
  for (const std::string& n : names) {
    INFO(n);
    CHECK(std::count(names.begin(), names.end(), n) == 1);
    TrackerOptions t;
    const std::string v = n == "recovery" ? "false" : n == "motion" ? "planar" : n == "estimate" ? "mode" : "77";
    CHECK_NOTHROW(set_tracker_option(t, n, v));
    for (const auto& [m, value] : fields(t)) CHECK((value != defaults.at(m)) == (m == n));
  }
  for (const auto& [name, value, want] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {"nope", "1", "unknown tracker option 'nope' (known: floor,"},
           {"floor", "0.3x", "tracker option floor: expected a finite number, got '0.3x'"},
           {"floor", "nan", "expected a finite number"},
           {"floor", "", "expected a finite number"},
           {"particles", "1.5", "tracker option particles: expected an integer, got '1.5'"},
           {"seed", "-1", "expected an integer >= 0"},
           {"recovery", "yes", "expected true or false"},
           {"motion", "teleport", "expected heading, planar or random-walk"},
           {"estimate", "mean", "expected median or mode"}}) {
    INFO(name << "=" << value);
    TrackerOptions t;
    CHECK_THROWS_WITH(set_tracker_option(t, name, value), Catch::Contains(want));
  }
}

TEST_CASE("tracking: today's default filter passes because of its floor, recovery and motion model", "[tracking]") {
  // Each switched off alone from TrackerOptions{} (the ablations above switch them off from a frozen older
  // configuration): on the synthetic sequence the floor and the motion model are what meet the bounds; on a
  // kidnapping (a parked vehicle's maps jump 40 m) recovery is what brings the track back.
  const Errors base = run_filter(sequence(), TrackerOptions{}, false);
  INFO("default: mean " << base.filtered_mean << " m, max " << base.filtered_max << " m");
  REQUIRE(base.filtered_mean < kMeanBoundM);
  REQUIRE(base.filtered_max < kMaxBoundM);
  for (const bool floor_off : {true, false}) {
    TrackerOptions o;
    if (floor_off) o.floor = 0;
    else o.motion = TrackerOptions::Motion::RandomWalk;
    const Errors e = run_filter(sequence(), o, false);
    INFO((floor_off ? "no floor" : "no motion model (random walk)") << ": mean " << e.filtered_mean << " m, max "
                                                                     << e.filtered_max << " m");
    CHECK_FALSE((e.filtered_mean < kMeanBoundM && e.filtered_max < kMaxBoundM));
  }
  const GridPlacement g{0, 0, 0.15};
  auto kidnapped = [&](bool recovery) {  // frames at B, 40 m from A, before the track is within 1 m of B
    TrackerOptions o;
    o.recovery = recovery;
    PoseTracker t(o);
    int far = 0;
    for (int k = 0; k < 25; ++k) {
      const double x = k < 10 ? 20 : 60;
      Tensor h, ori;
      draw({Blob{x, 38, 1.5, 1.0, 45}}, g, kConv, h, ori);
      if (k > 0) t.predict(1.0);
      t.update(h, ori, g, kConv);
      far += k >= 10 && std::hypot(t.state().x - x, t.state().y - 38) > 1.0;
    }
    return far;
  };
  const int with = kidnapped(true), without = kidnapped(false);
  INFO("frames off B after the jump: with recovery " << with << ", without " << without);
  CHECK(with <= 1);
  CHECK(without >= 8);  // measured 10 of the 15
}

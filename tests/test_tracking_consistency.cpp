// What PoseTracker reports about its own error (issue 30): the hypotheses of
// a split cloud, a covariance that a 3-DoF EKF can fuse and gate, and the
// single-frame covariance (spread_around, orientation_variance) on maps of
// known spread.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include "ccvpe/hypotheses.hpp"
#include "ccvpe/tracking.hpp"
#include "synthetic_drive.hpp"

using namespace ccvpe;

namespace {

// e^T C^-1 e for a symmetric positive definite 3x3 C (or its leading n x n block), by Cholesky.
double mahalanobis2(const std::array<double, 9>& c, const double* e, int n) {
  double l[3][3] = {};
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j) {
      double v = c[static_cast<std::size_t>(i * 3 + j)];
      for (int k = 0; k < j; ++k) v -= l[i][k] * l[j][k];
      if (i == j) {
        REQUIRE(v > 0);
        l[i][i] = std::sqrt(v);
      } else {
        l[i][j] = v / l[j][j];
      }
    }
  double z[3], out = 0;
  for (int i = 0; i < n; ++i) {
    double v = e[i];
    for (int k = 0; k < i; ++k) v -= l[i][k] * z[k];
    z[i] = v / l[i][i];
    out += z[i] * z[i];
  }
  return out;
}

}  // namespace

TEST_CASE("tracking: a map with two blobs gives two hypotheses, and the status says the cloud is split",
          "[tracking]") {
  // Two equal 1 m blobs 20 m apart, headings 90 and 270: the first map draws the cloud from both.
  const GridPlacement g{0, 0, 72.5 / 512};
  Tensor h, o;
  sim::draw_blobs({sim::Blob{26, 36, 1.0, 90}, sim::Blob{46, 36, 1.0, 270}}, g, 512, h, o);
  PoseTracker t;
  t.update(h, o, g, sim::kConvention);
  const TrackState s = t.state();
  REQUIRE(s.hypotheses.size() == 2);
  CHECK(s.hypotheses[0].weight >= s.hypotheses[1].weight);
  CHECK(s.hypotheses[0].weight + s.hypotheses[1].weight <= 1 + 1e-9);
  CHECK(s.hypotheses[1].weight > 0.4);
  for (const Hypothesis& y : s.hypotheses) {
    const bool left = y.x < 36;
    CHECK(std::hypot(y.x - (left ? 26 : 46), y.y - 36) < 0.2);
    CHECK(std::fabs(std::remainder(y.heading_deg - (left ? 90 : 270), 360.0)) < 2);
    // the blob's variance per axis (1 m^2 and the cell's step), no cross term; the heading's
    // spread is heading_sigma's (10 deg)
    CHECK(y.covariance[0] == Approx(1.0).epsilon(0.15));
    CHECK(y.covariance[4] == Approx(1.0).epsilon(0.15));
    CHECK(std::fabs(y.covariance[1]) < 0.1);
    CHECK(std::sqrt(y.covariance[8]) == Approx(10 * kRadPerDeg).epsilon(0.15));
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) CHECK(y.covariance[i * 3 + j] == y.covariance[j * 3 + i]);
  }
  // the estimate is in one of them, and its covariance is that one's spread about the estimate
  REQUIRE(s.hypothesis >= 0);
  const Hypothesis& own = s.hypotheses[static_cast<std::size_t>(s.hypothesis)];
  // (a geometric median between two equal halves lies anywhere between them: the covariance about
  // it holds its offset from its own hypothesis's mean)
  const double d2 = (s.x - own.x) * (s.x - own.x) + (s.y - own.y) * (s.y - own.y);
  CHECK(s.covariance[0] + s.covariance[4] == Approx(own.covariance[0] + own.covariance[4] + d2).epsilon(1e-6));
  CHECK(s.status != TrackStatus::Tracking);  // neither holds most of the weight

  TrackerOptions one;
  one.max_hypotheses = 1;
  PoseTracker u(one);
  u.update(h, o, g, sim::kConvention);
  CHECK(u.state().hypotheses.size() == 1);
  one.max_hypotheses = 0;
  CHECK_THROWS(PoseTracker(one));
}

TEST_CASE("tracking: weightless particles (floor 0) make no hypothesis and no NaN", "[tracking]") {
  const GridPlacement g{0, 0, 72.5 / 512};
  Tensor h, o;
  TrackerOptions opt;
  opt.floor = 0, opt.resample_fraction = 0, opt.recovery = false;
  opt.motion = TrackerOptions::Motion::RandomWalk;
  PoseTracker t(opt);
  sim::draw_blobs({sim::Blob{26, 36, 1.0, 90}, sim::Blob{46, 36, 1.0, 90}}, g, 512, h, o);
  t.update(h, o, g, sim::kConvention);
  sim::draw_blobs({sim::Blob{26, 36, 1.0, 90}}, g, 512, h, o);  // the right blob's particles get weight 0
  t.update(h, o, g, sim::kConvention);
  const TrackState s = t.state();
  REQUIRE(s.hypotheses.size() == 1);
  CHECK(s.hypotheses[0].weight == Approx(1.0));
  CHECK(s.hypothesis == 0);
  CHECK(std::hypot(s.x - 26, s.y - 36) < 0.3);
  for (double v : s.covariance) CHECK(std::isfinite(v));
  CHECK(s.covariance[0] > 0);
}

TEST_CASE("tracking: a map of tiny cells (1e-300 m) is read without overflow", "[tracking]") {
  // learn_scale's window is estimate_radius_m / cell_m cells wide: clamped to the map (UBSan checks the cast)
  const GridPlacement tiny{0, 0, 1e-300};
  Tensor h, o;
  sim::draw_blobs({sim::Blob{32, 32, 4.0, 90}}, GridPlacement{0, 0, 1}, 64, h, o);
  PoseTracker t;
  t.update(h, o, tiny, sim::kConvention);
  t.predict(0.5);
  t.update(h, o, tiny, sim::kConvention);
  const TrackState s = t.state();
  CHECK(std::isfinite(s.x));
  CHECK(std::isfinite(s.y));
  for (double v : s.covariance) CHECK(std::isfinite(v));
}

TEST_CASE("single-frame covariance: NEES near its degrees of freedom on maps of known spread", "[tracking]") {
  // Each trial: an anisotropic Gaussian map (std 1.2 and 0.5 m, turned 30 deg) around a centre
  // that is the truth + a draw from that same Gaussian (the map is the truth's posterior), and an
  // orientation field whose every cell is the true heading + N(0, 6 deg): the estimate is the
  // arg-max cell and the field there.
  const int n = 128;
  const double cell = 0.1, a = 30 * kRadPerDeg, s1 = 1.2, s2 = 0.5, hs = 6 * kRadPerDeg;
  const double ca = std::cos(a), sa = std::sin(a);
  const double cxx = ca * ca * s1 * s1 + sa * sa * s2 * s2, cyy = sa * sa * s1 * s1 + ca * ca * s2 * s2,
               cxy = ca * sa * (s1 * s1 - s2 * s2);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0, 1);
  double position = 0, heading = 0;
  const int trials = 300;
  for (int trial = 0; trial < trials; ++trial) {
    const double tx = 6.4 + 0.3 * n01(rng), ty = 6.4 + 0.3 * n01(rng), th = 0.7;
    const double u = n01(rng), v = n01(rng);
    const double mx = tx + ca * s1 * u - sa * s2 * v, my = ty + sa * s1 * u + ca * s2 * v;
    Tensor h({n, n, 1}), o({n, n, 2});
    const double det = cxx * cyy - cxy * cxy;
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < n; ++c) {
        const double dx = (c + 0.5) * cell - mx, dy = (r + 0.5) * cell - my;
        h.at(r, c, 0) = static_cast<float>(std::exp(-0.5 * (cyy * dx * dx - 2 * cxy * dx * dy + cxx * dy * dy) / det));
        const double f = th + hs * n01(rng);
        o.at(r, c, 0) = static_cast<float>(std::cos(f)), o.at(r, c, 1) = static_cast<float>(std::sin(f));
      }
    double sum = 0;
    for (int64_t i = 0; i < h.size(); ++i) sum += h[i];
    for (int64_t i = 0; i < h.size(); ++i) h[i] = static_cast<float>(h[i] / sum);
    const int64_t best = std::max_element(h.data(), h.data() + h.size()) - h.data();
    const int row = static_cast<int>(best / n), col = static_cast<int>(best % n);
    const Spread sp = spread_around(h, row, col, false);
    const double m2 = cell * cell;
    const std::array<double, 9> cov{sp.cov_cc * m2, sp.cov_rc * m2, 0, sp.cov_rc * m2, sp.cov_rr * m2, 0, 0, 0, 0};
    const double e[2] = {(col + 0.5) * cell - tx, (row + 0.5) * cell - ty};
    position += mahalanobis2(cov, e, 2);
    const double var = orientation_variance(h, o, row, col, 1.0 / cell);
    const double eh = std::remainder(std::atan2(o.at(row, col, 1), o.at(row, col, 0)) - th, 2 * kPi);
    heading += eh * eh / var;
  }
  // 2 and 1 on average; 300 trials put the means within about +-0.25 and +-0.15 of them
  CHECK(position / trials == Approx(2.0).margin(0.35));
  CHECK(heading / trials == Approx(1.0).margin(0.25));
}

TEST_CASE("tracking: a 3-DoF EKF fed the filtered poses and their covariances keeps them and gates the bad",
          "[tracking]") {
  // Two drives of the benchmark's "drive" regime (2 Hz, 25 % wrong and 15 % ambiguous maps, GNSS 8 m
  // with 3 % outliers 40 m off), with odometry. The EKF: state (x, y, heading rad clockwise), the
  // odometry as its motion (with noise a stack would give it), each frame's filtered pose as a measurement
  // of the whole state with TrackState::covariance, gated at a squared Mahalanobis distance of 49.5
  // (Autoware's ekf_localizer).
  sim::DriveParams p;
  p.frames = 300, p.dt_s = 0.5, p.min_speed = 5, p.max_speed = 14, p.max_turn_dps = 12;
  p.wrong_fraction = 0.25, p.ambiguous_fraction = 0.15, p.gnss_sigma_m = 8;
  p.gnss_outlier_fraction = 0.03, p.gnss_outlier_m = 40;
  struct Frame {
    Odometry odo;
    double z[3];                      // the filtered pose
    std::array<double, 9> cov, diag;  // TrackState::covariance, and diag(std_m^2, std_m^2, heading_std^2)
    double x, y, fix_off;             // the truth, and how far the fix is off it
  };
  std::vector<std::vector<Frame>> drives;
  Tensor h, o;
  for (uint64_t seed : {3, 4}) {
    const sim::SyntheticDrive drive(p, seed);
    TrackerOptions options;
    options.seed = seed;
    PoseTracker t(options);
    drives.emplace_back();
    for (int k = 0; k < p.frames; ++k) {
      const sim::DriveFrame& f = drive.frames()[static_cast<std::size_t>(k)];
      drive.draw(k, h, o);
      Frame fr{};
      if (k > 0) {
        fr.odo = drive.odometry(k);
        t.predict(p.dt_s, fr.odo);
      }
      t.update(h, o, f.grid, sim::kConvention);
      t.update_fix(f.fix_x, f.fix_y, p.gnss_sigma_m);
      const TrackState s = t.state();
      fr.z[0] = s.x, fr.z[1] = s.y, fr.z[2] = s.heading_deg * kRadPerDeg;
      fr.cov = s.covariance;
      const double hs = s.heading_std_deg * kRadPerDeg;
      fr.diag = {s.std_m * s.std_m, 0, 0, 0, s.std_m * s.std_m, 0, 0, 0, hs * hs};
      fr.x = f.x, fr.y = f.y, fr.fix_off = std::hypot(f.fix_x - f.x, f.fix_y - f.y);
      if (k >= 10) drives.back().push_back(fr);  // the EKF starts once the filter has settled
    }
  }
  struct Fused {
    std::vector<double> filter_errors, errors;
    int rejected = 0, rejected_good = 0, frames = 0, outlier_frames = 0, outlier_accepted = 0;
  };
  auto fuse = [&](bool with_diag) {
    Fused r;
    for (const std::vector<Frame>& d : drives) {
      double x[3] = {d[0].z[0], d[0].z[1], d[0].z[2]}, P[9];
      const std::array<double, 9>& c0 = with_diag ? d[0].diag : d[0].cov;
      std::copy(c0.begin(), c0.end(), P);
      for (std::size_t k = 1; k < d.size(); ++k) {
        const Frame& fr = d[k];
        const std::array<double, 9>& R = with_diag ? fr.diag : fr.cov;
        // predict: x += R(h) (forward, right), h += yaw; F = d/d(x, y, h)
        const double hh = x[2], fw = fr.odo.forward_m, rt = fr.odo.right_m;
        x[0] += fw * std::sin(hh) + rt * std::cos(hh);
        x[1] += -fw * std::cos(hh) + rt * std::sin(hh);
        x[2] += fr.odo.yaw_deg * kRadPerDeg;
        const double F[9] = {1, 0, fw * std::cos(hh) - rt * std::sin(hh), 0, 1, fw * std::sin(hh) + rt * std::cos(hh),
                             0, 0, 1};
        // a stack's generic odometry noise, looser than the drive's (the filter has used the odometry already)
        const double sd = 0.1 + 0.1 * std::hypot(fw, rt);
        const double sy = (1 + 0.1 * std::fabs(fr.odo.yaw_deg)) * kRadPerDeg;
        double FP[9] = {}, Pn[9] = {};
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int m = 0; m < 3; ++m) FP[i * 3 + j] += F[i * 3 + m] * P[m * 3 + j];
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int m = 0; m < 3; ++m) Pn[i * 3 + j] += FP[i * 3 + m] * F[j * 3 + m];
        Pn[0] += sd * sd, Pn[4] += sd * sd, Pn[8] += sy * sy;
        // update with the filtered pose, gated
        std::array<double, 9> S;
        for (std::size_t i = 0; i < 9; ++i) S[i] = Pn[i] + R[i];
        const double nu[3] = {fr.z[0] - x[0], fr.z[1] - x[1], std::remainder(fr.z[2] - x[2], 2 * kPi)};
        const bool good = std::hypot(fr.z[0] - fr.x, fr.z[1] - fr.y) < 1.5, outlier = fr.fix_off > 30;
        ++r.frames;
        r.outlier_frames += outlier;
        if (mahalanobis2(S, nu, 3) > 49.5) {
          ++r.rejected;
          r.rejected_good += good;
          std::copy(Pn, Pn + 9, P);
        } else {
          // K = Pn S^-1 (S symmetric: its inverse by cofactors)
          const double a = S[0], b = S[1], c = S[2], dd = S[4], e = S[5], g = S[8];
          const double det = a * (dd * g - e * e) - b * (b * g - e * c) + c * (b * e - dd * c);
          const double inv[9] = {(dd * g - e * e) / det, (c * e - b * g) / det, (b * e - c * dd) / det,
                                 (c * e - b * g) / det, (a * g - c * c) / det, (b * c - a * e) / det,
                                 (b * e - c * dd) / det, (b * c - a * e) / det, (a * dd - b * b) / det};
          double K[9] = {}, KP[9] = {};
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
              for (int m = 0; m < 3; ++m) K[i * 3 + j] += Pn[i * 3 + m] * inv[m * 3 + j];
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) x[i] += K[i * 3 + j] * nu[j];
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
              for (int m = 0; m < 3; ++m) KP[i * 3 + j] += K[i * 3 + m] * Pn[m * 3 + j];
          for (int i = 0; i < 9; ++i) P[i] = Pn[i] - KP[i];
          r.outlier_accepted += outlier;
        }
        r.filter_errors.push_back(std::hypot(fr.z[0] - fr.x, fr.z[1] - fr.y));
        r.errors.push_back(std::hypot(x[0] - fr.x, x[1] - fr.y));
      }
    }
    return r;
  };
  auto p95 = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(0.95 * static_cast<double>(v.size() - 1))];
  };
  auto mean = [](const std::vector<double>& v) {
    double s = 0;
    for (double e : v) s += e;
    return s / static_cast<double>(v.size());
  };
  const Fused now = fuse(false), before = fuse(true);
  INFO("filter mean " << mean(now.filter_errors) << " p95 " << p95(now.filter_errors) << "; fused mean "
                      << mean(now.errors) << " p95 " << p95(now.errors) << " (with diag(std^2): " << mean(before.errors)
                      << ", " << p95(before.errors) << "); rejected " << now.rejected << " of " << now.frames << " ("
                      << now.rejected_good << " good), GNSS outlier frames " << now.outlier_frames << ", accepted "
                      << now.outlier_accepted);
  // The fused track keeps the filter's accuracy (it cannot add to it: the filter has used the
  // odometry already), and does better than with the covariance before, which was ~10x too large.
  CHECK(mean(now.errors) <= mean(now.filter_errors) * 1.05);
  CHECK(p95(now.errors) <= p95(now.filter_errors) * 1.1);
  CHECK(mean(now.errors) < mean(before.errors));
  // the gate keeps the good poses: at most 1 % of the frames rejected, and the frames of GNSS
  // outliers are among those kept (the filter gated the fix itself: their poses are good)
  CHECK(now.rejected <= now.frames / 100);
  CHECK(now.rejected_good <= now.frames / 200);
  CHECK(now.outlier_frames > 5);
  CHECK(now.outlier_accepted == now.outlier_frames);
}

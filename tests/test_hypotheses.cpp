// Modes, confidence, spread and sub-cell refinement on synthetic heatmaps
// whose answers are known in closed form or by hand.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/hypotheses.hpp"

using namespace ccvpe;

namespace {

constexpr double kPi = 3.14159265358979323846;

// A Gaussian blob: centre in cell units (cell (i, j) has its centre at
// (i + 0.5, j + 0.5)), covariance (cells^2), and the mass it contributes.
struct Blob {
  double row, col;
  double var_rr, var_rc, var_cc;
  double mass;
};
Blob iso(double row, double col, double sigma, double mass) { return {row, col, sigma * sigma, 0, sigma * sigma, mass}; }
// Major axis sigma1 at angle theta (radians) from the row axis towards the column axis.
Blob rotated(double row, double col, double sigma1, double sigma2, double theta, double mass) {
  const double c = std::cos(theta), s = std::sin(theta);
  return {row, col, sigma1 * sigma1 * c * c + sigma2 * sigma2 * s * s, (sigma1 * sigma1 - sigma2 * sigma2) * s * c,
          sigma1 * sigma1 * s * s + sigma2 * sigma2 * c * c, mass};
}

// Each blob sampled at the cell centres and normalised over the grid to its
// mass; values below 1e-30 are cut to 0 (no denormal tails).
Tensor render(int n, const std::vector<Blob>& blobs, int m = -1) {
  if (m < 0) m = n;
  std::vector<double> acc(static_cast<std::size_t>(n) * m, 0.0);
  for (const Blob& b : blobs) {
    const double det = b.var_rr * b.var_cc - b.var_rc * b.var_rc;
    const double irr = b.var_cc / det, irc = -b.var_rc / det, icc = b.var_rr / det;
    std::vector<double> g(acc.size());
    double sum = 0;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < m; ++j) {
        const double dr = i + 0.5 - b.row, dc = j + 0.5 - b.col;
        const double v = std::exp(-0.5 * (irr * dr * dr + 2 * irc * dr * dc + icc * dc * dc));
        g[static_cast<std::size_t>(i) * m + j] = v;
        sum += v;
      }
    for (std::size_t k = 0; k < acc.size(); ++k) acc[k] += b.mass * g[k] / sum;
  }
  Tensor t({n, m, 1});
  for (std::size_t k = 0; k < acc.size(); ++k) t[static_cast<int64_t>(k)] = acc[k] < 1e-30 ? 0.0f : static_cast<float>(acc[k]);
  return t;
}

double disc_sum(const Tensor& t, const std::vector<std::pair<int, int>>& centres, double r) {
  double s = 0;
  for (int i = 0; i < t.dim(0); ++i)
    for (int j = 0; j < t.dim(1); ++j) {
      bool in = false;
      for (auto [ci, cj] : centres) in = in || (i - ci) * (i - ci) + (j - cj) * (j - cj) <= r * r;
      if (in) s += t.at(i, j, 0);
    }
  return s;
}

double error_of(double row, double col, double true_row, double true_col) { return std::hypot(row - true_row, col - true_col); }

}  // namespace

TEST_CASE("hypotheses: three Gaussian blobs give three modes, by peak, with their masses", "[hypotheses]") {
  // peaks: 0.5 / (2 pi 16) = 0.00497, 0.2 / (2 pi 9) = 0.00354, 0.3 / (2 pi 36) = 0.00133
  const Tensor hm = render(512, {iso(100.5, 100.5, 4, 0.5), iso(300.5, 200.5, 6, 0.3), iso(400.5, 420.5, 3, 0.2)});
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 10, 30);
  REQUIRE(modes.size() == 3);
  CHECK(modes[0].row == 100);
  CHECK(modes[0].col == 100);
  CHECK(modes[1].row == 400);
  CHECK(modes[1].col == 420);
  CHECK(modes[2].row == 300);
  CHECK(modes[2].col == 200);
  // 30 cells = 5 sigma of the widest blob: each disc holds its blob's mass.
  CHECK(modes[0].mass == Approx(0.5).margin(1e-4));
  CHECK(modes[1].mass == Approx(0.2).margin(1e-4));
  CHECK(modes[2].mass == Approx(0.3).margin(1e-4));
  for (const Mode& m : modes) CHECK(m.probability == Approx(hm.at(m.row, m.col, 0)));
  CHECK(modes[0].probability > modes[1].probability);
  CHECK(modes[1].probability > modes[2].probability);
  // The first mode is the arg-max cell of Model::estimate's rule.
  const int64_t best = std::max_element(hm.data(), hm.data() + hm.size()) - hm.data();
  CHECK(modes[0].row * 512 + modes[0].col == best);
  CHECK(modes[0].mass == Approx(confidence(hm, modes[0].row, modes[0].col, 30)).epsilon(1e-12));
}

TEST_CASE("hypotheses: max_modes keeps the highest peaks", "[hypotheses]") {
  const Tensor hm = render(512, {iso(100.5, 100.5, 4, 0.5), iso(300.5, 200.5, 6, 0.3), iso(400.5, 420.5, 3, 0.2)});
  const std::vector<Mode> two = find_modes(hm, Tensor(), 2, 30);
  REQUIRE(two.size() == 2);
  CHECK((two[0].row == 100 && two[1].row == 400));
  const std::vector<Mode> one = find_modes(hm, Tensor(), 1, 30);
  REQUIRE(one.size() == 1);
  CHECK(one[0].row == 100);
  CHECK_THROWS_AS(find_modes(hm, Tensor(), 0, 30), Error);
}

TEST_CASE("hypotheses: the NMS radius suppresses nearby peaks and masses are exclusive", "[hypotheses]") {
  // Two blobs 10 cells apart (rows 200 and 210), sigma 2: two local maxima.
  const Tensor hm = render(512, {iso(200.5, 300.5, 2, 0.6), iso(210.5, 300.5, 2, 0.4)});
  const std::vector<Mode> separate = find_modes(hm, Tensor(), 5, 4);
  REQUIRE(separate.size() == 2);
  CHECK((separate[0].row == 200 && separate[1].row == 210));

  const std::vector<Mode> merged = find_modes(hm, Tensor(), 5, 20);
  REQUIRE(merged.size() == 1);
  CHECK(merged[0].row == 200);
  CHECK(merged[0].mass == Approx(1.0).margin(1e-4));  // both blobs lie within 20 cells

  // Radius 8: the discs overlap; the first mode claims its whole disc, the
  // second the rest of its own, so the masses add up to the union's sum.
  const std::vector<Mode> overlap = find_modes(hm, Tensor(), 5, 10.5);
  REQUIRE(overlap.size() == 1);  // 10 cells apart, radius 10.5: suppressed
  const std::vector<Mode> pair = find_modes(hm, Tensor(), 5, 8);
  REQUIRE(pair.size() == 2);
  const double first = disc_sum(hm, {{200, 300}}, 8);
  const double both = disc_sum(hm, {{200, 300}, {210, 300}}, 8);
  CHECK(pair[0].mass == Approx(first).epsilon(1e-9));
  CHECK(pair[1].mass == Approx(both - first).epsilon(1e-9));
  CHECK(pair[1].mass < confidence(hm, 210, 300, 8));  // the shared cells went to the first
  CHECK(pair[0].mass + pair[1].mass <= 1.0 + 1e-6);
}

TEST_CASE("hypotheses: a plateau gives one mode at its first cell in row-major order", "[hypotheses]") {
  Tensor hm({8, 8, 1});
  for (int i = 3; i <= 4; ++i)
    for (int j = 3; j <= 4; ++j) hm.at(i, j, 0) = 0.25f;
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 10, 0);
  REQUIRE(modes.size() == 1);
  CHECK(modes[0].row == 3);
  CHECK(modes[0].col == 3);
  CHECK(modes[0].mass == Approx(0.25));

  // Two equal isolated peaks: row-major order, as the arg-max.
  Tensor two({8, 8, 1});
  two.at(5, 1, 0) = 0.5f;
  two.at(1, 6, 0) = 0.5f;
  const std::vector<Mode> m2 = find_modes(two, Tensor(), 10, 1);
  REQUIRE(m2.size() == 2);
  CHECK((m2[0].row == 1 && m2[0].col == 6));
  CHECK((m2[1].row == 5 && m2[1].col == 1));
  CHECK(m2[0].row * 8 + m2[0].col == std::max_element(two.data(), two.data() + two.size()) - two.data());
  // A plateau next to a higher cell is no mode.
  Tensor slope({4, 4, 1});
  slope.at(1, 1, 0) = 0.3f;
  slope.at(1, 2, 0) = 0.3f;
  slope.at(2, 2, 0) = 0.4f;
  const std::vector<Mode> m3 = find_modes(slope, Tensor(), 10, 0);
  REQUIRE(m3.size() == 1);
  CHECK((m3[0].row == 2 && m3[0].col == 2));
}

TEST_CASE("hypotheses: modes at the border of the map", "[hypotheses]") {
  // Centred on the corner cell (0, 511): a quarter of the blob is there.
  const Tensor hm = render(512, {iso(0.5, 511.5, 3, 1.0)});
  const std::vector<Mode> modes = find_modes(hm, Tensor(), 3, 12);
  REQUIRE(modes.size() == 1);
  CHECK(modes[0].row == 0);
  CHECK(modes[0].col == 511);
  CHECK(modes[0].mass == Approx(1.0).margin(1e-3));  // 4 sigma: 1 - exp(-8) = 0.99966
  CHECK(std::isfinite(modes[0].sub_row));
  CHECK(modes[0].sub_row == Approx(0.5).margin(1e-3));
  CHECK(modes[0].sub_col == Approx(511.5).margin(1e-3));
  CHECK(modes[0].sub_row >= 0.5);  // clamped to the map's cell centres
  CHECK(modes[0].sub_col <= 511.5);

  // On the top edge at a non-integer column: the column is still refined.
  const Tensor edge = render(512, {iso(0.8, 300.2, 3, 1.0)});
  const std::vector<Mode> e = find_modes(edge, Tensor(), 1, 12);
  REQUIRE(e.size() == 1);
  CHECK(e[0].row == 0);
  CHECK(e[0].col == 300);  // centre 300.5 is the nearest
  CHECK(e[0].sub_col == Approx(300.2).margin(1e-3));
  CHECK(e[0].sub_row == Approx(0.8).margin(1e-3));  // the window's rows 0..2 still fit
  // With a 3 x 3 window the border leaves too few cells: only the column moves.
  const SubCell k1 = refine_peak(edge, 0, 300, Refinement::Quadratic, 1);
  CHECK(k1.row == Approx(0.5));
  CHECK(k1.col == Approx(300.2).margin(1e-3));
}

TEST_CASE("hypotheses: confidence is the plain sum within the radius, hand-computed", "[hypotheses]") {
  Tensor hm({5, 5, 1});
  float v = 1;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) hm.at(i, j, 0) = v++ / 325.0f;  // 1..25, sum 325
  auto cell = [&](int i, int j) { return static_cast<double>(hm.at(i, j, 0)); };
  CHECK(confidence(hm, 2, 2, 0) == Approx(cell(2, 2)));
  // radius 1: the cross
  CHECK(confidence(hm, 2, 2, 1) == Approx(cell(2, 2) + cell(1, 2) + cell(3, 2) + cell(2, 1) + cell(2, 3)));
  // radius 1.5: the 3 x 3 block (d^2 = 2 <= 2.25): 7+8+9+12+13+14+17+18+19 = 117
  CHECK(confidence(hm, 2, 2, 1.5) == Approx(117.0 / 325));
  // radius 2 at the corner (0, 0): (0,0) (0,1) (0,2) (1,0) (1,1) (2,0) = 1+2+3+6+7+11 = 30
  CHECK(confidence(hm, 0, 0, 2) == Approx(30.0 / 325));
  // a radius past the map: everything
  CHECK(confidence(hm, 4, 4, 100) == Approx(1.0));
  CHECK(confidence(hm, 4, 4, 1e12) == Approx(1.0));
  CHECK_THROWS_AS(confidence(hm, 5, 0, 1), Error);
  CHECK_THROWS_AS(confidence(hm, 0, -1, 1), Error);
  CHECK_THROWS_AS(confidence(hm, 0, 0, -1), Error);
  CHECK_THROWS_AS(confidence(hm, 0, 0, std::nan("")), Error);
}

TEST_CASE("hypotheses: covariance of a rotated anisotropic Gaussian matches the analytic values", "[hypotheses]") {
  const double theta = 30 * kPi / 180;
  const Blob b = rotated(256.5, 240.5, 8, 3, theta, 1.0);
  const Tensor hm = render(512, {b});
  const Spread s = spread_around(hm, 256, 240);
  CHECK(s.valid);
  // analytic: rr = 64 cos^2 + 9 sin^2 = 50.25, rc = 55 sin cos = 23.816, cc = 64 sin^2 + 9 cos^2 = 22.75
  CHECK(s.cov_rr == Approx(50.25).epsilon(1e-4));
  CHECK(s.cov_rc == Approx(55 * std::sin(theta) * std::cos(theta)).epsilon(1e-4));
  CHECK(s.cov_cc == Approx(22.75).epsilon(1e-4));
  // Around a cell off the centre: second moments grow by the offset squared.
  const Spread off = spread_around(hm, 250, 240);
  CHECK(off.cov_rr == Approx(50.25 + 36).epsilon(1e-4));
  CHECK(off.cov_cc == Approx(22.75).epsilon(1e-4));
}

TEST_CASE("hypotheses: radius95 of an isotropic Gaussian and of a uniform disc", "[hypotheses]") {
  // Gaussian: P(d <= r) = 1 - exp(-r^2 / 2 sigma^2) -> r95 = sigma sqrt(2 ln 20) = 24.477 for sigma 10.
  const Tensor g = render(512, {iso(256.5, 256.5, 10, 1.0)});
  const Spread sg = spread_around(g, 256, 256);
  CHECK(sg.valid);
  CHECK(sg.radius95_cells == Approx(10 * std::sqrt(2 * std::log(20.0))).margin(0.5));
  CHECK(sg.cov_rr == Approx(100).epsilon(1e-4));
  CHECK(sg.cov_rc == Approx(0).margin(1e-6));

  // Uniform disc of radius 60: mass ~ area, r95 = 60 sqrt(0.95) = 58.48.
  Tensor d({512, 512, 1});
  int count = 0;
  for (int i = 0; i < 512; ++i)
    for (int j = 0; j < 512; ++j) count += (i - 256) * (i - 256) + (j - 256) * (j - 256) <= 3600;
  for (int i = 0; i < 512; ++i)
    for (int j = 0; j < 512; ++j)
      if ((i - 256) * (i - 256) + (j - 256) * (j - 256) <= 3600) d.at(i, j, 0) = 1.0f / count;
  const Spread sd = spread_around(d, 256, 256);
  CHECK(sd.valid);
  CHECK(sd.radius95_cells == Approx(60 * std::sqrt(0.95)).margin(0.6));
  CHECK(sd.cov_rr == Approx(3600.0 / 4).epsilon(0.01));  // E[x^2] = R^2 / 4 for a disc
  // A single cell: radius 0.
  Tensor one({16, 16, 1});
  one.at(3, 4, 0) = 1;
  CHECK(spread_around(one, 3, 4).radius95_cells == 0);
  CHECK(spread_around(one, 3, 7).radius95_cells == Approx(3));
}

TEST_CASE("hypotheses: degenerate maps stay finite and are flagged", "[hypotheses]") {
  SECTION("all zero") {
    const Tensor z({64, 64, 1});
    const HeatmapCheck c = check_heatmap(z);
    CHECK_FALSE(c.ok);
    CHECK(c.problem.find("zero") != std::string::npos);
    CHECK(find_modes(z, Tensor(), 5, 3).empty());
    CHECK(confidence(z, 10, 10, 5) == 0);
    const Spread s = spread_around(z, 10, 10);
    CHECK_FALSE(s.valid);
    CHECK(s.cov_rr == 0);
    CHECK(s.radius95_cells == 0);
    const SubCell sc = refine_peak(z, 10, 10);
    CHECK(sc.row == 10.5);
    CHECK(sc.col == 10.5);
  }
  SECTION("NaN, infinity and negative cells count as zero") {
    Tensor hm = render(64, {iso(30.5, 30.5, 2, 1.0)});
    hm.at(30, 31, 0) = std::numeric_limits<float>::quiet_NaN();
    hm.at(5, 5, 0) = std::numeric_limits<float>::infinity();
    hm.at(6, 6, 0) = -1.0f;
    const HeatmapCheck c = check_heatmap(hm);
    CHECK_FALSE(c.ok);
    CHECK(c.non_finite == 2);
    CHECK(c.negative == 1);
    CHECK(c.problem.find("NaN") != std::string::npos);
    const std::vector<Mode> modes = find_modes(hm, Tensor(), 3, 5);
    REQUIRE_FALSE(modes.empty());
    CHECK((modes[0].row == 30 && modes[0].col == 30));
    for (const Mode& m : modes) {
      CHECK(std::isfinite(m.mass));
      CHECK(std::isfinite(m.sub_row));
      CHECK(std::isfinite(m.sub_col));
    }
    CHECK(std::isfinite(confidence(hm, 30, 30, 100)));
    const Spread s = spread_around(hm, 30, 30);
    CHECK_FALSE(s.valid);
    CHECK(std::isfinite(s.cov_rr));
    CHECK(std::isfinite(s.cov_rc));
    CHECK(std::isfinite(s.radius95_cells));
  }
  SECTION("not summing to one") {
    Tensor hm = render(64, {iso(30.5, 30.5, 2, 2.0)});
    const HeatmapCheck c = check_heatmap(hm);
    CHECK_FALSE(c.ok);
    CHECK(c.total == Approx(2.0).epsilon(1e-5));
    CHECK(c.problem.find("sum") != std::string::npos);
    const Spread s = spread_around(hm, 30, 30);
    CHECK_FALSE(s.valid);
    CHECK(s.cov_rr == Approx(4.0).epsilon(1e-3));  // moments are normalised by the total
    CHECK(check_heatmap(render(64, {iso(30.5, 30.5, 2, 1.0)})).ok);
  }
  SECTION("shapes and arguments") {
    const Tensor hm = render(32, {iso(10.5, 10.5, 2, 1.0)});
    CHECK_THROWS_AS(find_modes(Tensor({32, 32, 2}), Tensor(), 3, 2), Error);
    CHECK_THROWS_AS(find_modes(hm, Tensor({32, 31, 2}), 3, 2), Error);
    CHECK_THROWS_AS(find_modes(hm, Tensor({32, 32, 1}), 3, 2), Error);
    CHECK_THROWS_AS(find_modes(hm, Tensor(), 3, -1), Error);
    CHECK_THROWS_AS(spread_around(hm, 32, 0), Error);
    CHECK_THROWS_AS(check_heatmap(Tensor({32, 32})), Error);
    CHECK_THROWS_AS(refine_peak(hm, 10, 10, Refinement::Centroid, -1), Error);
    CHECK_THROWS_AS(refine_peak(hm, 10, 10, Refinement::Quadratic, 0), Error);
    CHECK_THROWS_AS(find_modes(hm, Tensor(), 3, 2, {Refinement::Quadratic, 0}), Error);
    CHECK(refine_peak(hm, 10, 10, Refinement::Quadratic, 1 << 30).row == Approx(10.5).margin(1e-3));
  }
}

TEST_CASE("hypotheses: the native angle is read from the orientation field at the mode", "[hypotheses]") {
  const Tensor hm = render(64, {iso(20.5, 40.5, 2, 0.7), iso(50.5, 10.5, 2, 0.3)});
  Tensor ori({64, 64, 2});
  ori.at(20, 40, 0) = static_cast<float>(std::cos(30 * kPi / 180));
  ori.at(20, 40, 1) = static_cast<float>(std::sin(30 * kPi / 180));
  ori.at(50, 10, 0) = 0.0f;
  ori.at(50, 10, 1) = -2.0f;  // not unit: the angle only
  const std::vector<Mode> modes = find_modes(hm, ori, 5, 5);
  REQUIRE(modes.size() == 2);
  CHECK(modes[0].native_angle_deg == Approx(30).margin(1e-4));
  CHECK(modes[1].native_angle_deg == Approx(270).margin(1e-4));
  CHECK(find_modes(hm, Tensor(), 5, 5)[0].native_angle_deg == 0);
}

TEST_CASE("hypotheses: sub-cell refinement beats the arg-max on Gaussian blobs", "[hypotheses]") {
  // sigma 3 cells, centres at non-integer positions in cell units.
  double worst_argmax = 0, worst_quadratic = 0, worst_centroid = 0, mean_argmax = 0, mean_quadratic = 0;
  int count = 0;
  for (double fr : {0.1, 0.37, 0.5, 0.73, 0.95})
    for (double fc : {0.05, 0.3, 0.62, 0.88}) {
      const double r0 = 200 + fr, c0 = 150 + fc;
      const Tensor hm = render(512, {iso(r0, c0, 3, 1.0)});
      const Mode q = find_modes(hm, Tensor(), 1, 10, {Refinement::Quadratic, 2})[0];
      const Mode n = find_modes(hm, Tensor(), 1, 10, {Refinement::None, 2})[0];
      const Mode c = find_modes(hm, Tensor(), 1, 10, {Refinement::Centroid, 2})[0];
      CHECK(n.sub_row == n.row + 0.5);
      CHECK(n.sub_col == n.col + 0.5);
      const double ea = error_of(n.sub_row, n.sub_col, r0, c0);
      const double eq = error_of(q.sub_row, q.sub_col, r0, c0);
      const double ec = error_of(c.sub_row, c.sub_col, r0, c0);
      worst_argmax = std::max(worst_argmax, ea);
      worst_quadratic = std::max(worst_quadratic, eq);
      worst_centroid = std::max(worst_centroid, ec);
      mean_argmax += ea;
      mean_quadratic += eq;
      ++count;
      CHECK(eq < 0.01);
      if (ea > 0.05) CHECK(eq < ea);
    }
  mean_argmax /= count;
  mean_quadratic /= count;
  INFO("arg-max worst " << worst_argmax << " mean " << mean_argmax << ", quadratic worst " << worst_quadratic
                        << " mean " << mean_quadratic << ", centroid(k=2) worst " << worst_centroid);
  CHECK(worst_quadratic < 0.01);
  CHECK(worst_quadratic < worst_argmax);
  CHECK(worst_centroid < worst_argmax);
  CHECK(worst_argmax > 0.4);  // the grid alone is off by up to half a cell per axis

  // The named case: centre (200.3, 150.7), sigma 3.
  const Tensor hm = render(512, {iso(200.3, 150.7, 3, 1.0)});
  const Mode q = find_modes(hm, Tensor(), 1, 10)[0];
  CHECK(error_of(q.sub_row, q.sub_col, 200.3, 150.7) < 0.1);
  CHECK(error_of(q.sub_row, q.sub_col, 200.3, 150.7) < error_of(q.row + 0.5, q.col + 0.5, 200.3, 150.7));

  // Noisy logits (uniform noise of standard deviation 0.05 added to log p):
  // the 5 x 5 least-squares fit averages it out, the arg-max cannot.
  std::mt19937 rng(12345);
  auto uniform = [&] { return (rng() - double(rng.min())) / (double(rng.max()) - rng.min()); };
  double noisy_argmax = 0, noisy_quadratic = 0;
  for (int t = 0; t < 20; ++t) {
    const double r0 = 150 + 200 * uniform(), c0 = 150 + 200 * uniform();
    Tensor noisy = render(512, {iso(r0, c0, 3, 1.0)});
    double sum = 0;
    for (int64_t k = 0; k < noisy.size(); ++k) {
      noisy[k] = static_cast<float>(noisy[k] * std::exp(0.05 * std::sqrt(3.0) * (2 * uniform() - 1)));
      sum += noisy[k];
    }
    for (int64_t k = 0; k < noisy.size(); ++k) noisy[k] = static_cast<float>(noisy[k] / sum);
    const Mode m = find_modes(noisy, Tensor(), 1, 10)[0];
    noisy_argmax += error_of(m.row + 0.5, m.col + 0.5, r0, c0) / 20;
    noisy_quadratic += error_of(m.sub_row, m.sub_col, r0, c0) / 20;
  }
  INFO("noisy: arg-max mean " << noisy_argmax << ", quadratic mean " << noisy_quadratic);
  CHECK(noisy_quadratic < 0.5 * noisy_argmax);
  CHECK(noisy_quadratic < 0.25);

  // A rotated anisotropic blob: the 2-D fit takes the cross term.
  const Tensor rot = render(512, {rotated(300.21, 100.83, 6, 2, 0.6, 1.0)});
  const Mode r = find_modes(rot, Tensor(), 1, 10)[0];
  CHECK(error_of(r.sub_row, r.sub_col, 300.21, 100.83) < 0.01);
}

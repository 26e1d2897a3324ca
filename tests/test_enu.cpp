// EnuPose against PROJ (UTM positions, proj_factors' convergence; the
// topocentric conversion for local frames) and the ECEF geometry of the
// local tangent plane; orientation_variance on synthetic fields of set spread.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include <proj.h>

#include "ccvpe/enu.hpp"
#include "ccvpe/hypotheses.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180;

// PROJ: lat / lon -> the target's (x, y); target "EPSG:N" or a pipeline.
std::pair<double, double> proj_xy(const char* target, double lat, double lon, bool pipeline = false) {
  PJ_CONTEXT* c = proj_context_create();
  PJ* p = pipeline ? proj_create(c, target) : proj_create_crs_to_crs(c, "EPSG:4326", target, nullptr);
  REQUIRE(p);
  PJ* n = pipeline ? p : proj_normalize_for_visualization(c, p);
  const PJ_COORD in = pipeline ? proj_coord(lon * kDeg, lat * kDeg, 0, 0) : proj_coord(lon, lat, 0, 0);
  const PJ_COORD r = proj_trans(n, PJ_FWD, in);
  if (n != p) proj_destroy(n);
  proj_destroy(p);
  proj_context_destroy(c);
  return {r.xy.x, r.xy.y};
}
}  // namespace

TEST_CASE("enu: UTM frame against PROJ, yaw where grid and true north differ by 2.5 deg", "[enu]") {
  const double lat = 60.0, lon = 11.9;  // zone 32, 2.9 deg east of its meridian
  const EnuPose p = enu_pose(lat, lon, 30.0, 0.0, {4, 0, 0, 0, 1, 0, 0, 0, 0.01});
  CHECK(p.frame == "utm:32N");
  const auto [x, y] = proj_xy("EPSG:32632", lat, lon);
  CHECK(std::fabs(p.x_m - x) < 1e-3);
  CHECK(std::fabs(p.y_m - y) < 1e-3);
  PJ_CONTEXT* c = proj_context_create();
  PJ* utm = proj_create(c, "EPSG:32632");
  const double gamma = proj_factors(utm, proj_coord(lon * kDeg, lat * kDeg, 0, 0)).meridian_convergence;
  proj_destroy(utm);
  proj_context_destroy(c);
  CHECK(gamma > 1 * kDeg);
  // heading 30 deg from true north = 30 - gamma from grid north = 90 - 30 + gamma from grid east
  CHECK(std::fabs(p.yaw_rad - (60 * kDeg + gamma)) < 1e-6);
  CHECK(p.covariance[8] == 0.01);
  CHECK(p.covariance[2] == 0);
  // Image up at true north: the image's x axis (variance 4) is true east, gamma from grid east.
  const double cg = std::cos(gamma), sg = std::sin(gamma);
  CHECK(std::fabs(p.covariance[0] - (4 * cg * cg + sg * sg)) < 1e-6);
  CHECK(std::fabs(p.covariance[4] - (4 * sg * sg + cg * cg)) < 1e-6);
  // Image up at grid north: the covariance is the image's, y flipped.
  const EnuPose g = enu_pose(lat, lon, 30.0, gamma / kDeg, {4, 0.5, 0, 0.5, 1, 0, 0, 0, 0});
  CHECK(std::fabs(g.covariance[0] - 4) < 1e-9);
  CHECK(std::fabs(g.covariance[1] + 0.5) < 1e-9);
  CHECK(std::fabs(g.covariance[4] - 1) < 1e-9);
  // ... and the heading's terms negated into yaw's (counter-clockwise): J = diag(1, -1, -1).
  const EnuPose h = enu_pose(lat, lon, 30.0, gamma / kDeg, {4, 0.5, 0.2, 0.5, 1, -0.3, 0.2, -0.3, 0.04});
  const double expected[9] = {4, -0.5, -0.2, -0.5, 1, -0.3, -0.2, -0.3, 0.04};
  for (int i = 0; i < 9; ++i) CHECK(std::fabs(h.covariance[static_cast<std::size_t>(i)] - expected[i]) < 1e-9);
  // Southern hemisphere, yaw in (-pi, pi].
  const EnuPose s = enu_pose(-33.9, 151.2, 180.0, 0, {1, 0, 0, 0, 1, 0, 0, 0, 0});
  CHECK(s.frame == "utm:56S");
  CHECK(s.yaw_rad > -kPi);
  CHECK(s.yaw_rad <= kPi);
}

TEST_CASE("enu: local tangent plane against PROJ's topocentric conversion", "[enu]") {
  const EnuOrigin o{52.0, 4.36, 0};
  const double lat = 52.1, lon = 4.70;  // ~25 km away
  const EnuPose p = enu_pose(lat, lon, 75.0, 0.0, {1, 0, 0, 0, 1, 0, 0, 0, 0}, o);
  CHECK(p.frame == "local:52,4.36,0");
  const auto [x, y] = proj_xy(
      "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 +lat_0=52 +lon_0=4.36 +h_0=0",
      lat, lon, true);
  CHECK(std::fabs(p.x_m - x) < 1e-3);
  CHECK(std::fabs(p.y_m - y) < 1e-3);
  // The heading's tangent at the point (ECEF), in the origin's east / north.
  const double f = lat * kDeg, l = lon * kDeg, f0 = o.lat * kDeg, l0 = o.lon * kDeg, h = 75 * kDeg;
  const double n[3] = {-std::sin(f) * std::cos(l), -std::sin(f) * std::sin(l), std::cos(f)};
  const double e[3] = {-std::sin(l), std::cos(l), 0};
  const double e0[3] = {-std::sin(l0), std::cos(l0), 0};
  const double n0[3] = {-std::sin(f0) * std::cos(l0), -std::sin(f0) * std::sin(l0), std::cos(f0)};
  double de = 0, dn = 0;
  for (int i = 0; i < 3; ++i) {
    const double d = std::cos(h) * n[i] + std::sin(h) * e[i];
    de += d * e0[i], dn += d * n0[i];
  }
  CHECK(std::fabs(p.yaw_rad - std::atan2(dn, de)) < 1e-6);
  CHECK(std::fabs(p.yaw_rad - (90 - 75) * kDeg) > 0.2 * kDeg);  // the plane's north is not the point's
}

TEST_CASE("enu: --enu-origin parsing", "[enu]") {
  const EnuOrigin o = parse_enu_origin_arg("52.0,4.36,12.5");
  CHECK(o.lat == 52.0);
  CHECK(o.lon == 4.36);
  CHECK(o.height == 12.5);
  CHECK(parse_enu_origin_arg("52,4.36").height == 0);
  CHECK_THROWS_WITH(parse_enu_origin_arg("52,4.36,x"), Contains("--enu-origin") && Contains("height"));
  CHECK_THROWS_WITH(parse_enu_origin_arg("95,4"), Contains("--enu-origin") && Contains("latitude"));
}

namespace {
// A uniform heatmap and an orientation field of angles theta0 + sigma z, z standard normal.
void field(Tensor& heat, Tensor& ori, double sigma, uint32_t seed) {
  heat = Tensor({101, 101, 1});
  ori = Tensor({101, 101, 2});
  std::mt19937 rng(seed);
  std::normal_distribution<double> z(0, 1);
  for (int64_t i = 0; i < 101; ++i)
    for (int64_t j = 0; j < 101; ++j) {
      heat.at(i, j, 0) = 1.0f / (101 * 101);
      const double a = 1.0 + sigma * z(rng);
      ori.at(i, j, 0) = static_cast<float>(2 * std::cos(a));  // any length: normalised
      ori.at(i, j, 1) = static_cast<float>(2 * std::sin(a));
    }
}
}  // namespace

TEST_CASE("orientation_variance: synthetic fields of set spread", "[enu][hypotheses]") {
  Tensor heat, ori;
  for (const double sigma : {0.05, 0.2, 0.5}) {
    field(heat, ori, sigma, 7);
    // ~7850 cells within 50: the sample variance is within ~5% of sigma^2.
    const double v = orientation_variance(heat, ori, 50, 50, 50);
    INFO("sigma " << sigma << " variance " << v);
    CHECK(std::fabs(v / (sigma * sigma) - 1) < 0.06);
  }
  // Two directions +-a, equal weights: R = cos a exactly.
  field(heat, ori, 0, 1);
  for (int64_t i = 0; i < 101; ++i)
    for (int64_t j = 0; j < 101; ++j) {
      const double a = ((i + j) % 2 ? 0.3 : -0.3) + 2.0;
      ori.at(i, j, 0) = static_cast<float>(std::cos(a)), ori.at(i, j, 1) = static_cast<float>(std::sin(a));
    }
  CHECK(std::fabs(orientation_variance(heat, ori, 50, 50, 50) - (-2 * std::log(std::cos(0.3)))) < 1e-5);  // float32 fields
  // Radius 0: the cell alone, no spread.
  CHECK(orientation_variance(heat, ori, 50, 50, 0) < 1e-12);
  // Opposite directions cancel: the cap of a uniform heading.
  ori.at(50, 51, 0) = -ori.at(50, 50, 0), ori.at(50, 51, 1) = -ori.at(50, 50, 1);
  Tensor two({101, 101, 1});
  two.at(50, 50, 0) = 0.5f, two.at(50, 51, 0) = 0.5f;
  CHECK(orientation_variance(two, ori, 50, 50, 3) == Approx(kPi * kPi / 3));
  CHECK_THROWS_WITH(orientation_variance(heat, Tensor({5, 5, 2}), 50, 50, 3), Contains("orientation"));
}

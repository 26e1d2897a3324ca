#include <catch2/catch.hpp>

#include <cmath>

#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"

TEST_CASE("evaluation: smallest angle difference") {
  CHECK(ccvpe::angle_difference_deg(350, 10) == Approx(20));
  CHECK(ccvpe::angle_difference_deg(10, 350) == Approx(20));
  CHECK(ccvpe::angle_difference_deg(0, 180) == Approx(180));
  CHECK(ccvpe::angle_difference_deg(-90, 90) == Approx(180));
  CHECK(ccvpe::angle_difference_deg(725, 0) == Approx(5));
  CHECK(ccvpe::angle_difference_deg(359.5, 0.5) == Approx(1));
  CHECK(ccvpe::angle_difference_deg(123, 123) == 0);
}

TEST_CASE("evaluation: localization, lateral and longitudinal errors w.r.t. the true heading") {
  // The prediction is 3 px right of and 4 px above the truth; 0.5 m/px:
  // 1.5 m right, 2 m up, 2.5 m in all.
  auto at = [](double gt_heading, double pred_heading = 0) {
    return ccvpe::pose_errors(103, 96, pred_heading, 100, 100, gt_heading, 0.5);
  };
  const ccvpe::PoseErrors up = at(0, 350);  // true heading: aerial up
  CHECK(up.localization_m == Approx(2.5));
  CHECK(up.longitudinal_m == Approx(2.0));
  CHECK(up.lateral_m == Approx(1.5));
  CHECK(up.orientation_deg == Approx(10));
  const ccvpe::PoseErrors right = at(90);  // heading right: along = the 1.5 m, across = the 2 m
  CHECK(right.longitudinal_m == Approx(1.5));
  CHECK(right.lateral_m == Approx(2.0));
  CHECK(right.orientation_deg == Approx(90));
  const ccvpe::PoseErrors down = at(180);
  CHECK(down.longitudinal_m == Approx(2.0));
  CHECK(down.lateral_m == Approx(1.5));
  const ccvpe::PoseErrors left = at(270);
  CHECK(left.longitudinal_m == Approx(1.5));
  CHECK(left.lateral_m == Approx(2.0));
  // 45 deg (up-right): along = (1.5 + 2) / sqrt 2, across = (2 - 1.5) / sqrt 2
  const ccvpe::PoseErrors diag = at(45, 350);
  CHECK(diag.longitudinal_m == Approx(3.5 / std::sqrt(2.0)));
  CHECK(diag.lateral_m == Approx(0.5 / std::sqrt(2.0)));
  CHECK(diag.localization_m == Approx(2.5));
  CHECK(diag.orientation_deg == Approx(55));
  // a perfect position
  const ccvpe::PoseErrors zero = ccvpe::pose_errors(10, 20, 0, 10, 20, 33, 0.2);
  CHECK(zero.localization_m == 0);
  CHECK(zero.lateral_m == 0);
  CHECK(zero.longitudinal_m == 0);
  CHECK_THROWS_AS(ccvpe::pose_errors(0, 0, 0, 0, 0, 0, 0), ccvpe::Error);
  CHECK_THROWS_AS(ccvpe::pose_errors(0, 0, 0, 0, 0, 0, -1), ccvpe::Error);
}

TEST_CASE("evaluation: grid cell of an aerial pixel") {
  // 640 px image, 512 grid: 1.25 px per cell
  CHECK(ccvpe::grid_cell_at(0, 0, 640, 640, 512, 512).col == 0);
  CHECK(ccvpe::grid_cell_at(1.2499, 0, 640, 640, 512, 512).col == 0);
  CHECK(ccvpe::grid_cell_at(1.25, 0, 640, 640, 512, 512).col == 1);
  const ccvpe::GridCell c = ccvpe::grid_cell_at(323.125, 149.375, 640, 640, 512, 512);  // the centre of (119, 258)
  CHECK(c.row == 119);
  CHECK(c.col == 258);
  const ccvpe::GridCell last = ccvpe::grid_cell_at(639.99, 799.99, 640, 800, 512, 512);
  CHECK(last.col == 511);
  CHECK(last.row == 511);
  CHECK(ccvpe::grid_cell_at(100, 50, 200, 100, 4, 8).col == 4);  // non-square: 25 px per column
  CHECK(ccvpe::grid_cell_at(100, 50, 200, 100, 4, 8).row == 2);  // 25 px per row
  CHECK_THROWS_AS(ccvpe::grid_cell_at(640, 0, 640, 640, 512, 512), ccvpe::Error);
  CHECK_THROWS_AS(ccvpe::grid_cell_at(-0.1, 0, 640, 640, 512, 512), ccvpe::Error);
  CHECK_THROWS_AS(ccvpe::grid_cell_at(0, NAN, 640, 640, 512, 512), ccvpe::Error);
}

TEST_CASE("evaluation: mean, median and strict shares") {
  CHECK(ccvpe::mean_of({1, 2, 6}) == Approx(3));
  CHECK(ccvpe::median_of({5, 1, 3}) == 3);
  CHECK(ccvpe::median_of({4, 1, 3, 10}) == 3.5);
  CHECK(ccvpe::median_of({}) == 0);
  CHECK(ccvpe::share_below({0.5, 1, 2.9, 3, 7}, 1) == Approx(0.2));  // 1 itself is not under 1
  CHECK(ccvpe::share_below({0.5, 1, 2.9, 3, 7}, 3) == Approx(0.6));
  CHECK(ccvpe::share_below({}, 3) == 0);
}

namespace {
ccvpe::PairResult pair(int64_t index, double confidence, double loc, double ori, double lat = 0, double lon = 0,
                       double p_gt = 0) {
  ccvpe::PairResult r;
  r.index = index;
  r.confidence = confidence;
  r.errors.localization_m = loc;
  r.errors.orientation_deg = ori;
  r.errors.lateral_m = lat;
  r.errors.longitudinal_m = lon;
  r.probability_at_gt = p_gt;
  return r;
}
}  // namespace

TEST_CASE("evaluation: error-vs-confidence ranking of Fig. 8") {
  // Ranked: index 1 (0.9), 2 (0.7), then the tie 0.5 by index: 0, 3.
  const std::vector<ccvpe::PairResult> rs = {pair(0, 0.5, 10, 20), pair(1, 0.9, 1, 2), pair(2, 0.7, 2, 4),
                                             pair(3, 0.5, 4, 8)};
  const std::vector<ccvpe::RankingRow> r = ccvpe::confidence_ranking(rs, 10);
  REQUIRE(r.size() == 10);
  // counts ceil(s * 4 / 10): 1 1 2 2 2 3 3 4 4 4
  const std::size_t counts[10] = {1, 1, 2, 2, 2, 3, 3, 4, 4, 4};
  for (int s = 0; s < 10; ++s) {
    CHECK(r[s].percent == 10 * (s + 1));
    CHECK(r[s].count == counts[s]);
  }
  CHECK(r[0].localization_mean_m == 1);
  CHECK(r[0].orientation_median_deg == 2);
  CHECK(r[2].localization_mean_m == Approx(1.5));
  CHECK(r[2].localization_median_m == Approx(1.5));
  CHECK(r[5].localization_mean_m == Approx(13.0 / 3));  // {1, 2, 10}
  CHECK(r[5].localization_median_m == 2);
  CHECK(r[5].orientation_mean_deg == Approx(26.0 / 3));  // {2, 4, 20}
  CHECK(r[5].orientation_median_deg == 4);
  CHECK(r[9].localization_mean_m == Approx(17.0 / 4));  // all
  CHECK(r[9].localization_median_m == Approx(3));       // (2 + 4) / 2
  CHECK(r[9].orientation_median_deg == Approx(6));      // (4 + 8) / 2

  const std::vector<ccvpe::RankingRow> halves = ccvpe::confidence_ranking(rs, 2);
  REQUIRE(halves.size() == 2);
  CHECK(halves[0].percent == 50);
  CHECK(halves[0].count == 2);
  CHECK(halves[1].percent == 100);
  CHECK_THROWS_AS(ccvpe::confidence_ranking({}, 10), ccvpe::Error);
  CHECK_THROWS_AS(ccvpe::confidence_ranking(rs, 0), ccvpe::Error);
}

TEST_CASE("evaluation: summary of all metrics") {
  const std::vector<ccvpe::PairResult> rs = {
      pair(0, 0.5, 10, 20, 6, 8, 0.001), pair(1, 0.9, 1, 2, 0.6, 0.8, 0.004), pair(2, 0.7, 2, 4, 0, 2, 0.002),
      pair(3, 0.5, 4, 0.5, 4, 0, 0.0)};
  const ccvpe::Metrics m = ccvpe::summarize(rs);
  CHECK(m.pairs == 4);
  CHECK(m.localization.mean == Approx(17.0 / 4));
  CHECK(m.localization.median == Approx(3));
  CHECK(m.localization.share_below[0] == 0);  // 1 m is not under 1 m
  CHECK(m.localization.share_below[1] == Approx(0.5));
  CHECK(m.localization.share_below[2] == Approx(0.75));
  CHECK(m.lateral.mean == Approx(10.6 / 4));
  CHECK(m.lateral.median == Approx(2.3));  // (0.6 + 4) / 2
  CHECK(m.lateral.share_below[0] == Approx(0.5));  // 0, 0.6
  CHECK(m.lateral.share_below[2] == Approx(0.75));
  CHECK(m.longitudinal.mean == Approx(10.8 / 4));
  CHECK(m.longitudinal.median == Approx(1.4));  // (0.8 + 2) / 2
  CHECK(m.longitudinal.share_below[1] == Approx(0.75));
  CHECK(m.orientation.mean == Approx(26.5 / 4));
  CHECK(m.orientation.median == Approx(3));  // (2 + 4) / 2
  CHECK(m.orientation.share_below[0] == Approx(0.25));
  CHECK(m.orientation.share_below[1] == Approx(0.5));
  CHECK(m.orientation.share_below[2] == Approx(0.75));
  CHECK(m.probability_at_gt_mean == Approx(0.007 / 4));
  CHECK(m.probability_at_gt_median == Approx(0.0015));
  REQUIRE(m.ranking.size() == 10);
  CHECK(m.ranking[9].count == 4);
  CHECK_THROWS_AS(ccvpe::summarize({}), ccvpe::Error);
}

TEST_CASE("evaluation: ranking plot") {
  const std::vector<ccvpe::PairResult> rs = {pair(0, 0.5, 10, 20), pair(1, 0.9, 1, 2), pair(2, 0.7, 2, 4)};
  const cv::Mat img = ccvpe::render_ranking_plot(ccvpe::confidence_ranking(rs, 10), 800, 300);
  REQUIRE(img.type() == CV_8UC3);
  CHECK(img.cols == 800);
  CHECK(img.rows == 300);
  // both curves are drawn in both panels: pixels of the mean's and the median's colours on each half
  auto count_colour = [&](int x0, int x1, const cv::Vec3b& colour) {
    int n = 0;
    for (int y = 0; y < img.rows; ++y)
      for (int x = x0; x < x1; ++x) n += img.at<cv::Vec3b>(y, x) == colour;
    return n;
  };
  const cv::Vec3b blue(180, 100, 30), orange(20, 130, 240);
  CHECK(count_colour(0, 400, blue) > 50);
  CHECK(count_colour(0, 400, orange) > 50);
  CHECK(count_colour(400, 800, blue) > 50);
  CHECK(count_colour(400, 800, orange) > 50);
  CHECK_THROWS_AS(ccvpe::render_ranking_plot({}), ccvpe::Error);
}

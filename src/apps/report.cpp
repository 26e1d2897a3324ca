// An estimate's report and its JSON form (see include/ccvpe/report.hpp).
#include "ccvpe/report.hpp"

#include <cmath>

#include "ccvpe/error.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/image_transform.hpp"
#include "ccvpe/pose.hpp"

namespace ccvpe {

EstimateReport make_report(const ModelConfig& config, const Estimate& e, const EstimateOptions& asked,
                           const ReportOptions& o, int aerial_width, int aerial_height, const MapSource* map,
                           const MapSourceCrop* crop) {
  if (!(o.top_k >= 0 && o.top_k <= 100)) throw Error("report: top_k " + std::to_string(o.top_k) + " is outside [0, 100]");
  if (!(o.nms_radius_m > 0 && std::isfinite(o.nms_radius_m)))
    throw Error("report: nms_radius_m " + number_text(o.nms_radius_m) + " is not a positive number");
  if (!(o.confidence_radius_m > 0 && std::isfinite(o.confidence_radius_m)))
    throw Error("report: confidence_radius_m " + number_text(o.confidence_radius_m) + " is not a positive number");
  if ((map == nullptr) != (crop == nullptr)) throw Error("report: give a map and its crop, or neither");
  if (e.heatmap.empty() || e.orientation.empty()) throw Error("report: the estimate kept no maps (keep_maps)");
  if (aerial_width < 1 || aerial_height < 1)
    throw Error("report: aerial size " + std::to_string(aerial_width) + " x " + std::to_string(aerial_height) +
                " is not positive");

  EstimateReport r;
  r.family = config.family_name;
  r.aerial_width = aerial_width, r.aerial_height = aerial_height;
  r.row = e.row, r.col = e.col, r.u = e.u, r.v = e.v;
  r.heading_deg = e.heading_deg, r.native_angle_deg = e.native_angle_deg, r.probability = e.probability;
  r.heading_prior_deg = asked.heading_prior_deg;
  r.prior_halfwidth_deg = asked.heading_prior_deg ? asked.prior_halfwidth_deg : 0;
  r.fov_deg = asked.fov_deg, r.crop_fov_deg = asked.crop_fov_deg;
  r.flags = e.flags;
  r.aerial_heading_deg = asked.aerial_heading_deg;
  r.aerial_turn_deg = e.aerial_turn_deg;

  // With a turned aerial image (EstimateOptions::aerial_heading_deg) the maps
  // are of the turned image: cells, modes and spread are mapped back.
  const PilRotation turn = rotation_pil(e.aerial_turn_deg, aerial_width, aerial_height);
  auto source = [&](double u, double v) { return turn.to_source(u, v); };
  // [N, N] cells over the aerial image: cell_u x cell_v pixels each.
  const int64_t grid = e.heatmap.dim(1);
  const double cell_u = aerial_width / static_cast<double>(grid), cell_v = aerial_height / static_cast<double>(grid);
  if (map) {
    r.point = map->locate(*crop, e.u, e.v, e.heading_deg);
    r.geo_reference = map->describe(*crop);
    if (!crop->whole) {
      r.crop = *crop;
      r.crop->image = cv::Mat();
      r.crop->raster_crop.reset();
      r.map_crs = map->crs_name();
      r.warnings = crop->warnings;
    }
  }
  r.metres_per_cell = r.point ? r.point->geo.metres_per_pixel * cell_u : config.metres_per_pixel;
  const double fov = asked.fov_deg ? asked.fov_deg : asked.crop_fov_deg ? asked.crop_fov_deg : 360.0;

  const double radius_cells = o.confidence_radius_m / r.metres_per_cell;
  r.confidence_radius_m = o.confidence_radius_m;
  r.confidence = confidence(e.heatmap, e.row, e.col, radius_cells);
  r.accepted = r.confidence >= o.min_confidence;
  const Spread spread = spread_around(e.heatmap, e.row, e.col, o.with_radius95);
  const double m2 = r.metres_per_cell * r.metres_per_cell;
  if (spread.valid) {
    // C = M C' M^T, M the turn's linear part (the identity without a turn)
    const std::array<double, 4> c{spread.cov_cc * m2, spread.cov_rc * m2, spread.cov_rc * m2, spread.cov_rr * m2};
    const double a = turn.m[0], b = turn.m[1], d = turn.m[3], f = turn.m[4];
    const double xx = a * a * c[0] + 2 * a * b * c[1] + b * b * c[3];
    const double xy = a * d * c[0] + (a * f + b * d) * c[1] + b * f * c[3];
    const double yy = d * d * c[0] + 2 * d * f * c[1] + f * f * c[3];
    r.cov_xy_m2 = e.aerial_turn_deg == 0 ? c : std::array<double, 4>{xx, xy, xy, yy};
    r.radius95_m = spread.radius95_cells * r.metres_per_cell;
  }
  if (r.point) {
    const double yaw_var = orientation_variance(e.heatmap, e.orientation, e.row, e.col, radius_cells);
    const std::array<double, 4> c = r.cov_xy_m2.value_or(std::array<double, 4>{});
    // position and heading come from separate decoders: no cross terms
    r.enu = enu_pose(r.point->geo.lat, r.point->geo.lon, r.point->geo.heading_true_deg, r.point->image_up_true_deg,
                     {c[0], c[1], 0, c[2], c[3], 0, 0, 0, yaw_var}, o.enu_origin);
    r.enu_covariance_valid = spread.valid;
  }

  if (o.top_k > 0) {
    ModeOptions mode_options;
    mode_options.refinement = o.refine ? Refinement::Quadratic : Refinement::None;
    const std::vector<Mode> modes =
        find_modes(e.heatmap, e.orientation, o.top_k, o.nms_radius_m / r.metres_per_cell, mode_options);
    if (o.refine && !modes.empty()) {
      const auto p = source(modes[0].sub_col * cell_u, modes[0].sub_row * cell_v);
      r.u_refined = p[0], r.v_refined = p[1];
    }
    for (std::size_t k = 0; k < modes.size(); ++k) {
      const Mode& m = modes[k];
      ReportMode h;
      h.rank = static_cast<int>(k) + 1, h.row = m.row, h.col = m.col;
      const auto centre = source((m.col + 0.5) * cell_u, (m.row + 0.5) * cell_v);
      h.u = centre[0], h.v = centre[1];
      h.probability = m.probability, h.mass = m.mass, h.native_angle_deg = m.native_angle_deg;
      h.sub_row = m.sub_row, h.sub_col = m.sub_col;
      h.heading_deg = wrap360(heading_from_native(config, m.native_angle_deg, fov) + e.aerial_turn_deg);
      if (o.refine) {
        const auto p = source(m.sub_col * cell_u, m.sub_row * cell_v);
        h.u_refined = p[0], h.v_refined = p[1];
      }
      if (map) h.geo = map->locate(*crop, h.u, h.v, h.heading_deg).geo;
      r.modes.push_back(h);
    }
  }
  r.warnings.insert(r.warnings.end(), e.warnings.begin(), e.warnings.end());
  return r;
}

nlohmann::ordered_json to_json(const GeoPose& g) {
  return {{"lat", g.lat},
          {"lon", g.lon},
          {"utm", {{"zone", g.utm_zone}, {"northern", g.northern}, {"easting", g.easting}, {"northing", g.northing}}},
          {"heading_true_deg", g.heading_true_deg},
          {"metres_per_pixel", g.metres_per_pixel}};
}

nlohmann::ordered_json to_json(const EnuPose& p, bool covariance_valid) {
  nlohmann::ordered_json j{{"frame", p.frame}, {"x_m", p.x_m}, {"y_m", p.y_m}, {"yaw_rad", p.yaw_rad}};
  if (covariance_valid)
    j["covariance"] = p.covariance;
  else
    j["covariance"] = nullptr;
  return j;
}

nlohmann::ordered_json to_json(const EstimateReport& r) {
  using json = nlohmann::ordered_json;
  auto uv = [](double u, double v) { return json{{"u", u}, {"v", v}}; };
  json j{{"family", r.family},
         {"aerial_size", {{"width", r.aerial_width}, {"height", r.aerial_height}}},
         {"map_cell", {{"row", r.row}, {"col", r.col}}},
         {"pixel", uv(r.u, r.v)},
         {"heading_deg", r.heading_deg},
         {"native_angle_deg", r.native_angle_deg},
         {"probability", r.probability},
         {"aerial_turn_deg", r.aerial_turn_deg},
         {"metres_per_cell", r.metres_per_cell},
         {"confidence", r.confidence},
         {"confidence_radius_m", r.confidence_radius_m},
         {"accepted", r.accepted}};
  if (r.cov_xy_m2) {
    const auto& c = *r.cov_xy_m2;
    j["uncertainty"] = {{"cov_xy_m2", {{c[0], c[1]}, {c[2], c[3]}}}, {"radius95_m", r.radius95_m}};
  } else {
    j["uncertainty"] = nullptr;
  }
  if (r.u_refined) j["pixel_refined"] = uv(*r.u_refined, *r.v_refined);
  if (r.point) {
    j["geo"] = to_json(r.point->geo);
    j["geo"]["reference"] = r.geo_reference;
    j["enu"] = to_json(*r.enu, r.enu_covariance_valid);
  }
  if (r.crop) {
    j["map_pixel"] = uv(r.point->map_u, r.point->map_v);
    if (!r.map_crs.empty()) j["map_crs"] = {{"crs", r.map_crs}, {"x", r.point->map_x}, {"y", r.point->map_y}};
    const MapSourceCrop& c = *r.crop;
    j["crop"] = {{"x", c.roi.x}, {"y", c.roi.y}, {"width", c.roi.width}, {"height", c.roi.height},
                 {"shifted", c.shifted}};
    if (!r.map_crs.empty()) j["crop"]["warped"] = c.warped, j["crop"]["nodata_fraction"] = c.nodata_fraction;
  }
  json modes = json::array();
  for (const ReportMode& m : r.modes) {
    json jm{{"rank", m.rank},
            {"map_cell", {{"row", m.row}, {"col", m.col}}},
            {"pixel", uv(m.u, m.v)},
            {"probability", m.probability},
            {"mass", m.mass},
            {"heading_deg", m.heading_deg}};
    if (m.u_refined) jm["pixel_refined"] = uv(*m.u_refined, *m.v_refined);
    if (m.geo) jm["geo"] = to_json(*m.geo);
    modes.push_back(jm);
  }
  j["modes"] = modes;
  if (r.heading_prior_deg)
    j["heading_prior"] = {{"heading_deg", *r.heading_prior_deg}, {"halfwidth_deg", r.prior_halfwidth_deg}};
  if (r.fov_deg) j["fov_deg"] = r.fov_deg;
  if (r.crop_fov_deg) j["crop_fov_deg"] = r.crop_fov_deg;
  if (r.aerial_heading_deg) j["aerial_heading_deg"] = *r.aerial_heading_deg;
  j["warnings"] = r.warnings;
  return j;
}

}  // namespace ccvpe

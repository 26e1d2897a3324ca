// What an estimate says to a user: the pose in the aerial image, metres per
// cell, the heatmap's modes with their headings, confidence, the position's
// spread, and, where the aerial image is placed on the Earth (a crop of a
// MapSource, or an image with its own geo-reference), the geo pose and the
// ENU pose with its 3x3 covariance. One function makes it, one serialiser
// writes it: `ccvpe estimate --json`, the Python module's Estimate.to_dict()
// and the Localizer's single-frame block all come from here.
//
// Conventions: as model.hpp (pixels u right, v down, corner convention;
// headings clockwise from aerial up) and enu.hpp (REP-103).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "ccvpe/enu.hpp"
#include "ccvpe/map_source.hpp"
#include "ccvpe/model.hpp"

namespace ccvpe {

struct ReportOptions {
  int top_k = 3;                     // modes reported, 0 .. 100 (0: none, and no NMS work)
  double nms_radius_m = 5;           // modes at least this far apart, metres (> 0)
  double confidence_radius_m = 3;    // confidence = mass within this radius, metres (> 0)
  double min_confidence = 0;         // accepted = confidence >= this
  bool refine = false;               // sub-cell positions (hypotheses.hpp Refinement::Quadratic)
  bool with_radius95 = true;         // false: radius95_m stays 0 (saves about 1.5 ms a report)
  std::optional<EnuOrigin> enu_origin;  // the ENU frame (default: the point's UTM zone)
};

struct ReportMode {
  int rank = 0, row = 0, col = 0;  // rank 1 = the arg-max
  double u = 0, v = 0;             // the cell's centre, aerial pixels
  double probability = 0, mass = 0, heading_deg = 0, native_angle_deg = 0;
  double sub_row = 0, sub_col = 0; // the refined cell position (cell units), as Mode's
  std::optional<double> u_refined, v_refined;  // with refine: sub_col, sub_row in aerial pixels
  std::optional<GeoPose> geo;      // with a placement
};

struct EstimateReport {
  std::string family;
  int aerial_width = 0, aerial_height = 0;  // of the aerial image (or crop), pixels
  int row = 0, col = 0;                     // arg-max cell of the heatmap grid (of the turned image, if turned)
  double u = 0, v = 0, heading_deg = 0, native_angle_deg = 0, probability = 0;
  double metres_per_cell = 0;  // from the placement at the pose, else the family's
  double confidence = 0, confidence_radius_m = 0;
  bool accepted = true;        // confidence >= ReportOptions::min_confidence
  // The heatmap's second moments around the cell, m^2, image axes x right,
  // y down (row-major 2x2), and the radius holding 95 % of the mass; none
  // for a degenerate map.
  std::optional<std::array<double, 4>> cov_xy_m2;
  double radius95_m = 0;
  std::optional<double> u_refined, v_refined;
  std::vector<ReportMode> modes;
  // With a placement:
  std::optional<MapPoint> point;  // the pose in every frame (map_u / map_v: the map's pixels)
  std::string geo_reference;      // in words
  std::optional<EnuPose> enu;     // covariance from the spread and orientation_variance
  bool enu_covariance_valid = false;
  // With a crop of a map (not a whole image):
  std::optional<MapSourceCrop> crop;  // its pixels dropped
  std::string map_crs;                // a GDAL map's CRS
  // What the estimate was asked:
  std::optional<double> heading_prior_deg;
  double prior_halfwidth_deg = 0, fov_deg = 0, crop_fov_deg = 0;
  std::optional<double> aerial_heading_deg;  // the aerial image turned for this heading
  double aerial_turn_deg = 0;                // by this much (Estimate::aerial_turn_deg)
  unsigned flags = 0;
  std::vector<std::string> warnings;  // the crop's, then the estimate's (Estimate::warnings)
};

// The report of an estimate (made with keep_maps) of an aerial image of
// aerial_width x aerial_height pixels under these options; map and crop
// (both or neither) say where the aerial image lies. Errors (ccvpe::Error)
// name the bad option.
EstimateReport make_report(const ModelConfig& config, const Estimate& estimate, const EstimateOptions& asked,
                           const ReportOptions& options, int aerial_width, int aerial_height,
                           const MapSource* map = nullptr, const MapSourceCrop* crop = nullptr);

// The `ccvpe estimate --json` object, without the input file names.
nlohmann::ordered_json to_json(const EstimateReport& report);
// Blocks of it: {lat, lon, utm {...}, heading_true_deg, metres_per_pixel};
// {frame, x_m, y_m, yaw_rad, covariance (null when not valid)}.
nlohmann::ordered_json to_json(const GeoPose& pose);
nlohmann::ordered_json to_json(const EnuPose& pose, bool covariance_valid);

}  // namespace ccvpe

// ccvpe track: the pose of every frame of a traversal, single-frame and
// filtered (ccvpe::PoseTracker), cut from one geo-referenced map around each
// frame's coarse GNSS fix.
//
// FRAMES.csv (ccvpe::read_csv; one row per frame, in time order):
//   ground              ground image, relative to the CSV's folder (or absolute)
//   timestamp           seconds, increasing (non-decreasing with --no-fix-measurement)
//   lat, lon            coarse GNSS fix, degrees WGS 84: the aerial crop is cut around it,
//                       and the filter weighs it (PoseTracker::update_fix) unless
//                       --no-fix-measurement
//   fix_sigma_m         optional: the fix's standard deviation per axis, metres, >= 0
//                       (0: unknown, not weighed); empty: --fix-sigma-m
//   heading_prior_deg   optional: known heading, clockwise from TRUE north
//   prior_halfwidth_deg optional (needs heading_prior_deg; default 0): +- degrees
//   odom_forward_m, odom_right_m, odom_yaw_deg
//                       optional, read with --odometry only (then required from the
//                       second row on): motion since the previous frame in that
//                       frame's vehicle frame, yaw clockwise positive
//   gt_lat, gt_lon      optional ground truth (both or neither), degrees
//   gt_heading_deg      optional ground-truth heading, clockwise from true north
// Empty optional cells are "not given". Other columns are ignored.
//
// POSES.jsonl: one JSON object per frame, written to a temporary file as the
// frames go and renamed at the end (a failure leaves no output):
//   frame (0-based), line (of FRAMES.csv), timestamp, ground (as in the CSV),
//   crop {x, y, width, height, shifted}: the aerial crop in map pixels,
//   aerial_reused: the previous frame's aerial encoding was used (same crop),
//   single {lat, lon, map_u, map_v, heading_true_deg, heading_image_deg,
//           probability, confidence}: Model::estimate's arg-max pose,
//   filtered {lat, lon, map_u, map_v, heading_true_deg, heading_image_deg,
//             std_m, heading_std_deg, mass, reinitialized, status}: PoseTracker's
//             state, status "tracking", "uncertain" or "lost" (tracking.hpp),
//   error {single_m, filtered_m[, single_heading_deg, filtered_heading_deg]}
//           with ground truth: distances in metres, heading differences in
//           degrees [0, 180].
// map_u / map_v are big-map pixels (corner convention), headings clockwise
// from true north (_true_) or from map up (_image_).
// single.enu and filtered.enu {frame, x_m, y_m, yaw_rad, covariance}: the
// pose in the stack frame (enu.hpp; --enu-origin or the UTM zone), covariance
// 3x3 over (x, y, yaw): single from the heatmap's spread and the orientation
// field (orientation_variance), filtered diag(std_m^2, std_m^2, heading_std^2).
//
// --map is an image with --world-file/--utm-zone or --geo-tile, or any GDAL
// raster read by window (map_source.hpp): a VRT mosaic across tile seams in
// bounded memory. The filter's metric frame (FilterFrame below):
// - a map read directly (conformal north-up at the first fix: world-file
//   images, geo tiles, UTM / RD New GeoTIFFs): map pixels times the metres per
//   pixel at the first fix; every later crop must be read directly too;
// - a map whose crops are warped (maps.hpp: EPSG:4326, rotated or non-square
//   pixels): the first fix's UTM zone, x = easting, y = -northing. Each warped
//   crop is north-up in its fix's zone with square pixels, so it is placed
//   exactly; a crop of another zone (a drive across a zone boundary) is an
//   error naming the frame's row. Image headings (heading_image_deg, the
//   tracker's) are then from the zone's grid north, the crops' up.
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/TransverseMercator.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include "ccvpe/csv.hpp"
#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/geo.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/tracking.hpp"
#include "common.hpp"
#include "map_source.hpp"

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace ccvpe::cli {
namespace {

struct TrackArgs {
  std::string model, frames, out, motion = "heading", enu_origin;
  std::vector<std::string> tracker_options;  // NAME=VALUE, after the flags above
  MapArgs map;
  bool odometry = false, no_fix_measurement = false;
  double fix_sigma_m = 5;
  int threads = 1, particles = 4096;
  uint64_t seed = 1;
  double floor = TrackerOptions{}.floor, recrop_m = 0, confidence_radius_m = 3;
};

struct FrameRow {
  int line = 0;
  std::string where;  // "FRAMES.csv:LINE"
  std::string ground_text, ground_path;
  double timestamp = 0, lat = 0, lon = 0;
  std::optional<double> prior_deg;
  double halfwidth_deg = 0;
  std::optional<Odometry> odometry;
  double fix_sigma_m = 0;
  std::optional<double> gt_lat, gt_lon, gt_heading_deg;
};

// Every row is checked before the first (slow) estimate runs.
// fix_sigma_m < 0: the fixes are not weighed (--no-fix-measurement), else the default sigma.
std::vector<FrameRow> read_frames(const std::string& path, bool want_odometry, double fix_sigma_m) {
  const CsvTable t = read_csv(path);
  t.require_columns({"ground", "timestamp", "lat", "lon"});
  if (want_odometry) t.require_columns({"odom_forward_m", "odom_right_m", "odom_yaw_deg"});
  if (t.rows() == 0) throw Error(path + ": no frames");
  const fs::path folder = fs::path(path).parent_path();
  std::vector<FrameRow> rows;
  for (std::size_t r = 0; r < t.rows(); ++r) {
    FrameRow f;
    f.line = t.line(r);
    f.where = t.location(r);
    f.ground_text = t.text(r, "ground");
    if (f.ground_text.empty()) throw Error(f.where + ": column 'ground' is empty");
    const fs::path g(f.ground_text);
    f.ground_path = (g.is_absolute() ? g : folder / g).string();
    if (!fs::is_regular_file(f.ground_path))
      throw Error(f.where + ": column 'ground': " + f.ground_path + " is not a file");
    f.timestamp = t.number(r, "timestamp");
    if (!rows.empty() && f.timestamp < rows.back().timestamp)
      throw Error(f.where + ": column 'timestamp': " + t.text(r, "timestamp") +
                  " is before the previous frame's (frames must be in time order)");
    if (fix_sigma_m >= 0 && !rows.empty() && f.timestamp == rows.back().timestamp)
      throw Error(f.where + ": column 'timestamp': " + t.text(r, "timestamp") +
                  " repeats the previous frame's (a fix is weighed once per time; --no-fix-measurement allows it)");
    if (fix_sigma_m >= 0) {
      f.fix_sigma_m = t.optional_number(r, "fix_sigma_m").value_or(fix_sigma_m);
      if (f.fix_sigma_m < 0)
        throw Error(f.where + ": column 'fix_sigma_m': " + t.text(r, "fix_sigma_m") + " is negative");
    }
    f.lat = t.number(r, "lat");
    f.lon = t.number(r, "lon");
    if (std::fabs(f.lat) > 90) throw Error(f.where + ": column 'lat': " + t.text(r, "lat") + " is not in [-90, 90]");
    if (std::fabs(f.lon) > 180)
      throw Error(f.where + ": column 'lon': " + t.text(r, "lon") + " is not in [-180, 180]");
    f.prior_deg = t.optional_number(r, "heading_prior_deg");
    const std::optional<double> hw = t.optional_number(r, "prior_halfwidth_deg");
    if (hw && !f.prior_deg) throw Error(f.where + ": column 'prior_halfwidth_deg' is given without heading_prior_deg");
    if (hw && !(*hw >= 0 && *hw <= 180))
      throw Error(f.where + ": column 'prior_halfwidth_deg': " + t.text(r, "prior_halfwidth_deg") +
                  " is not in [0, 180]");
    f.halfwidth_deg = hw.value_or(0);
    if (want_odometry && r > 0)
      f.odometry = Odometry{t.number(r, "odom_forward_m"), t.number(r, "odom_right_m"), t.number(r, "odom_yaw_deg")};
    f.gt_lat = t.optional_number(r, "gt_lat");
    f.gt_lon = t.optional_number(r, "gt_lon");
    if (f.gt_lat.has_value() != f.gt_lon.has_value())
      throw Error(f.where + ": give both gt_lat and gt_lon, or neither");
    if (f.gt_lat && (std::fabs(*f.gt_lat) > 90 || std::fabs(*f.gt_lon) > 180))
      throw Error(f.where + ": ground truth (" + t.text(r, "gt_lat") + ", " + t.text(r, "gt_lon") +
                  ") is not a latitude / longitude");
    f.gt_heading_deg = t.optional_number(r, "gt_heading_deg");
    rows.push_back(f);
  }
  return rows;
}

// The filter's metric frame (x right, y down, metres; tracking.hpp), set at
// the first fix (see the header comment): map pixels times the metres per
// pixel there for a map read directly, else the fix's UTM zone (x = easting,
// y = -northing, from GeographicLib's transverse Mercator of the zone's
// meridian: continuous across the equator).
class FilterFrame {
 public:
  FilterFrame(const MapSource& geo, double lat, double lon) : geo_(geo) {
    if (geo.conformal_at(lat, lon)) {
      const auto [u, v] = geo.pixel_of(lat, lon);
      mpp_ = geo.locate(u, v, 0).geo.metres_per_pixel;
      return;
    }
    zone_ = GeographicLib::UTMUPS::StandardZone(lat, lon);
    if (zone_ == GeographicLib::UTMUPS::UPS)
      throw Error("(" + number_text(lat) + ", " + number_text(lon) +
                  ") is in a polar region: the map must be conformal north-up there");
    northern_ = lat >= 0;
    name_ = "utm:" + std::to_string(zone_) + (northern_ ? "N" : "S");
  }

  bool utm() const { return zone_ != 0; }

  // Frame (x, y) of a lat / lon.
  std::pair<double, double> of(double lat, double lon) const {
    if (!utm()) {
      const auto [u, v] = geo_.pixel_of(lat, lon);
      return {u * mpp_, v * mpp_};
    }
    double x, y, gamma, k;
    GeographicLib::TransverseMercator::UTM().Forward(lon0(), lat, lon, x, y, gamma, k);
    return {x + kFalseEasting, -(y + false_northing())};
  }

  // Where a crop's pixels lie in the frame: the corner of pixel (0, 0) and
  // the metres per crop pixel. A crop that is not north-up with square
  // pixels in the frame is an error (it cannot be placed by a GridPlacement).
  GridPlacement crop_pixels(const MapSourceCrop& c, const std::string& map) const {
    if (!utm()) {
      if (c.warped)
        throw Error(map + " is not conformal north-up at the fix (" + c.raster_crop->describe +
                    ") but was at the first fix: the filter works in its pixels (gdalwarp -t_srs the map to UTM)");
      return {c.roi.x * mpp_, c.roi.y * mpp_, mpp_};
    }
    const double side = c.image.cols;
    auto at = [&](double u, double v) {
      const MapPoint p = geo_.locate(c, u, v, 0);
      return of(p.geo.lat, p.geo.lon);
    };
    const auto [x0, y0] = at(0, 0);
    const auto [x1, y1] = at(side, 0);
    const auto [x2, y2] = at(0, side);
    const double px = (x1 - x0) / side, tolerance = 1e-4 * side * px;
    if (!(px > 0) || c.image.rows != c.image.cols || std::fabs(y1 - y0) > tolerance ||
        std::fabs(x2 - x0) > tolerance || std::fabs(y2 - y0 - side * px) > tolerance)
      throw Error("the crop (" + (c.raster_crop ? c.raster_crop->describe : std::string("window")) +
                  ") is not north-up with square pixels in the filter's frame (" + name_ +
                  ", the first fix's UTM zone): a drive across a UTM zone boundary is not supported (split it there)");
    return {x0, y0, px};
  }

  // Bearing of the crops' up at a lat / lon, clockwise from true north.
  double crop_up_true_deg(double lat, double lon) const {
    if (!utm()) {
      const auto [u, v] = geo_.pixel_of(lat, lon);
      return geo_.locate(u, v, 0).image_up_true_deg;
    }
    double x, y, gamma, k;
    GeographicLib::TransverseMercator::UTM().Forward(lon0(), lat, lon, x, y, gamma, k);
    return gamma;  // the bearing of grid north (GeographicLib's sign)
  }

  // Frame (x, y) and a heading from the frame's up in every frame: map_u /
  // map_v the map's pixel, image_up_true_deg the frame's up.
  MapPoint locate(double x, double y, double heading_deg) const {
    if (!utm()) {
      MapPoint p = geo_.locate(x / mpp_, y / mpp_, heading_deg);
      p.map_u = x / mpp_, p.map_v = y / mpp_;
      return p;
    }
    double lat, lon, gamma, k;
    GeographicLib::TransverseMercator::UTM().Reverse(lon0(), x - kFalseEasting, -y - false_northing(), lat, lon,
                                                     gamma, k);
    lon = std::remainder(lon, 360.0);
    const auto [u, v] = geo_.pixel_of(lat, lon);
    MapPoint p = geo_.locate(u, v, 0);
    p.geo.lat = lat, p.geo.lon = lon;
    p.geo.heading_true_deg = wrap360(heading_deg + gamma);
    p.image_up_true_deg = gamma;
    return p;
  }

  // Ground distance, metres, from a point to a lat / lon: map pixels times the
  // metres per pixel at the lat / lon (as the direct frame measures), else geodesic.
  double distance_m(const MapPoint& a, double lat, double lon) const {
    if (!utm()) {
      const auto [u, v] = geo_.pixel_of(lat, lon);
      return std::hypot(a.map_u - u, a.map_v - v) * geo_.locate(u, v, 0).geo.metres_per_pixel;
    }
    double s12;
    GeographicLib::Geodesic::WGS84().Inverse(a.geo.lat, a.geo.lon, lat, lon, s12);
    return s12;
  }

 private:
  static constexpr double kFalseEasting = 500000, kFalseNorthingSouth = 10000000;
  double lon0() const { return 6.0 * zone_ - 183.0; }
  double false_northing() const { return northern_ ? 0.0 : kFalseNorthingSouth; }

  const MapSource& geo_;
  double mpp_ = 0;     // direct: metres per map pixel at the first fix
  int zone_ = 0;       // UTM: zone and hemisphere of the first fix
  bool northern_ = true;
  std::string name_;   // "utm:18N"
};

int run_track(const TrackArgs& a) {
  TrackerOptions topt;
  topt.particles = a.particles;
  topt.seed = a.seed;
  topt.floor = a.floor;
  topt.motion = a.motion == "planar"        ? TrackerOptions::Motion::Planar
                : a.motion == "random-walk" ? TrackerOptions::Motion::RandomWalk
                                            : TrackerOptions::Motion::Heading;
  for (const std::string& nv : a.tracker_options) {
    const std::size_t eq = nv.find('=');
    if (eq == std::string::npos) throw Error("--tracker-option '" + nv + "': expected NAME=VALUE");
    try {
      set_tracker_option(topt, nv.substr(0, eq), nv.substr(eq + 1));
    } catch (const Error& e) {
      throw Error(std::string("--tracker-option: ") + e.what());
    }
  }
  PoseTracker tracker(topt);
  const std::vector<FrameRow> frames = read_frames(a.frames, a.odometry, a.no_fix_measurement ? -1.0 : a.fix_sigma_m);

  const Model model = Model::load(a.model);
  const ModelConfig& cfg = model.config();
  const MapSource geo(a.map, static_cast<int>(cfg.aerial_size));
  const std::optional<EnuOrigin> enu_origin =
      a.enu_origin.empty() ? std::nullopt : std::optional(parse_enu_origin_arg(a.enu_origin));
  std::optional<FilterFrame> frame;
  try {
    frame.emplace(geo, frames[0].lat, frames[0].lon);
  } catch (const Error& e) {
    throw Error(frames[0].where + ": " + e.what());
  }
  const HeadingConvention convention = heading_convention_of(cfg);
  const double extent = training_extent_m(cfg.family);

  AtomicFile out(a.out);
  ProgressBar progress("track", "frames", frames.size());
  const Clock::time_point t0 = Clock::now();
  std::optional<MapSourceCrop> crop;
  GridPlacement crop_pixels;                 // of the crop's pixels in the filter's frame
  std::pair<double, double> crop_fix{0, 0};  // frame (x, y) of the fix the crop was cut around
  AerialEncoding encoding;
  int encodings = 0, reused = 0, with_gt = 0, with_gt_heading = 0;
  double sum_single_m = 0, sum_filtered_m = 0, sum_single_deg = 0, sum_filtered_deg = 0;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const FrameRow& f = frames[k];
    json j;
    try {
      // The aerial crop: kept while the fix stays within --recrop-m of the fix it was cut around.
      const std::pair<double, double> fix = frame->of(f.lat, f.lon);
      bool reuse = false;
      if (crop && a.recrop_m > 0 &&
          std::hypot(fix.first - crop_fix.first, fix.second - crop_fix.second) <= a.recrop_m) {
        reuse = true;
      } else {
        MapSourceCrop next = geo.crop_around(f.lat, f.lon, extent);
        const GridPlacement next_pixels = frame->crop_pixels(next, a.map.path);
        for (const std::string& w : next.warnings)
          std::fprintf(stderr, "ccvpe: warning: %s: %s\n", f.where.c_str(), w.c_str());
        // The same window (a direct crop), or the same warped grid (a warped crop's roi is the source box).
        reuse = crop && next.roi == crop->roi && (!next.warped || (next_pixels.x0 == crop_pixels.x0 &&
                                                                  next_pixels.y0 == crop_pixels.y0));
        if (!reuse) crop = std::move(next), crop_pixels = next_pixels, crop_fix = fix;
      }
      if (!reuse) {
        encoding = model.encode_aerial(model.aerial_input(view_of(crop->image)), a.threads);
        ++encodings;
      } else {
        ++reused;
      }

      EstimateOptions o;
      o.threads = a.threads;
      o.keep_maps = true;
      if (f.prior_deg) {
        const double image_deg = *f.prior_deg - frame->crop_up_true_deg(f.lat, f.lon);
        o.heading_prior_deg = image_deg - 360.0 * std::floor(image_deg / 360.0);  // [0, 360)
        o.prior_halfwidth_deg = f.halfwidth_deg;
      }
      const cv::Mat ground = read_image(f.ground_path);
      const Estimate e = model.estimate(view_of(ground), encoding, crop->image.cols, crop->image.rows, o);

      const double cell_px = crop->image.cols / static_cast<double>(e.heatmap.dim(1));
      if (k > 0) {
        const double dt = f.timestamp - frames[k - 1].timestamp;
        if (f.odometry)
          tracker.predict(dt, *f.odometry);
        else
          tracker.predict(dt);
      }
      tracker.update(e.heatmap, e.orientation,
                     GridPlacement{crop_pixels.x0, crop_pixels.y0, cell_px * crop_pixels.cell_m}, convention);
      if (!a.no_fix_measurement) tracker.update_fix(fix.first, fix.second, f.fix_sigma_m);
      const TrackState s = tracker.state();

      const MapPoint single = geo.locate(*crop, e.u, e.v, e.heading_deg);
      const double metres_per_cell = single.geo.metres_per_pixel * cell_px;
      const MapPoint filtered_point = frame->locate(s.x, s.y, s.heading_deg);
      const GeoPose& filtered = filtered_point.geo;
      const Spread spread = spread_around(e.heatmap, e.row, e.col);
      std::array<double, 4> cov_m2{spread.cov_cc, spread.cov_rc, spread.cov_rc, spread.cov_rr};
      for (double& c : cov_m2) c *= metres_per_cell * metres_per_cell;
      const double radius_cells = a.confidence_radius_m / metres_per_cell;
      const EnuPose single_enu =
          enu_pose(single.geo.lat, single.geo.lon, single.geo.heading_true_deg, single.image_up_true_deg, cov_m2,
                   orientation_variance(e.heatmap, e.orientation, e.row, e.col, radius_cells), enu_origin);
      const double heading_std_rad = s.heading_std_deg * ccvpe::kPi / 180;
      const EnuPose filtered_enu =
          enu_pose(filtered.lat, filtered.lon, filtered.heading_true_deg, filtered_point.image_up_true_deg,
                   {s.std_m * s.std_m, 0, 0, s.std_m * s.std_m}, heading_std_rad * heading_std_rad, enu_origin);
      j = json{{"frame", k},
               {"line", f.line},
               {"timestamp", f.timestamp},
               {"ground", f.ground_text},
               {"crop",
                {{"x", crop->roi.x}, {"y", crop->roi.y}, {"width", crop->roi.width}, {"height", crop->roi.height},
                 {"shifted", crop->shifted}}},
               {"aerial_reused", reuse},
               {"single",
                {{"lat", single.geo.lat},
                 {"lon", single.geo.lon},
                 {"map_u", single.map_u},
                 {"map_v", single.map_v},
                 {"heading_true_deg", single.geo.heading_true_deg},
                 {"heading_image_deg", e.heading_deg},
                 {"probability", e.probability},
                 {"confidence", confidence(e.heatmap, e.row, e.col, radius_cells)},
                 {"warnings", e.warnings},
                 {"enu", enu_json(single_enu, spread.valid)}}},
               {"filtered",
                {{"lat", filtered.lat},
                 {"lon", filtered.lon},
                 {"map_u", filtered_point.map_u},
                 {"map_v", filtered_point.map_v},
                 {"heading_true_deg", filtered.heading_true_deg},
                 {"heading_image_deg", s.heading_deg},
                 {"std_m", s.std_m},
                 {"heading_std_deg", s.heading_std_deg},
                 {"mass", s.mass},
                 {"reinitialized", s.reinitialized},
                 {"status", status_name(s.status)},
                 {"enu", enu_json(filtered_enu, true)}}}};
      if (f.gt_lat) {
        const double es = frame->distance_m(single, *f.gt_lat, *f.gt_lon),
                     ef = frame->distance_m(filtered_point, *f.gt_lat, *f.gt_lon);
        j["error"] = {{"single_m", es}, {"filtered_m", ef}};
        sum_single_m += es, sum_filtered_m += ef, ++with_gt;
        if (f.gt_heading_deg) {
          const double hs = angle_difference_deg(single.geo.heading_true_deg, *f.gt_heading_deg);
          const double hf = angle_difference_deg(filtered.heading_true_deg, *f.gt_heading_deg);
          j["error"]["single_heading_deg"] = hs;
          j["error"]["filtered_heading_deg"] = hf;
          sum_single_deg += hs, sum_filtered_deg += hf, ++with_gt_heading;
        }
      }
    } catch (const std::exception& e) {
      progress.end_line();
      throw Error(f.where + ": " + e.what());
    }
    out.write(j.dump() + "\n");
    progress.step(k + 1);
  }
  out.commit();
  const double seconds = seconds_since(t0);
  std::printf("tracked %zu frames in %.1f s (%.2f frames/s), %d aerial encodings, %d reused", frames.size(), seconds,
              frames.size() / seconds, encodings, reused);
  if (with_gt)
    std::printf("; mean error single %.2f m, filtered %.2f m (%d frames)", sum_single_m / with_gt,
                sum_filtered_m / with_gt, with_gt);
  if (with_gt_heading)
    std::printf("; heading single %.1f deg, filtered %.1f deg", sum_single_deg / with_gt_heading,
                sum_filtered_deg / with_gt_heading);
  std::printf("\n");
  return 0;
}

}  // namespace

void add_track_command(CLI::App& app, Commands& commands) {
  auto a = std::make_shared<TrackArgs>();
  CLI::App* s = app.add_subcommand("track", "track the pose along a sequence of frames: single-frame and filtered");
  s->add_option("--model", a->model, "converted weight file")->required();
  s->add_option("--map", a->map.path,
                "map the aerial crops are cut from: an image with --world-file or --geo-tile, or any GDAL raster "
                "(GeoTIFF, VRT mosaic, MBTiles...)")
      ->required();
  add_geo_reference_options(s, a->map, "the map");
  s->add_option("--enu-origin", a->enu_origin, "the enu blocks' frame: a local tangent plane at LAT,LON[,H] "
                                               "(default: each pose's UTM zone)");
  s->add_option("--frames", a->frames, "FRAMES.csv: ground,timestamp,lat,lon[,heading_prior_deg,...] (see README)")
      ->required();
  s->add_flag("--odometry", a->odometry, "use the odom_forward_m, odom_right_m, odom_yaw_deg columns");
  s->add_option("--fix-sigma-m", a->fix_sigma_m,
                "standard deviation of the GNSS fixes per axis, metres, where FRAMES.csv has no fix_sigma_m (0: "
                "unknown, not weighed)")
      ->check(CLI::NonNegativeNumber);
  s->add_flag("--no-fix-measurement", a->no_fix_measurement,
              "use the fixes only to cut the crops, not as a measurement of the filter");
  s->add_option("--out", a->out, "POSES.jsonl: one JSON object per frame")->required();
  s->add_option("--threads", a->threads, "threads for one estimate")->check(CLI::Range(1, 256));
  s->add_option("--particles", a->particles, "particles of the filter")->check(CLI::Range(1, 10'000'000));
  s->add_option("--seed", a->seed, "seed of the filter's random draws");
  s->add_option("--floor", a->floor, "outlier floor of the filter's likelihood")->check(CLI::Range(0.0, 0.999));
  s->add_option("--motion", a->motion, "motion model without odometry: heading, planar or random-walk")
      ->check(CLI::IsMember({"heading", "planar", "random-walk"}));
  s->add_option("--tracker-option", a->tracker_options,
                "NAME=VALUE: set the filter's option NAME (a ccvpe::TrackerOptions field, e.g. manoeuvre_rate=0.1; "
                "repeatable; after --particles, --seed, --floor and --motion)");
  s->add_option("--recrop-m", a->recrop_m,
                "keep the aerial crop (and its encoding) while the fix stays within this many metres of the fix it "
                "was cut around (0: cut around every fix)")
      ->check(CLI::NonNegativeNumber);
  s->add_option("--confidence-radius-m", a->confidence_radius_m, "single-frame confidence radius, metres")
      ->check(CLI::PositiveNumber);
  commands.push_back(Command{s, [a]() { return run_track(*a); }});
}

}  // namespace ccvpe::cli

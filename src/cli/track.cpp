// ccvpe track: the pose of every frame of a traversal, single-frame and
// filtered (ccvpe::PoseTracker), cut from one geo-referenced map around each
// frame's coarse GNSS fix.
//
// FRAMES.csv (ccvpe::CsvReader, a row at a time; one row per frame, in time order):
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
//             std_m, heading_std_deg, mass, reinitialized, status, enu,
//             hypothesis, hypotheses}: PoseTracker's state, status "tracking",
//             "uncertain" or "lost" (tracking.hpp); hypotheses: the cloud's
//             modes, heaviest first, each {lat, lon, map_u, map_v,
//             heading_true_deg, heading_image_deg, weight, enu}; hypothesis:
//             the index of the estimate's own (-1: none of them),
//   error {single_m, filtered_m[, single_heading_deg, filtered_heading_deg]}
//           with ground truth: distances in metres, heading differences in
//           degrees [0, 180].
// map_u / map_v are big-map pixels (corner convention), headings clockwise
// from true north (_true_) or from map up (_image_).
// single.enu and filtered.enu {frame, x_m, y_m, yaw_rad, covariance}: the
// pose in the stack frame (enu.hpp; --enu-origin or the UTM zone), covariance
// 3x3 over (x, y, yaw): single from the heatmap's spread and the orientation
// field (orientation_variance), filtered TrackState::covariance.
//
// The loop itself is ccvpe::Localizer (localizer.hpp); this file reads
// FRAMES.csv, calls Localizer::step per row and writes each report. With
// --skip-bad-frames a row the Localizer refuses (or that cannot be parsed) is
// logged and skipped, and leaves every later frame as it would be without it;
// without it, every row is checked before the first estimate and the first
// bad row stops the run.
//
// --map is an image with --world-file/--utm-zone or --geo-tile, or any GDAL
// raster read by window (map_source.hpp): a VRT mosaic across tile seams in
// bounded memory. The filter's metric frame (MetricFrame, map_source.hpp):
// - a map read directly (conformal north-up at the first fix: world-file
//   images, geo tiles, UTM / RD New GeoTIFFs): map pixels times the metres per
//   pixel at the first fix; every later crop must be read directly too;
// - a map whose crops are warped (maps.hpp: EPSG:4326, rotated or non-square
//   pixels): the first fix's UTM zone, x = easting, y = -northing. Each warped
//   crop is north-up in its fix's zone with square pixels, so it is placed
//   exactly; a crop of another zone (a drive across a zone boundary) is an
//   error naming the frame's row. Image headings (heading_image_deg, the
//   tracker's) are then from the zone's grid north, the crops' up.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "ccvpe/csv.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/localizer.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/tracking.hpp"
#include "common.hpp"
#include "map_args.hpp"

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace ccvpe::cli {
namespace {

struct TrackArgs {
  std::string model, frames, out, motion = "heading", enu_origin, weight_cache;
  std::vector<std::string> tracker_options;  // NAME=VALUE, after the flags above
  MapArgs map;
  bool odometry = false, no_fix_measurement = false, skip_bad_frames = false, north_up_crops = false;
  double fix_sigma_m = 5;
  int threads = 1, particles = 4096;
  uint64_t seed = 1;
  double floor = TrackerOptions{}.floor, recrop_m = 0, confidence_radius_m = 3;
};

struct FrameRow {
  int line = 0;
  std::string where;  // "FRAMES.csv:LINE"
  std::string ground_text, ground_path;
  LocalizerFrame frame;
  std::string bad;    // with --skip-bad-frames: why the row cannot be used
};

// Every row of FRAMES.csv in order, a row at a time (memory bounded by a
// row), to visit(row): its columns and ranges checked, and its ground image's
// header (it exists and is an image of a sane size). fix_sigma_m < 0: the fixes are not weighed
// (--no-fix-measurement), else the default sigma. Without skip_bad a bad row
// throws (the first pass, before the model loads, finds them all); with it,
// a row that fails is passed on with its reason, and the order of the
// timestamps is left to the Localizer (which compares with the last frame it
// accepted). The number of rows.
std::size_t for_each_frame(const std::string& path, bool want_odometry, double fix_sigma_m, bool skip_bad,
                           const std::function<void(const FrameRow&)>& visit) {
  CsvReader reader(path);
  const CsvTable& t = reader.row();
  t.require_columns({"ground", "timestamp", "lat", "lon"});
  if (want_odometry) t.require_columns({"odom_forward_m", "odom_right_m", "odom_yaw_deg"});
  const fs::path folder = fs::path(path).parent_path();
  std::optional<double> previous;  // the last good row's timestamp
  std::string last_header;         // the last ground image whose header was read
  const std::size_t r = 0;         // the reader's one row
  while (reader.next()) {
    FrameRow row;
    row.line = t.line(r);
    row.where = t.location(r);
    try {
      row.ground_text = t.text(r, "ground");
      if (row.ground_text.empty()) throw Error(row.where + ": column 'ground' is empty");
      const fs::path g(row.ground_text);
      row.ground_path = (g.is_absolute() ? g : folder / g).string();
      if (!fs::is_regular_file(row.ground_path))
        throw Error(row.where + ": column 'ground': " + row.ground_path + " is not a file");
      if (row.ground_path != last_header) {  // consecutive frames may share an image: its header read once
        last_header.clear();
        try {
          read_image_file_header(row.ground_path);
        } catch (const Error& e) {
          throw Error(row.where + ": column 'ground': " + e.what());
        }
        last_header = row.ground_path;
      }
      LocalizerFrame& f = row.frame;
      f.timestamp = t.number(r, "timestamp");
      if (!skip_bad && previous && f.timestamp < *previous)
        throw Error(row.where + ": column 'timestamp': " + t.text(r, "timestamp") +
                    " is before the previous frame's (frames must be in time order)");
      if (!skip_bad && fix_sigma_m >= 0 && previous && f.timestamp == *previous)
        throw Error(row.where + ": column 'timestamp': " + t.text(r, "timestamp") +
                    " repeats the previous frame's (a fix is weighed once per time; --no-fix-measurement allows it)");
      if (fix_sigma_m >= 0) {
        f.fix_sigma_m = t.optional_number(r, "fix_sigma_m");
        if (f.fix_sigma_m && *f.fix_sigma_m < 0)
          throw Error(row.where + ": column 'fix_sigma_m': " + t.text(r, "fix_sigma_m") + " is negative");
      }
      f.lat = t.number(r, "lat");
      f.lon = t.number(r, "lon");
      if (std::fabs(f.lat) > 90)
        throw Error(row.where + ": column 'lat': " + t.text(r, "lat") + " is not in [-90, 90]");
      if (std::fabs(f.lon) > 180)
        throw Error(row.where + ": column 'lon': " + t.text(r, "lon") + " is not in [-180, 180]");
      f.heading_prior_deg = t.optional_number(r, "heading_prior_deg");
      const std::optional<double> hw = t.optional_number(r, "prior_halfwidth_deg");
      if (hw && !f.heading_prior_deg)
        throw Error(row.where + ": column 'prior_halfwidth_deg' is given without heading_prior_deg");
      if (hw && !(*hw >= 0 && *hw <= 180))
        throw Error(row.where + ": column 'prior_halfwidth_deg': " + t.text(r, "prior_halfwidth_deg") +
                    " is not in [0, 180]");
      f.prior_halfwidth_deg = hw.value_or(0);
      if (want_odometry && reader.rows() > 1) {
        f.odometry = Odometry{t.number(r, "odom_forward_m"), t.number(r, "odom_right_m"), t.number(r, "odom_yaw_deg")};
        for (const char* c : {"odom_forward_m", "odom_right_m"})
          if (!(std::fabs(t.number(r, c)) <= kMaxOdometryM))
            throw Error(row.where + ": column '" + c + "': " + t.text(r, c) + " is not within 1000 m (a frame's motion)");
        if (!(std::fabs(f.odometry->yaw_deg) <= kMaxOdometryYawDeg))
          throw Error(row.where + ": column 'odom_yaw_deg': " + t.text(r, "odom_yaw_deg") + " is not within 360 deg");
      }
      if (!skip_bad && previous && f.timestamp - *previous > kMaxStepS)
        throw Error(row.where + ": column 'timestamp': " + t.text(r, "timestamp") +
                    " is more than a day after the previous frame's");
      f.truth_lat = t.optional_number(r, "gt_lat");
      f.truth_lon = t.optional_number(r, "gt_lon");
      if (f.truth_lat.has_value() != f.truth_lon.has_value())
        throw Error(row.where + ": give both gt_lat and gt_lon, or neither");
      if (f.truth_lat && (std::fabs(*f.truth_lat) > 90 || std::fabs(*f.truth_lon) > 180))
        throw Error(row.where + ": ground truth (" + t.text(r, "gt_lat") + ", " + t.text(r, "gt_lon") +
                    ") is not a latitude / longitude");
      f.truth_heading_deg = t.optional_number(r, "gt_heading_deg");
    } catch (const Error& e) {
      if (!skip_bad) throw;
      row.bad = e.what();
    }
    if (row.bad.empty()) previous = row.frame.timestamp;
    visit(row);
  }
  if (reader.rows() == 0) throw Error(path + ": no frames");
  return reader.rows();
}

int run_track(const TrackArgs& a) {
  LocalizerOptions lo;
  TrackerOptions& topt = lo.tracker;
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
  PoseTracker{topt};  // bad option values fail here, before the frames are read
  lo.fix_sigma_m = a.fix_sigma_m;
  lo.fix_measurement = !a.no_fix_measurement;
  lo.recrop_m = a.recrop_m;
  lo.align_aerial = !a.north_up_crops;
  lo.confidence_radius_m = a.confidence_radius_m;
  lo.threads = a.threads;
  if (!a.enu_origin.empty()) lo.enu_origin = parse_enu_origin_arg(a.enu_origin);
  // One pass over FRAMES.csv before the model loads: every row checked, and
  // no output onto an input.
  const OutputGuard guard("--out", a.out);
  for (const std::string& f : {a.model, a.frames, a.map.path, a.map.world_file}) guard.check(f);
  const double fix_sigma_m = a.no_fix_measurement ? -1.0 : a.fix_sigma_m;
  const std::size_t rows = for_each_frame(a.frames, a.odometry, fix_sigma_m, a.skip_bad_frames,
                                          [&](const FrameRow& row) { guard.check(row.ground_path); });
  const Model model = load_model(a.model, a.weight_cache);
  Localizer localizer(model, MapSource::open(a.map.path, a.map.options(static_cast<int>(model.config().aerial_size))),
                      lo);

  AtomicFile out(a.out);
  ProgressBar progress("track", "frames", rows);
  const Clock::time_point t0 = Clock::now();
  int with_gt = 0, with_gt_heading = 0, skipped = 0;
  double sum_single_m = 0, sum_filtered_m = 0, sum_single_deg = 0, sum_filtered_deg = 0;
  std::vector<double> filter_s;
  std::size_t k = 0;  // the row's index (POSES.jsonl's frame)
  for_each_frame(a.frames, a.odometry, fix_sigma_m, a.skip_bad_frames, [&](const FrameRow& row) {
    FrameReport r;
    try {
      if (!row.bad.empty()) throw Error(row.bad);
      try {
        r = localizer.step(row.ground_path, row.frame);
      } catch (const std::exception& e) {
        throw Error(row.where + ": " + e.what());
      }
    } catch (const Error& e) {
      progress.end_line();
      if (!a.skip_bad_frames) throw;
      std::fprintf(stderr, "ccvpe: warning: skipped: %s\n", e.what());
      ++skipped;
      progress.step(++k);
      return;
    }
    if (!r.aerial_reused)
      for (const std::string& w : r.crop.warnings)
        std::fprintf(stderr, "ccvpe: warning: %s: %s\n", row.where.c_str(), w.c_str());
    json j{{"frame", k}, {"line", row.line}, {"ground", row.ground_text}};
    j.update(to_json(r));
    if (r.error_single_m) {
      sum_single_m += *r.error_single_m, sum_filtered_m += *r.error_filtered_m, ++with_gt;
      if (r.error_single_heading_deg)
        sum_single_deg += *r.error_single_heading_deg, sum_filtered_deg += *r.error_filtered_heading_deg,
            ++with_gt_heading;
    }
    filter_s.push_back(r.filter_s);
    out.write(j.dump() + "\n");
    progress.step(++k);
  });
  if (localizer.frames() == 0) throw Error(a.frames + ": every frame was skipped");
  out.commit();
  const double seconds = seconds_since(t0);
  const int frames = localizer.frames();
  std::printf("tracked %d frames in %.1f s (%.2f frames/s), %d aerial encodings, %d reused", frames, seconds,
              frames / seconds, localizer.encodings(), localizer.reused());
  if (skipped) std::printf(", %d skipped", skipped);
  std::printf("; filter and report %.2f ms a frame (median)", median_of(filter_s) * 1e3);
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
  add_weight_cache_option(s, a->weight_cache);
  s->add_option("--map", a->map.path,
                "map the aerial crops are cut from: an image with --world-file or --geo-tile, or any GDAL raster "
                "(GeoTIFF, VRT mosaic, MBTiles...)")
      ->required();
  add_geo_reference_options(s, a->map, "the map");
  s->add_option("--enu-origin", a->enu_origin, "the enu blocks' frame: a local tangent plane at LAT,LON[,H] "
                                               "(default: each pose's UTM zone)");
  s->add_option("--frames", a->frames, "FRAMES.csv: ground,timestamp,lat,lon[,heading_prior_deg,...] (see docs/tracking.md)")
      ->required();
  s->add_flag("--odometry", a->odometry, "use the odom_forward_m, odom_right_m, odom_yaw_deg columns");
  s->add_option("--fix-sigma-m", a->fix_sigma_m,
                "standard deviation of the GNSS fixes per axis, metres, where FRAMES.csv has no fix_sigma_m (0: "
                "unknown, not weighed)")->check(finite_number())
      ->check(CLI::NonNegativeNumber);
  s->add_flag("--north-up-crops", a->north_up_crops,
              "KITTI: never turn the crops (by default each is turned to the filter's heading once it is tracking, "
              "to the frame's heading prior before, as the model's training images were)");
  s->add_flag("--skip-bad-frames", a->skip_bad_frames,
              "log a row that cannot be used (a missing or corrupt image, a bad fix or timestamp, a fix off the map) "
              "and go on; later frames are as they would be without it");
  s->add_flag("--no-fix-measurement", a->no_fix_measurement,
              "use the fixes only to cut the crops, not as a measurement of the filter");
  s->add_option("--out", a->out, "POSES.jsonl: one JSON object per frame")->check(output_path())->required();
  s->add_option("--threads", a->threads, "threads for one estimate")->check(CLI::Range(1, 256));
  s->add_option("--particles", a->particles, "particles of the filter")->check(CLI::Range(1, 10'000'000));
  s->add_option("--seed", a->seed, "seed of the filter's random draws");
  s->add_option("--floor", a->floor, "outlier floor of the filter's likelihood")->check(finite_number())->check(CLI::Range(0.0, 0.999));
  s->add_option("--motion", a->motion, "motion model without odometry: heading, planar or random-walk")
      ->check(CLI::IsMember({"heading", "planar", "random-walk"}));
  s->add_option("--tracker-option", a->tracker_options,
                "NAME=VALUE: set the filter's option NAME (a ccvpe::TrackerOptions field, e.g. manoeuvre_rate=0.1; "
                "repeatable; after --particles, --seed, --floor and --motion)");
  s->add_option("--recrop-m", a->recrop_m,
                "keep the aerial crop (and its encoding) while the fix stays within this many metres of the fix it "
                "was cut around (0: cut around every fix)")->check(finite_number())
      ->check(CLI::NonNegativeNumber);
  s->add_option("--confidence-radius-m", a->confidence_radius_m, "single-frame confidence radius, metres")->check(finite_number())
      ->check(CLI::PositiveNumber);
  commands.push_back(Command{s, [a]() { return run_track(*a); }});
}

}  // namespace ccvpe::cli

// The vehicle loop (see include/ccvpe/localizer.hpp).
#include "ccvpe/localizer.hpp"

#include <chrono>
#include <cmath>
#include <utility>

#include "ccvpe/angles.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/evaluation.hpp"
#include "ccvpe/family.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/image_transform.hpp"

namespace ccvpe {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void require(bool ok, const std::string& message) {
  if (!ok) throw Error(message);
}

void check_frame(const LocalizerFrame& f) {
  require(std::isfinite(f.timestamp), "timestamp " + number_text(f.timestamp) + " is not a finite number");
  require(std::fabs(f.lat) <= 90, "fix: latitude " + number_text(f.lat) + " is not in [-90, 90]");
  require(std::fabs(f.lon) <= 180, "fix: longitude " + number_text(f.lon) + " is not in [-180, 180]");
  if (f.fix_sigma_m)
    require(*f.fix_sigma_m >= 0 && std::isfinite(*f.fix_sigma_m),
            "fix sigma " + number_text(*f.fix_sigma_m) + " m is not a finite number >= 0");
  if (f.odometry) {
    const Odometry& o = *f.odometry;
    require(std::fabs(o.forward_m) <= kMaxOdometryM && std::fabs(o.right_m) <= kMaxOdometryM,
            "odometry (" + number_text(o.forward_m) + ", " + number_text(o.right_m) +
                ") m is not within 1 km per frame");
    require(std::fabs(o.yaw_deg) <= kMaxOdometryYawDeg,
            "odometry yaw " + number_text(o.yaw_deg) + " deg is not within 360 deg per frame");
  }
  if (f.heading_prior_deg)
    require(std::isfinite(*f.heading_prior_deg),
            "heading prior " + number_text(*f.heading_prior_deg) + " is not a finite number");
  require(f.prior_halfwidth_deg >= 0 && f.prior_halfwidth_deg <= 180,
          "prior half-width " + number_text(f.prior_halfwidth_deg) + " is not in [0, 180]");
  require(f.heading_prior_deg || f.prior_halfwidth_deg == 0, "a prior half-width needs a heading prior");
  require(f.truth_lat.has_value() == f.truth_lon.has_value(), "ground truth: give both lat and lon, or neither");
  if (f.truth_lat)
    require(std::fabs(*f.truth_lat) <= 90 && std::fabs(*f.truth_lon) <= 180,
            "ground truth (" + number_text(*f.truth_lat) + ", " + number_text(*f.truth_lon) +
                ") is not a latitude / longitude");
  if (f.truth_heading_deg)
    require(std::isfinite(*f.truth_heading_deg),
            "ground-truth heading " + number_text(*f.truth_heading_deg) + " is not a finite number");
}

// Maps of an aerial image turned by turn_deg (rotate_pil) read back on the
// unturned image's grid, nearest cell: each cell takes the turned cell its
// centre falls in (none: probability 0), and the orientation vector turned
// by the same angle, so that its heading is the unturned image's.
std::pair<Tensor, Tensor> unturned_maps(const Tensor& heatmap, const Tensor& orientation, double turn_deg,
                                        const ModelConfig& config) {
  const int rows = static_cast<int>(heatmap.dim(0)), cols = static_cast<int>(heatmap.dim(1));
  const PilRotation turn = rotation_pil(turn_deg, cols, rows);  // in cells: the turn is about the centre
  Tensor h({rows, cols, 1}), o({rows, cols, 2});
  // heading = sign * native + offset: the heading grows by turn_deg when the native angle grows by sign * turn_deg
  const double a = heading_convention_of(config).sign * turn_deg * kPi / 180;
  const double ca = std::cos(a), sa = std::sin(a);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const auto t = turn.to_turned(c + 0.5, r + 0.5);
      const int tc = static_cast<int>(std::floor(t[0])), tr = static_cast<int>(std::floor(t[1]));
      const int64_t out = static_cast<int64_t>(r) * cols + c;
      if (tc < 0 || tc >= cols || tr < 0 || tr >= rows) {
        h[out] = 0, o[out * 2] = 1, o[out * 2 + 1] = 0;
        continue;
      }
      const int64_t in = static_cast<int64_t>(tr) * cols + tc;
      h[out] = heatmap[in];
      const float x = orientation[in * 2], y = orientation[in * 2 + 1];
      o[out * 2] = static_cast<float>(ca * x - sa * y);
      o[out * 2 + 1] = static_cast<float>(sa * x + ca * y);
    }
  return {std::move(h), std::move(o)};
}

}  // namespace

Localizer::Localizer(const Model& model, MapSource map, const LocalizerOptions& options)
    : model_(&model), map_(std::move(map)), options_(options), tracker_(options.tracker), next_(options.tracker) {
  require(options.fix_sigma_m >= 0 && std::isfinite(options.fix_sigma_m),
          "localizer: fix sigma " + number_text(options.fix_sigma_m) + " m is not a finite number >= 0");
  require(options.recrop_m >= 0 && std::isfinite(options.recrop_m),
          "localizer: re-crop distance " + number_text(options.recrop_m) + " m is not a finite number >= 0");
  require(options.confidence_radius_m > 0 && std::isfinite(options.confidence_radius_m),
          "localizer: confidence radius " + number_text(options.confidence_radius_m) + " m is not positive");
  require(options.threads >= 1 && options.threads <= 256,
          "localizer: threads " + std::to_string(options.threads) + " is outside [1, 256]");
}

FrameReport Localizer::step(const std::string& ground_path, const LocalizerFrame& frame) {
  const cv::Mat ground = read_image(ground_path);
  return step(view_of(ground), frame);
}

FrameReport Localizer::step(const ImageView& ground, const LocalizerFrame& f) {
  const Clock::time_point t0 = Clock::now();
  validate(ground);
  check_frame(f);
  double dt = 0;
  if (last_timestamp_) {
    dt = f.timestamp - *last_timestamp_;
    require(dt >= 0, "timestamp " + number_text(f.timestamp) + " is before the previous frame's (" +
                         number_text(*last_timestamp_) + ")");
    require(dt > 0 || !options_.fix_measurement,
            "timestamp " + number_text(f.timestamp) +
                " repeats the previous frame's (a fix is weighed once per time; without fix measurement it may)");
    require(dt <= kMaxStepS, "timestamp " + number_text(f.timestamp) + " is " + number_text(dt) +
                                " s after the previous frame's (more than a day)");
  }
  const double fix_sigma_m = f.fix_sigma_m.value_or(options_.fix_sigma_m);

  // Everything below works on copies; the members change only at the end.
  std::optional<MetricFrame> frame = frame_;
  if (!frame) frame.emplace(map_, f.lat, f.lon);
  const std::pair<double, double> fix = frame->of(f.lat, f.lon);

  // The aerial crop: kept while the fix stays within recrop_m of the fix it was cut around.
  const MapSourceCrop* crop = crop_ ? &*crop_ : nullptr;
  std::optional<MapSourceCrop> cut;
  CropPlacement place = crop_place_;
  std::pair<double, double> crop_fix = crop_fix_;
  bool reuse = crop && options_.recrop_m > 0 &&
               std::hypot(fix.first - crop_fix.first, fix.second - crop_fix.second) <= options_.recrop_m;
  if (!reuse) {
    MapSourceCrop next = map_.crop_around(f.lat, f.lon, training_extent_m(model_->config().family));
    const CropPlacement next_place = frame->place(next);
    // The same window (a direct crop), or the same warped grid (a warped crop's roi is the source box).
    reuse = crop && next.roi == crop->roi &&
            (!next.warped || (next_place.x0 == crop_place_.x0 && next_place.y0 == crop_place_.y0));
    if (!reuse) {
      cut = std::move(next);
      crop = &*cut;
      place = next_place;
      crop_fix = fix;
    }
  }
  EstimateOptions o;
  o.threads = options_.threads;
  o.keep_maps = true;
  if (f.heading_prior_deg) {
    const double image_deg = *f.heading_prior_deg - frame->up_true_deg(f.lat, f.lon);
    o.heading_prior_deg = image_deg - 360.0 * std::floor(image_deg / 360.0);  // [0, 360)
    o.prior_halfwidth_deg = f.prior_halfwidth_deg;
  }
  // A family trained on turned aerial images gets its crop turned to the best heading known.
  if (options_.align_aerial && family_spec(model_->config().family).aligned_heading_deg) {
    if (frames_ > 0 && tracker_.state().status == TrackStatus::Tracking)
      o.aerial_heading_deg = tracker_.state().heading_deg;  // the filter's frame is the crops'
    else if (o.heading_prior_deg)
      o.aerial_heading_deg = *o.heading_prior_deg;
  }
  const bool turned = o.aerial_heading_deg.has_value();
  reuse = reuse && !turned && encoding_of_crop_;
  AerialEncoding encoding;
  if (!reuse && !turned) encoding = model_->encode_aerial(model_->aerial_input(view_of(crop->image)), options_.threads);
  const Estimate e = turned ? model_->estimate(ground, view_of(crop->image), o)
                            : model_->estimate(ground, reuse ? encoding_ : encoding, crop->image.cols,
                                               crop->image.rows, o);
  const double estimate_s = seconds_since(t0);
  const Clock::time_point t1 = Clock::now();

  // The filter, on a copy of the tracker.
  next_ = tracker_;
  if (frames_ > 0) {
    if (f.odometry)
      next_.predict(dt, *f.odometry);
    else
      next_.predict(dt);
  }
  const double cell_px = crop->image.cols / static_cast<double>(e.heatmap.dim(1));
  const GridPlacement grid{place.x0, place.y0, cell_px * place.metres_per_pixel};
  if (turned) {
    // The filter reads maps on the crop's grid: the turned image's maps, read back through the turn.
    const auto [heatmap, orientation] = unturned_maps(e.heatmap, e.orientation, e.aerial_turn_deg, model_->config());
    next_.update(heatmap, orientation, grid, heading_convention_of(model_->config()));
  } else {
    next_.update(e.heatmap, e.orientation, grid, heading_convention_of(model_->config()));
  }
  if (options_.fix_measurement) next_.update_fix(fix.first, fix.second, fix_sigma_m);

  FrameReport r;
  r.timestamp = f.timestamp;
  r.estimate_s = estimate_s;
  r.aerial_reused = reuse;
  r.filtered = next_.state();
  require(std::isfinite(r.filtered.x) && std::isfinite(r.filtered.y) && std::isfinite(r.filtered.heading_deg),
          "the filter's state is not finite after this frame");
  ReportOptions ro;
  ro.top_k = 0;             // the track's single-frame block has no modes
  ro.with_radius95 = false;  // nor a 95 % radius
  ro.confidence_radius_m = options_.confidence_radius_m;
  ro.enu_origin = options_.enu_origin;
  r.single = make_report(model_->config(), e, o, ro, crop->image.cols, crop->image.rows, &map_, crop);
  r.crop = *r.single.crop;
  r.single_pose.point = *r.single.point;
  r.single_pose.heading_image_deg = e.heading_deg;
  r.single_pose.enu = *r.single.enu;
  r.single_pose.enu_covariance_valid = r.single.enu_covariance_valid;

  const TrackState& s = r.filtered;
  r.filtered_pose.point = frame->locate(s.x, s.y, s.heading_deg);
  require(std::isfinite(r.filtered_pose.point.geo.lat) && std::isfinite(r.filtered_pose.point.geo.lon),
          "the filter's pose (" + number_text(s.x) + ", " + number_text(s.y) + ") m has no coordinates");
  r.filtered_pose.heading_image_deg = s.heading_deg;
  const GeoPose& g = r.filtered_pose.point.geo;
  r.filtered_pose.enu =
      enu_pose(g.lat, g.lon, g.heading_true_deg, r.filtered_pose.point.image_up_true_deg, s.covariance, options_.enu_origin);
  r.filtered_pose.enu_covariance_valid = true;
  for (const Hypothesis& h : s.hypotheses) {
    FramePose hp;
    hp.point = frame->locate(h.x, h.y, h.heading_deg);
    hp.heading_image_deg = h.heading_deg;
    hp.enu = enu_pose(hp.point.geo.lat, hp.point.geo.lon, hp.point.geo.heading_true_deg, hp.point.image_up_true_deg,
                      h.covariance, options_.enu_origin);
    hp.enu_covariance_valid = true;
    r.hypotheses.push_back(std::move(hp));
  }
  if (f.truth_lat) {
    r.error_single_m = frame->distance_m(r.single_pose.point, *f.truth_lat, *f.truth_lon);
    r.error_filtered_m = frame->distance_m(r.filtered_pose.point, *f.truth_lat, *f.truth_lon);
    if (f.truth_heading_deg) {
      r.error_single_heading_deg = angle_difference_deg(r.single_pose.point.geo.heading_true_deg, *f.truth_heading_deg);
      r.error_filtered_heading_deg = angle_difference_deg(g.heading_true_deg, *f.truth_heading_deg);
    }
  }

  // Commit (nothing below throws).
  std::swap(tracker_, next_);
  frame_ = std::move(frame);
  if (cut) {
    crop_ = std::move(cut);
    crop_place_ = place;
    crop_fix_ = crop_fix;
  }
  if (turned) {
    encoding_of_crop_ = encoding_of_crop_ && !cut;  // a new crop makes the kept encoding stale
    ++encodings_;
  } else if (!reuse) {
    encoding_ = std::move(encoding);
    encoding_of_crop_ = true;
    ++encodings_;
  } else {
    ++reused_;
  }
  last_timestamp_ = f.timestamp;
  ++frames_;
  r.filter_s = seconds_since(t1);
  return r;
}

nlohmann::ordered_json to_json(const FrameReport& r) {
  using json = nlohmann::ordered_json;
  const MapPoint& sp = r.single_pose.point;
  const MapPoint& fp = r.filtered_pose.point;
  const TrackState& s = r.filtered;
  json j{{"timestamp", r.timestamp},
         {"crop",
          {{"x", r.crop.roi.x},
           {"y", r.crop.roi.y},
           {"width", r.crop.roi.width},
           {"height", r.crop.roi.height},
           {"shifted", r.crop.shifted}}},
         {"aerial_reused", r.aerial_reused},
         {"single",
          {{"lat", sp.geo.lat},
           {"lon", sp.geo.lon},
           {"map_u", sp.map_u},
           {"map_v", sp.map_v},
           {"heading_true_deg", sp.geo.heading_true_deg},
           {"heading_image_deg", r.single_pose.heading_image_deg},
           {"probability", r.single.probability},
           {"confidence", r.single.confidence},
           {"warnings", r.single.warnings},
           {"enu", to_json(r.single_pose.enu, r.single_pose.enu_covariance_valid)}}},
         {"filtered",
          {{"lat", fp.geo.lat},
           {"lon", fp.geo.lon},
           {"map_u", fp.map_u},
           {"map_v", fp.map_v},
           {"heading_true_deg", fp.geo.heading_true_deg},
           {"heading_image_deg", r.filtered_pose.heading_image_deg},
           {"std_m", s.std_m},
           {"heading_std_deg", s.heading_std_deg},
           {"mass", s.mass},
           {"reinitialized", s.reinitialized},
           {"status", status_name(s.status)},
           {"enu", to_json(r.filtered_pose.enu, r.filtered_pose.enu_covariance_valid)},
           {"hypothesis", s.hypothesis},
           {"hypotheses", json::array()}}}};
  for (std::size_t i = 0; i < r.hypotheses.size(); ++i) {
    const FramePose& h = r.hypotheses[i];
    j["filtered"]["hypotheses"].push_back({{"lat", h.point.geo.lat},
                                           {"lon", h.point.geo.lon},
                                           {"map_u", h.point.map_u},
                                           {"map_v", h.point.map_v},
                                           {"heading_true_deg", h.point.geo.heading_true_deg},
                                           {"heading_image_deg", h.heading_image_deg},
                                           {"weight", s.hypotheses[i].weight},
                                           {"enu", to_json(h.enu, h.enu_covariance_valid)}});
  }
  if (r.error_single_m) {
    j["error"] = {{"single_m", *r.error_single_m}, {"filtered_m", *r.error_filtered_m}};
    if (r.error_single_heading_deg) {
      j["error"]["single_heading_deg"] = *r.error_single_heading_deg;
      j["error"]["filtered_heading_deg"] = *r.error_filtered_heading_deg;
    }
  }
  return j;
}

}  // namespace ccvpe

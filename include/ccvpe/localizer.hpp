// The vehicle loop as a library object: per frame, cut the aerial crop of a
// map around the frame's GNSS fix, estimate, weigh the maps and the fix in a
// PoseTracker, and report the single-frame and filtered poses in every
// frame a stack needs. `ccvpe track` and the Python module's ccvpe.Localizer
// are thin front ends over it.
//
// The filter's metric frame is set at the first good frame's fix
// (MetricFrame, map_source.hpp). The crop and its aerial encoding are kept
// while the fix stays within recrop_m of the fix they were cut around, and
// reused when the next crop is the same window.
//
// Bad frames: step() checks the frame (ground image, fix, timestamp, fix
// sigma, odometry, heading prior), cuts the crop and runs the estimate and
// the filter on copies; any failure throws ccvpe::Error naming the fault and
// leaves the Localizer exactly as it was, so the next good frame gives the
// same result, bit for bit, as if the bad frame had never been offered.
//
// Threads: one Localizer per stream, for one thread at a time. The Model may
// be shared (it is immutable); it and the MapSource's files must outlive the
// Localizer.
#pragma once

#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "ccvpe/enu.hpp"
#include "ccvpe/map_source.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/preprocess.hpp"
#include "ccvpe/report.hpp"
#include "ccvpe/tracking.hpp"

namespace ccvpe {

struct LocalizerOptions {
  TrackerOptions tracker;          // the filter's options (tracking.hpp)
  double fix_sigma_m = 5;          // a frame's fix sigma when it gives none (>= 0; 0: unknown, not weighed)
  bool fix_measurement = true;     // false: fixes only place the crops (then timestamps may repeat)
  double recrop_m = 0;             // keep the crop while the fix is within this many metres (0: every frame)
  double confidence_radius_m = 3;  // the single-frame confidence radius, metres
  std::optional<EnuOrigin> enu_origin;  // the ENU blocks' frame (default: each pose's UTM zone)
  int threads = 1;                 // threads for one estimate, 1 .. 256
  // Families trained on turned aerial images (FamilySpec::aligned_heading_deg,
  // KITTI): each crop is turned (EstimateOptions::aerial_heading_deg) to the
  // filter's heading once it is tracking, before that to the frame's heading
  // prior, and not turned without either. false: never turned.
  bool align_aerial = true;
};

// One frame's inputs besides the ground image.
struct LocalizerFrame {
  double timestamp = 0;          // seconds; increasing (non-decreasing without fix_measurement)
  double lat = 0, lon = 0;       // the coarse GNSS fix, degrees WGS 84
  std::optional<double> fix_sigma_m;  // the fix's standard deviation per axis, metres (>= 0)
  std::optional<Odometry> odometry;   // motion since the previous frame (tracking.hpp)
  std::optional<double> heading_prior_deg;  // clockwise from TRUE north
  double prior_halfwidth_deg = 0;           // 0 .. 180
  // Ground truth, for the report's errors only (never read by the filter).
  std::optional<double> truth_lat, truth_lon, truth_heading_deg;
};

// One filtered or single-frame pose in every frame.
struct FramePose {
  MapPoint point;            // lat / lon, map pixels, true heading
  double heading_image_deg = 0;  // from the crops' up (the filter's frame up)
  EnuPose enu;
  bool enu_covariance_valid = false;
};

struct FrameReport {
  double timestamp = 0;
  MapSourceCrop crop;          // the crop used (its pixels dropped)
  bool aerial_reused = false;  // the previous frame's aerial encoding was used
  EstimateReport single;       // the single-frame estimate (no modes)
  FramePose single_pose, filtered_pose;
  TrackState filtered;         // the tracker's state after this frame
  std::vector<FramePose> hypotheses;  // the pose of each of filtered.hypotheses, with its covariance
  // With ground truth: distances in metres, heading differences in degrees [0, 180].
  std::optional<double> error_single_m, error_filtered_m, error_single_heading_deg, error_filtered_heading_deg;
  double estimate_s = 0, filter_s = 0;  // wall time of the estimate (with the crop) and of the rest
};

class Localizer {
 public:
  Localizer(const Model& model, MapSource map, const LocalizerOptions& options = {});
  Localizer(const Localizer&) = delete;  // its MetricFrame points at its MapSource
  Localizer& operator=(const Localizer&) = delete;

  // One frame: the ground image as the model reads it (preprocess.hpp).
  FrameReport step(const ImageView& ground, const LocalizerFrame& frame);
  // The same with the ground image read from a file (read_image).
  FrameReport step(const std::string& ground_path, const LocalizerFrame& frame);

  const MapSource& map() const { return map_; }
  const PoseTracker& tracker() const { return tracker_; }
  // The filter's frame, once a frame was accepted.
  const std::optional<MetricFrame>& frame() const { return frame_; }
  int encodings() const { return encodings_; }  // aerial encodings made
  int reused() const { return reused_; }        // frames that reused one
  int frames() const { return frames_; }        // frames accepted

 private:
  const Model* model_;
  MapSource map_;
  LocalizerOptions options_;
  PoseTracker tracker_, next_;  // next_: the copy a step works on (its buffers reused)
  std::optional<MetricFrame> frame_;
  std::optional<MapSourceCrop> crop_;
  CropPlacement crop_place_;
  std::pair<double, double> crop_fix_{0, 0};  // frame (x, y) of the fix the crop was cut around
  AerialEncoding encoding_;
  bool encoding_of_crop_ = false;  // encoding_ is of crop_ as it is (not stale after a turned frame's new crop)
  std::optional<double> last_timestamp_;
  int encodings_ = 0, reused_ = 0, frames_ = 0;
};

// The POSES.jsonl object of `ccvpe track` for the frame, without frame,
// line and ground: timestamp, crop, aerial_reused, single, filtered[, error].
nlohmann::ordered_json to_json(const FrameReport& report);

}  // namespace ccvpe

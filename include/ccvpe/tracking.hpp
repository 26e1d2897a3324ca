// Temporal filtering of per-frame pose estimates along a traversal: a
// particle filter over (x, y, heading) that fuses each frame's probability
// map and orientation field with a motion model (or odometry) and the GNSS
// fix, so that a frame whose map has two equal modes or is wrong does not
// drag the track away. docs/tracking.md is the manual: why each part is as
// it is, the benchmark (ccvpe-track-bench) and its figures.
//
// Frame. x right, y DOWN (metres), heading clockwise from up (degrees): the
// axes of the aerial images, as ccvpe::Estimate. `ccvpe track` and the
// Localizer use the map's pixels times its metres per pixel at the first
// fix, or the first fix's UTM zone for warped maps.
//
// State. TrackerOptions::particles particles, each (x, y, vx, vy, heading,
// yaw rate, held acceleration) with a weight. Memory is fixed at
// construction (about 0.55 MiB at 4096); nothing grows with the sequence.
// One std::mt19937_64 seeded by TrackerOptions::seed: a run is reproducible.
//
// Motion (predict):
//   * with odometry (forward, right metres, yaw degrees clockwise, in the
//     previous frame's vehicle frame): each particle moves by it along its
//     own heading, plus noise: std odom_noise_m + odom_noise_fraction *
//     distance per axis, odom_yaw_noise_deg + odom_yaw_noise_fraction * |yaw|;
//   * without, TrackerOptions::motion:
//     - Heading (default): constant speed and yaw rate along the particle's
//       heading. Per step a share manoeuvre_share of the particles gets the
//       full noise (accel_std, yaw_accel_std_deg), the others cruise_noise
//       times it; each particle holds an acceleration of 0 or
//       +-manoeuvre_accel, re-drawn at manoeuvre_rate per second; braking
//       ends at a standstill, and a particle at a standstill (under 0.5 m/s)
//       takes pull_away_accel at pull_away_rate per second;
//     - Planar: constant velocity in the plane, whatever the heading; the
//       heading random-walks by heading_rate_std_deg per second;
//     - RandomWalk: no velocity; the heading random-walks as in Planar.
//     Each adds a position random walk of position_noise_m per sqrt(second).
//   Odometry sets each particle's velocity and yaw rate, so the two can
//   alternate along a sequence.
//
// Measurement (update): heatmap [N, M, 1] and orientation [N, M, 2] (cos,
// sin of the native angle), placed by a GridPlacement. A particle in cell
// (r, c) gets the likelihood
//     L = (1 - floor) * q * H + floor,   q = p(r, c) * N * M / sum p,
//     H = (1 - heading_floor) * exp(kappa (cos(h - h_field) - 1)) + heading_floor,
// kappa = 1 / heading_sigma^2 (radians), h_field the field's heading there
// (HeadingConvention); a particle off the grid gets `floor`. A map with no
// positive finite cell is ignored. Systematic resampling when the effective
// sample size falls under resample_fraction * particles.
//
// Initialisation: the first map draws the particles from its heatmap (a
// uniform point in each drawn cell), the heading from the field there +
// N(0, heading_sigma), the velocity from N(0, init_speed_std) per axis, the
// yaw rate from N(0, init_yaw_rate_std_deg). reset_after > 0 re-draws them
// from the map after that many maps in a row whose evidence (the weighted
// mean of q at the particles) is under reset_evidence.
//
// Recovery (TrackerOptions::recovery, sensor resetting): the map likelihood
// of the prediction, averaged fast (recovery_fast) and slow (recovery_slow);
// a map that sees much less of the cloud than usual, or whose evidence is
// under reset_evidence, has a share up to inject_max of the particles
// re-drawn from it, each at inject_weight of a resampled particle's weight.
//
// GNSS fix (update_fix): a 2-D Student t of fix_dof degrees of freedom and
// scale sigma around the fix. The particles the same update's map re-drew
// are not weighed by it. After a prediction with odometry, a fix outside the
// predicted cloud's 99 % ellipse (its covariance + sigma^2 I) is not weighed
// while it is among the first fix_gate in a row (an outlier); later ones are.
// sigma 0 ("unknown") and fixes before the first map are ignored.
//
// Point estimate (TrackState::x, y): the particles' weighted geometric median
// (Estimate::Median: Weiszfeld's iteration from the main mode, the weighted
// mean of the particles within estimate_radius_m of the heaviest 3 x 3 block
// of cells of that side, after two mean-shift steps), or the main mode
// (Estimate::Mode).
//
// Hypotheses: the connected groups (8-neighbours) of occupied cells of side
// estimate_radius_m, the heaviest first. The estimate belongs to the group of
// the particle nearest it; that is hypotheses[0] when one group holds most
// of the weight, and may be another, or none of the first max_hypotheses,
// when the median falls between groups of similar weight.
//
// Covariance (TrackState::covariance, Hypothesis::covariance): the second
// moment of a group's particles, about the estimate for TrackState (so it
// holds the offset by which the rest of the cloud pulls the estimate off its
// group's centre) and about the group's mean for a Hypothesis, scaled by what
// the maps' innovations say of the filter's models: each map's peak against
// the predicted main mode, under S = P + R (P the prediction's spread within
// 2 estimate_radius_m, R the map's spread within estimate_radius_m of its
// peak), gated at the chi-square(2) 99 % point, gives the position blocks'
// scale (the mean NIS over its expected value, over about 20 maps); the
// field's heading error at the peak, less the prediction's variance, over
// heading_sigma^2 gives a, and the heading's scale is (1 + a) / 2. Cross
// terms take the geometric mean of the two scales. Starts at 1 (unscaled).
//
// Status (TrackState::status), from the state after the last update:
//   lost       the particles within estimate_radius_m of the estimate hold
//              less than lost_mass of the weight, or std_m exceeds
//              lost_std_m, or the last lost_after maps in a row had evidence
//              under reset_evidence;
//   tracking   not lost, the estimate belongs to hypotheses[0], which holds
//              at least tracking_mass of the weight, the covariance's
//              position std sqrt(cov_xx + cov_yy) is at most tracking_std_m,
//              and fewer than disagree_after maps in a row had evidence under
//              reset_evidence (their mass outside the prediction) and fewer
//              than disagree_after fixes in a row fell outside the predicted
//              cloud's 99 % ellipse;
//   uncertain  otherwise.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "ccvpe/tensor.hpp"
#include "ccvpe/family.hpp"

namespace ccvpe {

struct TrackerOptions {
  int particles = 4096;
  uint64_t seed = 1;
  // measurement
  double floor = 0.3;             // [0, 1): weight of "this map says nothing" (see Measurement)
  double heading_sigma_deg = 10;  // spread of the field's heading around the truth (see Measurement)
  double heading_floor = 0.05;    // [0, 1]: the field's heading may be wrong where the position is right
  double resample_fraction = 0.5;
  // motion without odometry
  enum class Motion { Heading, Planar, RandomWalk };
  Motion motion = Motion::Heading;
  double accel_std = 1.5;            // m/s^2 (stop-and-go at 2 m/s^2; 0.8 suits smooth driving)
  double position_noise_m = 0.3;     // per sqrt(second)
  double init_speed_std = 6.0;       // m/s, per axis, at initialisation
  double heading_rate_std_deg = 15;  // per second (Planar, RandomWalk)
  double yaw_accel_std_deg = 8;      // per second^2 (Heading)
  double init_yaw_rate_std_deg = 5;  // per second (Heading), at initialisation
  // Heading motion as two models (see Motion): manoeuvre_share of the particles per step
  // get the full accel_std and yaw_accel_std_deg, the others cruise_noise times them; and
  // each particle holds an acceleration of 0 or +-manoeuvre_accel, re-drawn at manoeuvre_rate.
  double manoeuvre_share = 0.3;      // [0, 1]
  double cruise_noise = 0.3;         // [0, 1]
  double manoeuvre_accel = 1.0;      // m/s^2, >= 0 (0: no held acceleration)
  double manoeuvre_rate = 0.2;       // per second, >= 0
  // A particle at a standstill (under 0.5 m/s, not speeding up) takes the held acceleration
  // pull_away_accel at pull_away_rate per second: a vehicle that stops drives on (see Motion).
  double pull_away_accel = 2.0;      // m/s^2, >= 0
  double pull_away_rate = 0.3;       // per second, >= 0 (0: never)
  // motion with odometry
  double odom_noise_m = 0.05;
  double odom_noise_fraction = 0.03;
  double odom_yaw_noise_deg = 0.3;
  double odom_yaw_noise_fraction = 0.03;
  // point estimate
  double estimate_radius_m = 3.0;  // TrackState: the window of mass and heading, and the main mode's cells
  enum class Estimate { Median, Mode };
  Estimate estimate = Estimate::Median;  // TrackState's (x, y): see Point estimate
  int median_iterations = 50;            // >= 1: Weiszfeld steps at most (Median)
  double median_tolerance_m = 0.005;     // > 0: they stop once a step moves less
  // lost track
  double reset_evidence = 0.01;
  int reset_after = 0;  // 0: never (see Initialisation)
  // recovery (sensor resetting, see Recovery)
  bool recovery = true;
  double recovery_fast = 0.5, recovery_slow = 0.05;  // (0, 1]: averaging rates of the map likelihood
  double inject_max = 0.3;        // [0, 1]: most of the particles one map re-draws
  double inject_weight = 0.05;     // (0, 1]: an injected particle's weight / a resampled one's
  double inject_speed_std = 2.0;  // m/s
  // GNSS fix (update_fix)
  double fix_dof = 12;            // > 0: degrees of freedom of the Student t
  int fix_gate = 1;               // >= 0: fixes in a row outside the prediction's 99 % ellipse not weighed
  // status (see Status)
  double tracking_mass = 0.8, tracking_std_m = 3.0;
  double lost_mass = 0.4, lost_std_m = 15.0;
  int lost_after = 3;
  int disagree_after = 2;  // >= 1: this many maps (or fixes) in a row outside the prediction end "tracking"
  // hypotheses (TrackState::hypotheses)
  int max_hypotheses = 3;  // >= 1
};

// Sets the field `name` of `options` (its name above, e.g. "manoeuvre_rate")
// from text: a finite number for the numeric fields (an integer for
// particles, seed, median_iterations, reset_after, lost_after,
// disagree_after, max_hypotheses, fix_gate), true or false
// for recovery, heading, planar or random-walk for motion, median or mode for
// estimate. An unknown name or a value that does not parse throws
// ccvpe::Error naming both; the ranges are PoseTracker's constructor's to
// check. For front ends (`ccvpe track --tracker-option NAME=VALUE`).
void set_tracker_option(TrackerOptions& options, const std::string& name, const std::string& value);
std::vector<std::string> tracker_option_names();  // every name set_tracker_option takes

enum class TrackStatus { Tracking, Uncertain, Lost };
const char* status_name(TrackStatus status);  // "tracking", "uncertain", "lost"

// Where the measurement grid lies in the metric frame: the top-left corner
// of cell (0, 0) at (x0, y0), square cells of cell_m metres, rows along +y,
// columns along +x.
struct GridPlacement {
  double x0 = 0, y0 = 0, cell_m = 0;
};

// A map's headings: heading (clockwise from image up) = sign * native angle
// + offset_deg, HeadingConvention and heading_convention_of in family.hpp.

// Motion since the previous frame, in that frame's vehicle frame.
struct Odometry {
  double forward_m = 0, right_m = 0;
  double yaw_deg = 0;  // clockwise positive
};

struct Particle {
  double x = 0, y = 0, vx = 0, vy = 0;
  double heading_deg = 0;  // [0, 360)
  double yaw_rate_dps = 0; // degrees per second, clockwise (Heading motion)
  double accel = 0;        // m/s^2 along the heading: 0 or +-manoeuvre_accel (Heading motion)
  double weight = 0;       // the weights sum to 1
};

// A mode of the particle cloud (see Hypotheses).
struct Hypothesis {
  double x = 0, y = 0;                 // weighted mean of its particles, metres
  double heading_deg = 0;              // their circular mean, [0, 360)
  double weight = 0;                   // its share of the cloud's weight
  std::array<double, 9> covariance{};  // row-major over (x m, y m, heading rad) about (x, y, heading)
};

// The tracker's report after its last update (see above for the estimate,
// hypotheses, covariance and status).
struct TrackState {
  bool initialized = false;
  double x = 0, y = 0;             // the estimate, metres (the geometric median, or the main mode: see above)
  double heading_deg = 0;          // circular mean of the particles within the radius of (x, y), [0, 360)
  double mass = 0;                 // weight of the particles within the radius of (x, y)
  double std_m = 0;                // RMS distance of all particles from (x, y): sqrt(sum w |p - (x, y)|^2)
  double heading_std_deg = 0;      // circular std sqrt(-2 ln R) of all particles' headings, degrees
  double mean_x = 0, mean_y = 0;   // weighted mean of all particles, metres
  double vx = 0, vy = 0;           // weighted mean velocity of all particles, m/s
  double effective_particles = 0;  // 1 / sum w^2 before any resampling of the last update
  double evidence = 0;             // weighted mean of q at the particles in the last update (1 = uniform map)
  bool reinitialized = false;      // the last update (re-)drew the particles from its heatmap
  double injected = 0;             // share of the particles the last update re-drew from its map (recovery)
  TrackStatus status = TrackStatus::Lost;  // see Status; Lost before the first map
  // The error covariance of (x, y, heading_deg): row-major 3x3 over (x m, y m, heading rad,
  // clockwise), in the tracker's frame (see Covariance).
  std::array<double, 9> covariance{};
  std::vector<Hypothesis> hypotheses;  // the heaviest first, at most max_hypotheses; weights sum to <= 1
  int hypothesis = -1;                 // the index in hypotheses of the estimate's own, -1: not among them
};

// The motion PoseTracker::predict takes in one step; beyond it the state
// could leave the doubles (1e300 m of odometry). The Localizer and ccvpe
// track check frames against the same bounds before any work.
constexpr double kMaxStepS = 86400;         // a day
constexpr double kMaxOdometryM = 1000;      // per axis
constexpr double kMaxOdometryYawDeg = 360;

// Thread-compatible: one tracker per sequence; no global state.
class PoseTracker {
 public:
  explicit PoseTracker(const TrackerOptions& options = {});  // bad options throw ccvpe::Error

  // dt_s in [0, 86400] (a day); odometry within 1000 m and 360 deg a step.
  // Other motion, which could take the state beyond the doubles, throws
  // ccvpe::Error before anything moves. Before the first update these do nothing.
  void predict(double dt_s);
  void predict(double dt_s, const Odometry& odometry);
  // heatmap [N, M, 1], orientation [N, M, 2], where.cell_m > 0; other
  // shapes throw ccvpe::Error.
  void update(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
              const HeadingConvention& convention);
  // The GNSS fix in the filter's frame, sigma_m its standard deviation per
  // axis (see GNSS fix): x_m, y_m finite and sigma_m finite and >= 0, else
  // ccvpe::Error; sigma_m = 0 (unknown) is ignored, as is any fix before the
  // first map.
  void update_fix(double x_m, double y_m, double sigma_m);

  bool initialized() const { return initialized_; }
  TrackState state() const;
  const std::vector<Particle>& particles() const { return particles_; }
  const TrackerOptions& options() const { return options_; }

 private:
  void initialize_from(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                       const HeadingConvention& convention);
  void resample();
  // Learns position_scale_ and heading_noise_scale_ from this map's peak against the prediction.
  void learn_scale(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                   const HeadingConvention& convention, int64_t peak);
  // The main mode (see Point estimate), and with cells given the weight per cell of side estimate_radius_m.
  std::pair<double, double> main_mode(std::unordered_map<uint64_t, double>* cells = nullptr) const;
  void reweight(double total);  // w *= scratch_ / total, then resample if the ESS is low
  // A uniform point in `cell` of the grid, the field's heading there + N(0, heading_sigma).
  void place_in_cell(Particle& p, int64_t cell, const Tensor& orientation, const GridPlacement& where,
                     const HeadingConvention& convention);
  void inject(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
              const HeadingConvention& convention, double total_p, double share);

  TrackerOptions options_;
  std::mt19937_64 rng_;
  std::vector<Particle> particles_, spare_;  // spare_: resampling's output buffer
  std::vector<char> fresh_;  // per particle: re-drawn by the last map and not yet past a fix (update_fix)
  std::vector<double> scratch_;  // likelihoods (particles), or the cells' cumulative sum while initialising
  bool initialized_ = false;
  double last_ess_ = 0, last_evidence_ = 0;
  bool last_reinit_ = false;
  int low_evidence_run_ = 0;
  int fix_disagreements_ = 0;
  bool odometry_carried_ = false;  // the last predict had odometry (the fix gate's condition)
  // The covariance's calibration (see Covariance), learned by learn_scale over the maps.
  double position_scale_ = 1;       // the map peaks' mean NIS against the prediction, over its expected value
  double heading_noise_scale_ = 1;  // the field's heading error variance over heading_sigma^2
  double scale_count_ = 0;          // maps learned from  // fixes in a row outside the predicted cloud's 99 % ellipse
  double fast_likelihood_ = 0, slow_likelihood_ = 0;  // recovery's averages (0: none yet)
  double last_injected_ = 0;
};

}  // namespace ccvpe

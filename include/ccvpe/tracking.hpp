// Temporal filtering of per-frame pose estimates along a traversal: a
// particle filter over (x, y, heading) that fuses each frame's probability
// map and orientation field with a motion model, so that a frame whose map
// has two equal modes (a crossroads, a symmetric layout) is resolved by the
// history and a frame whose mode is far from the truth does not drag the
// track away.
//
// Frame. The filter lives in a local metric frame whose axes are those of the
// aerial images: x right (metres), y DOWN (metres), heading clockwise from
// image up (degrees), the conventions of ccvpe::Estimate. `ccvpe track` uses
// big-map pixels times the map's metres per pixel at the first fix (a
// north-up orthophoto or Web-Mercator map is conformal, so this is metric to
// well under 1 % over a traversal of kilometres).
//
// State. A fixed number of particles (TrackerOptions::particles), each
// (x, y, vx, vy, heading) with a weight. Why particles rather than a grid
// window: heading is a third dimension that a histogram would need ~36
// times the cells for, and the heatmaps are sharp (a blob of a metre or two
// on 0.14 m cells), which a coarse grid would blur. Memory is O(particles),
// fixed at construction: nothing grows with the number of frames (no
// history is kept; each update reads the heatmap at the particles only):
// 48 bytes a particle twice (the set and resampling's buffer) plus 8 bytes
// of likelihood, 0.4 MiB at the default 4096, and N * M doubles (2 MiB for
// 512 x 512) only while (re-)initialising.
// Random draws come from one std::mt19937_64 seeded by TrackerOptions::seed,
// so a run is reproducible.
//
// Motion model (predict):
//   * with odometry (forward, right metres and yaw degrees clockwise, in the
//     previous frame's vehicle frame): each particle moves by it along its own
//     heading, plus noise (std odom_noise_m + odom_noise_fraction * distance,
//     and odom_yaw_noise_deg + odom_yaw_noise_fraction * |yaw|);
//   * without, one of three (TrackerOptions::motion):
//     - Heading (default): constant speed and yaw rate along the particle's
//       heading (a vehicle whose camera looks along its travel, as Oxford
//       RobotCar's and KITTI's do): yaw rate += N(0, (yaw_accel_std_deg dt)^2),
//       heading += yaw rate * dt, speed += a dt with a ~ N(0, accel_std^2),
//       the position moves by speed dt along the mean of the old and new
//       heading. Keeps the cloud narrow on straight roads and follows turns
//       through frames without information.
//     - Planar: constant velocity in the plane whatever the heading (a camera
//       at any angle to the travel), x += vx dt + a dt^2 / 2, v += a dt per
//       axis, the heading random-walks by N(0, (heading_rate_std_deg dt)^2).
//     - RandomWalk: no velocity; the heading random-walks as in Planar.
//     Each adds a position random walk of position_noise_m per sqrt(second).
// Odometry sets each particle's velocity to its displacement / dt and its
// yaw rate to yaw / dt, so the models can alternate along a sequence.
// The tracked heading is the ground image's heading (its centre / camera
// axis), which odometry takes as the vehicle's forward direction.
//
// Measurement (update): heatmap [N, M, 1] (probabilities, as
// Estimate::heatmap) and orientation [N, M, 2] (cos, sin of the native
// angle), placed in the metric frame by a GridPlacement. A particle in cell
// (r, c) gets the likelihood
//     L = (1 - floor) * q(r, c) * H + floor,   q = p(r, c) * N * M / sum p,
//     H = (1 - heading_floor) * exp(kappa (cos(h - h_field(r, c)) - 1)) + heading_floor,
// kappa = 1 / heading_sigma^2 (radians), h_field the heading the field gives
// (HeadingConvention). q is the map's likelihood ratio against a uniform map
// (the network's posterior over cells divided by its flat prior): 1 where
// the map says nothing, N * M where it is certain. So L is the mixture
// "inlier map" / "outlier map that says nothing" with prior odds
// (1 - floor) : floor, and a particle outside the grid gets `floor`. The
// floor bounds what one wrong frame can do: no likelihood falls under
// `floor`, so no single map can annihilate the true hypothesis, and a map
// whose mass lies far from every particle (weighted mean q << floor) leaves
// the weights almost as they were, while a sharp map near the prediction
// (q >> 1) dominates.
// Systematic resampling when the effective sample size falls under
// resample_fraction * particles. A map with no positive finite cell is
// ignored (the weights stay as they were).
//
// Initialisation: the first update samples the particles from that frame's
// heatmap (a cell with its probability, a uniform point inside it), the
// heading from the field there plus N(0, heading_sigma), the velocity from
// N(0, init_speed_std) per axis, the yaw rate from N(0, init_yaw_rate_std_deg).
// Re-initialisation (lost track): when the evidence, the weighted mean of q
// over the particles (how much of the map's mass the prediction sees; 1 for a
// uniform map), stays under reset_evidence for reset_after updates in a
// row, the last of them re-draws the particles from its heatmap.
// reset_after = 0 never re-initialises.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "ccvpe/tensor.hpp"
#include "ccvpe/weights.hpp"

namespace ccvpe {

struct TrackerOptions {
  int particles = 4096;
  uint64_t seed = 1;
  // measurement
  double floor = 0.3;             // [0, 1): weight of "this map says nothing" (see Measurement)
  double heading_sigma_deg = 15;  // spread of the field's heading around the truth
  double heading_floor = 0.05;    // [0, 1]: the field's heading may be wrong where the position is right
  double resample_fraction = 0.5;
  // motion without odometry
  enum class Motion { Heading, Planar, RandomWalk };
  Motion motion = Motion::Heading;
  double accel_std = 0.8;            // m/s^2 (smooth driving; raise it for stop-and-go)
  double position_noise_m = 0.3;     // per sqrt(second)
  double init_speed_std = 6.0;       // m/s, per axis, at initialisation
  double heading_rate_std_deg = 15;  // per second (Planar, RandomWalk)
  double yaw_accel_std_deg = 8;      // per second^2 (Heading)
  double init_yaw_rate_std_deg = 5;  // per second (Heading), at initialisation
  // motion with odometry
  double odom_noise_m = 0.2;
  double odom_noise_fraction = 0.1;
  double odom_yaw_noise_deg = 1.0;
  double odom_yaw_noise_fraction = 0.1;
  // point estimate
  double estimate_radius_m = 3.0;  // TrackState: the main mode's window
  // lost track
  double reset_evidence = 0.01;
  int reset_after = 5;
};

// Where the measurement grid lies in the metric frame: the top-left corner
// of cell (0, 0) at (x0, y0), square cells of cell_m metres, rows along +y,
// columns along +x.
struct GridPlacement {
  double x0 = 0, y0 = 0, cell_m = 0;
};

// heading (clockwise from image up) = sign * native angle + offset_deg, the
// affine map ccvpe::heading_from_native is for every family.
struct HeadingConvention {
  double sign = 1;
  double offset_deg = 0;
};
HeadingConvention heading_convention_of(const ModelConfig& config, double fov_deg = 360.0);

// Motion since the previous frame, in that frame's vehicle frame.
struct Odometry {
  double forward_m = 0, right_m = 0;
  double yaw_deg = 0;  // clockwise positive
};

struct Particle {
  double x = 0, y = 0, vx = 0, vy = 0;
  double heading_deg = 0;  // [0, 360)
  double yaw_rate_dps = 0; // degrees per second, clockwise (Heading motion)
  double weight = 0;       // the weights sum to 1
};

// The point estimate is the posterior's main mode, not its mean: after a
// wrong or ambiguous frame a few per cent of the weight may sit on particles
// spread far away (the floor keeps them), which would pull a mean off by
// metres. The particles are binned on square cells of estimate_radius_m,
// the 3 x 3 block of cells holding the most weight picked, and from that
// block's weighted mean two mean-shift steps taken (the weighted mean of the
// particles within estimate_radius_m).
struct TrackState {
  bool initialized = false;
  double x = 0, y = 0;             // the main mode, metres
  double heading_deg = 0;          // circular mean of the particles within the radius of (x, y), [0, 360)
  double mass = 0;                 // weight of the particles within the radius of (x, y)
  double std_m = 0;                // RMS distance of all particles from (x, y): sqrt(sum w |p - (x, y)|^2)
  double heading_std_deg = 0;      // circular std sqrt(-2 ln R) of all particles' headings, degrees
  double mean_x = 0, mean_y = 0;   // weighted mean of all particles, metres
  double vx = 0, vy = 0;           // weighted mean velocity of all particles, m/s
  double effective_particles = 0;  // 1 / sum w^2 before any resampling of the last update
  double evidence = 0;             // weighted mean of q at the particles in the last update (1 = uniform map)
  bool reinitialized = false;      // the last update (re-)drew the particles from its heatmap
};

// Thread-compatible: one tracker per sequence; no global state.
class PoseTracker {
 public:
  explicit PoseTracker(const TrackerOptions& options = {});  // bad options throw ccvpe::Error

  // dt_s >= 0 (finite); before the first update these do nothing.
  void predict(double dt_s);
  void predict(double dt_s, const Odometry& odometry);
  // heatmap [N, M, 1], orientation [N, M, 2], where.cell_m > 0; other
  // shapes throw ccvpe::Error.
  void update(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
              const HeadingConvention& convention);

  bool initialized() const { return initialized_; }
  TrackState state() const;
  const std::vector<Particle>& particles() const { return particles_; }
  const TrackerOptions& options() const { return options_; }

 private:
  void initialize_from(const Tensor& heatmap, const Tensor& orientation, const GridPlacement& where,
                       const HeadingConvention& convention);
  void resample();

  TrackerOptions options_;
  std::mt19937_64 rng_;
  std::vector<Particle> particles_, spare_;  // spare_: resampling's output buffer
  std::vector<double> scratch_;  // likelihoods (particles), or the cells' cumulative sum while initialising
  bool initialized_ = false;
  double last_ess_ = 0, last_evidence_ = 0;
  bool last_reinit_ = false;
  int low_evidence_run_ = 0;
};

}  // namespace ccvpe

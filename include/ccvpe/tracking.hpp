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
// (x, y, vx, vy, heading; yaw rate and held acceleration in Heading motion)
// with a weight. Why particles rather than a grid
// window: heading is a third dimension that a histogram would need ~36
// times the cells for, and the heatmaps are sharp (a blob of a metre or two
// on 0.14 m cells), which a coarse grid would blur. Memory is O(particles),
// fixed at construction: nothing grows with the number of frames (no
// history is kept; each update reads the heatmap at the particles and, to
// draw particles from it, once in raster order): 64 bytes a particle twice
// (the set and resampling's buffer) plus 8 bytes of likelihood and 1 byte of
// flag, 0.55 MiB at the default 4096; nothing of the map's size is allocated.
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
//       RobotCar's and KITTI's do): yaw rate += N(0, (s yaw_accel_std_deg dt)^2),
//       heading += yaw rate * dt, speed += (accel + s a) dt with
//       a ~ N(0, accel_std^2), the position moves by speed dt along the mean
//       of the old and new heading. Keeps the cloud narrow on straight roads
//       and follows turns through frames without information.
//       Two models in one cloud (a jump-Markov / multiple-model filter):
//       a vehicle cruises most of the time and manoeuvres now and then, and a
//       single Gaussian wide enough for the manoeuvres gives the cruising
//       cloud tails of metres after a frame or two without a map, where a
//       wrong map's sharp blob then captures the track (issue 17's worst
//       frames). So per step a share manoeuvre_share of the particles gets the
//       full noise (s = 1), the others s = cruise_noise; and each particle
//       holds an acceleration `accel` of 0 or +-manoeuvre_accel, re-drawn
//       (equally likely) at manoeuvre_rate per second, so that braking for a
//       stop or speeding up to a new cruise is a state the cloud keeps through
//       frames without maps, not a run of unlikely noise draws; braking ends
//       at a standstill (speed 0). Tried and not kept (issue 17, track3;
//       median / p95 / max on seeds 1-20, then 21-40): a held acceleration
//       that starts at a rate and ends at another (mostly cruising, as the
//       benchmark's vehicle: +-2 m/s^2 starting at 0.08/s and ending at
//       0.33/s, 0.55 / 1.90 / 10.67 m, 0.57 / 2.07 / 18.83 m; +-1.5 m/s^2,
//       0.1/s and 0.33/s, 0.56 / 1.94 / 9.27, 0.57 / 2.08 / 18.46 m; +-1 m/s^2,
//       0.1/s and 0.2/s, 0.57 / 1.97 / 10.31, 0.58 / 2.17 / 11.94 m) and held
//       accelerations of 0, +-1 and +-2 m/s^2 (0.56 / 2.03 / 10.15, 0.58 /
//       2.14 / 18.92 m), against 0.57 / 2.03 / 9.15, 0.58 / 2.17 / 11.33 m:
//       a cloud that can hold 2 m/s^2 follows the benchmark's starts but runs
//       ahead of the vehicle once it stops speeding up (seed 36: 17 m/s
//       against 10 after two wrong maps, where an ambiguous map's second blob
//       then takes it, 18.8 m), and the tighter cruise trades one worst seed
//       for another; a set speed per particle instead of an acceleration
//       (re-drawn at 0.1-0.2/s as the speed + N(0, 3-6 m/s), reached at 2
//       m/s^2 and then held, as the benchmark's vehicle drives): p95 1.87-1.94
//       and 2.02-2.11 m, max 9.40-12.37 and 11.95-18.61 m (seed 36 again:
//       two fixes 11.6 and 17.5 m ahead draw the cloud to 15 m/s).
//       A vehicle that stops drives on: a particle at a standstill (under
//       0.5 m/s, not speeding up) takes the held acceleration
//       pull_away_accel at pull_away_rate per second, which the re-draws at
//       manoeuvre_rate end as any other. Before, a stopped cloud pulled away
//       only at manoeuvre_rate / 3 per second and at manoeuvre_accel, and a
//       vehicle pulling away at 2 m/s^2 behind two wrong maps left it 12 m
//       behind (issue 17, seed 77, frames 166-169). 2 m/s^2 is a brisk start
//       (the benchmark's); 0.3/s a wait of about 3 s (the benchmark's are
//       2-8 s). Issue regime, seeds 1-100 at three filter seeds
//       (ccvpe-track-bench --filter-seed-offset 0, 1000, 2000; 69000 frames),
//       without and with: p95 2.24 / 2.18 m, frames over 5 m 0.80 / 0.75 %,
//       over 10 m 35 / 29, median 0.586 / 0.585 m; easy p95 1.26 / 1.23 m;
//       harsh p95 3.48 / 3.33 m, over 10 m 436 / 362. The max of those
//       69000 frames did not fall (13.0 / 13.5 m): a filter told which maps
//       are wrong, not given them, and given the ambiguous frames' true blob
//       alone (ccvpe-track-bench --oracle) reaches 12.2 / 11.6 m, over 10 m
//       (with) on 9 of the 12 blocks of 20 seeds other than 1-20: telling wrong
//       maps from right ones is not all that bounds the max. Nor is the drive's
//       information: inside runs of wrong maps, an estimator that knows the
//       drive's own law and the truth's state before each run
//       (ccvpe-track-bench --bound, sim::gap_bound) errs by p95
//       0.6-1.0 m and max 3.6-10.5 m on the five blocks of seeds 1-100, the
//       filter by p95 4.2-4.6 m and max 8.7-13.5 m; told only the truth's
//       speed and yaw rate, not which way they were changing
//       (--bound-modes hidden), by p95 1.1-2.1 m and max 6.0-10.5 m. So the
//       state is what is missing; odometry (predict(dt, odometry)) gives it:
//       the same drives with the benchmark's odometry (ccvpe-track-bench
//       --odometry) have max 6.8 m and p95 1.05 m. The benchmark's vehicle
//       cruises at set speeds and turns in ramps, nearly certain from a
//       known state, while this generic model spreads a cloud held on good
//       maps at 10 m/s to 5.9 m along the road and 7.3 m across (std) after
//       three frames without a map, where a fix 10-15 m off pulls it; the
//       models nearer the benchmark's law above, and narrower noise
//       (manoeuvre_share 0.1, cruise_noise 0.1, yaw_accel_std_deg 4: max
//       12.7, 23.4 and 17.2 m against 13.5 m on seeds 1-100 at three filter
//       seeds) moved the worst frame rather than lowering it; the full
//       noise held by a particle for 3 s on average instead of drawn per
//       step gave 18.4 m on one filter seed (13.5 m the default), 12.1 m
//       with a share of 0.15 at three (26 frames over 10 m against 29, p95
//       2.14 against 2.18 m, over 10 m in 12 of 15 blocks of 20 seeds).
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
// heading_sigma_deg is 10 (15 before): by position alone, a wrong map's
// blob in the tail of a cloud that has spread (frames without a telling
// map) weighs as much as a right one would there, and the field's heading
// is what tells them apart (a wrong map's heading is anyone's). At 15 deg a
// blob 35 deg off the particles' heading still weighs 0.12 of a matching
// one, at 10 deg 0.05 (the heading floor), and the kernel's half-height
// width falls from +-18.5 to +-12.3 deg, so a false blob with a random
// heading agrees with the track a third less often. Picked on
// ccvpe-track-bench seeds 1-20, issue regime (max error 10.54 m at 15 deg;
// 9.28, 9.15, 9.17, 9.08, 9.36 m at 12, 10, 8, 7, 5: a flat range, 10 taken
// from its middle rather than its best), checked on seeds 21-60 and the
// easy and harsh regimes (the max lower in all nine, the median, p95 and
// share over 5 m no higher, the 2 std_m coverage no lower). The
// benchmark's field errs by 5 deg (std); a network's errs more at times,
// which heading_floor keeps from ruling the truth out (a right position
// with a wrong heading still weighs heading_floor of a match). Tried and
// not kept: q H tempered (raised to a power alpha < 1) when the map's
// evidence falls short of what a right map would give the predicted cloud
// (from the map's own sharpness and the cloud's covariance): it slows the
// return after the cloud has drifted as much as it damps a wrong map
// (max 13.0-13.9 m on seeds 1-20).
// Systematic resampling when the effective sample size falls under
// resample_fraction * particles. A map with no positive finite cell is
// ignored (the weights stay as they were).
//
// Initialisation: the first update samples the particles from that frame's
// heatmap (cells by systematic sampling of their probabilities, a uniform
// point inside each), the
// heading from the field there plus N(0, heading_sigma), the velocity from
// N(0, init_speed_std) per axis, the yaw rate from N(0, init_yaw_rate_std_deg).
// Re-initialisation (lost track): when the evidence, the weighted mean of q
// over the particles (how much of the map's mass the prediction sees; 1 for a
// uniform map), stays under reset_evidence for reset_after updates in a
// row, the last of them re-draws the particles from its heatmap.
// reset_after = 0 (the default) never re-initialises: with recovery (below)
// the vote is needless, and harmful: five wrong maps in a row (1 in 3000
// frames at 20 % wrong maps) had it re-draw every particle from the fifth,
// wrong, map (26 m off on a benchmark seed).
//
// Recovery (TrackerOptions::recovery): sensor resetting, augmented MCL
// (Thrun, Burgard, Fox, Probabilistic Robotics, 8.3.5). Why: the floor keeps
// one wrong map from dragging the track, but once a wrong or ambiguous map has
// pulled the cloud off, the next good maps fall outside it, weigh every
// particle at about `floor`, and the cloud coasts on a wrong velocity until the
// reset vote (5 frames in a row, broken by any frame in between) re-draws it:
// excursions of 40-70 m. A multi-hypothesis track would need its own data
// association and track management; sensor resetting keeps the one particle
// set and costs one pass over the map. Each update averages the map's
// likelihood of the prediction, l = sum w L, fast and slow
// (w_f += recovery_fast (l - w_f), w_s += recovery_slow (l - w_s)); a map
// that sees much less of the cloud than usual (w_f << w_s) has the update
// re-draw a share min(inject_max, 1 - w_f / w_s) of the particles, and one
// whose evidence is under reset_evidence inject_max of them (evenly
// spread over the resampled set) from the map: the cell by systematic sampling
// of its probability, a uniform point in it, the heading from the field +
// N(0, heading_sigma), the speed the replaced particle's +
// N(0, inject_speed_std) along that heading, its yaw rate +
// N(0, init_yaw_rate_std). An injected particle weighs inject_weight times a
// resampled one: the map that placed it has not weighed it (so one wrong map
// only holds a minority: the estimate stays on the cloud), and the next map
// that agrees with it multiplies its weight by q H (hundreds) against the
// stale cloud's `floor`: back on the maps one or two frames after they agree
// again, no vote needed.
//
// GNSS fix (update_fix): the coarse fix (x, y) with its standard deviation
// sigma per axis, in the filter's frame, as a weak measurement with a heavy
// tail: a 2-D Student t of fix_dof degrees of freedom and scale sigma,
//     L = (1 + d^2 / (fix_dof sigma^2))^(-(fix_dof + 2) / 2),  d = |p - fix|.
// Near the fix it is a Gaussian of sigma; far off its log falls only as
// (fix_dof + 2) ln d, so a fix 50 m off (a jump, multipath) weighs a cloud of
// a few metres almost uniformly (ratio 0.62 across 2 m at 50 m with sigma 6
// and fix_dof 12, where a Gaussian gives 0.06) and the maps hold the track,
// while it keeps particles re-drawn from a wrong map far from the fix at a
// disadvantage. A fix does not weigh the particles that the map of the same
// update re-drew (recovery): the crop was cut around this same fix, so a
// wrong map's false blob lies near the fix more often than the truth does
// when the fix is off (a GNSS outlier of 20 m with a false blob at the crop's
// centre), and the fix would multiply those particles by ~100 against the
// cloud and move the estimate there; they keep their weight relative to the
// cloud until the next map (cut around another fix) weighs them.
// fix_dof 12 and inject_max 0.3 were picked on
// ccvpe-track-bench (issue regime: max error 12.4 m against 15.3 m with 4
// and 0.5). sigma = 0 means "unknown":
// the fix is ignored. Before the first map it does nothing.
//
// Status (TrackState::status), from the state after the last update:
//   lost       the particles within estimate_radius_m of the estimate hold
//              less than lost_mass of the weight (mass), or the
//              particles' RMS distance from it (std_m) exceeds lost_std_m, or
//              the last lost_after maps in a row had evidence under
//              reset_evidence (they saw almost none of their mass on the cloud);
//   uncertain  not lost, and mass < tracking_mass, or std_m > tracking_std_m,
//              or the last map had evidence under reset_evidence;
//   tracking   otherwise.
// std_m counts every particle, injected ones included, so it grows when the
// maps disagree with the track: in the benchmark's runs the truth lies
// within 2 std_m of the estimate in at least 95 % of frames.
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
  // Heading motion as two models (see Motion model): manoeuvre_share of the particles per step
  // get the full accel_std and yaw_accel_std_deg, the others cruise_noise times them; and
  // each particle holds an acceleration of 0 or +-manoeuvre_accel, re-drawn at manoeuvre_rate.
  double manoeuvre_share = 0.3;      // [0, 1]
  double cruise_noise = 0.3;         // [0, 1]
  double manoeuvre_accel = 1.0;      // m/s^2, >= 0 (0: no held acceleration)
  double manoeuvre_rate = 0.2;       // per second, >= 0
  // A particle at a standstill (under 0.5 m/s, not speeding up) takes the held acceleration
  // pull_away_accel at pull_away_rate per second: a vehicle that stops drives on (see Motion model).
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
  Estimate estimate = Estimate::Median;  // TrackState's (x, y): see TrackState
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
// particles, seed, median_iterations, reset_after, lost_after), true or false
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

// The point estimate (TrackerOptions::estimate) is the posterior's weighted
// geometric median (Median, the default): the point that minimises the
// expected distance to the vehicle, sum w |p - (x, y)|, i.e. the Bayes
// estimate for the error that the benchmark and the targets measure
// (the mean of the posterior minimises the squared error, its mode the 0-1
// loss). Why not the mode (Mode, the estimate before): after two to four
// frames without a map that tells (wrong or ambiguous maps in a row) the
// cloud has spread over 10-15 m along the road, and a wrong map's sharp blob
// in its tail can gather 40-50 % of the weight into one compact block while
// the rest stays spread; the mode then jumps the whole way to the blob (the
// issue's worst frames, 12-14 m), while the median stays inside the
// majority, and goes with the blob only once it holds most of the weight.
// Why not the mean: a few per cent of the weight may sit on particles far
// away (the floor keeps them, recovery re-draws some from each map), which
// would pull a mean off by metres (by that share times their distance); they
// move the median by a bounded amount however far they are, of the order of
// that share times the cloud's own spread (breakdown point 1/2). When the
// posterior has one mode the median lies in it, near the mode. Computation:
// the main mode (the particles binned on square cells of estimate_radius_m,
// the 3 x 3 block of cells holding the most weight picked, and from that
// block's weighted mean two mean-shift steps taken, the weighted mean of the
// particles within estimate_radius_m), then Weiszfeld's iteration from it
// (each step the mean of the particles weighed by w / distance; the sum
// descends at every step) until a step moves less than median_tolerance_m or
// after median_iterations (about 0.12 ms more per state() at 4096 particles).
// mass and the heading are those of the particles within estimate_radius_m
// of (x, y). What
// the median does not do: a capture that takes most of the weight (a sharp
// blob with the track's heading after frames without maps) still moves it,
// since the posterior itself went there (issue regime, heading_sigma_deg 15:
// max 10.5 m on seeds 1-20, 11.5 and 13.5 m on 21-40 and 41-60, against
// 12.2, 13.0, 14.4 m with the mode; 9.2, 11.3, 12.0 m at 10 deg); a point
// estimate that waits for a second map before leaving its mode was tried again (an anchor carried by its velocity, switched when the
// challenger holds 80 % or a second map supports it) and was worse (22.8 m:
// the anchor coasted on a stale speed after a stop). Tried a third time
// without an anchor (issue 17, track3): when a map moved the median more than
// 3 m from the prediction's, and the prediction was confident (mass >= 0.6
// within estimate_radius_m, spread <= 3 m), the particles nearer the old
// median than the new were tagged incumbent and the estimate was their median
// (they move with their own velocities) until a second map weighed the others
// 3 times more, the incumbents fell under 5 % or came back to 80 % of the
// weight, or 5 maps had passed. Max 9.00, 11.33, 12.00, 12.28, 11.16 m on
// seeds 1-20 .. 81-100 against 9.15, 11.33, 12.00, 12.28, 11.16 m, p95 up by
// 0-0.09 m and the share over 5 m by up to 0.1 point (without the confidence
// test it held the wrong side too: the good map that ends a capture is a jump
// as well, seed 15 frame 107 12.61 m against 0.77 m), and the worst frames of
// seeds 21-100 are not captures of a confident track at all: the truth
// speeding up at 2 m/s^2 through two or three maps that say nothing while the
// cloud follows at the held 1 m/s^2 (seeds 36, 77), four wrong maps in a row
// with fixes 11-15 m off (seed 100), a wrong blob taking a cloud already
// spread 5.6 m (seed 60).
// With the confidence test at the status's own tracking_mass 0.8 it never
// fires (the prediction has 0.73 within 3 m at seed 1's capture).
// A mode of the particle cloud: a connected group of occupied cells of side
// estimate_radius_m (8-neighbours), so that two groups are at least one
// empty cell apart.
struct Hypothesis {
  double x = 0, y = 0;               // weighted mean of its particles, metres
  double heading_deg = 0;            // their circular mean, [0, 360)
  double weight = 0;                 // its share of the cloud's weight
  std::array<double, 9> covariance{};  // row-major over (x m, y m, heading rad) about (x, y, heading)
};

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
  // The main mode (see TrackState), and with cells given the weight per cell of side estimate_radius_m.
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

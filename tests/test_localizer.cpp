// ccvpe::Localizer: frame by frame equal to `ccvpe track`'s POSES.jsonl on a
// PNG + world file map and on a GeoTIFF mosaic (VRT) made here with GDAL's
// API from the golden aerial image; and every kind of bad frame, inserted
// into a drive, refused with ccvpe::Error naming the fault while every later
// frame (its JSON and the particles) stays bit for bit as without it.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include <unistd.h>

#include <gdal.h>
#include <gdal_utils.h>
#include <ogr_srs_api.h>
#include <opencv2/imgcodecs.hpp>

#include "ccvpe/image_io.hpp"
#include "ccvpe/localizer.hpp"

using namespace ccvpe;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

const std::string kGolden = std::string(CCVPE_TEST_DATA) + "/golden/vigor-pano/";

struct TempDir {
  fs::path path = fs::temp_directory_path() / ("ccvpe-localizer-" + std::to_string(getpid()));
  TempDir() { fs::create_directories(path); }
  ~TempDir() { fs::remove_all(path); }
  std::string operator/(const std::string& name) const { return (path / name).string(); }
};

const Model& vigor() {
  static const Model m = Model::load(std::string(CCVPE_TEST_MODELS) + "/vigor-s1.ccvpe");
  return m;
}

// An RGB GeoTIFF of the BGR image in UTM 18N with this geotransform.
void write_tiff(const std::string& path, const cv::Mat& bgr, const double gt[6]) {
  GDALAllRegister();
  GDALDatasetH ds = GDALCreate(GDALGetDriverByName("GTiff"), path.c_str(), bgr.cols, bgr.rows, 3, GDT_Byte, nullptr);
  REQUIRE(ds);
  GDALSetGeoTransform(ds, const_cast<double*>(gt));
  OGRSpatialReferenceH srs = OSRNewSpatialReference(nullptr);
  REQUIRE(OSRSetFromUserInput(srs, "EPSG:32618") == OGRERR_NONE);
  GDALSetSpatialRef(ds, srs);
  OSRDestroySpatialReference(srs);
  int bands[3] = {3, 2, 1};
  REQUIRE(GDALDatasetRasterIO(ds, GF_Write, 0, 0, bgr.cols, bgr.rows, const_cast<uint8_t*>(bgr.data), bgr.cols,
                              bgr.rows, GDT_Byte, 3, bands, 3, static_cast<int>(bgr.step), 1) == CE_None);
  GDALClose(ds);
}

// The golden aerial image (640 x 640) as a 0.2 m UTM 18N map, twice: a PNG
// with a world file, and a VRT over two GeoTIFF tiles split at column 400.
struct Maps {
  TempDir tmp;
  std::string png = tmp / "map.png", pgw = tmp / "map.pgw", vrt = tmp / "mosaic.vrt", right = tmp / "right.tif";
  Maps() {
    const cv::Mat img = cv::imread(kGolden + "aerial.png", cv::IMREAD_COLOR);
    REQUIRE(img.cols == 640);
    cv::imwrite(png, img);
    std::ofstream(pgw) << "0.2\n0\n0\n-0.2\n583000.1\n4507999.9\n";
    const double left_gt[6] = {583000, 0.2, 0, 4508000, 0, -0.2}, right_gt[6] = {583080, 0.2, 0, 4508000, 0, -0.2};
    const std::string left = tmp / "left.tif";
    write_tiff(left, img(cv::Rect(0, 0, 400, 640)).clone(), left_gt);
    write_tiff(right, img(cv::Rect(400, 0, 240, 640)).clone(), right_gt);
    const char* names[] = {left.c_str(), right.c_str()};
    int err = 0;
    GDALDatasetH ds = GDALBuildVRT(vrt.c_str(), 2, nullptr, names, nullptr, &err);
    REQUIRE(ds);
    GDALClose(ds);
  }
  MapSource open_png() const {
    MapSourceOptions o;
    o.world_file = pgw, o.utm_zone = "18N";
    return MapSource::open(png, o);
  }
  MapSource open_vrt() const { return MapSource::open(vrt, {}); }
};

// Five frames over the left tile, 0.5 s apart, with odometry and ground truth.
std::vector<LocalizerFrame> drive(const MapSource& map) {
  std::vector<LocalizerFrame> frames;
  const double us[5] = {185, 190, 196, 203, 209}, vs[5] = {320, 318, 313, 309, 306};
  for (int k = 0; k < 5; ++k) {
    const MapPoint p = map.locate(us[k], vs[k], 0);
    LocalizerFrame f;
    f.timestamp = 0.5 * k;
    f.lat = p.geo.lat, f.lon = p.geo.lon;
    if (k > 0) f.odometry = Odometry{1.2, 0.05, 2.0};
    if (k == 2) f.heading_prior_deg = 60, f.prior_halfwidth_deg = 30;
    const MapPoint t = map.locate(us[k] + 3, vs[k] - 2, 0);
    f.truth_lat = t.geo.lat, f.truth_lon = t.geo.lon, f.truth_heading_deg = 45;
    frames.push_back(f);
  }
  return frames;
}

LocalizerOptions options() {
  LocalizerOptions o;
  o.threads = 2;
  o.recrop_m = 2;
  o.tracker.particles = 1024;
  return o;
}

std::string number(double x) {
  char s[32];
  std::snprintf(s, sizeof s, "%.17g", x);
  return s;
}

// FRAMES.csv of the drive, as ccvpe track reads it.
void write_frames(const std::string& path, const std::vector<LocalizerFrame>& frames, const std::string& ground) {
  std::ofstream f(path);
  f << "ground,timestamp,lat,lon,heading_prior_deg,prior_halfwidth_deg,odom_forward_m,odom_right_m,odom_yaw_deg,"
       "gt_lat,gt_lon,gt_heading_deg\n";
  for (const LocalizerFrame& r : frames) {
    f << ground << "," << number(r.timestamp) << "," << number(r.lat) << "," << number(r.lon) << ",";
    if (r.heading_prior_deg) f << number(*r.heading_prior_deg) << "," << number(r.prior_halfwidth_deg);
    else f << ",";
    f << ",";
    if (r.odometry) f << number(r.odometry->forward_m) << "," << number(r.odometry->right_m) << "," << number(r.odometry->yaw_deg);
    else f << ",,";
    f << "," << number(*r.truth_lat) << "," << number(*r.truth_lon) << "," << number(*r.truth_heading_deg) << "\n";
  }
}

std::vector<json> read_jsonl(const std::string& path) {
  std::ifstream f(path);
  std::vector<json> lines;
  for (std::string line; std::getline(f, line);) lines.push_back(json::parse(line));
  return lines;
}

}  // namespace

#ifdef CCVPE_TEST_CLI
TEST_CASE("localizer: frame by frame equal to ccvpe track's POSES.jsonl", "[localizer]") {
  const Maps maps;
  for (const bool vrt : {false, true}) {
    INFO((vrt ? "VRT mosaic" : "PNG + world file"));
    Localizer loc(vigor(), vrt ? maps.open_vrt() : maps.open_png(), options());
    const std::vector<LocalizerFrame> frames = drive(loc.map());
    const std::string csv = maps.tmp / "frames.csv", out = maps.tmp / "poses.jsonl";
    write_frames(csv, frames, kGolden + "ground.png");
    std::string cmd = std::string(CCVPE_TEST_CLI) + " track --model " + CCVPE_TEST_MODELS + "/vigor-s1.ccvpe --map " +
                      (vrt ? maps.vrt : maps.png + " --world-file " + maps.pgw + " --utm-zone 18N") + " --frames " +
                      csv + " --out " + out + " --odometry --recrop-m 2 --threads 2 --particles 1024 > /dev/null";
    REQUIRE(std::system(cmd.c_str()) == 0);
    const std::vector<json> cli = read_jsonl(out);
    REQUIRE(cli.size() == frames.size());
    int reused = 0;
    for (std::size_t k = 0; k < frames.size(); ++k) {
      json expected = cli[k];
      CHECK(expected["frame"] == k);
      expected.erase("frame"), expected.erase("line"), expected.erase("ground");
      const FrameReport r = loc.step(kGolden + "ground.png", frames[k]);
      INFO("frame " << k);
      CHECK(to_json(r) == expected);
      reused += r.aerial_reused;
    }
    CHECK(reused > 0);  // the crop was kept for a frame within 2 m (the test covers the reuse)
  }
}
#endif

TEST_CASE("localizer: a bad frame is refused and changes nothing", "[localizer]") {
  Maps maps;
  fs::remove(maps.right);  // the mosaic's right tile is gone: a crop over it cannot be read
  const std::string ground = kGolden + "ground.png";
  std::vector<std::string> expected;  // the good drive's frames 2..4
  std::vector<Particle> expected_particles;
  {
    Localizer loc(vigor(), maps.open_vrt(), options());
    for (const LocalizerFrame& f : drive(loc.map())) expected.push_back(to_json(loc.step(ground, f)).dump());
    expected_particles = loc.tracker().particles();
    expected.erase(expected.begin(), expected.begin() + 2);
  }
  const std::string corrupt = maps.tmp / "corrupt.png";
  std::ofstream(corrupt) << "\x89PNG\r\n\x1a\n not an image at all";

  struct Bad {
    const char* name;
    std::function<void(Localizer&, LocalizerFrame)> step;  // offers the bad frame (built from frame 2)
    const char* message;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Bad> bad = {
      {"a missing ground image", [&](Localizer& l, LocalizerFrame f) { l.step(maps.tmp / "missing.png", f); },
       "missing.png"},
      {"a corrupt ground image", [&](Localizer& l, LocalizerFrame f) { l.step(corrupt, f); }, "corrupt.png"},
      {"an empty ground image", [&](Localizer& l, LocalizerFrame f) { l.step(ImageView{}, f); }, "image"},
      {"a NaN fix", [&](Localizer& l, LocalizerFrame f) { f.lat = nan, l.step(ground, f); }, "latitude"},
      {"a fix out of range", [&](Localizer& l, LocalizerFrame f) { f.lon = 181, l.step(ground, f); }, "longitude 181"},
      {"a timestamp that goes backwards", [&](Localizer& l, LocalizerFrame f) { f.timestamp = 0.25, l.step(ground, f); },
       "before the previous frame's"},
      {"a repeated timestamp", [&](Localizer& l, LocalizerFrame f) { f.timestamp = 0.5, l.step(ground, f); }, "repeats"},
      {"a NaN timestamp", [&](Localizer& l, LocalizerFrame f) { f.timestamp = nan, l.step(ground, f); }, "timestamp"},
      {"a fix off the map", [&](Localizer& l, LocalizerFrame f) { f.lat += 0.01, l.step(ground, f); }, "off"},
      {"a crop that cannot be read",
       [&](Localizer& l, LocalizerFrame f) {
         const MapPoint p = l.map().locate(560, 320, 0);
         f.lat = p.geo.lat, f.lon = p.geo.lon, l.step(ground, f);
       },
       "mosaic.vrt: cannot read the window"},
      {"odometry of 1e300 m", [&](Localizer& l, LocalizerFrame f) { f.odometry->forward_m = 1e300, l.step(ground, f); },
       "odometry"},
      {"a negative fix sigma", [&](Localizer& l, LocalizerFrame f) { f.fix_sigma_m = -1, l.step(ground, f); }, "sigma"},
  };
  for (const Bad& b : bad) {
    INFO(b.name);
    Localizer loc(vigor(), maps.open_vrt(), options());
    const std::vector<LocalizerFrame> frames = drive(loc.map());
    loc.step(ground, frames[0]);
    loc.step(ground, frames[1]);
    CHECK_THROWS_AS(b.step(loc, frames[2]), Error);
    CHECK_THROWS_WITH(b.step(loc, frames[2]), Contains(b.message));
    CHECK(loc.frames() == 2);
    for (int k = 2; k < 5; ++k) CHECK(to_json(loc.step(ground, frames[k])).dump() == expected[k - 2]);
    const std::vector<Particle>& ps = loc.tracker().particles();
    REQUIRE(ps.size() == expected_particles.size());
    int differing = 0;
    for (std::size_t i = 0; i < ps.size(); ++i)
      differing += ps[i].x != expected_particles[i].x || ps[i].y != expected_particles[i].y ||
                   ps[i].heading_deg != expected_particles[i].heading_deg || ps[i].weight != expected_particles[i].weight;
    CHECK(differing == 0);
  }
}

TEST_CASE("localizer: the first frame's fix may be bad too, and bad options are refused", "[localizer]") {
  const Maps maps;
  Localizer loc(vigor(), maps.open_png(), options());
  std::vector<LocalizerFrame> frames = drive(loc.map());
  LocalizerFrame off = frames[0];
  off.lat += 1;
  CHECK_THROWS_AS(loc.step(kGolden + "ground.png", off), Error);
  CHECK_FALSE(loc.frame().has_value());  // the metric frame is set by the first frame accepted
  const FrameReport r = loc.step(kGolden + "ground.png", frames[0]);
  CHECK(loc.frame().has_value());
  CHECK(r.filtered.initialized);
  CHECK(r.error_single_m.has_value());
  CHECK(std::isfinite(*r.error_filtered_m));

  LocalizerOptions o = options();
  o.recrop_m = -1;
  CHECK_THROWS_WITH(Localizer(vigor(), maps.open_png(), o), Contains("re-crop"));
  o = options();
  o.threads = 0;
  CHECK_THROWS_WITH(Localizer(vigor(), maps.open_png(), o), Contains("threads"));
}

TEST_CASE("localizer: a KITTI model's crops are turned to the prior, then to the filter's heading", "[localizer]") {
  static const Model kitti = Model::load(std::string(CCVPE_TEST_MODELS) + "/kitti-s1.ccvpe");
  const Maps maps;
  const cv::Mat ground = read_image(std::string(CCVPE_TEST_DATA) + "/golden/kitti/ground.png");
  const MapSource map = maps.open_png();
  std::vector<LocalizerFrame> frames = drive(map);
  LocalizerOptions o = options();
  o.tracker.particles = 512;
  Localizer aligned(kitti, maps.open_png(), o);
  o.align_aerial = false;
  Localizer north_up(kitti, maps.open_png(), o);
  bool tracking = false;
  double filter_heading = 0;
  int turned = 0;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    INFO("frame " << k);
    const FrameReport a = aligned.step(view_of(ground), frames[k]);
    const FrameReport n = north_up.step(view_of(ground), frames[k]);
    CHECK(n.single.aerial_turn_deg == 0);
    if (tracking) {
      CHECK(a.single.aerial_turn_deg == filter_heading - 90);
    } else if (frames[k].heading_prior_deg) {
      REQUIRE(a.single.heading_prior_deg);
      CHECK(a.single.aerial_turn_deg == *a.single.heading_prior_deg - 90);
      CHECK(!a.aerial_reused);
    } else {
      CHECK(a.single.aerial_turn_deg == 0);
    }
    turned += a.single.aerial_turn_deg != 0;
    CHECK(std::isfinite(a.filtered.x));
    CHECK(std::isfinite(a.single.u));
    CHECK(a.single.heading_deg >= 0);
    CHECK(a.single.heading_deg < 360);
    tracking = a.filtered.status == TrackStatus::Tracking;
    filter_heading = a.filtered.heading_deg;
  }
  CHECK(turned >= 1);
}

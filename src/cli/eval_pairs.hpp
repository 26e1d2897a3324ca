// ccvpe eval's pair list (docs/evaluation.md): the CSV schema,
// checked whole before the first estimate and read again as the run goes
// (a row at a time), and the shards of a job array.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "ccvpe/image_io.hpp"
#include "ccvpe/image_transform.hpp"

namespace ccvpe::cli {

struct Shard {
  int64_t index = 0, count = 1;
};
// "I/N" with 0 <= I < N; nullopt for anything else.
std::optional<Shard> parse_shard(const std::string& s);

// FNV-1a, 64 bits, as 16 hex digits: identifies the pair list a shard was made from.
std::string fnv1a64_hex(const std::string& bytes);
// The same of a file's bytes, read in blocks.
std::string fnv1a64_file_hex(const std::string& path);

struct Window {
  int x = 0, y = 0, size = 0;
  bool operator==(const Window& o) const { return x == o.x && y == o.y && size == o.size; }
};

struct PairSpec {
  int64_t index = 0;
  std::string location;  // PATH:LINE
  int line = 0;
  std::string id, ground, aerial;  // paths as written in the list
  std::filesystem::path ground_path, aerial_path;  // resolved against the list's folder
  double gt_u = 0, gt_v = 0, gt_heading = 0, mpp = 0;
  std::optional<double> prior;
  double halfwidth = 0;
  std::optional<Window> window;
  // The reference's test protocols (ccvpe-lists ... --help, docs/reproducing.md):
  double ground_roll_deg = 0;                // ground_roll_deg: VIGOR's unknown-orientation roll
  std::optional<KittiTestAerial> kitti;      // kitti_*: SatGrdDatasetTest's aerial image of the satmap
  struct Reference {                         // ref_*: what its test loop measures against
    double label_x0 = 0, label_y0 = 0, angle_deg = 0, metres_per_pixel = 0;
  };
  std::optional<Reference> reference;
};

// Which protocol columns a list has (all pairs of a list share them).
struct PairListColumns {
  bool ground_roll = false, kitti = false, reference = false;
};
// The columns of the list at `path`, from its header row.
PairListColumns pair_list_columns(const std::string& path);

// A pixel of an aerial image is at most a kilometre on the ground.
constexpr double kMaxMetresPerPixel = 1000;

// Every row of the list at `path`, checked (ccvpe::Error naming PATH:LINE),
// a row at a time in memory bounded by a row: visit(pair) for each row in
// order; the number of rows.
int64_t for_each_pair(const std::string& path, const std::function<void(const PairSpec&)>& visit);

// A pair's images checked by their headers (read_image_file_header): they
// exist and are images, the window fits in the aerial image and the ground
// truth lies in it. ccvpe::Error naming PATH:LINE and the file. The cache
// holds the last pair's images (consecutive rows often share one).
struct ImageHeaderCache {
  std::filesystem::path ground, aerial;
  ImageHeader aerial_header;
};
void check_pair_image(const PairSpec& pair, ImageHeaderCache& cache);

}  // namespace ccvpe::cli

#include "eval_pairs.hpp"

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "ccvpe/csv.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/preprocess.hpp"

namespace ccvpe::cli {

namespace fs = std::filesystem;

std::optional<Shard> parse_shard(const std::string& s) {
  Shard sh;
  char slash = 0, extra = 0;
  std::istringstream in(s);
  if (!(in >> sh.index >> slash >> sh.count) || slash != '/' || (in >> extra) || sh.count < 1 || sh.index < 0 ||
      sh.index >= sh.count)
    return std::nullopt;
  return sh;
}

std::string fnv1a64_hex(const std::string& bytes) {
  uint64_t h = 14695981039346656037ull;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}

std::string fnv1a64_file_hex(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open");
  uint64_t h = 14695981039346656037ull;
  std::vector<char> block(1 << 16);
  while (in.read(block.data(), static_cast<std::streamsize>(block.size())) || in.gcount() > 0)
    for (std::streamsize i = 0; i < in.gcount(); ++i) {
      h ^= static_cast<unsigned char>(block[i]);
      h *= 1099511628211ull;
    }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}

namespace {

int whole_number(const CsvTable& t, std::size_t r, const std::string& col, int min) {
  const double v = t.number(r, col);
  if (v != std::floor(v) || v < min || v > kMaxImageSide)
    throw Error(t.location(r) + ": column '" + col + "': " + t.text(r, col) + " is not a whole number in [" +
                std::to_string(min) + ", " + std::to_string(kMaxImageSide) + "]");
  return static_cast<int>(v);
}

}  // namespace

namespace {

// The list's layout, from its header.
struct PairColumns {
  bool window = false;
  PairListColumns protocol;
};

constexpr const char* kKittiColumns[] = {"kitti_heading_rotation_deg", "kitti_align_dx", "kitti_align_dy",
                                         "kitti_shift_dx", "kitti_shift_dy", "kitti_test_rotation_deg",
                                         "kitti_crop_size"};
constexpr const char* kReferenceColumns[] = {"ref_label_x0", "ref_label_y0", "ref_angle_deg",
                                             "ref_metres_per_pixel"};

// true when the list has all of `names`, false when none; an error for some.
template <std::size_t N>
bool column_group(const CsvTable& t, const std::string& path, const char* const (&names)[N], const char* what) {
  std::size_t have = 0;
  for (const char* n : names) have += t.has_column(n);
  if (have != 0 && have != N)
    throw Error(path + ": the " + what + " columns go together: " + [&] {
      std::string all;
      for (const char* n : names) all += (all.empty() ? "" : ", ") + std::string(n);
      return all;
    }());
  return have == N;
}

PairColumns pair_columns(const CsvTable& t, const std::string& path) {
  t.require_columns({"ground", "aerial", "gt_u", "gt_v", "gt_heading_deg", "metres_per_pixel"});
  PairColumns c;
  c.window = t.has_column("aerial_x") || t.has_column("aerial_y") || t.has_column("aerial_size");
  if (c.window) t.require_columns({"aerial_x", "aerial_y", "aerial_size"});
  if (t.has_column("heading_prior_deg") != t.has_column("prior_halfwidth_deg"))
    throw Error(path + ": columns 'heading_prior_deg' and 'prior_halfwidth_deg' go together");
  c.protocol.ground_roll = t.has_column("ground_roll_deg");
  c.protocol.kitti = column_group(t, path, kKittiColumns, "KITTI test aerial (kitti_*)");
  c.protocol.reference = column_group(t, path, kReferenceColumns, "reference protocol (ref_*)");
  if (c.protocol.kitti && c.window) throw Error(path + ": give a window (aerial_x, ...) or kitti_* columns, not both");
  return c;
}

PairSpec parse_pair(const CsvTable& t, std::size_t r, int64_t index, const PairColumns& cols, const fs::path& dir) {
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? fs::path(p) : dir / p; };
  PairSpec p;
  p.index = index;
  p.location = t.location(r);
  p.line = t.line(r);
  p.id = t.optional_text(r, "id");
  p.ground = t.text(r, "ground");
  p.aerial = t.text(r, "aerial");
  if (p.ground.empty()) throw Error(p.location + ": column 'ground' is empty");
  if (p.aerial.empty()) throw Error(p.location + ": column 'aerial' is empty");
  p.ground_path = resolve(p.ground);
  p.aerial_path = resolve(p.aerial);
  p.gt_u = t.number(r, "gt_u");
  p.gt_v = t.number(r, "gt_v");
  p.gt_heading = t.number(r, "gt_heading_deg");
  p.mpp = t.number(r, "metres_per_pixel");
  if (p.gt_u < 0 || p.gt_v < 0) throw Error(p.location + ": gt_u and gt_v must not be negative");
  if (!(p.mpp > 0 && p.mpp <= kMaxMetresPerPixel))
    throw Error(p.location + ": column 'metres_per_pixel': " + t.text(r, "metres_per_pixel") +
                " is not in (0, 1000] metres");
  const auto prior = t.optional_number(r, "heading_prior_deg");
  const auto halfwidth = t.optional_number(r, "prior_halfwidth_deg");
  if (prior.has_value() != halfwidth.has_value())
    throw Error(p.location + ": give both 'heading_prior_deg' and 'prior_halfwidth_deg', or neither");
  if (prior) {
    if (*halfwidth < 0 || *halfwidth > 180)
      throw Error(p.location + ": column 'prior_halfwidth_deg' must lie in [0, 180]");
    p.prior = *prior;
    p.halfwidth = *halfwidth;
  }
  if (cols.protocol.ground_roll) p.ground_roll_deg = t.number(r, "ground_roll_deg");
  if (cols.protocol.kitti) {
    KittiTestAerial k;
    k.heading_rotation_deg = t.number(r, "kitti_heading_rotation_deg");
    k.align_dx = t.number(r, "kitti_align_dx");
    k.align_dy = t.number(r, "kitti_align_dy");
    k.shift_dx = t.number(r, "kitti_shift_dx");
    k.shift_dy = t.number(r, "kitti_shift_dy");
    k.test_rotation_deg = t.number(r, "kitti_test_rotation_deg");
    k.crop_size = whole_number(t, r, "kitti_crop_size", 1);
    if (p.gt_u >= k.crop_size || p.gt_v >= k.crop_size)
      throw Error(p.location + ": the ground truth lies outside the " + std::to_string(k.crop_size) +
                  "-pixel KITTI test aerial image");
    p.kitti = k;
  }
  if (cols.protocol.reference) {
    PairSpec::Reference ref;
    ref.label_x0 = t.number(r, "ref_label_x0");
    ref.label_y0 = t.number(r, "ref_label_y0");
    ref.angle_deg = t.number(r, "ref_angle_deg");
    ref.metres_per_pixel = t.number(r, "ref_metres_per_pixel");
    if (!(ref.metres_per_pixel > 0 && ref.metres_per_pixel <= kMaxMetresPerPixel))
      throw Error(p.location + ": column 'ref_metres_per_pixel' is not in (0, 1000] metres");
    p.reference = ref;
  }
  if (cols.window) {
    const bool any =
        !t.text(r, "aerial_x").empty() || !t.text(r, "aerial_y").empty() || !t.text(r, "aerial_size").empty();
    if (any) {
      p.window = Window{whole_number(t, r, "aerial_x", 0), whole_number(t, r, "aerial_y", 0),
                        whole_number(t, r, "aerial_size", 1)};
      if (p.gt_u >= p.window->size || p.gt_v >= p.window->size)
        throw Error(p.location + ": the ground truth lies outside the " + std::to_string(p.window->size) +
                    "-pixel aerial window");
    }
  }
  return p;
}

}  // namespace

PairListColumns pair_list_columns(const std::string& path) {
  CsvReader reader(path);
  return pair_columns(reader.row(), path).protocol;
}

int64_t for_each_pair(const std::string& path, const std::function<void(const PairSpec&)>& visit) {
  CsvReader reader(path);
  const PairColumns cols = pair_columns(reader.row(), path);
  const fs::path dir = fs::path(path).parent_path();
  int64_t index = 0;
  while (reader.next()) visit(parse_pair(reader.row(), 0, index++, cols, dir));
  if (index == 0) throw Error(path + ": no pairs");
  return index;
}

void check_pair_image(const PairSpec& p, ImageHeaderCache& cache) {
  ImageHeader aerial;
  try {
    if (p.ground_path != cache.ground) {
      cache.ground.clear();
      read_image_file_header(p.ground_path.string());
      cache.ground = p.ground_path;
    }
    if (p.aerial_path != cache.aerial) {
      cache.aerial.clear();
      cache.aerial_header = read_image_file_header(p.aerial_path.string());
      cache.aerial = p.aerial_path;
    }
    aerial = cache.aerial_header;
  } catch (const Error& e) {
    throw Error(p.location + ": " + e.what());
  }
  if (p.kitti) {
    if (p.kitti->crop_size > aerial.width || p.kitti->crop_size > aerial.height)
      throw Error(p.location + ": the " + std::to_string(p.kitti->crop_size) + "-pixel KITTI test crop does not fit in " +
                  p.aerial + " (" + std::to_string(aerial.width) + " x " + std::to_string(aerial.height) + " pixels)");
  } else if (p.window) {
    const Window& w = *p.window;
    if (w.x + w.size > aerial.width || w.y + w.size > aerial.height)
      throw Error(p.location + ": aerial window x " + std::to_string(w.x) + ", y " + std::to_string(w.y) +
                  ", size " + std::to_string(w.size) + " does not fit in " + p.aerial + " (" +
                  std::to_string(aerial.width) + " x " + std::to_string(aerial.height) + " pixels)");
  } else if (p.gt_u >= aerial.width || p.gt_v >= aerial.height) {
    throw Error(p.location + ": position (" + number_text(p.gt_u) + ", " + number_text(p.gt_v) +
                ") is outside the " + std::to_string(aerial.width) + " x " + std::to_string(aerial.height) +
                " pixel image " + p.aerial);
  }
}

}  // namespace ccvpe::cli

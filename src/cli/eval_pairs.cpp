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
};

PairColumns pair_columns(const CsvTable& t, const std::string& path) {
  t.require_columns({"ground", "aerial", "gt_u", "gt_v", "gt_heading_deg", "metres_per_pixel"});
  PairColumns c;
  c.window = t.has_column("aerial_x") || t.has_column("aerial_y") || t.has_column("aerial_size");
  if (c.window) t.require_columns({"aerial_x", "aerial_y", "aerial_size"});
  if (t.has_column("heading_prior_deg") != t.has_column("prior_halfwidth_deg"))
    throw Error(path + ": columns 'heading_prior_deg' and 'prior_halfwidth_deg' go together");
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
  if (p.window) {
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

// The packed-weights cache (weight_cache.hpp): a hit gives the same bits as
// a full load; stale, corrupt, truncated and foreign files are rejected with
// their reason and rewritten; an unwritable cache never fails a load; two
// processes writing at once leave one whole file.
#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "ccvpe/error.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/isa.hpp"
#include "ccvpe/weight_cache.hpp"
#include "ccvpe/weights.hpp"
#include "golden.hpp"
#include <nlohmann/json.hpp>

using namespace ccvpe;
using namespace ccvpe::test;
namespace fs = std::filesystem;

namespace {

// A fresh directory under the system's temporary folder, removed at the end.
struct ScratchDir {
  fs::path path;
  explicit ScratchDir(const std::string& name) : path(fs::temp_directory_path() / (name + "." + std::to_string(::getpid()))) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

Estimate estimate_pair(const Model& m) {
  static const cv::Mat ground = read_image(golden_path("vigor-pano", "ground.png"));
  static const cv::Mat aerial = read_image(golden_path("vigor-pano", "aerial.png"));
  EstimateOptions o;
  o.threads = 2;
  o.keep_maps = true;
  return m.estimate(view_of(ground), view_of(aerial), o);
}

void require_same_bits(const Estimate& a, const Estimate& b) {
  REQUIRE(a.logits.shape() == b.logits.shape());
  CHECK(std::memcmp(a.logits.data(), b.logits.data(), sizeof(float) * a.logits.size()) == 0);
  CHECK(std::memcmp(a.orientation.data(), b.orientation.data(), sizeof(float) * a.orientation.size()) == 0);
  CHECK(a.row == b.row);
  CHECK(a.col == b.col);
  CHECK(a.heading_deg == b.heading_deg);
}

Model load_with(const std::string& model, const fs::path& dir, LoadInfo& info) {
  LoadOptions o;
  o.cache_dir = dir.string();
  return Model::load(model, o, &info);
}

// Overwrites one byte of a file at `offset` with its complement.
void flip_byte(const std::string& path, std::streamoff offset) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(offset);
  char c = 0;
  f.read(&c, 1);
  c = static_cast<char>(~c);
  f.seekp(offset);
  f.write(&c, 1);
}

}  // namespace

TEST_CASE("weight cache: a hit gives the bits of a full load", "[weight_cache]") {
  const ScratchDir dir("ccvpe-wc-hit");
  const std::string model = model_path("vigor");
  const Estimate plain = estimate_pair(cached_model("vigor"));

  LoadInfo first;
  const Model written = load_with(model, dir.path, first);
  CHECK(first.cache == "written");
  CHECK(first.rejected == "none yet");
  CHECK(fs::exists(first.cache_path));
  CHECK(first.cache_path == weight_cache_path(dir.path.string(), model));
  require_same_bits(estimate_pair(written), plain);

  LoadInfo second;
  const Model hit = load_with(model, dir.path, second);
  CHECK(second.cache == "hit");
  CHECK(second.rejected.empty());
  CHECK(hit.config().family_name == "vigor");
  require_same_bits(estimate_pair(hit), plain);
  // A copy shares the mapped weights and outlives the original.
  Model copy = hit;
  { const Model gone = std::move(copy); require_same_bits(estimate_pair(gone), plain); }
}

TEST_CASE("weight cache: the file name names the model and the kernel level", "[weight_cache]") {
  const std::string p = weight_cache_path("/tmp/c", "models/vigor-s1.ccvpe");
  CHECK(p.rfind("/tmp/c/vigor-s1-", 0) == 0);
  CHECK(p.size() > std::strlen(isa_name(active_isa())));
  CHECK(p.find(std::string("-") + isa_name(active_isa()) + ".packed") != std::string::npos);
  // Another path to another file of the same name: another cache file.
  CHECK(weight_cache_path("/tmp/c", "other/vigor-s1.ccvpe") != p);
  CHECK(weight_cache_path("/tmp/c", "models/./vigor-s1.ccvpe") == p);
}

TEST_CASE("weight cache: stale, corrupt, truncated and foreign files are rejected and rewritten", "[weight_cache]") {
  const ScratchDir dir("ccvpe-wc-bad");
  const std::string model = (dir.path / "model.ccvpe").string();
  fs::copy_file(model_path("kitti"), model);
  const fs::path cache_dir = dir.path / "cache";
  LoadInfo info;
  const Estimate plain = [&] {
    const Model m = load_with(model, cache_dir, info);
    REQUIRE(info.cache == "written");
    return estimate_pair(m);
  }();
  const std::string cache = info.cache_path;
  const auto size = fs::file_size(cache);

  auto reload = [&](const std::string& why) {
    LoadInfo li;
    const Model m = load_with(model, cache_dir, li);
    INFO("rejected: " << li.rejected);
    CHECK(li.rejected.find(why) != std::string::npos);
    CHECK(li.cache == "written");
    require_same_bits(estimate_pair(m), plain);
    LoadInfo again;
    load_with(model, cache_dir, again);
    CHECK(again.cache == "hit");
  };
  SECTION("the model file changed (modification time)") {
    fs::last_write_time(model, fs::last_write_time(model) + std::chrono::seconds(5));
    reload("stale");
  }
  SECTION("a byte of the weights flipped") {
    flip_byte(cache, static_cast<std::streamoff>(size - 1000));
    reload("checksum mismatch");
  }
  SECTION("a byte of the fields flipped") {
    flip_byte(cache, 4096 + 10);
    reload("checksum mismatch");
  }
  SECTION("a byte of the header flipped") {
    flip_byte(cache, 40);
    reload("header checksum");
  }
  SECTION("truncated") {
    fs::resize_file(cache, size - 64);
    reload("truncated");
  }
  SECTION("shorter than a header") {
    fs::resize_file(cache, 100);
    reload("truncated");
  }
  SECTION("not a cache file") {
    fs::copy_file(model, cache, fs::copy_options::overwrite_existing);
    reload("bad magic");
  }
}

TEST_CASE("weight cache: one that cannot be written does not fail the load", "[weight_cache]") {
  const ScratchDir dir("ccvpe-wc-ro");
  const fs::path not_a_dir = dir.path / "file";
  std::ofstream(not_a_dir) << "x";
  LoadInfo info;
  const Model m = load_with(model_path("oxford"), not_a_dir / "cache", info);
  CHECK(info.cache.rfind("not written: ", 0) == 0);
  CHECK(m.config().family_name == "oxford");
  // A model file's own errors come first, as without a cache.
  std::ofstream(dir.path / "bad.ccvpe") << "not a model";
  CHECK_THROWS_WITH(load_with((dir.path / "bad.ccvpe").string(), dir.path / "c", info),
                    Catch::Contains("bad.ccvpe") && Catch::Contains("truncated fixed header"));
}

TEST_CASE("weight cache: two processes that write at once leave one whole file", "[weight_cache][cli]") {
#ifndef CCVPE_TEST_CLI
  SKIP("needs the CLI");
#else
  const ScratchDir dir("ccvpe-wc-race");
  const std::string out = (dir.path / "out").string();
  std::string cmd;
  for (int i = 0; i < 2; ++i)
    cmd += std::string(CCVPE_TEST_CLI) + " estimate --model " + model_path("vigor") + " --ground " +
           golden_path("vigor-pano", "ground.png") + " --aerial " + golden_path("vigor-pano", "aerial.png") +
           " --weight-cache " + (dir.path / "cache").string() + " --json " + out + std::to_string(i) + ".json >/dev/null & ";
  REQUIRE(std::system(("sh -c '" + cmd + "wait'").c_str()) == 0);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir.path / "cache")) {
    ++files;
    CHECK(e.path().extension() == ".packed");  // no temporary left behind
  }
  CHECK(files == 1);
  LoadInfo info;
  const Model m = load_with(model_path("vigor"), dir.path / "cache", info);
  CHECK(info.cache == "hit");
  require_same_bits(estimate_pair(m), estimate_pair(cached_model("vigor")));
  const auto j0 = nlohmann::json::parse(std::ifstream(out + "0.json")), j1 = nlohmann::json::parse(std::ifstream(out + "1.json"));
  CHECK(j0["heading_deg"] == j1["heading_deg"]);
#endif
}

TEST_CASE("weight file: load_header reads the header only", "[weights][weight_cache]") {
  const WeightFile full = WeightFile::load(model_path("vigor"));
  const WeightFile head = WeightFile::load_header(model_path("vigor"));
  CHECK(head.header_crc() == full.header_crc());
  CHECK(head.data_crc() == full.data_crc());
  CHECK(head.size() == full.size());
  CHECK(head.file_size() == fs::file_size(model_path("vigor")));
  CHECK_THROWS_WITH(head.get("sat_efficientnet._conv_stem.weight", {32, 3, 3, 3}), Catch::Contains("header only"));
}

TEST_CASE("tensor pool: reserve_tensor_pool leaves that much free", "[tensor]") {
  reserve_tensor_pool(std::size_t{8} << 20);
  CHECK(tensor_pool_usage().free_bytes >= (std::size_t{8} << 20));
}

// .npy / .npz reading and writing (include/ccvpe/npy.hpp).
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <fstream>
#include <string>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"
#include "npz_writer.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;
using ccvpe::NpyArray;
using ccvpe::NpyDtype;
using ccvpe::Shape;

namespace {

const std::string kData = CCVPE_TEST_DATA;

// A fresh directory per test case, removed afterwards.
struct TempDir {
  fs::path path;
  TempDir() {
    static int counter = 0;
    path = fs::temp_directory_path() /
           ("ccvpe-test-npy-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
  std::vector<std::string> entries() const {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(path)) out.push_back(e.path().filename().string());
    return out;
  }
};

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// A .npy image with the given header dictionary text and payload.
std::string make_npy(const std::string& dict, const std::string& payload, int major = 1) {
  std::string h = dict;
  const std::size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + h.size() + 1) % 64 != 0) h += ' ';
  h += '\n';
  std::string out("\x93NUMPY", 6);
  out += static_cast<char>(major);
  out += '\0';
  const uint32_t n = static_cast<uint32_t>(h.size());
  out += static_cast<char>(n & 0xFF);
  out += static_cast<char>((n >> 8) & 0xFF);
  if (major != 1) {
    out += static_cast<char>((n >> 16) & 0xFF);
    out += static_cast<char>((n >> 24) & 0xFF);
  }
  return out + h + payload;
}

std::string floats(std::initializer_list<float> v) {
  std::string s(v.size() * 4, '\0');
  std::memcpy(&s[0], v.begin(), s.size());
  return s;
}

const char* kDict23 = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";

}  // namespace

TEST_CASE("npy: write then read round trip", "[npy]") {
  TempDir dir;
  const std::vector<Shape> shapes = {{}, {1}, {7}, {2, 3}, {1, 3, 5, 4}, {0}, {3, 0, 2}, {2, 1, 1, 1, 1, 3}};
  for (const Shape& shape : shapes) {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    std::vector<float> v(static_cast<std::size_t>(n));
    for (int64_t i = 0; i < n; ++i) v[static_cast<std::size_t>(i)] = std::sin(0.7f * static_cast<float>(i)) * 1e3f;
    if (n > 2) {
      v[1] = -0.0f;
      v[2] = std::numeric_limits<float>::denorm_min();
    }
    const std::string path = dir.file("a.npy");
    ccvpe::write_npy(path, v.data(), shape);
    const NpyArray a = ccvpe::read_npy(path);
    INFO("shape " << ccvpe::shape_string(shape));
    CHECK(a.shape == shape);
    CHECK(a.stored_dtype == NpyDtype::Float32);
    REQUIRE(a.data.size() == v.size());
    CHECK((v.empty() || std::memcmp(a.data.data(), v.data(), v.size() * 4) == 0));

    // numpy's layout: version 1.0, header padded to 64 bytes, ends in '\n'.
    const std::string bytes = read_bytes(path);
    REQUIRE(bytes.size() >= 64);
    CHECK(bytes.compare(0, 8, std::string("\x93NUMPY\x01\x00", 8)) == 0);
    const std::size_t hlen = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
    CHECK((10 + hlen) % 64 == 0);
    CHECK(bytes[10 + hlen - 1] == '\n');
    CHECK(bytes.size() == 10 + hlen + v.size() * 4);
    CHECK_THAT(bytes.substr(10, hlen), Contains("'descr': '<f4'") && Contains("'fortran_order': False"));
  }
  // Only the file itself is left: no temporary files.
  CHECK(dir.entries() == std::vector<std::string>{"a.npy"});
}

TEST_CASE("npy: shape tuples are written as numpy writes them", "[npy]") {
  TempDir dir;
  const float x[6] = {};
  ccvpe::write_npy(dir.file("s.npy"), x, {});
  CHECK_THAT(read_bytes(dir.file("s.npy")), Contains("'shape': (), }"));
  ccvpe::write_npy(dir.file("v.npy"), x, {6});
  CHECK_THAT(read_bytes(dir.file("v.npy")), Contains("'shape': (6,), }"));
  ccvpe::write_npy(dir.file("m.npy"), x, {2, 3});
  CHECK_THAT(read_bytes(dir.file("m.npy")), Contains("'shape': (2, 3), }"));
}

TEST_CASE("npy: reads format versions 1.0, 2.0 and 3.0", "[npy]") {
  TempDir dir;
  const std::string payload = floats({1, 2, 3, 4, 5, 6});
  for (int major : {1, 2, 3}) {
    const std::string path = dir.file("v" + std::to_string(major) + ".npy");
    write_bytes(path, make_npy(kDict23, payload, major));
    const NpyArray a = ccvpe::read_npy(path);
    CHECK(a.shape == Shape{2, 3});
    CHECK(a.data == std::vector<float>{1, 2, 3, 4, 5, 6});
  }
  // Key order, quoting and spacing are free as in any Python literal.
  const std::string path = dir.file("free.npy");
  write_bytes(path, make_npy("{\"shape\":(6,),\"fortran_order\":False,\"descr\":\"<f4\"}", payload));
  CHECK(ccvpe::read_npy(path).shape == Shape{6});
  // parse_npy reads the same bytes from memory.
  const std::string mem = make_npy(kDict23, payload);
  CHECK(ccvpe::parse_npy(mem.data(), mem.size(), "mem").data.size() == 6);
}

TEST_CASE("npy: rejects broken, truncated and wrong-dtype files, naming the file", "[npy]") {
  TempDir dir;
  const std::string payload = floats({1, 2, 3, 4, 5, 6});
  const std::string good = make_npy(kDict23, payload);
  struct Bad {
    const char* name;
    std::string bytes;
    const char* message;
  };
  std::string bad_version = good;
  bad_version[6] = 4;
  std::string bad_minor = good;
  bad_minor[7] = 1;
  std::string huge_hlen = good;
  huge_hlen[8] = '\xFF';
  huge_hlen[9] = '\x7F';
  const std::vector<Bad> cases = {
      {"empty.npy", "", "too short"},
      {"magic.npy", "\x93NUMPX" + good.substr(6), "bad magic"},
      {"text.npy", std::string(200, 'a'), "bad magic"},
      {"version.npy", bad_version, "version 4.0"},
      {"minor.npy", bad_minor, "version 1.1"},
      {"header_cut.npy", good.substr(0, 40), "truncated"},
      {"header_len.npy", huge_hlen, "truncated"},
      {"data_cut.npy", good.substr(0, good.size() - 3), "truncated"},
      {"data_long.npy", good + "xxxx", "trailing bytes"},
      {"f8.npy", make_npy("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", payload + payload),
       "'<f8' is not supported"},
      {"i8.npy", make_npy("{'descr': '<i8', 'fortran_order': False, 'shape': (2, 3), }", payload + payload),
       "'<i8' is not supported"},
      {"u1.npy", make_npy("{'descr': '|u1', 'fortran_order': False, 'shape': (6,), }", "abcdef"),
       "'|u1' is not supported"},
      {"big_endian.npy", make_npy("{'descr': '>f4', 'fortran_order': False, 'shape': (2, 3), }", payload),
       "big-endian"},
      {"fortran.npy", make_npy("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }", payload),
       "fortran_order is True"},
      {"structured.npy", make_npy("{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (6,), }", payload),
       "structured"},
      {"no_shape.npy", make_npy("{'descr': '<f4', 'fortran_order': False, }", payload), "missing key 'shape'"},
      {"no_descr.npy", make_npy("{'fortran_order': False, 'shape': (6,), }", payload), "missing key 'descr'"},
      {"extra_key.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (6,), 'x': 1}", payload),
       "unexpected key 'x'"},
      {"dup_key.npy", make_npy("{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (6,)}", payload),
       "duplicate key"},
      {"not_tuple.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': [2, 3], }", payload),
       "not a tuple"},
      {"int_shape.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (6), }", payload),
       "not a tuple"},
      {"neg_shape.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (-2, 3), }", payload),
       "non-negative integers"},
      {"bad_bool.npy", make_npy("{'descr': '<f4', 'fortran_order': 0, 'shape': (2, 3), }", payload),
       "not True or False"},
      {"no_brace.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), ", payload),
       "invalid .npy header"},
      {"junk_after.npy", make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3)} x", payload),
       "after the header"},
      {"overflow.npy",
       make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }", payload),
       "too many elements"},
  };
  for (const Bad& b : cases) {
    const std::string path = dir.file(b.name);
    write_bytes(path, b.bytes);
    INFO(b.name);
    REQUIRE_THROWS_AS(ccvpe::read_npy(path), ccvpe::Error);
    REQUIRE_THROWS_WITH(ccvpe::read_npy(path), Contains(path) && Contains(b.message));
  }
  REQUIRE_THROWS_WITH(ccvpe::read_npy(dir.file("missing.npy")), Contains(dir.file("missing.npy")));
  REQUIRE_THROWS_WITH(ccvpe::read_npy(dir.path.string()), Contains("directory"));
}

TEST_CASE("npy: a failed write leaves nothing behind", "[npy]") {
  TempDir dir;
  const float v[3] = {1, 2, 3};
  // Directory missing: error naming the path.
  const std::string nowhere = dir.file("no/such/dir/a.npy");
  REQUIRE_THROWS_WITH(ccvpe::write_npy(nowhere, v, {3}), Contains(nowhere));
  // Bad arguments fail before the target is touched.
  const std::string path = dir.file("keep.npy");
  ccvpe::write_npy(path, v, {3});
  const std::string before = read_bytes(path);
  REQUIRE_THROWS_AS(ccvpe::write_npy(path, nullptr, {3}), ccvpe::Error);
  const Shape negative = {-1, 3};
  REQUIRE_THROWS_WITH(ccvpe::write_npy(path, v, negative), Contains("negative"));
  CHECK(read_bytes(path) == before);
  CHECK(dir.entries() == std::vector<std::string>{"keep.npy"});
  // The target is replaced as a whole.
  const float w[2] = {5, 6};
  ccvpe::write_npy(path, w, {2});
  CHECK(ccvpe::read_npy(path).data == std::vector<float>{5, 6});
  CHECK(dir.entries() == std::vector<std::string>{"keep.npy"});
}

TEST_CASE("npy: npz reads the BatchNorm statistics files", "[npy][npz]") {
  for (const char* variant : {"vigor", "kitti", "oxford"}) {
    const std::string path = kData + "/bnstats-" + std::string(variant) + "-seed1.npz";
    const auto m = ccvpe::read_npz(path);
    INFO(path);
    CHECK(m.size() == 196);  // 98 BatchNorms x (running_mean, running_var)
    int means = 0, vars = 0;
    for (const auto& kv : m) {
      const NpyArray& a = kv.second;
      CHECK(a.stored_dtype == NpyDtype::Float32);
      REQUIRE(a.shape.size() == 1);
      CHECK(a.data.size() == static_cast<std::size_t>(a.shape[0]));
      const bool is_var = kv.first.size() > 12 && kv.first.compare(kv.first.size() - 12, 12, ".running_var") == 0;
      const bool is_mean = kv.first.size() > 13 && kv.first.compare(kv.first.size() - 13, 13, ".running_mean") == 0;
      CHECK((is_var || is_mean));
      means += is_mean;
      vars += is_var;
      for (float x : a.data) {
        CHECK(std::isfinite(x));
        if (is_var) CHECK(x > 0.0f);
      }
    }
    CHECK(means == 98);
    CHECK(vars == 98);
    const auto& first = m.at("grd_efficientnet._bn0.running_mean");
    CHECK(first.shape == Shape{32});
  }
}

TEST_CASE("npy: npz reads numpy's stored and deflated archives alike", "[npy][npz]") {
  const auto stored = ccvpe::read_npz(kData + "/npz/savez.npz");
  const auto deflated = ccvpe::read_npz(kData + "/npz/savez_compressed.npz");
  for (const auto* m : {&stored, &deflated}) {
    REQUIRE(m->size() == 5);
    const NpyArray& a = m->at("a");
    CHECK(a.shape == Shape{2, 3});
    CHECK(a.data == std::vector<float>{-1.0f, -0.5f, 0.0f, 0.5f, 1.0f, 1.5f});
    CHECK(m->at("s").shape == Shape{});
    CHECK(m->at("s").data == std::vector<float>{3.25f});
    const NpyArray& n = m->at("n");
    CHECK(n.stored_dtype == NpyDtype::Int64);
    CHECK(n.data == std::vector<float>{0.0f, 7.0f, -3.0f, 123456789.0f});  // converted to float32
    CHECK(m->at("e").shape == Shape{0, 4});
    CHECK(m->at("e").data.empty());
    const NpyArray& big = m->at("big");
    REQUIRE(big.data.size() == 5000);
    for (int i = 0; i < 5000; i += 97) CHECK(std::abs(big.data[static_cast<std::size_t>(i)] - std::sin(static_cast<float>(i))) < 1e-6f);
  }
  for (const auto& kv : stored) {
    INFO(kv.first);
    const bool same = deflated.at(kv.first).data == kv.second.data;
    CHECK(same);
  }
}

TEST_CASE("npy: npz write then read, float32 and int64 members, in order", "[npy][npz]") {
  TempDir dir;
  std::vector<float> w(24);
  for (std::size_t i = 0; i < w.size(); ++i) w[i] = 0.25f * static_cast<float>(i) - 3.0f;
  const float b[2] = {0.5f, -0.5f};
  const int64_t nbt = 0;
  const std::vector<ccvpe::NpzMember> members = {
      {"z.weight", {2, 3, 2, 2}, NpyDtype::Float32, w.data()},
      {"a.bias", {2}, NpyDtype::Float32, b},
      {"a.num_batches_tracked", {}, NpyDtype::Int64, &nbt},
      {"empty", {0}, NpyDtype::Float32, nullptr},
  };
  const std::string path = dir.file("m.npz");
  ccvpe::write_npz(path, members);
  const auto m = ccvpe::read_npz(path);
  REQUIRE(m.size() == 4);
  CHECK(m.at("z.weight").shape == Shape{2, 3, 2, 2});
  CHECK(m.at("z.weight").data == w);
  CHECK(m.at("a.bias").data == std::vector<float>{0.5f, -0.5f});
  CHECK(m.at("a.num_batches_tracked").stored_dtype == NpyDtype::Int64);
  CHECK(m.at("a.num_batches_tracked").shape == Shape{});
  CHECK(m.at("a.num_batches_tracked").data == std::vector<float>{0.0f});
  CHECK(m.at("empty").data.empty());
  CHECK(dir.entries() == std::vector<std::string>{"m.npz"});

  // Members appear in the archive in the order given (np.load's .files order).
  const std::string bytes = read_bytes(path);
  CHECK(bytes.find("z.weight.npy") < bytes.find("a.bias.npy"));
  CHECK(bytes.find("a.bias.npy") < bytes.find("a.num_batches_tracked.npy"));
  // Deterministic: same input, same bytes.
  ccvpe::write_npz(dir.file("m2.npz"), members);
  CHECK(read_bytes(dir.file("m2.npz")) == bytes);

  // The map overload round-trips read_npz's result, int64 members included.
  ccvpe::write_npz(dir.file("m3.npz"), m);
  const auto m3 = ccvpe::read_npz(dir.file("m3.npz"));
  CHECK(m3.at("a.num_batches_tracked").stored_dtype == NpyDtype::Int64);
  CHECK(m3.at("z.weight").data == w);

  // Invalid member lists fail before anything is written.
  const std::vector<ccvpe::NpzMember> dup = {members[1], members[1]};
  REQUIRE_THROWS_WITH(ccvpe::write_npz(dir.file("dup.npz"), dup), Contains("twice"));
  const std::vector<ccvpe::NpzMember> null_data = {{"x", {3}, NpyDtype::Float32, nullptr}};
  REQUIRE_THROWS_WITH(ccvpe::write_npz(dir.file("null.npz"), null_data), Contains("null data"));
  const std::vector<ccvpe::NpzMember> no_name = {{"", {1}, NpyDtype::Float32, b}};
  REQUIRE_THROWS_WITH(ccvpe::write_npz(dir.file("noname.npz"), no_name), Contains("empty name"));
  CHECK(dir.entries().size() == 3);
}

TEST_CASE("npy: npz with more than 65535 members uses zip64 records", "[npy][npz]") {
  TempDir dir;
  const int count = 70000;
  std::vector<float> values(count);
  std::vector<std::string> names(count);
  std::vector<ccvpe::NpzMember> members;
  members.reserve(count);
  for (int i = 0; i < count; ++i) {
    values[static_cast<std::size_t>(i)] = static_cast<float>(i);
    names[static_cast<std::size_t>(i)] = "t" + std::to_string(i);
    members.push_back({names[static_cast<std::size_t>(i)], {1}, NpyDtype::Float32, &values[static_cast<std::size_t>(i)]});
  }
  const std::string path = dir.file("many.npz");
  ccvpe::write_npz(path, members);
  const std::string bytes = read_bytes(path);
  CHECK(bytes.find(std::string("PK\x06\x06", 4)) != std::string::npos);  // zip64 end record
  CHECK(bytes.find(std::string("PK\x06\x07", 4)) != std::string::npos);  // zip64 locator
  const auto m = ccvpe::read_npz(path);
  REQUIRE(m.size() == static_cast<std::size_t>(count));
  CHECK(m.at("t0").data[0] == 0.0f);
  CHECK(m.at("t69999").data[0] == 69999.0f);
}

TEST_CASE("npy: npz rejects corrupt archives, naming the file", "[npy][npz]") {
  TempDir dir;
  const float v[4] = {1, 2, 3, 4};
  const std::string good_path = dir.file("good.npz");
  ccvpe::write_npz(good_path, {{"x", {4}, NpyDtype::Float32, v}});
  const std::string good = read_bytes(good_path);

  auto expect_error = [&](const std::string& name, const std::string& bytes, const std::string& message) {
    const std::string path = dir.file(name);
    write_bytes(path, bytes);
    INFO(name);
    REQUIRE_THROWS_AS(ccvpe::read_npz(path), ccvpe::Error);
    REQUIRE_THROWS_WITH(ccvpe::read_npz(path), Contains(path) && Contains(message));
  };
  expect_error("empty.npz", "", "too short");
  expect_error("text.npz", std::string(300, 'x'), "not a zip");
  // A flipped data byte: the CRC catches it.
  std::string flipped = good;
  const std::size_t data_at = good.find(std::string(reinterpret_cast<const char*>(v), sizeof v));
  REQUIRE(data_at != std::string::npos);
  flipped[data_at + 5] ^= 0x40;
  expect_error("crc.npz", flipped, "CRC-32 mismatch");
  // Cut in the middle: the end record is gone.
  expect_error("cut.npz", good.substr(0, good.size() / 2), "not a zip");
  // A member that is not an .npy array.
  std::string renamed = good;
  for (std::size_t p = renamed.find("x.npy"); p != std::string::npos; p = renamed.find("x.npy", p + 1))
    renamed.replace(p, 5, "x.txt");
  expect_error("txt.npz", renamed, "not an .npy array");
  // An unsupported compression method (12 = bzip2) in the central directory.
  std::string method = good;
  const std::size_t cd = method.find(std::string("PK\x01\x02", 4));
  REQUIRE(cd != std::string::npos);
  method[cd + 10] = 12;
  expect_error("bzip2.npz", method, "compression method 12");
  // A wrong-dtype member inside an archive.
  std::string f8 = good;
  f8.replace(f8.find("<f4"), 3, "<f8");
  expect_error("f8.npz", f8, "'<f8' is not supported");
  REQUIRE_THROWS_WITH(ccvpe::read_npz(dir.file("missing.npz")), Contains(dir.file("missing.npz")));
}

// ARM hosts differ from x86 in char signedness and tolerate unaligned loads
// less; the reader must not care. Bytes >= 0x80 in the header length field
// (a signed char would read 0xB6 as -74) and in the float payload, and images
// at every offset modulo 8 of a buffer, read the same values bit for bit.
TEST_CASE("npy: bytes >= 0x80 and unaligned images read the same on every host", "[npy][portable]") {
  // Payload bit patterns with high bytes (little-endian on disk, assembled by hand).
  const uint32_t bits[2] = {0xBF8000FFu, 0x80FF7F81u};
  std::string payload;
  for (uint32_t b : bits)
    for (int i = 0; i < 4; ++i) payload += static_cast<char>((b >> (8 * i)) & 0xFF);
  // Header lengths 182 = 0xB6 (v1) and 436 = 0x01B4 (v2): a low byte >= 0x80.
  const std::string dict = std::string("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }") +
                           std::string(80, ' ');
  for (int major : {1, 2}) {
    std::string image = make_npy(major == 1 ? dict : dict + std::string(256, ' '), payload, major);
    REQUIRE(static_cast<unsigned char>(image[8]) == (major == 1 ? 0xB6 : 0xB4));
    for (std::size_t offset = 0; offset < 8; ++offset) {
      INFO("version " << major << ", image at buffer offset " << offset);
      std::vector<char> buffer(offset + image.size());
      std::memcpy(buffer.data() + offset, image.data(), image.size());
      const ccvpe::NpyArray a = ccvpe::parse_npy(buffer.data() + offset, image.size(), "buffer");
      REQUIRE(a.shape == ccvpe::Shape{2});
      for (int i = 0; i < 2; ++i) {
        uint32_t got = 0;
        std::memcpy(&got, &a.data[i], 4);
        CHECK(got == bits[i]);
      }
    }
  }
}

TEST_CASE("npy: npz member names with bytes >= 0x80 round trip", "[npy][npz][portable]") {
  const std::string name = "gewicht_\xc3\xa4_\xe2\x82\xac_\xff";  // UTF-8 and a lone 0xFF
  const float values[3] = {-0.0f, -1.5f, 3.0e38f};
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("ccvpe-npy-portable-" + std::to_string(getpid()) + ".npz")).string();
  ccvpe::write_npz(path, std::vector<ccvpe::NpzMember>{{name, {3}, ccvpe::NpyDtype::Float32, values}});
  const auto members = ccvpe::read_npz(path);
  std::filesystem::remove(path);
  REQUIRE(members.size() == 1);
  REQUIRE(members.begin()->first == name);
  CHECK(std::memcmp(members.begin()->second.data.data(), values, sizeof values) == 0);
}

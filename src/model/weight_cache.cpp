// The packed-weights cache (weight_cache.hpp) and Model::load with it.
//
// File layout (little-endian; this library's own):
//   [0, 4096)       header: magic "CCVPEPKD", the key (kCacheLayout, library
//                   version, ISA, the model file's size, mtime and CRCs), the
//                   offsets and sizes of the two sections, their checksum
//   [4096, ..)      fields: every layer's sizes and small vectors in the
//                   order Model::serialize visits them, each packed weight
//                   buffer as (count, offset into the payload)
//   [page-aligned)  payload: the packed weight buffers, 64-byte aligned
#include "ccvpe/weight_cache.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <future>
#include <thread>
#include <type_traits>
#include <vector>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/efficientnet.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/family.hpp"
#include "ccvpe/gemm.hpp"
#include "ccvpe/isa.hpp"
#include "ccvpe/layers.hpp"
#include "ccvpe/model.hpp"

#ifndef CCVPE_VERSION
#error "CCVPE_VERSION must be defined (src/model/CMakeLists.txt)"
#endif

namespace ccvpe {

// ------------------------------------------------------------ the fields

template <class A>
void PackedMatrix::serialize(A& ar) {
  ar(k_, n_, data_);
  ar.expect(data_.size() == static_cast<std::size_t>(floats_for(k_, n_)), "packed matrix size");
}

template <class A>
void Conv2d::serialize(A& ar) {
  ar(cin_, cout_, kh_, kw_, stride_, groups_, pad_, mode_, act_, packed_, depthwise_, winograd_, bias_);
  ar.expect(bias_.size() == static_cast<std::size_t>(cout_), "conv bias size");
}

template <class A>
void Linear::serialize(A& ar) {
  ar(in_, out_, weight_, bias_);
  ar.expect(bias_.size() == static_cast<std::size_t>(out_), "linear bias size");
}

template <class A>
void SqueezeExcite::serialize(A& ar) {
  ar(reduce_, expand_);
}

template <class A>
void ConvTranspose2x2::serialize(A& ar) {
  ar(cin_, cout_, packed_, bias_);
}

template <class A>
void EfficientNetB0::serialize(A& ar) {
  ar(stem_, head_);
  uint64_t n = blocks_.size();
  ar(n);
  ar.expect(n <= 64, "block count");
  blocks_.resize(static_cast<std::size_t>(n));
  for (Block& b : blocks_) ar(b.has_expand, b.expand, b.depthwise, b.se, b.project, b.residual);
}

template <class A>
void Model::serialize(A& ar) {
  ar(ground_encoder_, aerial_encoder_, ground_channels_, ground_row_mix_, ground_row_bias_, aerial_projector_);
  for (std::array<Level, 6>* levels : {&loc_, &ori_})
    for (Level& l : *levels) ar(l.up, l.conv.first, l.conv.second);
}

namespace {

constexpr char kMagic[8] = {'C', 'C', 'V', 'P', 'E', 'P', 'K', 'D'};
constexpr uint32_t kCacheLayout = 1;  // bump when a layer's fields or packed layout change
constexpr uint64_t kHeaderBytes = 4096;
constexpr uint64_t kAlign = 64;
constexpr std::size_t kHugePage = std::size_t{2} << 20;  // a transparent huge page, x86-64 and arm64 (4 KiB base pages)

// ------------------------------------------------------------ checksum

// 16 lanes of Fletcher-style sums (a += w, b += a, mod 2^32) over the 32-bit
// words of each 16 MiB chunk, the last block zero-padded; the chunks' lanes
// are mixed into the digest in order. Chunks are independent, so a reader
// sums them on several threads; GCC's vector types make it SIMD at any level.
constexpr uint64_t kChunk = uint64_t{16} << 20;
typedef uint32_t Lanes __attribute__((vector_size(64)));

struct ChunkSums {
  Lanes a{}, b{};
  void block(const unsigned char* p) {
    Lanes w;
    std::memcpy(&w, p, 64);
    a += w;
    b += a;
  }
};

uint64_t mix(uint64_t h, uint64_t v) {
  h ^= v + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
  h *= 0xff51afd7ed558ccdull;
  return h ^ (h >> 33);
}
uint64_t mix(uint64_t h, const ChunkSums& s) {
  for (int l = 0; l < 16; ++l) h = mix(h, (uint64_t{s.a[l]} << 32) | s.b[l]);
  return h;
}

ChunkSums sum_chunk(const unsigned char* p, uint64_t n) {
  ChunkSums s;
  uint64_t i = 0;
  for (; i + 64 <= n; i += 64) s.block(p + i);
  if (i < n) {
    unsigned char tail[64] = {};
    std::memcpy(tail, p + i, n - i);
    s.block(tail);
  }
  return s;
}

// The digest of n contiguous bytes, chunks split over up to 4 threads.
uint64_t checksum(const unsigned char* p, uint64_t n) {
  const uint64_t chunks = (n + kChunk - 1) / kChunk;
  std::vector<ChunkSums> sums(chunks);
  const uint64_t parts = std::min<uint64_t>({4, std::max(1u, std::thread::hardware_concurrency()), chunks});
  auto run = [&](uint64_t part) {
    for (uint64_t c = part; c < chunks; c += parts) sums[c] = sum_chunk(p + c * kChunk, std::min(kChunk, n - c * kChunk));
  };
  std::vector<std::future<void>> others;
  for (uint64_t t = 1; t < parts; ++t) others.push_back(std::async(std::launch::async, run, t));
  run(0);
  for (auto& f : others) f.get();
  uint64_t h = mix(0x243f6a8885a308d3ull, n);
  for (const ChunkSums& s : sums) h = mix(h, s);
  return h;
}

// The same digest, fed piece by piece (the writer's sections are not contiguous in memory).
class StreamingChecksum {
 public:
  void update(const void* data, uint64_t n) {
    const unsigned char* p = static_cast<const unsigned char*>(data);
    total_ += n;
    while (n > 0) {
      if (pending_ == 0 && n >= 64 && in_chunk_ + 64 <= kChunk) {
        const uint64_t blocks = std::min(n / 64, (kChunk - in_chunk_) / 64);
        for (uint64_t i = 0; i < blocks; ++i) sums_.block(p + 64 * i);
        advance(64 * blocks);
        p += 64 * blocks, n -= 64 * blocks;
        continue;
      }
      const uint64_t k = std::min<uint64_t>(64 - pending_, n);
      std::memcpy(buf_ + pending_, p, k);
      pending_ += k, p += k, n -= k;
      if (pending_ == 64) {
        sums_.block(buf_);
        pending_ = 0;
        advance(64);
      }
    }
  }
  uint64_t digest() {
    uint64_t h = mix(0x243f6a8885a308d3ull, total_);
    for (const ChunkSums& s : done_) h = mix(h, s);
    if (in_chunk_ > 0 || pending_ > 0) {
      ChunkSums s = sums_;
      if (pending_ > 0) {
        unsigned char tail[64] = {};
        std::memcpy(tail, buf_, pending_);
        s.block(tail);
      }
      h = mix(h, s);
    }
    return h;
  }

 private:
  void advance(uint64_t k) {
    in_chunk_ += k;
    if (in_chunk_ == kChunk) done_.push_back(sums_), sums_ = ChunkSums{}, in_chunk_ = 0;
  }
  ChunkSums sums_;
  std::vector<ChunkSums> done_;
  uint64_t in_chunk_ = 0, total_ = 0, pending_ = 0;
  unsigned char buf_[64] = {};
};

// ------------------------------------------------------------ the key

struct Key {
  uint32_t layout = kCacheLayout;
  char version[24] = {};
  char isa[16] = {};
  uint64_t model_size = 0;
  int64_t model_mtime_ns = 0;
  uint32_t header_crc = 0, data_crc = 0;
};
static_assert(std::is_trivially_copyable_v<Key>, "Key is written as its bytes");

struct Header {
  char magic[8];
  Key key;
  uint64_t fields_offset, fields_size, payload_offset, payload_size;
  uint64_t sections_checksum;  // over [fields_offset, end of file)
  uint64_t header_checksum;    // over the bytes of this struct before it
};
static_assert(sizeof(Header) < kHeaderBytes, "header");

Key key_of(const std::string& model_path, const WeightFile& header) {
  Key k;
  std::strncpy(k.version, CCVPE_VERSION, sizeof k.version - 1);
  std::strncpy(k.isa, isa_name(active_isa()), sizeof k.isa - 1);
  struct stat st;
  if (::stat(model_path.c_str(), &st) != 0) throw Error(model_path + ": cannot stat: " + std::strerror(errno));
  k.model_size = static_cast<uint64_t>(st.st_size);
  k.model_mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
  k.header_crc = header.header_crc();
  k.data_crc = header.data_crc();
  return k;
}

// Why two keys differ ("" when they do not).
std::string key_difference(const Key& file, const Key& want) {
  if (file.layout != want.layout) return "cache layout " + std::to_string(file.layout) + ", this library writes " +
                                         std::to_string(want.layout);
  if (std::strncmp(file.version, want.version, sizeof file.version) != 0)
    return "made by version " + std::string(file.version, strnlen(file.version, sizeof file.version)) +
           ", this is " + want.version;
  if (std::strncmp(file.isa, want.isa, sizeof file.isa) != 0) return "made for another kernel level";
  if (file.model_size != want.model_size || file.model_mtime_ns != want.model_mtime_ns ||
      file.header_crc != want.header_crc || file.data_crc != want.data_crc)
    return "stale: the model file changed since the cache was made";
  return "";
}

// ------------------------------------------------------------ archives

template <class T>
struct IsVector : std::false_type {};
template <class T>
struct IsVector<std::vector<T>> : std::true_type {};
template <class T>
struct IsArray : std::false_type {};
template <class T, std::size_t N>
struct IsArray<std::array<T, N>> : std::true_type {};

template <class Derived>
struct Archive {
  template <class... T>
  void operator()(T&... v) {
    (one(v), ...);
  }
  template <class T>
  void one(T& v) {
    Derived& d = static_cast<Derived&>(*this);
    if constexpr (std::is_same_v<T, WeightBuffer>)
      d.buffer(v);
    else if constexpr (std::is_same_v<T, std::vector<float>>)
      d.floats(v);
    else if constexpr (std::is_trivially_copyable_v<T>)
      d.pod(&v, sizeof v);
    else if constexpr (IsVector<T>::value) {
      uint64_t n = v.size();
      d.pod(&n, sizeof n);
      d.expect(n <= 4096, "list length");
      v.resize(static_cast<std::size_t>(n));
      for (auto& e : v) one(e);
    } else if constexpr (IsArray<T>::value) {
      for (auto& e : v) one(e);
    } else {
      v.serialize(d);
    }
  }
};

class Writer : public Archive<Writer> {
 public:
  void pod(const void* p, std::size_t n) {
    if (n > 0) fields_.append(static_cast<const char*>(p), n);  // an empty vector's data() may be null
  }
  void floats(std::vector<float>& v) {
    const uint64_t n = v.size();
    pod(&n, sizeof n);
    pod(v.data(), n * sizeof(float));
  }
  void buffer(WeightBuffer& b) {
    const uint64_t n = b.size(), offset = payload_;
    pod(&n, sizeof n);
    pod(&offset, sizeof offset);
    blobs_.push_back({b.data(), n * sizeof(float)});
    payload_ += (n * sizeof(float) + kAlign - 1) / kAlign * kAlign;
  }
  void expect(bool, const char*) {}

  // The whole file through `out`.
  void write(AtomicFile& out, const Key& key) {
    Header h{};
    std::memcpy(h.magic, kMagic, sizeof kMagic);
    h.key = key;
    h.fields_offset = kHeaderBytes;
    h.fields_size = fields_.size();
    h.payload_offset = (kHeaderBytes + fields_.size() + 4095) / 4096 * 4096;
    h.payload_size = payload_;
    StreamingChecksum sum;
    each_section_piece([&](const void* p, uint64_t n) { sum.update(p, n); });
    h.sections_checksum = sum.digest();
    h.header_checksum = checksum(reinterpret_cast<const unsigned char*>(&h), offsetof(Header, header_checksum));
    std::vector<char> head(kHeaderBytes, 0);
    std::memcpy(head.data(), &h, sizeof h);
    out.write(head.data(), head.size());
    each_section_piece([&](const void* p, uint64_t n) { out.write(p, n); });
  }

 private:
  // The bytes from the fields on, padding included, in file order (no empty pieces: an empty buffer's data() is null).
  template <class F>
  void each_section_piece(F f) const {
    static const std::vector<char> zeros(4096, 0);
    auto piece = [&f](const void* p, uint64_t n) {
      if (n > 0) f(p, n);
    };
    piece(fields_.data(), fields_.size());
    const uint64_t end = kHeaderBytes + fields_.size();
    piece(zeros.data(), (end + 4095) / 4096 * 4096 - end);
    for (const auto& [p, n] : blobs_) {
      piece(p, n);
      piece(zeros.data(), (n + kAlign - 1) / kAlign * kAlign - n);
    }
  }
  std::string fields_;
  std::vector<std::pair<const float*, uint64_t>> blobs_;
  uint64_t payload_ = 0;
};

class Reader : public Archive<Reader> {
 public:
  Reader(std::shared_ptr<const void> keep, const unsigned char* fields, uint64_t fields_size,
         const unsigned char* payload, uint64_t payload_size)
      : keep_(std::move(keep)), p_(fields), left_(fields_size), payload_(payload), payload_size_(payload_size) {}
  void pod(void* p, std::size_t n) {
    expect(n <= left_, "fields end early");
    if (n == 0) return;  // an empty vector's data() may be null
    std::memcpy(p, p_, n);
    p_ += n, left_ -= n;
  }
  void floats(std::vector<float>& v) {
    uint64_t n;
    pod(&n, sizeof n);
    expect(n <= left_ / sizeof(float), "vector length");
    v.resize(static_cast<std::size_t>(n));
    pod(v.data(), n * sizeof(float));
  }
  void buffer(WeightBuffer& b) {
    uint64_t n, offset;
    pod(&n, sizeof n);
    pod(&offset, sizeof offset);
    expect(offset % kAlign == 0 && offset <= payload_size_ && n <= (payload_size_ - offset) / sizeof(float),
           "weight buffer outside the payload");
    b = WeightBuffer(keep_, reinterpret_cast<const float*>(payload_ + offset), static_cast<std::size_t>(n));
  }
  void expect(bool ok, const char* what) {
    if (!ok) throw Error(std::string("corrupt: ") + what);
  }
  uint64_t left() const { return left_; }

 private:
  std::shared_ptr<const void> keep_;
  const unsigned char* p_;
  uint64_t left_;
  const unsigned char* payload_;
  uint64_t payload_size_;
};

// The file's n bytes mapped read-only at a 2 MiB boundary, advised for huge
// pages, and its page tables made in one call (not a fault per page as the
// estimate first reads it); nullptr with errno when the kernel refuses.
// Where the page cache holds the file in 2 MiB folios (readahead makes them
// with this advice, as after a reboot) they map as huge pages.
void* map_huge_aligned(int fd, std::size_t n) {
  const std::size_t mapped = (n + 4095) / 4096 * 4096;  // the file's mapping ends at a page boundary
  void* r = ::mmap(nullptr, mapped + kHugePage, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
  if (r == MAP_FAILED) return nullptr;
  char* raw = static_cast<char*>(r);
  char* p = reinterpret_cast<char*>((reinterpret_cast<std::uintptr_t>(raw) + kHugePage - 1) / kHugePage * kHugePage);
  if (::mmap(p, n, PROT_READ, MAP_SHARED | MAP_FIXED, fd, 0) == MAP_FAILED) {
    const int e = errno;
    ::munmap(raw, mapped + kHugePage);
    errno = e;
    return nullptr;
  }
  const std::size_t head = static_cast<std::size_t>(p - raw);  // the reservation around the file: head + tail = 2 MiB
  if (head > 0) ::munmap(raw, head);
  if (head < kHugePage) ::munmap(p + mapped, kHugePage - head);
  ::madvise(p, n, MADV_HUGEPAGE);       // advice: without THP for files, 4 KiB pages
  ::madvise(p, n, MADV_POPULATE_READ);  // kernels before 5.14 refuse it; then the reads fault page by page
  return p;
}

// The cache file mapped read-only, checked against `want`; throws ccvpe::Error with the reason.
Reader open_cache(const std::string& path, const Key& want) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(errno == ENOENT ? "none yet" : std::string("cannot open: ") + std::strerror(errno));
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw Error("not a regular file");
  }
  const uint64_t size = static_cast<uint64_t>(st.st_size);
  if (size < kHeaderBytes) {
    ::close(fd);
    throw Error("truncated: " + std::to_string(size) + " bytes");
  }
  void* m = map_huge_aligned(fd, static_cast<std::size_t>(size));
  ::close(fd);
  if (m == nullptr) throw Error(std::string("cannot map: ") + std::strerror(errno));
  std::shared_ptr<const void> keep(m, [size](const void* p) { ::munmap(const_cast<void*>(p), static_cast<std::size_t>(size)); });
  const unsigned char* base = static_cast<const unsigned char*>(m);
  Header h;
  std::memcpy(&h, base, sizeof h);
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0) throw Error("not a ccvpe weight cache (bad magic)");
  if (h.header_checksum != checksum(base, offsetof(Header, header_checksum))) throw Error("corrupt: header checksum");
  if (const std::string d = key_difference(h.key, want); !d.empty()) throw Error(d);
  if (h.fields_offset != kHeaderBytes || h.fields_size > size - kHeaderBytes ||
      h.payload_offset != (kHeaderBytes + h.fields_size + 4095) / 4096 * 4096 || h.payload_offset > size ||
      h.payload_size != size - h.payload_offset)
    throw Error("truncated or corrupt: sections do not match the file's " + std::to_string(size) + " bytes");
  if (checksum(base + kHeaderBytes, size - kHeaderBytes) != h.sections_checksum) throw Error("corrupt: checksum mismatch");
  return Reader(std::move(keep), base + h.fields_offset, h.fields_size, base + h.payload_offset, h.payload_size);
}

// At most kKeep cache files in dir: the least recently used (modification
// time, which a hit refreshes) beyond that are removed. A process that has
// one mapped keeps it.
constexpr std::size_t kKeep = 8;
void prune(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  std::vector<std::pair<fs::file_time_type, fs::path>> files;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec))
    if (e.path().extension() == ".packed" && e.is_regular_file(ec)) files.push_back({e.last_write_time(ec), e.path()});
  if (files.size() <= kKeep) return;
  std::sort(files.begin(), files.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  for (std::size_t i = kKeep; i < files.size(); ++i) fs::remove(files[i].second, ec);
}

uint64_t fnv1a(const std::string& s) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : s) h = (h ^ c) * 0x100000001b3ull;
  return h;
}

}  // namespace

std::string default_weight_cache_dir() {
  if (const char* v = std::getenv("CCVPE_WEIGHT_CACHE")) {
    const std::string s = v;
    return s == "off" ? "" : s;
  }
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return (std::filesystem::path(x) / "ccvpe").string();
  if (const char* home = std::getenv("HOME"); home && *home)
    return (std::filesystem::path(home) / ".cache" / "ccvpe").string();
  return "";
}

std::string weight_cache_path(const std::string& dir, const std::string& model_path) {
  std::error_code ec;
  std::filesystem::path abs = std::filesystem::absolute(model_path, ec);
  if (ec) abs = model_path;
  char hash[17];
  std::snprintf(hash, sizeof hash, "%016llx", static_cast<unsigned long long>(fnv1a(abs.lexically_normal().string())));
  return (std::filesystem::path(dir) / (abs.stem().string() + "-" + hash + "-" + isa_name(active_isa()) + ".packed"))
      .string();
}

Model Model::load(const std::string& path, const LoadOptions& options, LoadInfo* info) {
  LoadInfo local;
  LoadInfo& li = info ? *info : local;
  li = LoadInfo{};
  if (options.cache_dir.empty()) {
    li.cache = "off";
    return load(path);
  }
  li.cache_path = weight_cache_path(options.cache_dir, path);
  ModelFile header = load_model_file(path, true);  // the file's own errors come first, as without a cache
  const Key key = key_of(path, header.weights);
  try {
    Reader r = open_cache(li.cache_path, key);
    Model m;
    m.config_ = header.config;
    m.serialize(r);
    if (r.left() != 0) throw Error("corrupt: " + std::to_string(r.left()) + " bytes after the last field");
    li.cache = "hit";
    ::utimensat(AT_FDCWD, li.cache_path.c_str(), nullptr, 0);  // recently used (prune)
    m.reserve_activation_pool();
    return m;
  } catch (const Error& e) {
    li.rejected = e.what();
  }
  Model m = load(path);
  try {
    std::filesystem::create_directories(options.cache_dir);
    Writer w;
    m.serialize(w);
    AtomicFile out(li.cache_path);
    w.write(out, key);
    out.commit();
    li.cache = "written";
    prune(options.cache_dir);
  } catch (const std::exception& e) {
    li.cache = std::string("not written: ") + e.what();
  }
  return m;
}

}  // namespace ccvpe

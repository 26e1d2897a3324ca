// ccvpe-seeded-weights: C++ port of the golden data's seeded_weights.py.
//
// Writes a CCVPE state_dict as .npz (np.savez layout: stored members, one
// .npy per tensor, in manifest order) whose values depend only on the seed,
// the tensor name and the element index, bit-identical to the Python script:
//
//   key   = fnv1a64(name) ^ (seed * 0x9E3779B97F4A7C15)        (mod 2^64)
//   u[i]  = (splitmix64(key + i) >> 40) / 2^24                  (exact float32)
//   conv / linear weight : (2u-1) * float32(sqrt(6 / fan_in))
//        fan_in = shape[0] for names starting with 'deconv', else prod(shape[1:])
//   BN weight (gamma)    : 0.5 + u
//   BN bias (beta)       : (2u-1) * 0.25
//   other bias           : (2u-1) * 0.05
//   BN running_mean/var  : from the bnstats file (0 and 1 if absent there)
//   num_batches_tracked  : 0 (int64)
//
// numpy evaluates the value rules on float32 arrays with Python scalars, so
// every step (2*u, -1, *0.05, 0.5+) is a float32 operation with the scalar
// rounded to float32 first; the code below does exactly those float
// operations (no 0-d float tensors exist in the manifests, where numpy 1.x
// would promote to float64 instead: they are refused).
//
// Differences from the script: --manifest is explicit; a --bnstats file that
// is given but missing is an error (the script silently uses defaults), and
// omitting --bnstats means "no statistics" (running_mean 0, running_var 1);
// a statistics tensor whose shape differs from the manifest is an error.
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"
#include "npz_writer.hpp"

namespace {

using ccvpe::Error;
using ccvpe::Shape;

constexpr uint64_t kGolden = 0x9E3779B97F4A7C15ull;

uint64_t fnv1a64(const std::string& s) {
  uint64_t h = 0xCBF29CE484222325ull;
  for (unsigned char b : s) h = (h ^ b) * 0x100000001B3ull;
  return h;
}

inline float uniform_at(uint64_t key, uint64_t i) {
  uint64_t z = key + i + kGolden;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z = z ^ (z >> 31);
  // (z >> 40) has 24 bits: float64 division by 2^24, then float32, is exact.
  return static_cast<float>(static_cast<double>(z >> 40) / static_cast<double>(1 << 24));
}

struct Entry {
  std::string name;
  Shape shape;
  bool is_int64 = false;
  std::vector<float> f;
  std::vector<int64_t> i;
};

[[noreturn]] void usage(const std::string& why) {
  std::cerr << "ccvpe-seeded-weights: " << why << "\n"
            << "usage: ccvpe-seeded-weights --variant vigor|kitti|oxford --seed S --manifest M.json\n"
            << "                            [--bnstats B.npz] --out OUT.npz\n";
  std::exit(2);
}

int run(int argc, char** argv) {
  std::map<std::string, std::string> args;
  for (int a = 1; a < argc; ++a) {
    const std::string k = argv[a];
    if (k == "-h" || k == "--help") usage("deterministic CCVPE test weights");
    if (k != "--variant" && k != "--seed" && k != "--manifest" && k != "--bnstats" && k != "--out")
      usage("unknown argument '" + k + "'");
    if (a + 1 >= argc) usage("missing value after " + k);
    if (args.count(k)) usage(k + " given twice");
    args[k] = argv[++a];
  }
  for (const char* req : {"--variant", "--seed", "--manifest", "--out"})
    if (!args.count(req)) usage(std::string("missing ") + req);
  const std::string variant = args["--variant"];
  if (variant != "vigor" && variant != "kitti" && variant != "oxford")
    usage("--variant must be vigor, kitti or oxford, not '" + variant + "'");
  // The seed is a Python int in the script; any int64 gives the same key mod 2^64.
  int64_t seed = 0;
  {
    const std::string& s = args["--seed"];
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(s.c_str(), &end, 10);
    if (s.empty() || *end != '\0' || errno == ERANGE) usage("--seed must be an integer, not '" + s + "'");
    seed = v;
  }
  const uint64_t seed_mix = static_cast<uint64_t>(seed) * kGolden;

  const auto t0 = std::chrono::steady_clock::now();
  const std::string manifest_path = args["--manifest"];
  std::ifstream mf(manifest_path);
  if (!mf) throw Error(manifest_path + ": cannot open manifest");
  nlohmann::ordered_json manifest;
  try {
    mf >> manifest;
  } catch (const std::exception& e) {
    throw Error(manifest_path + ": invalid JSON: " + e.what());
  }
  if (!manifest.is_object() || manifest.empty()) throw Error(manifest_path + ": expected a non-empty JSON object");

  // The values depend on names and shapes only; --variant guards against a
  // mixed-up manifest via the first ground descriptor's width C_1 (docs/reference.md section 1).
  {
    const int64_t want_c1 = variant == "vigor" ? 64 : variant == "kitti" ? 16 : 32;
    const auto d1 = manifest.find("grd_feature_to_descriptor1.0.weight");
    if (d1 == manifest.end()) throw Error(manifest_path + ": not a CCVPE manifest (no grd_feature_to_descriptor1.0.weight)");
    const Shape s1 = d1->at("shape").get<Shape>();
    if (s1.empty() || s1[0] != want_c1)
      throw Error(manifest_path + ": not a " + variant + " manifest (grd_feature_to_descriptor1.0.weight has shape " +
                  ccvpe::shape_string(s1) + ", expected " + std::to_string(want_c1) + " output channels)");
  }

  std::map<std::string, ccvpe::NpyArray> stats;
  if (args.count("--bnstats")) stats = ccvpe::read_npz(args["--bnstats"]);

  std::vector<Entry> entries;
  entries.reserve(manifest.size());
  for (auto it = manifest.begin(); it != manifest.end(); ++it) {
    const std::string& name = it.key();
    const auto& meta = it.value();
    Entry e;
    e.name = name;
    try {
      e.shape = meta.at("shape").get<Shape>();
    } catch (const std::exception& ex) {
      throw Error(manifest_path + ": entry '" + name + "' has no valid shape: " + ex.what());
    }
    const std::string dtype = meta.value("dtype", "");
    uint64_t n = 1;
    for (int64_t d : e.shape) {
      if (d < 0 || d > (int64_t(1) << 32)) throw Error(manifest_path + ": entry '" + name + "' has a bad shape");
      n *= static_cast<uint64_t>(d);
      if (n > (uint64_t(1) << 34)) throw Error(manifest_path + ": entry '" + name + "' is implausibly large");
    }
    const std::size_t dot = name.rfind('.');
    if (dot == std::string::npos) throw Error(manifest_path + ": entry '" + name + "' has no '.' in its name");
    const std::string leaf = name.substr(dot + 1);
    const std::string base = name.substr(0, dot);

    if (leaf == "num_batches_tracked") {
      if (dtype != "int64") throw Error(manifest_path + ": '" + name + "' should be int64, manifest says " + dtype);
      e.is_int64 = true;
      e.i.assign(n, 0);
      entries.push_back(std::move(e));
      continue;
    }
    if (dtype != "float32") throw Error(manifest_path + ": '" + name + "' has dtype '" + dtype + "', expected float32");
    if (e.shape.empty())
      throw Error(manifest_path + ": '" + name + "' is a 0-d float tensor (numpy would compute it in float64; unsupported)");
    e.f.resize(n);
    if (leaf == "running_mean" || leaf == "running_var") {
      auto s = stats.find(name);
      if (s == stats.end()) {
        std::fill(e.f.begin(), e.f.end(), leaf == "running_mean" ? 0.0f : 1.0f);
      } else {
        if (s->second.shape != e.shape)
          throw Error(args["--bnstats"] + ": '" + name + "' has shape " + ccvpe::shape_string(s->second.shape) +
                      ", the manifest " + ccvpe::shape_string(e.shape));
        e.f = s->second.data;  // float32 (an int64 member would be converted, as astype does)
      }
      entries.push_back(std::move(e));
      continue;
    }
    const uint64_t key = fnv1a64(name) ^ seed_mix;
    float* v = e.f.data();
    const bool bn = manifest.contains(base + ".running_var");
    if (bn && leaf == "weight") {
      for (uint64_t i = 0; i < n; ++i) v[i] = 0.5f + uniform_at(key, i);
    } else if (bn) {
      for (uint64_t i = 0; i < n; ++i) v[i] = (2.0f * uniform_at(key, i) - 1.0f) * 0.25f;
    } else if (leaf == "weight" && e.shape.size() >= 2) {
      int64_t fan_in = 1;
      if (name.compare(0, 6, "deconv") == 0) {
        fan_in = e.shape[0];
      } else {
        for (std::size_t d = 1; d < e.shape.size(); ++d) fan_in *= e.shape[d];
      }
      if (fan_in <= 0) throw Error(manifest_path + ": '" + name + "' has fan_in 0");
      const float scale = static_cast<float>(std::sqrt(6.0 / static_cast<double>(fan_in)));
      for (uint64_t i = 0; i < n; ++i) v[i] = (2.0f * uniform_at(key, i) - 1.0f) * scale;
    } else {
      const float scale = static_cast<float>(0.05);
      for (uint64_t i = 0; i < n; ++i) v[i] = (2.0f * uniform_at(key, i) - 1.0f) * scale;
    }
    entries.push_back(std::move(e));
  }
  const auto t1 = std::chrono::steady_clock::now();

  std::vector<ccvpe::NpzMember> members;
  members.reserve(entries.size());
  uint64_t values = 0;
  for (const Entry& e : entries) {
    ccvpe::NpzMember m;
    m.name = e.name;
    m.shape = e.shape;
    m.dtype = e.is_int64 ? ccvpe::NpyDtype::Int64 : ccvpe::NpyDtype::Float32;
    m.data = e.is_int64 ? static_cast<const void*>(e.i.data()) : static_cast<const void*>(e.f.data());
    values += e.is_int64 ? e.i.size() : e.f.size();
    members.push_back(std::move(m));
  }
  ccvpe::write_npz(args["--out"], members);
  const auto t2 = std::chrono::steady_clock::now();
  const auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
  std::printf("wrote %s: %zu tensors, %llu values (generate %.0f ms, write %.0f ms)\n", args["--out"].c_str(),
              entries.size(), static_cast<unsigned long long>(values), ms(t0, t1), ms(t1, t2));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "ccvpe-seeded-weights: " << e.what() << "\n";
    return 1;
  }
}

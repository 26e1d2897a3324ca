// Test helpers: paths to the bundled golden data and seeded models, and a
// tensor comparison that names the first element out of tolerance.
#pragma once

#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>

#include "ccvpe/model.hpp"
#include "ccvpe/npy.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe::test {

inline std::string data_path(const std::string& rel) { return std::string(CCVPE_TEST_DATA) + "/" + rel; }
inline std::string golden_path(const std::string& case_name, const std::string& file) {
  return data_path("golden/" + case_name + "/" + file);
}
// Seeded model made by the make_models CTest fixture: vigor, kitti, oxford, vigor-zero.
inline std::string model_path(const std::string& name) {
  return std::string(CCVPE_TEST_MODELS) + "/" + name + "-s1.ccvpe";
}

// One loaded model per name for the whole test run (loading is the slow part).
inline const Model& cached_model(const std::string& name) {
  static std::mutex mutex;
  static std::map<std::string, std::unique_ptr<Model>> models;
  std::lock_guard<std::mutex> lock(mutex);
  auto& slot = models[name];
  if (!slot) slot = std::make_unique<Model>(Model::load(model_path(name)));
  return *slot;
}

// A golden [1, C, H, W] tensor as [H, W, C]; [1, L] as rank 1.
inline Tensor golden_tensor(const std::string& case_name, const std::string& name) {
  const NpyArray a = read_npy(golden_path(case_name, name + ".npy"));
  if (a.shape.size() == 4 && a.shape[0] == 1) return from_chw(a.data.data(), a.shape[1], a.shape[2], a.shape[3]);
  if (a.shape.size() == 2 && a.shape[0] == 1) {
    Tensor t({a.shape[1]});
    std::copy(a.data.begin(), a.data.end(), t.data());
    return t;
  }
  throw Error("golden " + name + ": unexpected shape " + shape_string(a.shape));
}

struct Comparison {
  bool ok = true;
  double max_abs = 0, ref_scale = 0;  // max |got - want|, max |want|
  std::string message;                // first element out of tolerance, or a summary
};

// Passes when every |got - want| <= abs_tol + rel_tol * max|want|. The first
// element that fails is reported as (h, w, c) for rank 3 (the golden's
// [c, h, w] index is the same triple reordered) or as a flat index.
inline Comparison compare(const Tensor& got, const Tensor& want, double rel_tol, double abs_tol = 0) {
  Comparison r;
  std::ostringstream s;
  if (got.shape() != want.shape()) {
    r.ok = false;
    s << "shape " << shape_string(got.shape()) << " != expected " << shape_string(want.shape());
    r.message = s.str();
    return r;
  }
  for (int64_t i = 0; i < want.size(); ++i) r.ref_scale = std::max(r.ref_scale, std::fabs(double(want[i])));
  const double tol = abs_tol + rel_tol * r.ref_scale;
  int64_t first = -1;
  for (int64_t i = 0; i < want.size(); ++i) {
    const double d = std::fabs(double(got[i]) - double(want[i]));
    if (!(d <= tol) && first < 0) first = i;  // NaN fails too
    if (!(d <= r.max_abs)) r.max_abs = d;
  }
  s << "max |diff| " << r.max_abs << ", max |ref| " << r.ref_scale << ", rel " << r.max_abs / r.ref_scale
    << " (tolerance " << tol << ")";
  if (first >= 0) {
    r.ok = false;
    s << "; first out of tolerance at ";
    if (want.rank() == 3) {
      const int64_t c = want.dim(2), w = want.dim(1);
      s << "(h=" << first / c / w << ", w=" << first / c % w << ", c=" << first % c << ")";
    } else {
      s << "flat index " << first;
    }
    s << ": got " << got[first] << ", expected " << want[first];
  }
  r.message = s.str();
  return r;
}

inline Tensor vector_tensor(const std::vector<float>& v) {
  Tensor t({static_cast<int64_t>(v.size())});
  std::copy(v.begin(), v.end(), t.data());
  return t;
}

}  // namespace ccvpe::test

#define CHECK_CLOSE_TENSOR(got, want, rel, abs_)                                      \
  do {                                                                                  \
    const auto cmp_ = ::ccvpe::test::compare((got), (want), (rel), (abs_));             \
    INFO(#got << " vs " << #want << ": " << cmp_.message);                             \
    CHECK(cmp_.ok);                                                                     \
  } while (0)

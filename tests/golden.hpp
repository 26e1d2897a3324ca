// Test helpers: paths to the bundled golden data and seeded models (the
// comparisons are in compare.hpp).
#pragma once

#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>

#include "ccvpe/model.hpp"
#include "ccvpe/tensor.hpp"
#include "compare.hpp"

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
  return npy_tensor(golden_path(case_name, name + ".npy"));
}

}  // namespace ccvpe::test

#define CHECK_CLOSE_TENSOR(got, want, rel, abs_)                                      \
  do {                                                                                  \
    const auto cmp_ = ::ccvpe::test::compare((got), (want), (rel), (abs_));             \
    INFO(#got << " vs " << #want << ": " << cmp_.message);                             \
    CHECK(cmp_.ok);                                                                     \
  } while (0)

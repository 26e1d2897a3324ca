// Comparisons of computed tensors with golden ones (tests and
// tools/golden_case.cpp): each names the first element out of tolerance.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe::test {

// A golden [1, C, H, W] tensor as [H, W, C]; [1, L] as rank 1.
inline Tensor npy_tensor(const std::string& path) {
  const NpyArray a = read_npy(path);
  if (a.shape.size() == 4 && a.shape[0] == 1) return from_chw(a.data.data(), a.shape[1], a.shape[2], a.shape[3]);
  if (a.shape.size() == 2 && a.shape[0] == 1) {
    Tensor t({a.shape[1]});
    std::copy(a.data.begin(), a.data.end(), t.data());
    return t;
  }
  throw Error(path + ": unexpected shape " + shape_string(a.shape));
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

// The orientation criterion of the goldens (tests/data/golden/README.md): abs
// 1e-3 except at most 1 pixel in 10^4 (none over 0.25), and abs 1e-4 at the
// reference's arg-max cell (row-major index `cell`), where the heading is read.
struct OrientationCheck {
  bool ok = false;
  int64_t pixels = 0, over = 0;  // pixels, and those off by more than 1e-3
  double max_abs = 0, at_cell = 0;  // max |diff| overall and at the cell
  std::string message;
};
inline OrientationCheck check_orientation_field(const Tensor& got, const Tensor& want, int64_t cell) {
  OrientationCheck r;
  if (got.shape() != want.shape()) {
    r.message = "orientation: shape " + shape_string(got.shape()) + " != expected " + shape_string(want.shape());
    return r;
  }
  r.pixels = want.size() / 2;
  if (cell < 0 || cell >= r.pixels) {
    r.message = "orientation: reference cell " + std::to_string(cell) + " outside the " + std::to_string(r.pixels) +
                " pixels";
    return r;
  }
  for (int64_t p = 0; p < r.pixels; ++p) {
    const double d = std::max(std::fabs(double(got[2 * p]) - want[2 * p]), std::fabs(double(got[2 * p + 1]) - want[2 * p + 1]));
    if (!(d <= 1e-3)) ++r.over;
    if (!(d <= r.max_abs)) r.max_abs = d;
    if (p == cell) r.at_cell = d;
  }
  const bool few = r.over * 10000 <= r.pixels, bounded = r.max_abs <= 0.25, cell_ok = r.at_cell <= 1e-4;
  r.ok = few && bounded && cell_ok;
  std::ostringstream s;
  s << r.over << " of " << r.pixels << " pixels off by > 1e-3" << (few ? "" : " (more than 1 in 10^4)")
    << ", max |diff| " << r.max_abs << (bounded ? "" : " (over 0.25)") << ", at the reference's arg-max cell "
    << r.at_cell << (cell_ok ? "" : " (over 1e-4)");
  r.message = s.str();
  return r;
}

}  // namespace ccvpe::test

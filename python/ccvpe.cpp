// Python bindings: `import ccvpe` (pybind11). Images in as numpy arrays
// (RGB, HxW / HxWx3 / HxWx4 uint8, any strides) or file paths; maps out as
// numpy arrays that own the library's tensors (no copy); Tracker wraps
// ccvpe::PoseTracker (maps in as float arrays, copied). The GIL is released
// from the first pixel read to the last hypothesis, so Python threads can
// share one Model. ccvpe.pyi documents the API for IDEs; the docstrings here
// are what help() shows.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/family.hpp"
#include "ccvpe/geo.hpp"
#include "ccvpe/hypotheses.hpp"
#include "ccvpe/image_io.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/pose.hpp"
#include "ccvpe/preprocess.hpp"
#include "ccvpe/localizer.hpp"
#include "ccvpe/map_source.hpp"
#include "ccvpe/report.hpp"
#include "ccvpe/tracking.hpp"
#include "ccvpe/weight_cache.hpp"
#include "ccvpe/weights.hpp"

#include <opencv2/imgproc.hpp>

namespace py = pybind11;
using ccvpe::ImageView;

namespace {

// ---- images in ------------------------------------------------------------

bool is_path(const py::handle& obj) {
  return py::isinstance<py::str>(obj) || py::isinstance<py::bytes>(obj) ||
         py::isinstance(obj, py::module_::import("os").attr("PathLike"));
}

// A str / bytes / os.PathLike as a file name (os.fsdecode). A NUL byte,
// which the C library would cut the name at, is a ValueError.
std::string path_of(const py::handle& obj, const std::string& what) {
  if (!is_path(obj)) throw py::type_error(what + ": expected a path (str, bytes or os.PathLike)");
  const std::string path = py::module_::import("os").attr("fsdecode")(obj).cast<std::string>();
  if (path.find('\0') != std::string::npos)
    throw py::value_error(what + ": the path " + py::repr(py::str(path)).cast<std::string>() +
                          " holds a NUL character");
  return path;
}

// An input image: a numpy array viewed in place (or a packed copy of one
// whose pixels are not interleaved), or a file decoded by load() without the GIL.
struct Image {
  py::object keep;      // the array the view points into (held with the GIL)
  std::string path;     // set for a file
  cv::Mat decoded;      // the file's pixels (BGR)
  ImageView view;

  void load() {  // GIL released
    if (path.empty()) return;
    decoded = ccvpe::read_image(path);
    view = ccvpe::view_of(decoded);
  }
};

ImageView::ChannelOrder order_of(const std::string& order) {
  if (order == "rgb" || order == "RGB") return ImageView::ChannelOrder::RGB;
  if (order == "bgr" || order == "BGR") return ImageView::ChannelOrder::BGR;
  throw py::value_error("order: expected 'rgb' or 'bgr', got '" + order + "'");
}

std::string shape_text(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// obj: str / bytes / os.PathLike (a file), or anything numpy.asarray takes
// (ndarray, PIL image, memoryview). Held with the GIL.
Image image_of(const py::handle& obj, const std::string& what, ImageView::ChannelOrder order) {
  Image im;
  if (is_path(obj)) {
    im.path = path_of(obj, what);
    return im;
  }
  if (py::hasattr(obj, "read") || py::hasattr(obj, "readinto"))
    throw py::type_error(what + ": expected a numpy uint8 array, a PIL image or a path (str, bytes, os.PathLike), "
                                "got a file object (pass its name, or PIL.Image.open(it))");
  // A released memoryview raises ValueError here (numpy would make an object array of it).
  if (py::isinstance<py::memoryview>(obj)) py::object(obj.attr("nbytes"));
  py::object source = py::reinterpret_borrow<py::object>(obj);
  // A PIL image of any mode but RGB goes through convert('RGB'), as the reference's loader does (CMYK,
  // YCbCr, LAB, HSV, palettes, 16-bit grey...); a mode Pillow cannot convert is a ValueError.
  if (py::hasattr(obj, "mode") && py::hasattr(obj, "convert") && py::hasattr(obj, "getbands")) {
    const std::string mode = py::str(obj.attr("mode")).cast<std::string>();
    if (mode != "RGB") {
      try {
        source = obj.attr("convert")("RGB");
      } catch (py::error_already_set& e) {
        if (e.matches(PyExc_ValueError) && std::string(e.what()).find("closed") != std::string::npos) throw;
        throw py::value_error(what + ": a PIL image of mode " + mode + " has no conversion to RGB (" + e.what() + ")");
      }
    }
  }
  const py::module_ np = py::module_::import("numpy");
  py::array a = np.attr("asarray")(source);  // ValueError from a closed PIL image
  if (a.dtype().kind() == 'O')
    throw py::type_error(what + ": expected a numpy uint8 array, a PIL image or a path (str, bytes, os.PathLike), got " +
                         py::str(py::type::of(obj)).cast<std::string>());
  if (a.dtype().kind() != 'u' || a.itemsize() != 1)
    throw py::type_error(what + ": expected a uint8 image, got dtype " + py::str(a.dtype()).cast<std::string>() +
                         " (convert with numpy.clip(x, 0, 255).astype(numpy.uint8))");
  const bool grey = a.ndim() == 2;
  if (!(grey || (a.ndim() == 3 && (a.shape(2) == 1 || a.shape(2) == 3 || a.shape(2) == 4))))
    throw py::value_error(what + ": expected an image of shape (H, W), (H, W, 3) or (H, W, 4), got " + shape_text(a));
  if (a.shape(0) < 1 || a.shape(1) < 1) throw py::value_error(what + ": empty image of shape " + shape_text(a));
  if (a.shape(0) > ccvpe::kMaxImageSide || a.shape(1) > ccvpe::kMaxImageSide)
    throw py::value_error(what + ": image of shape " + shape_text(a) + " has a side over " +
                          std::to_string(ccvpe::kMaxImageSide));
  if (a.shape(0) * a.shape(1) > ccvpe::kMaxImagePixels)  // before any packing copy
    throw py::value_error(what + ": image of shape " + shape_text(a) + " has more than " +
                          std::to_string(ccvpe::kMaxImagePixels) + " pixels");
  const int channels = grey ? 1 : static_cast<int>(a.shape(2));
  // The library reads interleaved rows: channel stride 1, pixel stride = channels,
  // a positive row stride. Anything else (column steps, Fortran order, flips) is packed.
  const bool interleaved = (grey || a.strides(2) == 1) && a.strides(1) == channels &&
                           a.strides(0) >= a.shape(1) * channels;
  if (!interleaved) a = np.attr("ascontiguousarray")(a);
  im.keep = a;
  im.view.data = static_cast<const uint8_t*>(a.data());
  im.view.height = static_cast<int>(a.shape(0));
  im.view.width = static_cast<int>(a.shape(1));
  im.view.row_stride_bytes = a.strides(0);
  im.view.channels = channels;
  im.view.order = order;
  try {
    ccvpe::validate(im.view);  // what the library checks besides
  } catch (const ccvpe::Error& e) {
    throw py::value_error(what + ": " + e.what());
  }
  return im;
}

// ---- arrays out -----------------------------------------------------------

// A float32 array owning the tensor (moved, not copied), of the given shape (C order).
py::array numpy_of(ccvpe::Tensor&& t, std::vector<py::ssize_t> shape) {
  auto* owned = new ccvpe::Tensor(std::move(t));
  py::capsule base(owned, [](void* p) { delete static_cast<ccvpe::Tensor*>(p); });
  return py::array_t<float>(shape, owned->data(), base);
}
py::array map_numpy(ccvpe::Tensor&& t) {  // [N, M, 1] -> (N, M); [N, M, C] -> (N, M, C)
  std::vector<py::ssize_t> shape{t.dim(0), t.dim(1)};
  if (t.dim(2) != 1) shape.push_back(t.dim(2));
  return numpy_of(std::move(t), shape);
}

// ---- results --------------------------------------------------------------

struct Uncertainty {
  std::array<std::array<double, 2>, 2> cov_xy_m2{};  // image axes x right, y down
  double radius95_m = 0;
};
struct Crop {
  int x = 0, y = 0, width = 0, height = 0;
  bool shifted = false;
};
struct Hypothesis {
  int rank = 0, row = 0, col = 0;
  double u = 0, v = 0, probability = 0, mass = 0, heading_deg = 0, native_angle_deg = 0;
  std::optional<double> u_refined, v_refined;
  std::optional<ccvpe::GeoPose> geo;
};
struct Result {
  int row = 0, col = 0, aerial_width = 0, aerial_height = 0;
  double u = 0, v = 0, heading_deg = 0, native_angle_deg = 0, probability = 0;
  double confidence = 0, confidence_radius_m = 0, metres_per_cell = 0;
  std::optional<double> u_refined, v_refined;
  std::optional<Uncertainty> uncertainty;
  std::vector<Hypothesis> modes;
  std::optional<ccvpe::GeoPose> geo;
  std::optional<std::string> geo_reference;
  std::optional<double> map_u, map_v;
  std::optional<Crop> crop;
  unsigned flags = 0;
  std::vector<std::string> warnings;
  std::string json;  // the report's JSON (ccvpe::to_json), for to_dict()
  // numpy arrays, set by attach_maps with the GIL (null until then: a Result is
  // built and moved without the GIL)
  py::object logits, heatmap, orientation, scores;
};

// An aerial image encoded once for many ground images.
struct Encoding {
  std::shared_ptr<const ccvpe::Model> model;  // the one that made it
  std::shared_ptr<const ccvpe::AerialEncoding> encoding;
  int width = 0, height = 0;  // of the original aerial image, pixels
};

// ---- options --------------------------------------------------------------

struct Options {
  ccvpe::EstimateOptions estimate;
  int top_k = 3;
  double nms_radius_m = 5, confidence_radius_m = 3;
  bool refine = false;
  std::optional<std::string> geo_tile, world_file, utm_zone, map_crs, gnss;
};

// "a,b,c" from a str or a sequence of numbers (then parsed as the CLI does).
std::optional<std::string> csv_arg(const py::object& obj, const char* name) {
  if (obj.is_none()) return std::nullopt;
  if (py::isinstance<py::str>(obj)) return obj.cast<std::string>();
  if (!py::isinstance<py::sequence>(obj))
    throw py::type_error(std::string(name) + ": expected a str or a sequence of numbers");
  std::string s;
  for (const py::handle& x : obj.cast<py::sequence>()) {
    if (!s.empty()) s += ",";
    // ints as ints (a zoom level), other numbers as Python's round-trip float text
    const py::object number = py::isinstance<py::int_>(x) ? py::reinterpret_borrow<py::object>(x)
                                                           : py::float_(py::reinterpret_borrow<py::object>(x));
    s += py::str(number).cast<std::string>();
  }
  return s;
}

void check_range(double x, double lo, double hi, const char* name) {
  if (!(x >= lo && x <= hi))
    throw py::value_error(std::string(name) + ": " + py::repr(py::float_(x)).cast<std::string>() +
                          " is outside [" + py::repr(py::float_(lo)).cast<std::string>() + ", " +
                          py::repr(py::float_(hi)).cast<std::string>() + "]");
}

// The `ccvpe estimate` options, with its ranges and combinations.
Options options_of(std::optional<double> fov, std::optional<double> crop_fov, std::optional<double> heading_prior,
                   std::optional<double> prior_halfwidth, int threads, int top_k, double nms_radius_m,
                   double confidence_radius_m, bool refine, bool scores, const py::object& geo_tile,
                   std::optional<std::string> world_file, std::optional<std::string> utm_zone,
                   const py::object& gnss) {
  Options o;
  if (fov && crop_fov) throw py::value_error("fov, crop_fov: give one of them, not both");
  if (fov) check_range(*fov, 1, 360, "fov");
  if (crop_fov) check_range(*crop_fov, 1, 360, "crop_fov");
  o.estimate.fov_deg = fov.value_or(0);
  o.estimate.crop_fov_deg = crop_fov.value_or(0);
  if (prior_halfwidth && !heading_prior) throw py::value_error("prior_halfwidth: needs heading_prior");
  if (heading_prior) {
    if (!std::isfinite(*heading_prior)) throw py::value_error("heading_prior: not a finite number");
    o.estimate.heading_prior_deg = *heading_prior;
    o.estimate.prior_halfwidth_deg = prior_halfwidth.value_or(0);
    check_range(o.estimate.prior_halfwidth_deg, 0, 180, "prior_halfwidth");
  }
  if (threads < 1 || threads > 256) throw py::value_error("threads: " + std::to_string(threads) + " is outside [1, 256]");
  o.estimate.threads = threads;
  o.estimate.keep_maps = true;
  o.estimate.keep_scores = scores;
  if (top_k < 1 || top_k > 100) throw py::value_error("top_k: " + std::to_string(top_k) + " is outside [1, 100]");
  o.top_k = top_k;
  if (!(nms_radius_m > 0)) throw py::value_error("nms_radius_m: must be positive");
  if (!(confidence_radius_m > 0)) throw py::value_error("confidence_radius_m: must be positive");
  o.nms_radius_m = nms_radius_m;
  o.confidence_radius_m = confidence_radius_m;
  o.refine = refine;
  o.geo_tile = csv_arg(geo_tile, "geo_tile");
  o.world_file = std::move(world_file);
  o.utm_zone = std::move(utm_zone);
  o.gnss = csv_arg(gnss, "gnss");
  if (o.world_file && o.geo_tile) throw py::value_error("world_file, geo_tile: give one of them, not both");
  if (o.world_file.has_value() != o.utm_zone.has_value())
    throw py::value_error("world_file, utm_zone: give both or neither");
  return o;
}

// The map options (geo_tile, world_file / utm_zone, map_crs) as the library takes them.
ccvpe::MapSourceOptions map_options_of(const Options& o, int network_side) {
  ccvpe::MapSourceOptions m;
  m.geo_tile = o.geo_tile.value_or(""), m.world_file = o.world_file.value_or(""), m.utm_zone = o.utm_zone.value_or("");
  m.crs = o.map_crs.value_or("");
  m.network_side = network_side;
  return m;
}

// ---- the estimate ---------------------------------------------------------

// The Estimate's fields from the library's report (ccvpe::make_report, as
// `ccvpe estimate` makes it). GIL released.
Result result_of(const ccvpe::EstimateReport& rep) {
  Result r;
  r.row = rep.row, r.col = rep.col, r.u = rep.u, r.v = rep.v;
  r.aerial_width = rep.aerial_width, r.aerial_height = rep.aerial_height;
  r.heading_deg = rep.heading_deg, r.native_angle_deg = rep.native_angle_deg, r.probability = rep.probability;
  r.metres_per_cell = rep.metres_per_cell;
  r.confidence_radius_m = rep.confidence_radius_m;
  r.confidence = rep.confidence;
  if (rep.cov_xy_m2) {
    const auto& c = *rep.cov_xy_m2;
    r.uncertainty = Uncertainty{{{{c[0], c[1]}, {c[2], c[3]}}}, rep.radius95_m};
  }
  r.u_refined = rep.u_refined, r.v_refined = rep.v_refined;
  if (rep.point) r.geo = rep.point->geo, r.geo_reference = rep.geo_reference;
  for (const ccvpe::ReportMode& m : rep.modes) {
    Hypothesis h;
    h.rank = m.rank, h.row = m.row, h.col = m.col, h.u = m.u, h.v = m.v;
    h.probability = m.probability, h.mass = m.mass, h.native_angle_deg = m.native_angle_deg;
    h.heading_deg = m.heading_deg, h.u_refined = m.u_refined, h.v_refined = m.v_refined, h.geo = m.geo;
    r.modes.push_back(h);
  }
  if (rep.crop) {
    const cv::Rect& c = rep.crop->roi;
    r.map_u = rep.point->map_u, r.map_v = rep.point->map_v;
    r.crop = Crop{c.x, c.y, c.width, c.height, rep.crop->shifted};
  }
  r.flags = rep.flags;
  r.warnings = rep.warnings;
  r.json = ccvpe::to_json(rep).dump();
  return r;
}

// A decoded image as the BGR cv::Mat a MapSource keeps (a copy).
cv::Mat bgr_of(const ImageView& view) {
  const ccvpe::RgbImage rgb = ccvpe::to_rgb(view);
  cv::Mat bgr;
  cv::cvtColor(cv::Mat(rgb.height, rgb.width, CV_8UC3, const_cast<uint8_t*>(rgb.data.data())), bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

// Hands the estimate's maps to numpy (with the GIL).
void attach_maps(Result& r, ccvpe::Estimate& e) {
  r.logits = map_numpy(std::move(e.logits));
  r.heatmap = map_numpy(std::move(e.heatmap));
  r.orientation = map_numpy(std::move(e.orientation));
  py::list scores;
  for (ccvpe::Tensor& s : e.scores) {
    std::vector<py::ssize_t> shape{s.dim(0), s.dim(1), s.dim(2)};
    scores.append(numpy_of(std::move(s), shape));
  }
  r.scores = scores;
}

Result estimate(const std::shared_ptr<ccvpe::Model>& model, const py::object& ground_obj,
                const py::object& aerial_obj, const std::string& order, std::optional<double> fov,
                std::optional<double> crop_fov, std::optional<double> heading_prior,
                std::optional<double> prior_halfwidth, int threads, int top_k, double nms_radius_m,
                double confidence_radius_m, bool refine, bool scores, const py::object& geo_tile,
                const py::object& world_file, std::optional<std::string> utm_zone, const py::object& map_obj,
                const py::object& gnss, std::optional<std::string> map_crs, const py::object& enu_origin,
                std::optional<double> aerial_heading) {
  std::optional<std::string> world_file_path;
  if (!world_file.is_none()) world_file_path = path_of(world_file, "world_file");
  Options o = options_of(fov, crop_fov, heading_prior, prior_halfwidth, threads, top_k, nms_radius_m,
                         confidence_radius_m, refine, scores, geo_tile, std::move(world_file_path), std::move(utm_zone),
                         gnss);
  o.map_crs = std::move(map_crs);
  if (aerial_heading && !std::isfinite(*aerial_heading)) throw py::value_error("aerial_heading: not a finite number");
  o.estimate.aerial_heading_deg = aerial_heading;
  ccvpe::ReportOptions ro;
  ro.top_k = o.top_k, ro.nms_radius_m = o.nms_radius_m, ro.confidence_radius_m = o.confidence_radius_m;
  ro.refine = o.refine;
  if (const std::optional<std::string> origin = csv_arg(enu_origin, "enu_origin"))
    ro.enu_origin = ccvpe::parse_enu_origin_arg(*origin);
  const ImageView::ChannelOrder ord = order_of(order);
  const bool from_map = !map_obj.is_none();
  if (aerial_obj.is_none() == !from_map)
    throw py::value_error("aerial, map: give the aerial image (or its encoding), or a map to cut it from (one of them)");
  if (from_map && !o.gnss) throw py::value_error("map: needs gnss (the coarse fix LAT, LON)");
  if (!from_map && o.gnss) throw py::value_error("gnss: needs map");
  if (o.map_crs && !from_map) throw py::value_error("map_crs: needs map");
  const bool placed = o.geo_tile || o.world_file;
  if (from_map && !placed && !is_path(map_obj))
    throw py::value_error("map: an array needs world_file and utm_zone, or geo_tile (a GDAL map is a path)");

  Image ground = image_of(ground_obj, "ground", ord);
  const Encoding* encoding = nullptr;
  Image aerial;
  std::string map_path;
  if (!from_map && py::isinstance<Encoding>(aerial_obj)) {
    encoding = &aerial_obj.cast<const Encoding&>();
    if (encoding->model != model)
      throw py::value_error("aerial: this AerialEncoding was made by another Model (encode with this one)");
  } else if (from_map && is_path(map_obj)) {
    map_path = path_of(map_obj, "map");
  } else {
    aerial = image_of(from_map ? map_obj : aerial_obj, from_map ? "map" : "aerial", ord);
  }

  ccvpe::Estimate e;
  Result r;
  {
    py::gil_scoped_release unlocked;
    ground.load();
    aerial.load();
    const ccvpe::MapSourceOptions mo = map_options_of(o, static_cast<int>(model->config().aerial_size));
    std::optional<ccvpe::MapSource> map;
    std::optional<ccvpe::MapSourceCrop> crop;
    ImageView view = aerial.view;
    int w = encoding ? encoding->width : view.width, h = encoding ? encoding->height : view.height;
    if (from_map) {  // the aerial image is a crop of the map, as `ccvpe estimate --map` cuts it
      map = map_path.empty() ? ccvpe::MapSource::from_image(bgr_of(view), mo) : ccvpe::MapSource::open(map_path, mo);
      const auto [lat, lon] = ccvpe::parse_lat_lon_arg(*o.gnss);
      crop = map->crop_around(lat, lon, ccvpe::training_extent_m(model->config().family));
      view = ccvpe::view_of(crop->image);
      w = view.width, h = view.height;
    } else if (placed) {  // the aerial image placed on Earth as it is
      map = ccvpe::MapSource::placement(w, h, mo);
      crop = map->whole();
    }
    e = encoding ? model->estimate(ground.view, *encoding->encoding, w, h, o.estimate)
                 : model->estimate(ground.view, view, o.estimate);
    r = result_of(ccvpe::make_report(model->config(), e, o.estimate, ro, w, h, map ? &*map : nullptr,
                                     crop ? &*crop : nullptr));
  }
  attach_maps(r, e);
  return r;
}

Encoding encode_aerial(const std::shared_ptr<ccvpe::Model>& model, const py::object& aerial_obj,
                       const std::string& order, int threads) {
  if (threads < 1 || threads > 256) throw py::value_error("threads: " + std::to_string(threads) + " is outside [1, 256]");
  Image aerial = image_of(aerial_obj, "aerial", order_of(order));
  Encoding enc;
  enc.model = model;
  py::gil_scoped_release unlocked;
  aerial.load();
  enc.encoding = std::make_shared<const ccvpe::AerialEncoding>(
      model->encode_aerial(model->aerial_input(aerial.view), threads));
  enc.width = aerial.view.width, enc.height = aerial.view.height;
  return enc;
}

py::array read_image(const py::object& path_obj) {
  const std::string path = path_of(path_obj, "read_image");
  auto rgb = std::make_unique<ccvpe::RgbImage>();
  {
    py::gil_scoped_release unlocked;
    *rgb = ccvpe::to_rgb(ccvpe::view_of(ccvpe::read_image(path)));
  }
  const py::ssize_t h = rgb->height, w = rgb->width;
  uint8_t* data = rgb->data.data();
  py::capsule base(rgb.release(), [](void* p) { delete static_cast<ccvpe::RgbImage*>(p); });
  return py::array_t<uint8_t>({h, w, py::ssize_t{3}}, data, base);
}

std::string fmt(double x) { return py::repr(py::float_(x)).cast<std::string>(); }

// ---- tracking -------------------------------------------------------------

// TrackerOptions from keyword arguments, each by its ccvpe::TrackerOptions name (set_tracker_option).
ccvpe::TrackerOptions tracker_options(const py::kwargs& kwargs) {
  ccvpe::TrackerOptions o;
  for (const auto& [key, value] : kwargs) {
    const std::string name = py::str(key).cast<std::string>();
    std::string text;
    if (py::isinstance<py::bool_>(value))
      text = value.cast<bool>() ? "true" : "false";
    else if (py::isinstance<py::int_>(value) || py::isinstance<py::float_>(value) || py::isinstance<py::str>(value))
      text = py::str(value).cast<std::string>();
    else
      throw py::type_error("Tracker: option " + name + " must be a number, bool or str, got " +
                           py::str(py::type::of(value)).cast<std::string>());
    try {
      ccvpe::set_tracker_option(o, name, text);
    } catch (const ccvpe::Error& e) {
      throw py::value_error(std::string("Tracker: ") + e.what());
    }
  }
  return o;
}

// A float array of shape (N, M) or (N, M, channels) (any float or int dtype) as a Tensor [N, M, channels].
ccvpe::Tensor map_tensor(const py::handle& obj, const std::string& what, py::ssize_t channels) {
  const py::module_ np = py::module_::import("numpy");
  py::array a = np.attr("asarray")(obj);
  if (a.dtype().kind() != 'f' && a.dtype().kind() != 'i' && a.dtype().kind() != 'u')
    throw py::type_error(what + ": expected a float array, got dtype " + py::str(a.dtype()).cast<std::string>());
  const bool plain = a.ndim() == 2 && channels == 1;
  if (!(plain || (a.ndim() == 3 && a.shape(2) == channels)) || a.shape(0) < 1 || a.shape(1) < 1)
    throw py::value_error(what + ": expected shape " + (channels == 1 ? "(N, M) or (N, M, 1)" : "(N, M, 2)") +
                          ", got " + shape_text(a));
  const auto f = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(a);
  ccvpe::Tensor t({a.shape(0), a.shape(1), channels});
  std::copy(f.data(), f.data() + t.size(), t.data());
  return t;
}

py::array particles_array(const ccvpe::PoseTracker& t) {  // (P, 8) float64, a copy
  const auto& ps = t.particles();
  py::array_t<double> out({static_cast<py::ssize_t>(ps.size()), py::ssize_t{8}});
  auto m = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < ps.size(); ++i) {
    const ccvpe::Particle& p = ps[i];
    const double row[8] = {p.x, p.y, p.vx, p.vy, p.heading_deg, p.yaw_rate_dps, p.accel, p.weight};
    for (py::ssize_t j = 0; j < 8; ++j) m(static_cast<py::ssize_t>(i), j) = row[j];
  }
  return out;
}

// ---- the localizer --------------------------------------------------------

// ccvpe::Localizer with the Model it reads kept alive; one step at a time
// (a second thread waits for the first, without the GIL).
struct PyLocalizer {
  std::shared_ptr<ccvpe::Model> model;
  std::unique_ptr<ccvpe::Localizer> localizer;
  std::unique_ptr<std::mutex> busy = std::make_unique<std::mutex>();
};

struct PyFrameReport {
  ccvpe::FrameReport report;
  std::string json;
};

PyLocalizer make_localizer(const std::shared_ptr<ccvpe::Model>& model, const py::object& map_obj,
                           const py::object& world_file, std::optional<std::string> utm_zone,
                           const py::object& geo_tile, std::optional<std::string> map_crs, const py::object& enu_origin,
                           int threads, double fix_sigma_m, double recrop_m, double confidence_radius_m,
                           bool fix_measurement, const std::string& order, bool align_aerial,
                           const py::kwargs& tracker_kwargs) {
  ccvpe::LocalizerOptions lo;
  lo.align_aerial = align_aerial;
  lo.tracker = tracker_options(tracker_kwargs);
  try {
    ccvpe::PoseTracker{lo.tracker};  // a value out of its range
  } catch (const ccvpe::Error& e) {
    throw py::value_error(std::string("Tracker: ") + e.what());
  }
  lo.threads = threads, lo.fix_sigma_m = fix_sigma_m, lo.recrop_m = recrop_m;
  lo.confidence_radius_m = confidence_radius_m, lo.fix_measurement = fix_measurement;
  if (const std::optional<std::string> origin = csv_arg(enu_origin, "enu_origin"))
    lo.enu_origin = ccvpe::parse_enu_origin_arg(*origin);
  ccvpe::MapSourceOptions mo;
  mo.network_side = static_cast<int>(model->config().aerial_size);
  if (!world_file.is_none()) mo.world_file = path_of(world_file, "world_file");
  mo.utm_zone = utm_zone.value_or("");
  mo.geo_tile = csv_arg(geo_tile, "geo_tile").value_or("");
  mo.crs = map_crs.value_or("");
  if (!mo.world_file.empty() && !mo.geo_tile.empty())
    throw py::value_error("world_file, geo_tile: give one of them, not both");
  if (mo.world_file.empty() != mo.utm_zone.empty()) throw py::value_error("world_file, utm_zone: give both or neither");
  const bool placed = !mo.world_file.empty() || !mo.geo_tile.empty();
  std::string map_path;
  Image image;
  if (is_path(map_obj)) {
    map_path = path_of(map_obj, "map");
  } else {
    if (!placed) throw py::value_error("map: an array needs world_file and utm_zone, or geo_tile (a GDAL map is a path)");
    image = image_of(map_obj, "map", order_of(order));
  }
  PyLocalizer l;
  l.model = model;
  py::gil_scoped_release unlocked;
  ccvpe::MapSource map = map_path.empty() ? ccvpe::MapSource::from_image(bgr_of(image.view), mo)
                                          : ccvpe::MapSource::open(map_path, mo);
  l.localizer = std::make_unique<ccvpe::Localizer>(*model, std::move(map), lo);
  return l;
}

PyFrameReport localizer_step(PyLocalizer& l, const py::object& ground_obj, double timestamp, double lat, double lon,
                             std::optional<double> fix_sigma_m, const std::optional<std::array<double, 3>>& odometry,
                             std::optional<double> heading_prior, std::optional<double> prior_halfwidth,
                             const std::optional<std::vector<double>>& truth, const std::string& order) {
  ccvpe::LocalizerFrame f;
  f.timestamp = timestamp, f.lat = lat, f.lon = lon, f.fix_sigma_m = fix_sigma_m;
  if (odometry) f.odometry = ccvpe::Odometry{(*odometry)[0], (*odometry)[1], (*odometry)[2]};
  if (prior_halfwidth && !heading_prior) throw py::value_error("prior_halfwidth: needs heading_prior");
  f.heading_prior_deg = heading_prior;
  f.prior_halfwidth_deg = prior_halfwidth.value_or(0);
  if (truth) {
    if (truth->size() != 2 && truth->size() != 3)
      throw py::value_error("truth: expected (lat, lon) or (lat, lon, heading_deg)");
    f.truth_lat = (*truth)[0], f.truth_lon = (*truth)[1];
    if (truth->size() == 3) f.truth_heading_deg = (*truth)[2];
  }
  Image ground = image_of(ground_obj, "ground", order_of(order));
  PyFrameReport r;
  {
    py::gil_scoped_release unlocked;
    const std::lock_guard<std::mutex> lock(*l.busy);
    ground.load();
    r.report = l.localizer->step(ground.view, f);
    r.json = ccvpe::to_json(r.report).dump();
  }
  return r;
}


// ---- weight files and UTM, for tools/ccvpe-convert and tools/ccvpe-lists -------

py::list expected_tensors_of(const std::string& family) {
  ccvpe::Family f{};
  if (!ccvpe::family_from_name(family, f))
    throw py::value_error("family: '" + family + "' is not a model family ('vigor', 'kitti' or 'oxford')");
  py::list out;
  for (const auto& [name, shape] : ccvpe::expected_tensors(f))
    out.append(py::make_tuple(name, py::tuple(py::cast(shape)), "float32"));
  return out;
}

ccvpe::MetadataEntry metadata_entry(const py::handle& item) {
  using T = ccvpe::MetadataType;
  const auto [key, type, value] = item.cast<std::tuple<std::string, std::string, py::object>>();
  const std::string what = "metadata '" + key + "'";
  for (const T t : {T::Int64, T::Float64, T::String, T::Int64Array, T::Float64Array}) {
    if (type != ccvpe::metadata_type_name(t)) continue;
    try {
      switch (t) {
        case T::Int64: return ccvpe::metadata_int(key, value.cast<int64_t>());
        case T::Float64: return ccvpe::metadata_float(key, value.cast<double>());
        case T::String: return ccvpe::metadata_string(key, value.cast<std::string>());
        case T::Int64Array: return ccvpe::metadata_ints(key, value.cast<std::vector<int64_t>>());
        case T::Float64Array: return ccvpe::metadata_floats(key, value.cast<std::vector<double>>());
      }
    } catch (const py::cast_error&) {
      throw py::type_error(what + ": the value is not of type " + type);
    }
  }
  throw py::value_error(what + ": unknown type '" + type + "' (int64, float64, string, int64[] or float64[])");
}

// The values a file may hold: finite, and for float16 inside its range (a
// value that rounds to Inf would make a file the loader refuses).
void check_values(const std::string& name, const float* v, int64_t n, bool f16) {
  for (int64_t i = 0; i < n; ++i) {
    if (!std::isfinite(v[i]))
      throw py::value_error("tensor " + name + " holds " + (std::isnan(v[i]) ? "NaN" : v[i] > 0 ? "inf" : "-inf") +
                            " at index " + std::to_string(i));
    if (f16 && !(std::fabs(v[i]) < 65520.0f))
      throw py::value_error("tensor " + name + ": value " + py::repr(py::float_(v[i])).cast<std::string>() +
                            " at index " + std::to_string(i) + " is outside the float16 range (|x| < 65520)");
  }
}

int64_t write_weight_file_from(const std::string& path, const py::list& metadata, const py::list& tensors,
                               const std::string& dtype) {
  if (dtype != "f32" && dtype != "f16") throw py::value_error("dtype: '" + dtype + "', expected 'f32' or 'f16'");
  std::vector<ccvpe::MetadataEntry> meta;
  for (const py::handle item : metadata) meta.push_back(metadata_entry(item));
  std::vector<ccvpe::TensorToWrite> out;
  std::vector<py::buffer_info> held;        // the callers' bytes, read in place
  std::vector<std::vector<float>> copies;  // those not float-aligned
  held.reserve(tensors.size());
  copies.reserve(tensors.size());
  for (const py::handle item : tensors) {
    auto [name, shape, data] = item.cast<std::tuple<std::string, ccvpe::Shape, py::buffer>>();
    held.push_back(data.request());
    const py::buffer_info& b = held.back();
    int64_t n = 1;
    for (const int64_t d : shape) n *= d;
    const int64_t bytes = b.size * b.itemsize;
    if (b.ndim > 1 || (b.ndim == 1 && b.strides[0] != b.itemsize))
      throw py::value_error("tensor " + name + ": the data are not a contiguous buffer");
    if (bytes != n * 4)
      throw py::value_error("tensor " + name + ": " + std::to_string(bytes) + " data bytes, expected " +
                            std::to_string(n * 4) + " (float32, little-endian)");
    const float* v = static_cast<const float*>(b.ptr);
    if (reinterpret_cast<std::uintptr_t>(b.ptr) % alignof(float) != 0) {
      copies.emplace_back(static_cast<std::size_t>(n));
      std::memcpy(copies.back().data(), b.ptr, static_cast<std::size_t>(bytes));
      v = copies.back().data();
    }
    check_values(name, v, n, dtype == "f16");
    out.push_back({std::move(name), std::move(shape), v, dtype == "f16"});
  }
  {
    py::gil_scoped_release unlocked;
    ccvpe::write_weight_file(path, meta, out);
  }
  return static_cast<int64_t>(std::filesystem::file_size(path));
}

ccvpe::UtmZone utm_zone_of(int zone, bool northern) {
  if (zone < 1 || zone > 60) throw py::value_error("zone: " + std::to_string(zone) + ", expected 1 .. 60");
  return {zone, northern};
}

}  // namespace

PYBIND11_MODULE(ccvpe, m) {
  m.doc() =
      "CCVPE cross-view pose estimation (Xia et al., T-PAMI 2023): where a ground image was taken in an aerial\n"
      "image, and which way it faces.\n\n"
      "Conventions: images are numpy uint8 arrays in RGB order (H x W grey, H x W x 3 RGB, H x W x 4 RGBA, any\n"
      "strides; order='bgr' for OpenCV arrays) or image file paths. Pixel coordinates (u, v) are in the original\n"
      "aerial image: u right, v down, (0, 0) the top-left corner of the top-left pixel. Headings are degrees\n"
      "clockwise from aerial-image up, of the ground image's centre, in [0, 360). Maps are 512 x 512 cells\n"
      "(row down, col right) over the aerial image.\n\n"
      "Errors: ccvpe.Error (a RuntimeError) carries the library's message (missing or broken files, options the\n"
      "model cannot serve); TypeError for a wrong dtype or argument type; ValueError for a wrong shape or option.";
  m.attr("__version__") = "0.1.0";
  py::register_exception<ccvpe::Error>(m, "Error", PyExc_RuntimeError);
  // Bits of Estimate.flags (ccvpe::EstimateFlag)
  m.attr("ZERO_NORM_MATCHING") = static_cast<unsigned>(ccvpe::kZeroNormMatching);
  m.attr("TIED_MAXIMUM") = static_cast<unsigned>(ccvpe::kTiedMaximum);
  m.attr("SATURATED_HEATMAP") = static_cast<unsigned>(ccvpe::kSaturatedHeatmap);

  py::class_<ccvpe::GeoPose>(m, "GeoPose", "Where a pixel is on Earth (WGS 84).")
      .def_readonly("lat", &ccvpe::GeoPose::lat, "latitude, degrees")
      .def_readonly("lon", &ccvpe::GeoPose::lon, "longitude, degrees, in [-180, 180)")
      .def_readonly("utm_zone", &ccvpe::GeoPose::utm_zone, "UTM zone (0 = UPS)")
      .def_readonly("northern", &ccvpe::GeoPose::northern, "UTM hemisphere")
      .def_readonly("easting", &ccvpe::GeoPose::easting, "UTM easting, metres")
      .def_readonly("northing", &ccvpe::GeoPose::northing, "UTM northing, metres")
      .def_readonly("heading_true_deg", &ccvpe::GeoPose::heading_true_deg,
                    "heading clockwise from true north, degrees, [0, 360)")
      .def_readonly("metres_per_pixel", &ccvpe::GeoPose::metres_per_pixel, "ground size of an aerial pixel there")
      .def("__repr__", [](const ccvpe::GeoPose& g) {
        return "GeoPose(lat=" + fmt(g.lat) + ", lon=" + fmt(g.lon) + ", heading_true_deg=" + fmt(g.heading_true_deg) +
               ")";
      });

  py::class_<Uncertainty>(m, "Uncertainty", "Spread of the probability map around the arg-max cell.")
      .def_readonly("cov_xy_m2", &Uncertainty::cov_xy_m2,
                    "2 x 2 second moments around the cell, square metres, image axes x right, y down")
      .def_readonly("radius95_m", &Uncertainty::radius95_m, "radius around the cell holding 95% of the mass, metres");

  py::class_<Crop>(m, "Crop", "The window of the map the aerial image was cut from, map pixels.")
      .def_readonly("x", &Crop::x)
      .def_readonly("y", &Crop::y)
      .def_readonly("width", &Crop::width)
      .def_readonly("height", &Crop::height)
      .def_readonly("shifted", &Crop::shifted, "moved to stay inside the map (the fix is off its centre)");

  py::class_<Hypothesis>(m, "Mode", "One hypothesis: a mode of the probability map (as `ccvpe estimate --top-k`).")
      .def_readonly("rank", &Hypothesis::rank, "1 = the arg-max")
      .def_readonly("row", &Hypothesis::row)
      .def_readonly("col", &Hypothesis::col)
      .def_readonly("u", &Hypothesis::u, "the cell's centre, aerial pixels")
      .def_readonly("v", &Hypothesis::v)
      .def_readonly("probability", &Hypothesis::probability, "heatmap value at the cell")
      .def_readonly("mass", &Hypothesis::mass, "probability within nms_radius_m, each cell counted for one mode")
      .def_readonly("heading_deg", &Hypothesis::heading_deg, "clockwise from aerial up, [0, 360)")
      .def_readonly("native_angle_deg", &Hypothesis::native_angle_deg)
      .def_readonly("u_refined", &Hypothesis::u_refined, "sub-cell position (refine=True), else None")
      .def_readonly("v_refined", &Hypothesis::v_refined)
      .def_readonly("geo", &Hypothesis::geo, "GeoPose with a geo-reference, else None")
      .def("__repr__", [](const Hypothesis& h) {
        return "Mode(rank=" + std::to_string(h.rank) + ", u=" + fmt(h.u) + ", v=" + fmt(h.v) +
               ", heading_deg=" + fmt(h.heading_deg) + ", probability=" + fmt(h.probability) + ")";
      });

  py::class_<Result>(m, "Estimate",
                     "The result of Model.estimate: the pose, its hypotheses and the maps it was read from.")
      .def_readonly("u", &Result::u, "the arg-max cell's centre in the aerial image, pixels (x right)")
      .def_readonly("v", &Result::v, "... (y down)")
      .def_readonly("heading_deg", &Result::heading_deg,
                    "heading of the ground image's centre, degrees clockwise from aerial up, [0, 360)")
      .def_readonly("native_angle_deg", &Result::native_angle_deg,
                    "atan2(sin, cos) of the orientation field at the cell, [0, 360)")
      .def_readonly("probability", &Result::probability, "heatmap value at the cell")
      .def_readonly("row", &Result::row, "arg-max cell of the 512 x 512 heatmap, row (down)")
      .def_readonly("col", &Result::col, "... column (right)")
      .def_readonly("confidence", &Result::confidence, "probability mass within confidence_radius_m of the cell")
      .def_readonly("confidence_radius_m", &Result::confidence_radius_m)
      .def_readonly("metres_per_cell", &Result::metres_per_cell,
                    "from the geo-reference where one is given, else the model family's")
      .def_readonly("uncertainty", &Result::uncertainty, "Uncertainty, or None for a degenerate map")
      .def_readonly("u_refined", &Result::u_refined, "sub-cell position of the arg-max (refine=True), else None")
      .def_readonly("v_refined", &Result::v_refined)
      .def_readonly("modes", &Result::modes, "list of Mode, at most top_k, highest first; modes[0] is the arg-max")
      .def_readonly("geo", &Result::geo, "GeoPose of (u, v, heading_deg) with a geo-reference, else None")
      .def_readonly("geo_reference", &Result::geo_reference, "the geo-reference in words, else None")
      .def_readonly("map_u", &Result::map_u, "with map=: the position in the map's pixels, else None")
      .def_readonly("map_v", &Result::map_v)
      .def_readonly("crop", &Result::crop, "with map=: the Crop of the map used as the aerial image, else None")
      .def_readonly("aerial_width", &Result::aerial_width, "size of the aerial image (or map crop), pixels")
      .def_readonly("aerial_height", &Result::aerial_height)
      .def_readonly("flags", &Result::flags,
                    "numerical hazards met: bits ZERO_NORM_MATCHING, TIED_MAXIMUM, SATURATED_HEATMAP; 0 normally")
      .def_readonly("warnings", &Result::warnings, "one line per hazard; empty normally")
      .def_readonly("logits", &Result::logits, "float32 (512, 512): the localisation logits before softmax")
      .def_readonly("heatmap", &Result::heatmap, "float32 (512, 512): softmax of the logits, sums to 1")
      .def_readonly("orientation", &Result::orientation, "float32 (512, 512, 2): cos, sin of the native angle")
      .def_readonly("scores", &Result::scores,
                    "with scores=True: six float32 (N, N, R) matching volumes, N = 8 ... 256; else []")
      .def(
          "to_dict", [](const Result& r) { return py::module_::import("json").attr("loads")(r.json); },
          "The `ccvpe estimate --json` object of this estimate, key for key and bit for bit, without the "
          "input file names (model, ground, aerial).")
      .def("__repr__", [](const Result& r) {
        return "Estimate(u=" + fmt(r.u) + ", v=" + fmt(r.v) + ", heading_deg=" + fmt(r.heading_deg) +
               ", probability=" + fmt(r.probability) + ", confidence=" + fmt(r.confidence) + ")";
      });

  py::class_<Encoding>(m, "AerialEncoding",
                       "An aerial image run through the aerial encoder once (Model.encode_aerial), for many ground "
                       "images: pass it to Model.estimate as `aerial`.")
      .def_readonly("width", &Encoding::width, "the aerial image's width, pixels")
      .def_readonly("height", &Encoding::height, "the aerial image's height, pixels");

  py::class_<ccvpe::Model, std::shared_ptr<ccvpe::Model>>(
      m, "Model",
      "A converted CCVPE weight file (tools/ccvpe-convert). Immutable: one Model can serve several Python threads "
      "at once (the GIL is released while it computes).")
      .def(py::init([](const py::object& path, const py::object& cache_dir) {
             const std::string p = path_of(path, "Model");
             ccvpe::LoadOptions o;
             if (!cache_dir.is_none()) o.cache_dir = path_of(cache_dir, "Model cache_dir");
             py::gil_scoped_release unlocked;
             return std::make_shared<ccvpe::Model>(ccvpe::Model::load(p, o));
           }),
           py::arg("path"), py::arg("cache_dir") = py::none(),
           "Loads a .ccvpe file. Raises ccvpe.Error when it is missing or broken. cache_dir: a directory for the "
           "packed-weights cache (about 10x faster loads after the first; docs/performance.md), "
           "ccvpe.default_weight_cache_dir() for the CLI's")
      .def_property_readonly("family", [](const ccvpe::Model& md) { return md.config().family_name; },
                             "'vigor', 'kitti' or 'oxford'")
      .def_property_readonly(
          "ground_size", [](const ccvpe::Model& md) { return std::make_pair(md.config().ground_height, md.config().ground_width); },
          "(height, width) the ground image is resized to")
      .def_property_readonly("aerial_size", [](const ccvpe::Model& md) { return md.config().aerial_size; },
                             "side the aerial image is resized to (512)")
      .def_property_readonly("orientations", [](const ccvpe::Model& md) { return md.config().orientations; },
                             "orientation channels R")
      .def_property_readonly("circular", [](const ccvpe::Model& md) { return md.config().ground_circular; },
                             "circular ground padding (a 360 deg VIGOR model)")
      .def_property_readonly("metres_per_pixel", [](const ccvpe::Model& md) { return md.config().metres_per_pixel; },
                             "the family's ground size of a 512-grid cell, metres")
      .def(
          "heading_convention",
          [](const ccvpe::Model& md, double fov) {
            const ccvpe::HeadingConvention c = ccvpe::heading_convention_of(md.config(), fov);
            return std::make_pair(c.sign, c.offset_deg);
          },
          py::arg("fov") = 360.0,
          "(sign, offset_deg) of this model's maps, for Tracker.update: heading = sign * native angle + offset_deg "
          "(fov: the ground image's field of view, VIGOR)")
      .def("__repr__", [](const ccvpe::Model& md) { return "<ccvpe.Model " + md.config().family_name + ">"; })
      .def("estimate", &estimate, py::arg("ground"), py::arg("aerial") = py::none(), py::kw_only(),
           py::arg("order") = "rgb", py::arg("fov") = py::none(), py::arg("crop_fov") = py::none(),
           py::arg("heading_prior") = py::none(), py::arg("prior_halfwidth") = py::none(), py::arg("threads") = 1,
           py::arg("top_k") = 3, py::arg("nms_radius_m") = 5.0, py::arg("confidence_radius_m") = 3.0,
           py::arg("refine") = false, py::arg("scores") = false, py::arg("geo_tile") = py::none(),
           py::arg("world_file") = py::none(), py::arg("utm_zone") = py::none(), py::arg("map") = py::none(),
           py::arg("gnss") = py::none(), py::arg("map_crs") = py::none(), py::arg("enu_origin") = py::none(),
           py::arg("aerial_heading") = py::none(),
           R"(The pose of the ground image in the aerial image, as `ccvpe estimate` computes it.

ground, aerial: uint8 numpy arrays (or PIL images), RGB: (H, W) grey, (H, W, 3) RGB or
    (H, W, 4) RGBA (alpha dropped), any strides and size; or image file paths (str,
    os.PathLike), decoded by the library. The images are resized inside, Pillow-exact.
    aerial may also be an AerialEncoding from encode_aerial (same Model).
order: 'rgb' or 'bgr' (OpenCV arrays), for 3- and 4-channel arrays; files need none.
fov: VIGOR only: the ground image shows only this many degrees (1 .. 360).
crop_fov: VIGOR only: crop a panorama to its first F degrees (reference evaluation).
heading_prior, prior_halfwidth: known heading, degrees clockwise from aerial up, +- half-width
    (0 .. 180): the localisation looks only at orientations in that window.
aerial_heading: KITTI only: the expected heading, degrees clockwise from aerial up; the aerial
    image is turned so that it points east, as the model's training images (a model trained
    with an orientation prior needs it); every result stays in the original image's frame.
threads: threads for this one estimate (1 .. 256).
top_k, nms_radius_m: report up to top_k modes of the heatmap at least nms_radius_m apart.
confidence_radius_m: Estimate.confidence is the mass within this radius of the arg-max.
refine: sub-cell positions (u_refined, v_refined) by a quadratic fit of the log-probability.
scores: also return the six matching volumes (Estimate.scores).
geo_tile: the aerial image (or map) is a Web-Mercator tile: 'LAT,LON,ZOOM[,SCALE]' or a tuple.
world_file, utm_zone: the aerial image (or map) is a north-up UTM orthophoto with this world file
    (.pgw/.jgw/.tfw) in this zone ('32N').
map, gnss: instead of aerial, cut the aerial image from this map around the coarse fix
    gnss = (lat, lon), as `ccvpe estimate --map` does: an array or image path with geo_tile or
    world_file, or a path of any GDAL raster with a geotransform and a CRS (GeoTIFF, VRT,
    MBTiles...; map_crs: the CRS of one without, e.g. 'EPSG:28992').
enu_origin: the enu block's frame: a local tangent plane at (lat, lon[, h]) (default: UTM).

Pixel u right, v down in the aerial image; heading clockwise from aerial up.
Raises TypeError (dtype, argument types), ValueError (shapes, options), ccvpe.Error (files,
geo-references, options the model cannot serve). The GIL is released while it runs.)")
      .def("encode_aerial", &encode_aerial, py::arg("aerial"), py::kw_only(), py::arg("order") = "rgb",
           py::arg("threads") = 1,
           R"(Runs the aerial encoder once; estimate(ground, encoding) then runs only the ground encoder
and the decoders, for many ground images against one aerial image. aerial as for estimate.)");

  m.def("default_weight_cache_dir", &ccvpe::default_weight_cache_dir,
        "the CLI's packed-weights cache directory: $CCVPE_WEIGHT_CACHE, else $XDG_CACHE_HOME/ccvpe or "
        "~/.cache/ccvpe ('' = none)");
  m.def("tracker_option_names", &ccvpe::tracker_option_names,
        "The names Tracker takes as keyword arguments: the fields of ccvpe::TrackerOptions (tracking.hpp).");

  // A 3x3 covariance as a (3, 3) float64 array (a copy).
  const auto covariance_array = [](const std::array<double, 9>& c) {
    py::array_t<double> a({py::ssize_t{3}, py::ssize_t{3}});
    std::copy(c.begin(), c.end(), a.mutable_data());
    return a;
  };
  py::class_<ccvpe::Hypothesis>(m, "Hypothesis", "A mode of the tracker's particle cloud (Hypothesis, tracking.hpp).")
      .def_readonly("x", &ccvpe::Hypothesis::x, "weighted mean of its particles, metres, x right")
      .def_readonly("y", &ccvpe::Hypothesis::y, "... y down")
      .def_readonly("heading_deg", &ccvpe::Hypothesis::heading_deg, "circular mean, clockwise from up, [0, 360)")
      .def_readonly("weight", &ccvpe::Hypothesis::weight, "its share of the cloud's weight")
      .def_property_readonly(
          "covariance", [covariance_array](const ccvpe::Hypothesis& h) { return covariance_array(h.covariance); },
          "(3, 3) over (x m, y m, heading rad clockwise) about (x, y, heading_deg)")
      .def("__repr__", [](const ccvpe::Hypothesis& h) {
        return "Hypothesis(x=" + fmt(h.x) + ", y=" + fmt(h.y) + ", heading_deg=" + fmt(h.heading_deg) +
               ", weight=" + fmt(h.weight) + ")";
      });

  py::class_<ccvpe::TrackState>(m, "TrackState", "The tracker's estimate after its last update (TrackState, tracking.hpp).")
      .def_property_readonly(
          "covariance", [covariance_array](const ccvpe::TrackState& s) { return covariance_array(s.covariance); },
          "(3, 3) error covariance of (x, y, heading) over (x m, y m, heading rad clockwise) (tracking.hpp, Covariance)")
      .def_readonly("hypotheses", &ccvpe::TrackState::hypotheses, "the cloud's modes, heaviest first")
      .def_readonly("hypothesis", &ccvpe::TrackState::hypothesis,
                    "index in hypotheses of the estimate's own, -1 when it is not among them")
      .def_readonly("initialized", &ccvpe::TrackState::initialized, "False until the first map")
      .def_readonly("x", &ccvpe::TrackState::x, "the estimate (the particles' weighted geometric median), metres, x right")
      .def_readonly("y", &ccvpe::TrackState::y, "... y down")
      .def_readonly("heading_deg", &ccvpe::TrackState::heading_deg, "clockwise from up, [0, 360)")
      .def_readonly("mass", &ccvpe::TrackState::mass, "weight within estimate_radius_m of (x, y)")
      .def_readonly("std_m", &ccvpe::TrackState::std_m, "RMS distance of the particles from (x, y), metres")
      .def_readonly("heading_std_deg", &ccvpe::TrackState::heading_std_deg)
      .def_readonly("mean_x", &ccvpe::TrackState::mean_x)
      .def_readonly("mean_y", &ccvpe::TrackState::mean_y)
      .def_readonly("vx", &ccvpe::TrackState::vx, "mean velocity, m/s")
      .def_readonly("vy", &ccvpe::TrackState::vy)
      .def_readonly("effective_particles", &ccvpe::TrackState::effective_particles)
      .def_readonly("evidence", &ccvpe::TrackState::evidence, "the last map's mean likelihood ratio at the particles")
      .def_readonly("reinitialized", &ccvpe::TrackState::reinitialized)
      .def_readonly("injected", &ccvpe::TrackState::injected, "share of the particles the last map re-drew")
      .def_property_readonly("status", [](const ccvpe::TrackState& s) { return ccvpe::status_name(s.status); },
                             "'tracking', 'uncertain' or 'lost' (the rule: tracking.hpp, Status)")
      .def("__repr__", [](const ccvpe::TrackState& s) {
        return "TrackState(x=" + fmt(s.x) + ", y=" + fmt(s.y) + ", heading_deg=" + fmt(s.heading_deg) +
               ", std_m=" + fmt(s.std_m) + ", status='" + ccvpe::status_name(s.status) + "')";
      });

  py::class_<ccvpe::PoseTracker>(
      m, "Tracker",
      R"(Temporal filtering of per-frame maps along a traversal (ccvpe::PoseTracker, as `ccvpe track` runs it):
a particle filter over (x, y, heading) in a metric frame of your choosing (x right, y down, metres;
headings clockwise from up). One Tracker per sequence; not for several threads at once.)")
      .def(py::init([](const py::kwargs& kwargs) {
             try {
               return ccvpe::PoseTracker(tracker_options(kwargs));
             } catch (const ccvpe::Error& e) {  // a value out of its range
               throw py::value_error(std::string("Tracker: ") + e.what());
             }
           }),
           R"(Tracker(**options): any ccvpe::TrackerOptions field by name (tracker_option_names()), e.g.
Tracker(particles=2048, seed=7, motion='planar', recovery=False). ValueError names a bad option or value.)")
      .def(
          "predict",
          [](ccvpe::PoseTracker& t, double dt_s, const std::optional<std::array<double, 3>>& odometry) {
            if (odometry)
              t.predict(dt_s, ccvpe::Odometry{(*odometry)[0], (*odometry)[1], (*odometry)[2]});
            else
              t.predict(dt_s);
          },
          py::arg("dt_s"), py::arg("odometry") = py::none(),
          R"(Moves the particles dt_s seconds on (>= 0): by the motion model, or by odometry =
(forward_m, right_m, yaw_deg clockwise) in the previous frame's vehicle frame. Nothing before the first map.)")
      .def(
          "update",
          [](ccvpe::PoseTracker& t, const py::handle& heatmap, const py::handle& orientation, double x0, double y0,
             double cell_m, const std::array<double, 2>& convention) {
            const ccvpe::Tensor h = map_tensor(heatmap, "heatmap", 1), o = map_tensor(orientation, "orientation", 2);
            if (o.dim(0) != h.dim(0) || o.dim(1) != h.dim(1))
              throw py::value_error("orientation: shape (" + std::to_string(o.dim(0)) + ", " +
                                    std::to_string(o.dim(1)) + ", 2) does not match the heatmap's (" +
                                    std::to_string(h.dim(0)) + ", " + std::to_string(h.dim(1)) + ")");
            for (int64_t i = 0; i < o.size(); ++i)
              if (!std::isfinite(o[i]))
                throw py::value_error("orientation: element " + std::to_string(i / 2) + " (row " +
                                      std::to_string(i / 2 / o.dim(1)) + ", col " + std::to_string(i / 2 % o.dim(1)) +
                                      ") is not finite");
            t.update(h, o, ccvpe::GridPlacement{x0, y0, cell_m}, ccvpe::HeadingConvention{convention[0], convention[1]});
          },
          py::arg("heatmap"), py::arg("orientation"), py::kw_only(), py::arg("x0"), py::arg("y0"), py::arg("cell_m"),
          py::arg("convention"),
          R"(Weighs the particles by one frame's maps (the first map places them).

heatmap: (N, M) probabilities (Estimate.heatmap; NaN, inf and negatives count as 0).
orientation: (N, M, 2) cos, sin of the native angle (Estimate.orientation), finite.
x0, y0, cell_m: the top-left corner of cell (0, 0) in the filter's frame and the cells' side, metres
    (rows along +y, columns along +x).
convention: (sign, offset_deg): heading = sign * native angle + offset_deg (Model.heading_convention()).)")
      .def("update_fix", &ccvpe::PoseTracker::update_fix, py::arg("x_m"), py::arg("y_m"), py::arg("sigma_m"),
           "A GNSS fix in the filter's frame with its standard deviation per axis (a heavy-tailed weak "
           "measurement); sigma_m 0 means unknown and is ignored. ccvpe.Error for NaN or a negative sigma.")
      .def("state", &ccvpe::PoseTracker::state, "TrackState after the last update")
      .def_property_readonly("initialized", &ccvpe::PoseTracker::initialized)
      .def_property_readonly("particles", &particles_array,
                             "float64 (P, 8), a copy: x, y, vx, vy, heading_deg, yaw_rate_dps, accel, weight");

  py::class_<PyFrameReport>(m, "FrameReport", "One frame of a Localizer: the single-frame and filtered poses.")
      .def(
          "to_dict", [](const PyFrameReport& r) { return py::module_::import("json").attr("loads")(r.json); },
          "The POSES.jsonl object `ccvpe track` writes for this frame, key for key and bit for bit, without frame, "
          "line and ground.")
      .def_property_readonly("timestamp", [](const PyFrameReport& r) { return r.report.timestamp; })
      .def_property_readonly("aerial_reused", [](const PyFrameReport& r) { return r.report.aerial_reused; },
                             "the previous frame's aerial encoding was used (same crop)")
      .def_property_readonly("state", [](const PyFrameReport& r) { return r.report.filtered; },
                             "TrackState: the filter after this frame, in its metric frame")
      .def_property_readonly("status", [](const PyFrameReport& r) { return ccvpe::status_name(r.report.filtered.status); },
                             "'tracking', 'uncertain' or 'lost'")
      .def_property_readonly("lat", [](const PyFrameReport& r) { return r.report.filtered_pose.point.geo.lat; },
                             "the filtered pose, degrees WGS 84")
      .def_property_readonly("lon", [](const PyFrameReport& r) { return r.report.filtered_pose.point.geo.lon; })
      .def_property_readonly(
          "heading_true_deg", [](const PyFrameReport& r) { return r.report.filtered_pose.point.geo.heading_true_deg; },
          "the filtered heading, clockwise from true north")
      .def_property_readonly("estimate_s", [](const PyFrameReport& r) { return r.report.estimate_s; },
                             "wall time of the crop and the estimate, seconds")
      .def_property_readonly("filter_s", [](const PyFrameReport& r) { return r.report.filter_s; },
                             "wall time of the filter and the report, seconds")
      .def("__repr__", [](const PyFrameReport& r) {
        const ccvpe::GeoPose& g = r.report.filtered_pose.point.geo;
        return "FrameReport(lat=" + fmt(g.lat) + ", lon=" + fmt(g.lon) + ", heading_true_deg=" +
               fmt(g.heading_true_deg) + ", status='" + ccvpe::status_name(r.report.filtered.status) + "')";
      });

  py::class_<PyLocalizer>(
      m, "Localizer",
      R"(The vehicle loop of `ccvpe track` (ccvpe::Localizer): per frame, the aerial crop of a map around the
frame's GNSS fix, the estimate, the particle filter, and the poses in every frame. One per stream.)")
      .def(py::init(&make_localizer), py::arg("model"), py::arg("map"), py::kw_only(), py::arg("world_file") = py::none(),
           py::arg("utm_zone") = py::none(), py::arg("geo_tile") = py::none(), py::arg("map_crs") = py::none(),
           py::arg("enu_origin") = py::none(), py::arg("threads") = 1, py::arg("fix_sigma_m") = 5.0,
           py::arg("recrop_m") = 0.0, py::arg("confidence_radius_m") = 3.0, py::arg("fix_measurement") = true,
           py::arg("order") = "rgb", py::arg("align_aerial") = true,
           R"(Localizer(model, map, *, world_file=None, utm_zone=None, geo_tile=None, map_crs=None, enu_origin=None,
threads=1, fix_sigma_m=5.0, recrop_m=0.0, confidence_radius_m=3.0, fix_measurement=True, order='rgb',
align_aerial=True, **tracker_options): the options of `ccvpe track` with its defaults (align_aerial=False:
--north-up-crops). map: a path (an image with
world_file + utm_zone or geo_tile, or any GDAL raster) or an array with those. tracker_options: any
ccvpe::TrackerOptions field by name (tracker_option_names()).)")
      .def("step", &localizer_step, py::arg("ground"), py::arg("timestamp"), py::arg("lat"), py::arg("lon"),
           py::kw_only(), py::arg("fix_sigma_m") = py::none(), py::arg("odometry") = py::none(),
           py::arg("heading_prior") = py::none(), py::arg("prior_halfwidth") = py::none(),
           py::arg("truth") = py::none(), py::arg("order") = "rgb",
           R"(One frame: ground as for Model.estimate; timestamp in seconds (increasing); the coarse fix lat, lon.
fix_sigma_m: the fix's standard deviation (default: the Localizer's); odometry: (forward_m, right_m,
yaw_deg clockwise) since the previous frame; heading_prior, prior_halfwidth: a known heading, clockwise
from TRUE north, +- degrees; truth: (lat, lon[, heading_deg]) for the report's errors only.
A bad frame raises ccvpe.Error (or ValueError / TypeError) and leaves the Localizer as it was.)")
      .def_property_readonly("frames", [](const PyLocalizer& l) { return l.localizer->frames(); },
                             "frames accepted")
      .def_property_readonly("encodings", [](const PyLocalizer& l) { return l.localizer->encodings(); })
      .def_property_readonly("reused", [](const PyLocalizer& l) { return l.localizer->reused(); });

  m.def("read_image", &read_image, py::arg("path"),
        R"(The image file decoded as the library (and the CLI) decodes it: uint8 (H, W, 3), RGB. PNG, JPEG,
BMP, TIFF, WebP, PBM/PGM/PPM; grey and palette images expanded, alpha dropped, EXIF orientation
not applied (as PIL's Image.open(path).convert('RGB')). Raises ccvpe.Error naming the file when it
is missing, not an image, too large or corrupt.)");

  m.def("expected_tensors", &expected_tensors_of, py::arg("family"),
        R"(The tensors a weight file of the family ('vigor', 'kitti', 'oxford') holds, in file order: a list of
(name, shape, dtype) with dtype 'float32' (the library's table, ccvpe::expected_tensors).)");
  m.def("write_weight_file", &write_weight_file_from, py::arg("path"), py::arg("metadata"), py::arg("tensors"),
        py::arg("dtype") = "f32",
        R"(Writes a weight file (weights_format.md) atomically with the library's writer; returns its size in bytes.
metadata: (key, type, value) in file order, type 'int64', 'float64', 'string', 'int64[]' or 'float64[]';
tensors: (name, shape, data) in file order, data a buffer of little-endian float32 values; dtype 'f32' or
'f16' (rounded to nearest even). A NaN / Inf, or a value outside the float16 range, is a ValueError naming
the tensor and index; a file that cannot be written, a ccvpe.Error naming it.)");
  py::class_<ccvpe::UtmZone>(m, "UtmZone", "A hemisphere-qualified UTM zone.")
      .def(py::init(&utm_zone_of), py::arg("zone"), py::arg("northern"))
      .def_readonly("zone", &ccvpe::UtmZone::zone, "1 .. 60")
      .def_readonly("northern", &ccvpe::UtmZone::northern, "the hemisphere (southern: 10 000 km false northing)");
  py::class_<ccvpe::UtmLatLon>(m, "UtmLatLon", "A UTM point on WGS 84 (ccvpe::utm_reverse).")
      .def_readonly("lat", &ccvpe::UtmLatLon::lat, "latitude, degrees")
      .def_readonly("lon", &ccvpe::UtmLatLon::lon, "longitude, degrees, in [-180, 180]")
      .def_readonly("convergence_deg", &ccvpe::UtmLatLon::convergence_deg,
                    "bearing of grid north clockwise from true north: heading_true = heading_grid + this")
      .def_readonly("scale", &ccvpe::UtmLatLon::scale, "point scale: grid metres per ground metre");
  m.def("utm_reverse", &ccvpe::utm_reverse, py::arg("zone"), py::arg("easting"), py::arg("northing"),
        "UTM (easting with the 500 km false easting, northing with the 10 000 km false northing in the south) to\n"
        "WGS 84, with GeographicLib (exact to a few nanometres), also outside the zone's standard area.");
}

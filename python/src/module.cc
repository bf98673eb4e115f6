// flawforge's Python face: the compiled part of the `flawforge` package
// (flawforge._core), through pybind11.
//
// Conventions, the same everywhere:
//  - Images are numpy arrays of shape (H, W) or (H, W, 3); colour arrays are
//    RGB (flawforge works in OpenCV's BGR inside, so colour arrays are
//    reordered, which is a copy; grey arrays and every other result share the
//    C++ buffer with no copy). Normal maps are (x, y, z), never reordered.
//  - Work runs with the GIL released, so Python threads (and a DataLoader's
//    main process) go on meanwhile.
//  - A flawforge::Error becomes flawforge.Error, whose `what`, `where` and
//    `fix` attributes are the C++ error's; str() is the full text.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <filesystem>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/dataset/record.h"
#include "flawforge/image/io.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/pipeline/render.h"
#include "flawforge/ps/capture.h"
#include "flawforge/ps/integrate.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/ps/solver.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/scene.h"
#include "flawforge/util/error.h"
#include "flawforge/version.h"

namespace py = pybind11;
namespace fs = std::filesystem;

namespace flawforge::python {
namespace {

// ---------------------------------------------------------------- arrays

py::dtype DtypeOf(int depth) {
  switch (depth) {
    case CV_8U:
      return py::dtype::of<uint8_t>();
    case CV_16U:
      return py::dtype::of<uint16_t>();
    case CV_32S:
      return py::dtype::of<int32_t>();
    case CV_32F:
      return py::dtype::of<float>();
    case CV_64F:
      return py::dtype::of<double>();
    default:
      throw InternalError("no numpy type for OpenCV depth " + std::to_string(depth));
  }
}

// A numpy array over `m`'s pixels, no copy: the array keeps the cv::Mat (and
// so its reference-counted buffer) alive.
py::array Share(const cv::Mat& m) {
  if (m.empty()) return py::array(py::dtype::of<float>(), std::vector<py::ssize_t>{0, 0});
  auto owner = std::make_unique<cv::Mat>(m);
  const cv::Mat& kept = *owner;
  std::vector<py::ssize_t> shape = {kept.rows, kept.cols};
  std::vector<py::ssize_t> strides = {static_cast<py::ssize_t>(kept.step[0]),
                                      static_cast<py::ssize_t>(kept.elemSize())};
  if (kept.channels() > 1) {
    shape.push_back(kept.channels());
    strides.push_back(static_cast<py::ssize_t>(kept.elemSize1()));
  }
  void* data = kept.data;
  py::capsule capsule(owner.release(), [](void* p) { delete static_cast<cv::Mat*>(p); });
  return py::array(DtypeOf(kept.depth()), shape, strides, data, capsule);
}

// An image for Python: colour BGR(A) reordered to RGB, grey shared.
py::array ImageToPython(const cv::Mat& m) {
  if (m.channels() != 3) return Share(m);
  cv::Mat rgb;
  cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
  return Share(rgb);
}

// A cv::Mat header over a numpy array (H, W) or (H, W, C) of the array's own
// type, no copy (the array must outlive it); colour converted RGB -> BGR.
// `what` names the argument in errors.
cv::Mat ImageFromPython(const py::array& array, const std::string& what, bool rgb_to_bgr = true) {
  const py::buffer_info info = array.request();
  if (info.ndim != 2 && info.ndim != 3) {
    throw Error(what + " must be an array of shape (H, W) or (H, W, C); it has " +
                    std::to_string(info.ndim) + " dimension(s)",
                {}, "pass one image per array");
  }
  const int channels = info.ndim == 3 ? static_cast<int>(info.shape[2]) : 1;
  if (channels < 1 || channels > 4) {
    throw Error(what + " has " + std::to_string(channels) + " channels", {},
                "pass grey (H, W) or colour (H, W, 3) images");
  }
  int depth = -1;
  if (info.format == py::format_descriptor<float>::format()) depth = CV_32F;
  if (info.format == py::format_descriptor<uint16_t>::format()) depth = CV_16U;
  if (info.format == py::format_descriptor<uint8_t>::format()) depth = CV_8U;
  if (info.format == py::format_descriptor<double>::format()) depth = CV_64F;
  if (info.format == py::format_descriptor<bool>::format()) depth = CV_8U;
  if (depth < 0) {
    throw Error(what + " has numpy type '" + info.format + "'", {},
                "pass float32 (linear), uint16, uint8 or float64 arrays");
  }
  // Rows may be padded; within a row, pixels and channels must be packed.
  const auto elem = static_cast<py::ssize_t>(info.itemsize);
  const bool packed =
      info.strides[info.ndim - 1] == elem && (info.ndim == 2 || info.strides[1] == elem * channels);
  if (!packed || info.strides[0] < info.shape[1] * elem * channels) {
    throw InternalError("ImageFromPython needs C-contiguous pixels");
  }
  cv::Mat m(static_cast<int>(info.shape[0]), static_cast<int>(info.shape[1]),
            CV_MAKETYPE(depth, channels), info.ptr, static_cast<size_t>(info.strides[0]));
  if (channels == 3 && rgb_to_bgr) {
    cv::Mat bgr;
    cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
    return bgr;
  }
  return m;
}

// A C-contiguous view of any array (a copy only when it is not).
py::array Contiguous(const py::object& object) {
  return py::array::ensure(object, py::array::c_style);
}

// An N x 3 array of doubles as vectors.
std::vector<cv::Vec3d> Vec3s(const py::object& object, const std::string& what) {
  const auto array = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(object);
  if (!array || array.ndim() != 2 || array.shape(1) != 3) {
    throw Error(what + " must be an array of shape (N, 3)", {}, "give one (x, y, z) row per image");
  }
  std::vector<cv::Vec3d> out;
  for (py::ssize_t i = 0; i < array.shape(0); ++i)
    out.emplace_back(array.at(i, 0), array.at(i, 1), array.at(i, 2));
  return out;
}

py::object Json(const nlohmann::json& j) {
  return py::module_::import("json").attr("loads")(j.dump());
}

std::string PathOrText(const py::object& object) {
  return py::str(py::module_::import("os").attr("fspath")(object));
}

// The text of a recipe or scene given as a path or as YAML text, and the
// name it has in errors (relative paths in it resolve against that name's
// folder). A string naming no file is YAML text when it holds a newline or
// a colon; else it is a missing file.
struct Source {
  bool is_file = false;
  std::string path;  // the file, or base_dir/<text> for text
};

Source ResolveSource(const py::object& object, const std::optional<std::string>& base_dir,
                     const std::string& kind) {
  const std::string s = PathOrText(object);
  std::error_code ec;
  if (s.find('\n') == std::string::npos && fs::is_regular_file(s, ec)) return {true, s};
  if (s.find('\n') != std::string::npos || s.find(':') != std::string::npos) {
    const fs::path dir = base_dir ? fs::path(*base_dir) : fs::current_path();
    return {false, (dir / ("<" + kind + " text>")).string()};
  }
  throw Error("no such " + kind + " file", s,
              "give the path of a " + kind + " file, or its YAML text");
}

// ---------------------------------------------------------------- recipes

class PyRecipe {
 public:
  PyRecipe(const py::object& path_or_text, std::optional<std::string> base_dir,
           std::optional<int64_t> count, std::optional<uint64_t> seed)
      : base_dir_(std::move(base_dir)), count_(count), seed_(seed) {
    const Source source = ResolveSource(path_or_text, base_dir_, "recipe");
    source_ = PathOrText(path_or_text);
    recipe::Recipe r;
    if (source.is_file) {
      r = recipe::LoadRecipe(source.path);
    } else {
      r = recipe::ParseRecipe(source_, source.path, fs::path(source.path).parent_path().string());
    }
    if (count) {
      FF_CHECK_OPTION(*count >= 1 && *count <= 1'000'000'000, "count",
                      "use a count between 1 and 1e9");
      r.count = *count;
    }
    if (seed) r.seed = *seed;
    plan_ = std::make_shared<pipeline::Plan>(pipeline::BuildPlan(std::move(r)));
  }

  const recipe::Recipe& recipe() const { return plan_->recipe; }

  py::dict Validate() const {
    py::dict d;
    d["path"] = recipe().path;
    d["generator"] = recipe().generator;
    d["count"] = recipe().count;
    d["seed"] = recipe().seed;
    d["about"] = plan_->generator->Describe();
    std::vector<std::string> writers;
    for (const auto& w : plan_->writers) writers.push_back(w->name());
    d["writers"] = writers;
    d["patches"] = plan_->dataset.patches.enabled;
    d["patch_size"] = plan_->dataset.patches.size;
    return d;
  }

  std::string SplitOf(int64_t index) const {
    CheckIndex(index);
    return pipeline::SplitOf(recipe().seed, index, plan_->dataset.split);
  }

  std::vector<int64_t> Indices(const std::optional<std::string>& split) const {
    if (split && *split != "train" && *split != "val" && *split != "test") {
      throw Error("unknown split '" + *split + "'", {}, "use 'train', 'val', 'test' or None");
    }
    std::vector<int64_t> out;
    for (int64_t i = 0; i < recipe().count; ++i) {
      if (!split || pipeline::SplitOf(recipe().seed, i, plan_->dataset.split) == *split)
        out.push_back(i);
    }
    return out;
  }

  py::dict Sample(int64_t index, bool linear) const {
    CheckIndex(index);
    dataset::Sample sample;
    dataset::SampleRecord record;
    cv::Mat written, union_mask;
    {
      py::gil_scoped_release release;
      // As generate: one thread per sample, OpenCV's pool left out (set
      // once: setting it again rebuilds OpenCV's pool, about 8 ms a call).
      if (cv::getNumThreads() != 1) cv::setNumThreads(1);
      sample = plan_->generator->Generate(index);
      FF_CHECK_MSG(sample.index == index, "generator returned the wrong index");
      record = pipeline::DescribeSample(*plan_, sample);
      written = image::ToFixed(sample.image, sample.bit_depth, sample.encoding);
      union_mask = dataset::UnionMask(sample);
    }
    py::dict d;
    d["index"] = index;
    d["image"] = ImageToPython(written);
    if (linear) d["linear"] = ImageToPython(sample.image);
    d["mask"] = Share(union_mask);
    py::list masks;
    for (const cv::Mat& m : sample.masks) masks.append(Share(m));
    d["masks"] = masks;
    d["depth"] =
        sample.depth_um.empty() ? py::object(py::none()) : py::object(Share(sample.depth_um));
    py::dict layers;
    for (const dataset::Layer& layer : sample.layers)
      layers[layer.name.c_str()] = ImageToPython(layer.image);
    d["layers"] = layers;
    d["label"] = sample.defects.empty() ? "OK" : "NG";
    d["split"] = record.split;
    d["record"] = Json(dataset::ToJson(record));
    return d;
  }

  py::dict Generate(const py::object& out_dir, std::optional<int64_t> count,
                    std::optional<uint64_t> seed, int threads, std::pair<int, int> shard,
                    bool resume, const std::optional<py::function>& progress) const {
    pipeline::GenerateOptions o;
    o.recipe_path = recipe().path;
    o.output_dir = PathOrText(out_dir);
    o.count = count;
    o.seed = seed;
    o.threads = threads;
    o.shard_index = shard.first;
    o.shard_count = shard.second;
    o.resume = resume;
    o.progress = false;
    if (progress) {
      const py::function callback = *progress;
      o.on_progress = [callback](int64_t done, int64_t total) {
        py::gil_scoped_acquire acquire;
        callback(done, total);
      };
    }
    pipeline::GenerateResult r;
    {
      py::gil_scoped_release release;
      r = pipeline::RunGenerate(o, recipe());
    }
    py::dict d;
    d["generated"] = r.generated;
    d["reused"] = r.reused;
    d["total"] = r.total;
    d["already_complete"] = r.already_complete;
    return d;
  }

  py::tuple GetState() const { return py::make_tuple(source_, base_dir_, count_, seed_); }

 private:
  void CheckIndex(int64_t index) const {
    if (index < 0 || index >= recipe().count) {
      throw py::index_error("sample index " + std::to_string(index) + " is outside 0.." +
                            std::to_string(recipe().count - 1));
    }
  }

  std::string source_;
  std::optional<std::string> base_dir_;
  std::optional<int64_t> count_;
  std::optional<uint64_t> seed_;
  std::shared_ptr<pipeline::Plan> plan_;
};

// ---------------------------------------------------------------- render

render::SceneOptions LoadSceneFrom(const py::object& scene,
                                   const std::optional<std::string>& base_dir) {
  const Source source = ResolveSource(scene, base_dir, "scene");
  if (source.is_file) return render::LoadScene(source.path);
  return render::ParseScene(recipe::Dict::Parse(PathOrText(scene), source.path));
}

py::dict Render(const py::object& scene, int threads, const std::optional<std::string>& base_dir) {
  render::SceneOptions options = LoadSceneFrom(scene, base_dir);
  pipeline::SceneImages s;
  {
    py::gil_scoped_release release;
    s = pipeline::RenderSceneImages(std::move(options), threads);
  }
  py::dict d;
  py::list linear, digital;
  for (const cv::Mat& m : s.linear) linear.append(ImageToPython(m));
  for (const cv::Mat& m : s.digital) digital.append(ImageToPython(m));
  d["images"] = linear;
  d["digital"] = digital;
  d["mask"] = Share(s.aov.mask);
  d["normal"] = Share(s.aov.normal_camera);
  d["depth_mm"] = Share(s.aov.depth_mm);
  d["position_mm"] = Share(s.aov.position_mm);
  d["albedo"] = ImageToPython(s.albedo);
  d["defect_depth_um"] = Share(s.aov.defect_depth_um);
  d["defect_mask"] = Share(s.defect_mask);
  d["defect_id"] = Share(s.defect_id);
  d["defects"] = Json(s.defects);
  d["lights"] = Json(s.lights);
  if (!s.light_directions_camera.empty()) {
    py::array_t<double> dirs(
        {static_cast<py::ssize_t>(s.light_directions_camera.size()), py::ssize_t{3}});
    py::array_t<double> power(
        {static_cast<py::ssize_t>(s.light_intensities.size()), py::ssize_t{3}});
    for (size_t k = 0; k < s.light_directions_camera.size(); ++k) {
      for (int c = 0; c < 3; ++c) {
        dirs.mutable_at(k, c) = s.light_directions_camera[k][c];
        power.mutable_at(k, c) = s.light_intensities[k][c];
      }
    }
    d["light_directions"] = dirs;
    d["light_intensities"] = power;
  } else {
    d["light_directions"] = py::none();
    d["light_intensities"] = py::none();
  }
  return d;
}

// ---------------------------------------------------------------- ps

// The images of a capture: a sequence of (H, W[, 3]) arrays or one
// (N, H, W[, 3]) array, float (linear) or uint16 (codes, full scale 1).
// `keep` holds the arrays the returned headers point into.
std::vector<cv::Mat> CaptureImages(const py::object& images, std::vector<py::array>* keep,
                                   double* scale) {
  std::vector<py::object> items;
  if (py::isinstance<py::array>(images)) {
    const auto all = py::cast<py::array>(images);
    if (all.ndim() != 3 && all.ndim() != 4) {
      throw Error("images as one array must have shape (N, H, W) or (N, H, W, 3); it has " +
                      std::to_string(all.ndim()) + " dimension(s)",
                  {}, "stack one image per light along the first axis, or pass a list");
    }
    for (py::ssize_t i = 0; i < all.shape(0); ++i) items.emplace_back(all[py::int_(i)]);
  } else if (py::isinstance<py::sequence>(images) && !py::isinstance<py::str>(images)) {
    for (const auto& item : py::cast<py::sequence>(images))
      items.push_back(py::reinterpret_borrow<py::object>(item));
  } else {
    throw Error("images must be a list of (H, W[, 3]) arrays or one (N, H, W[, 3]) array", {},
                "pass one image per light");
  }
  std::vector<cv::Mat> out;
  bool any_u16 = false, any_float = false;
  for (size_t k = 0; k < items.size(); ++k) {
    py::array a = Contiguous(items[k]);
    const std::string what = "images[" + std::to_string(k) + "]";
    // The solvers read float32 or uint16 as they are; 8-bit codes become
    // [0, 1] floats and float64 float32 (copies).
    if (a.dtype().is(py::dtype::of<uint8_t>())) {
      const py::module_ np = py::module_::import("numpy");
      a = Contiguous(np.attr("divide")(a, np.attr("float32")(255), py::arg("dtype") = "float32"));
    } else if (a.dtype().is(py::dtype::of<double>())) {
      a = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(a);
    }
    keep->push_back(a);
    cv::Mat m = ImageFromPython(a, what);
    (m.depth() == CV_16U ? any_u16 : any_float) = true;
    out.push_back(m);
  }
  if (any_u16 && any_float) {
    throw Error("images mix uint16 codes and float values", {},
                "pass every image as float32 (linear) or every one as uint16");
  }
  *scale = any_u16 ? 1.0 / 65535.0 : 1.0;
  return out;
}

py::dict SolvePs(const py::object& images, const py::object& lights, const std::string& solver,
                 const py::object& material, const py::object& mask, const py::object& intensities,
                 double dark_fraction, double bright_fraction, int refine_iterations,
                 bool color_albedo, int threads) {
  std::vector<py::array> keep;
  ps::Capture capture;
  capture.images = CaptureImages(images, &keep, &capture.image_scale);
  capture.light_directions = Vec3s(lights, "lights");
  if (intensities.is_none()) {
    capture.light_intensities.assign(capture.images.size(), cv::Vec3d(1, 1, 1));
  } else {
    capture.light_intensities = Vec3s(intensities, "intensities");
  }
  py::array mask_array;
  if (!mask.is_none()) {
    mask_array = Contiguous(py::module_::import("numpy").attr("asarray")(mask, "uint8"));
    capture.mask = ImageFromPython(mask_array, "mask");
  }
  ps::SolverOptions o;
  o.solver = solver;
  o.dark_fraction = dark_fraction;
  o.bright_fraction = bright_fraction;
  o.refine_iterations = refine_iterations;
  o.color_albedo = color_albedo;
  o.threads = threads;
  if (!material.is_none()) {
    o.material = std::make_shared<const render::Material>(ps::LoadPsMaterial(PathOrText(material)));
  }
  o.Check();
  ps::SolverResult r;
  {
    py::gil_scoped_release release;
    ps::CheckCapture(capture);
    r = ps::Solve(capture, o);
  }
  py::dict d;
  d["normal"] = Share(r.normal);
  d["albedo"] = ImageToPython(r.albedo);
  d["residual"] = Share(r.residual);
  d["confidence"] = Share(r.confidence);
  d["valid"] = Share(r.valid);
  return d;
}

py::array Integrate(const py::object& normals, const std::string& method, const py::object& mask,
                    double pixel_size_um, double min_normal_z) {
  const py::array n =
      py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(normals);
  if (!n || n.ndim() != 3 || n.shape(2) != 3) {
    throw Error("normals must be a float array of shape (H, W, 3) holding (x, y, z)", {},
                "pass the 'normal' of flawforge.ps.solve or flawforge.render");
  }
  const cv::Mat normal = ImageFromPython(n, "normals", /*rgb_to_bgr=*/false);
  py::array mask_array;
  cv::Mat mask_mat;
  if (!mask.is_none()) {
    mask_array = Contiguous(py::module_::import("numpy").attr("asarray")(mask, "uint8"));
    mask_mat = ImageFromPython(mask_array, "mask");
    if (mask_mat.size() != normal.size() || mask_mat.channels() != 1) {
      throw Error("mask must be an (H, W) array of the normals' size", {},
                  "pass the capture's mask");
    }
  }
  ps::IntegrateOptions o;
  o.method = method;
  o.pixel_size_um = pixel_size_um;
  o.min_normal_z = min_normal_z;
  o.Check();
  cv::Mat height;
  {
    py::gil_scoped_release release;
    height = ps::HeightFromNormals(normal, mask_mat, o);
  }
  return Share(height);
}

py::dict ReadCapture(const py::object& path) {
  ps::Capture c;
  {
    const std::string p = PathOrText(path);
    py::gil_scoped_release release;
    c = ps::ReadCapture(p);
  }
  py::list images;
  for (const cv::Mat& m : c.images) images.append(ImageToPython(m));
  py::array_t<double> dirs({static_cast<py::ssize_t>(c.light_directions.size()), py::ssize_t{3}});
  py::array_t<double> power({static_cast<py::ssize_t>(c.light_intensities.size()), py::ssize_t{3}});
  for (size_t k = 0; k < c.light_directions.size(); ++k) {
    for (int i = 0; i < 3; ++i) {
      dirs.mutable_at(k, i) = c.light_directions[k][i];
      power.mutable_at(k, i) = c.light_intensities[k][i];
    }
  }
  py::dict d;
  d["images"] = images;
  d["image_scale"] = c.image_scale;
  d["lights"] = dirs;
  d["intensities"] = power;
  d["mask"] = c.mask.empty() ? py::object(py::none()) : py::object(Share(c.mask));
  return d;
}

py::array ReadImage(const py::object& path) {
  const std::string p = PathOrText(path);
  cv::Mat m;
  {
    py::gil_scoped_release release;
    m = image::Read(p);
  }
  return ImageToPython(m);
}

}  // namespace
}  // namespace flawforge::python

PYBIND11_MODULE(_core, m) {
  using flawforge::python::PyRecipe;
  namespace fp = flawforge::python;
  m.doc() = "flawforge's compiled core; use the flawforge package.";
  m.attr("__version__") = FLAWFORGE_VERSION;

  static py::exception<flawforge::Error> error(m, "Error");
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const flawforge::Error& e) {
      py::object instance = py::handle(error.ptr())(e.Format());
      instance.attr("what") = e.what_text();
      instance.attr("where") = e.where();
      instance.attr("fix") = e.fix();
      instance.attr("field") = e.field();
      PyErr_SetObject(error.ptr(), instance.ptr());
    }
  });

  py::class_<PyRecipe>(m, "Recipe")
      .def(py::init<const py::object&, std::optional<std::string>, std::optional<int64_t>,
                    std::optional<uint64_t>>(),
           py::arg("path_or_text"), py::kw_only(), py::arg("base_dir") = py::none(),
           py::arg("count") = py::none(), py::arg("seed") = py::none())
      .def_property_readonly("path", [](const PyRecipe& r) { return r.recipe().path; })
      .def_property_readonly("text", [](const PyRecipe& r) { return r.recipe().text; })
      .def_property_readonly("sha256", [](const PyRecipe& r) { return r.recipe().sha256; })
      .def_property_readonly("generator", [](const PyRecipe& r) { return r.recipe().generator; })
      .def_property_readonly("count", [](const PyRecipe& r) { return r.recipe().count; })
      .def_property_readonly("seed", [](const PyRecipe& r) { return r.recipe().seed; })
      .def("__len__", [](const PyRecipe& r) { return r.recipe().count; })
      .def("validate", &PyRecipe::Validate)
      .def("split_of", &PyRecipe::SplitOf, py::arg("index"))
      .def("indices", &PyRecipe::Indices, py::arg("split") = py::none())
      .def("sample", &PyRecipe::Sample, py::arg("index"), py::kw_only(), py::arg("linear") = false)
      .def("generate", &PyRecipe::Generate, py::arg("out_dir"), py::kw_only(),
           py::arg("count") = py::none(), py::arg("seed") = py::none(), py::arg("threads") = 0,
           py::arg("shard") = std::pair<int, int>(0, 1), py::arg("resume") = false,
           py::arg("progress") = py::none())
      .def(py::pickle([](const PyRecipe& r) { return r.GetState(); },
                      [](const py::tuple& t) {
                        return PyRecipe(py::object(t[0]), t[1].cast<std::optional<std::string>>(),
                                        t[2].cast<std::optional<int64_t>>(),
                                        t[3].cast<std::optional<uint64_t>>());
                      }));

  m.def("read_image", &fp::ReadImage, py::arg("path"));
  m.def("render", &fp::Render, py::arg("scene"), py::kw_only(), py::arg("threads") = -1,
        py::arg("base_dir") = py::none());

  py::module_ ps = m.def_submodule("ps", "photometric stereo");
  const flawforge::ps::SolverOptions defaults;
  ps.def("solve", &fp::SolvePs, py::arg("images"), py::arg("lights"), py::kw_only(),
         py::arg("solver") = "robust", py::arg("material") = py::none(),
         py::arg("mask") = py::none(), py::arg("intensities") = py::none(),
         py::arg("dark_fraction") = defaults.dark_fraction,
         py::arg("bright_fraction") = defaults.bright_fraction,
         py::arg("refine_iterations") = defaults.refine_iterations,
         py::arg("color_albedo") = defaults.color_albedo, py::arg("threads") = 0);
  ps.def("integrate", &fp::Integrate, py::arg("normals"), py::kw_only(),
         py::arg("method") = "poisson", py::arg("mask") = py::none(),
         py::arg("pixel_size_um") = 0.0,
         py::arg("min_normal_z") = flawforge::ps::IntegrateOptions{}.min_normal_z);
  ps.def("read_capture", &fp::ReadCapture, py::arg("path"));
}

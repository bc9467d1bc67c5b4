// SPDX-License-Identifier: MIT
// The Python module `skinffd` (pybind11, numpy): load a rig and evaluate
// batches of poses into numpy arrays; fit an example set with the command
// line's options and read the report as a dict. See bindings/README.md.
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#if defined(_OPENMP)
#include <omp.h>
#endif

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "fitter/cli/cli_common.h"
#include "fitter/cli/fit_command.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"
#include "runtime/vertex_order.h"

namespace py = pybind11;
namespace sr = skinffd::runtime;

namespace {

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

// A pose array as float32: an array or anything numpy.asarray takes (nested
// lists); any real dtype (floats, integers) converts; a complex, bool or
// object array is refused rather than silently cast. A copy that cannot be
// made raises numpy's error (MemoryError), never a null array.
FloatArray AsFloats(const py::object& value, const char* what) {
  const py::array a = py::isinstance<py::array>(value)
                          ? value.cast<py::array>()
                          : py::module_::import("numpy").attr("asarray")(value).cast<py::array>();
  const char kind = a.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw py::value_error(std::string(what) + ": dtype " + py::str(a.dtype()).cast<std::string>() +
                          " is not a real number type (float or integer)");
  return FloatArray(a);  // the converting constructor throws error_already_set on failure
}

std::optional<FloatArray> AsFloats(const py::object& value, const char* what, bool optional) {
  if (optional && value.is_none()) return std::nullopt;
  return AsFloats(value, what);
}

std::string ShapeText(const FloatArray& a) {
  std::string out = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) out += (i ? ", " : "") + std::to_string(a.shape(i));
  return out + (a.ndim() == 1 ? ",)" : ")");
}

// A path as Python gives one: str, bytes or os.PathLike (os.fspath).
std::string PathText(const py::object& path) {
  const py::object text = py::module_::import("os").attr("fsdecode")(path);
  return text.cast<std::string>();
}

[[noreturn]] void ThrowFileNotFound(const std::string& message) {
  PyErr_SetString(PyExc_FileNotFoundError, message.c_str());
  throw py::error_already_set();
}

py::object JsonToPython(const std::string& json) {
  if (json.empty()) return py::none();
  return py::module_::import("json").attr("loads")(json);
}

// A rig file and its Deformer (immutable, shared). Each evaluate call runs
// its own Evaluator (the per-frame workspace) with the GIL released, so
// threads may evaluate one Rig at once.
class PyRig {
 public:
  // order_vertices: the vertices sorted by the drivers that move them
  // (runtime/vertex_order.h); the rig's vertex arrays and outputs are then
  // in that order, vertex_order() giving each one's index in the file.
  PyRig(skinffd::formats::RigFile file, bool half_deltas, bool order_vertices) : file_(std::move(file)) {
    const sr::DeformerOptions options{half_deltas ? sr::DeltaPrecision::kHalf : sr::DeltaPrecision::kFloat};
    sr::Rig rig = file_.rig();
    if (order_vertices) {
      ordered_triangles_ = file_.extras().triangles;
      skinffd::Status s = sr::ReorderVerticesByDrivers(rig, &order_, &ordered_);
      if (s.ok()) s = sr::RemapIndices(order_, ordered_triangles_);
      if (!s.ok()) throw py::value_error(s.message());
      rig = ordered_.view();
    }
    if (skinffd::Status s = sr::Deformer::Create(rig, &deformer_, options); !s.ok())
      throw py::value_error(s.message());
  }

  static std::unique_ptr<PyRig> Load(const py::object& path_object, bool half_deltas, bool order_vertices) {
    const std::string path = PathText(path_object);
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) ThrowFileNotFound(path + ": no such file");
    if (std::filesystem::is_directory(path, ec)) {
      PyErr_SetString(PyExc_IsADirectoryError, (path + ": is a directory").c_str());
      throw py::error_already_set();
    }
    skinffd::formats::RigFile file;
    if (skinffd::Status s = skinffd::formats::RigFile::Load(path, &file); !s.ok()) throw py::value_error(s.message());
    return std::make_unique<PyRig>(std::move(file), half_deltas, order_vertices);
  }

  // `data`: bytes, or an object with the buffer protocol (bytearray,
  // memoryview, a numpy array); not an int (bytes(5) is five zero bytes).
  static std::unique_ptr<PyRig> FromBytes(const py::object& data, bool half_deltas, bool order_vertices) {
    if (!py::isinstance<py::bytes>(data) && !PyObject_CheckBuffer(data.ptr()))
      throw py::type_error("from_bytes: expected bytes, bytearray or memoryview, not " +
                           py::str(py::type::of(data).attr("__name__")).cast<std::string>());
    const py::bytes bytes = py::isinstance<py::bytes>(data) ? data.cast<py::bytes>()
                                                             : py::module_::import("builtins").attr("bytes")(data).cast<py::bytes>();
    const std::string_view view = bytes;
    skinffd::formats::RigFile file;
    if (skinffd::Status s = skinffd::formats::RigFile::LoadFromMemory(
            std::span<const std::byte>(reinterpret_cast<const std::byte*>(view.data()), view.size()), &file);
        !s.ok())
      throw py::value_error(s.message());
    return std::make_unique<PyRig>(std::move(file), half_deltas, order_vertices);
  }

  bool half_deltas() const { return deformer_->delta_precision() == sr::DeltaPrecision::kHalf; }

  // The rig as loaded: the file's, or its vertices ordered.
  const sr::Rig& rig() const { return deformer_->rig(); }
  const skinffd::formats::RigFile& file() const { return file_; }
  const std::vector<uint32_t>& triangles() const {
    return order_.empty() ? file_.extras().triangles : ordered_triangles_;
  }
  const std::vector<uint32_t>& vertex_order() const { return order_; }  // empty: the file's order

  // Poses (..., J, width) -> positions (..., V, 3) [and normals].
  py::object Evaluate(const FloatArray& rotations, const std::optional<FloatArray>& translations, bool normals,
                      bool quaternions) {
    const uint32_t J = rig().skeleton.joint_count, V = rig().vertex_count;
    const py::ssize_t width = quaternions ? 4 : 3;
    const char* what = quaternions ? "rotations" : "euler";
    if (rotations.ndim() < 2 || rotations.shape(rotations.ndim() - 1) != width ||
        rotations.shape(rotations.ndim() - 2) != py::ssize_t(J)) {
      const bool other_width = rotations.ndim() >= 2 && rotations.shape(rotations.ndim() - 1) == (quaternions ? 3 : 4);
      throw py::value_error(std::string(what) + " has shape " + ShapeText(rotations) + "; it must be (..., " +
                            std::to_string(J) + ", " + std::to_string(width) + ") for this rig's " + std::to_string(J) +
                            " joints" +
                            (other_width ? (quaternions ? " (Euler angles: use evaluate)" : " (quaternions: use evaluate_quaternion)")
                                         : ""));
    }
    const py::ssize_t batch_dims = rotations.ndim() - 2;
    py::ssize_t poses = 1;
    std::vector<py::ssize_t> shape;
    for (py::ssize_t i = 0; i < batch_dims; ++i) poses *= rotations.shape(i), shape.push_back(rotations.shape(i));
    if (translations) {
      bool same = translations->ndim() == rotations.ndim() && translations->shape(translations->ndim() - 1) == 3;
      for (py::ssize_t i = 0; same && i + 1 < rotations.ndim(); ++i) same = translations->shape(i) == rotations.shape(i);
      if (!same) throw py::value_error("translations must have the shape of the rotations with 3 per joint");
    }
    if (normals && !deformer_->has_normals()) throw py::value_error("normals requested but the rig has none");
    shape.push_back(V);
    shape.push_back(3);
    FloatArray positions(shape);
    FloatArray out_normals = normals ? FloatArray(shape) : FloatArray();
    const float* rot = rotations.data();
    const float* tra = translations ? translations->data() : nullptr;
    float* pos = positions.mutable_data();
    float* nrm = normals ? out_normals.mutable_data() : nullptr;
    std::string error;
    {
      py::gil_scoped_release release;
      sr::Evaluator evaluator(*deformer_);
      for (py::ssize_t p = 0; p < poses && error.empty(); ++p) {
        sr::MeshOutput out;
        out.positions = {pos + p * 3 * size_t(V), 3 * size_t(V)};
        if (nrm != nullptr) out.normals = {nrm + p * 3 * size_t(V), 3 * size_t(V)};
        const std::span<const float> r(rot + p * width * J, size_t(width) * J);
        const std::span<const float> t = tra ? std::span<const float>(tra + p * 3 * J, 3 * size_t(J)) : std::span<const float>();
        skinffd::Status s;
        if (quaternions) {
          const sr::QuaternionPose pose{r, t};
          s = evaluator.Run(pose, out);
        } else {
          const sr::EulerPose pose{r, t};
          s = evaluator.Run(pose, out);
        }
        if (!s.ok()) {
          // The pose's index in the batch's own dimensions, e.g. [2, 5].
          std::string index;
          for (py::ssize_t i = batch_dims - 1, rest = p; i >= 0; --i) {
            index = std::to_string(rest % shape[size_t(i)]) + (index.empty() ? "" : ", ") + index;
            rest /= shape[size_t(i)];
          }
          error = (batch_dims == 0 ? "the pose: " : "pose [" + index + "]: ") + s.message();
        }
      }
    }
    if (!error.empty()) throw py::value_error(error);
    if (normals) return py::make_tuple(positions, out_normals);
    return positions;
  }

 private:
  skinffd::formats::RigFile file_;
  std::vector<uint32_t> order_;     // order_vertices: file index of each vertex
  sr::RigArrays ordered_;           // order_vertices: the rig in that order
  std::vector<uint32_t> ordered_triangles_;  // order_vertices: the file's triangles in that order
  std::unique_ptr<sr::Deformer> deformer_;
};

FloatArray CopyRows(std::span<const float> data, py::ssize_t width) {
  FloatArray a({py::ssize_t(data.size()) / width, width});
  std::memcpy(a.mutable_data(), data.data(), data.size() * sizeof(float));
  return a;
}

// A Python value as the command line's text: numbers as Python prints them;
// None is refused (leave the option out instead).
std::string FlagValue(const std::string& name, const py::handle& value) {
  if (value.is_none()) throw py::value_error(name + "=None: give a value, or leave the option out for its default");
  return py::str(value).cast<std::string>();
}

// Python's and numpy's booleans (numpy.bool_ is not a Python bool).
bool IsBool(const py::handle& value) {
  return py::isinstance<py::bool_>(value) || py::isinstance(value, py::module_::import("numpy").attr("bool_"));
}

py::object Fit(const py::object& examples_path, const py::object& output_path, const py::kwargs& options) {
  const std::string examples = PathText(examples_path), output = PathText(output_path);
  // The command line's state (--force, the last error) is the process's:
  // one fit at a time.
  static std::mutex fitting;
  py::gil_scoped_release wait;
  std::lock_guard<std::mutex> lock(fitting);
  py::gil_scoped_acquire hold;
  std::vector<std::string> args = {"skinffd", "fit", examples, "-o", output};
  // The program's own options, which the command line takes after the
  // command too: threads=N (OpenMP threads for this fit), force=True.
  int threads = 0;
  bool force = false;
  for (const auto& [key, value] : options) {
    const std::string name = key.cast<std::string>();
    if (name == "threads") {  // as the command line's --threads: 0 is all cores
      // Any integer type (numpy's too: operator.index), not a bool or float.
      PyObject* index = IsBool(value) ? nullptr : PyNumber_Index(value.ptr());
      if (index == nullptr) {
        PyErr_Clear();
        throw py::value_error("threads=" + py::repr(value).cast<std::string>() + ": not an integer");
      }
      const long long n = py::reinterpret_steal<py::int_>(index).cast<long long>();
      if (n < 0 || n > skinffd::cli::kMaxThreads)
        throw py::value_error("threads=" + std::to_string(n) + ": not in [0, " +
                              std::to_string(skinffd::cli::kMaxThreads) + "] (0: all cores)");
      threads = int(n);
      continue;
    }
    if (name == "force") {
      if (!IsBool(value)) throw py::value_error("force=" + py::repr(value).cast<std::string>() + ": not True or False");
      force = PyObject_IsTrue(value.ptr()) == 1;
      continue;
    }
    if (name == "help") throw py::value_error("help: not a fit option; help(skinffd.fit) lists them");
    std::string flag = "--" + name;
    for (char& c : flag)
      if (c == '_') c = '-';
    if (IsBool(value)) {
      if (PyObject_IsTrue(value.ptr()) == 1) args.push_back(flag);
    } else if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
      for (const py::handle item : value) args.push_back(flag), args.push_back(FlagValue(name, item));
    } else {
      args.push_back(flag);
      args.push_back(FlagValue(name, value));
    }
  }
  CLI::App app{"skinffd"};
  app.require_subcommand(1);
  std::function<int()> run;
  std::string report;
  skinffd::cli::AddFitCommand(app, &run, &report);
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  try {
    app.parse(int(argv.size()), argv.data());
  } catch (const CLI::ParseError& e) {
    skinffd::cli::ParseFailure(app, e);
    throw py::value_error(skinffd::cli::LastFailure());
  }
  int code = 0;
  {
    py::gil_scoped_release release;
    // Set for this fit, put back however it ends.
    struct Settings {
      bool force = skinffd::cli::ForceOverwrite();
#if defined(_OPENMP)
      int threads = omp_get_max_threads();
#endif
      ~Settings() {
        skinffd::cli::ForceOverwrite() = force;
#if defined(_OPENMP)
        omp_set_num_threads(threads);
#endif
      }
    } previous;
    skinffd::cli::ForceOverwrite() = force;
#if defined(_OPENMP)
    // As the command line: only threads that start are asked for (libgomp
    // ends the process when it cannot start one).
    skinffd::cli::UseThreads(threads);
#endif
    code = run();
  }
  if (code != 0) throw std::runtime_error(skinffd::cli::LastFailure());
  return JsonToPython(report);
}

}  // namespace

PYBIND11_MODULE(skinffd, m) {
  m.doc() = "skinffd: example-based skinning with FFD correctives; load and evaluate rigs, fit example sets";

  py::class_<PyRig>(m, "Rig", "A rig file loaded for evaluation (immutable)")
      .def(py::init(&PyRig::Load), py::arg("path"), py::arg("half_deltas") = false, py::arg("order_vertices") = false,
           "Load and validate a rig file; half_deltas stores the corrective deltas as binary16 halves (half the "
           "FFD's bytes a frame, each delta within 2^-11 of its float); order_vertices sorts the vertices by the "
           "drivers that move them (fewer corrective bytes a frame; every vertex array and output is then in that "
           "order, vertex_order giving each vertex's index in the file; the fit report's vertex indices stay the "
           "file's)")
      .def_static("from_bytes", &PyRig::FromBytes, py::arg("data"), py::arg("half_deltas") = false,
                  py::arg("order_vertices") = false, "Load a rig file's bytes (bytes, bytearray or memoryview)")
      .def_property_readonly("half_deltas", &PyRig::half_deltas)
      .def_property_readonly(
          "vertex_order",
          [](const PyRig& r) -> py::object {
            const std::vector<uint32_t>& o = r.vertex_order();
            if (o.empty()) return py::none();
            py::array_t<uint32_t> a(py::ssize_t(o.size()));
            std::memcpy(a.mutable_data(), o.data(), o.size() * sizeof(uint32_t));
            return a;
          },
          "With order_vertices: (V,) the file's index of each vertex (remap[order[i]] = i); else None")
      .def_property_readonly("vertex_count", [](const PyRig& r) { return r.rig().vertex_count; })
      .def_property_readonly("joint_count", [](const PyRig& r) { return r.rig().skeleton.joint_count; })
      .def_property_readonly("joint_names", [](const PyRig& r) { return r.file().extras().joint_names; })
      .def_property_readonly("parents",
                             [](const PyRig& r) {
                               const auto& p = r.rig().skeleton.parents;
                               return std::vector<int32_t>(p.begin(), p.end());
                             })
      .def_property_readonly("has_normals", [](const PyRig& r) { return !r.rig().rest_normals.empty(); })
      .def_property_readonly("rest_positions", [](const PyRig& r) { return CopyRows(r.rig().rest_positions, 3); },
                             "(V, 3) bind-space positions")
      .def_property_readonly("rest_rotations",
                             [](const PyRig& r) { return CopyRows(r.rig().skeleton.rest_rotations, 4); },
                             "(J, 4) local rest rotations, quaternions x, y, z, w")
      .def_property_readonly("rest_translations",
                             [](const PyRig& r) { return CopyRows(r.rig().skeleton.rest_translations, 3); },
                             "(J, 3) local rest translations")
      .def_property_readonly("triangles",
                             [](const PyRig& r) {
                               const auto& t = r.triangles();
                               py::array_t<uint32_t> a({py::ssize_t(t.size() / 3), py::ssize_t(3)});
                               std::memcpy(a.mutable_data(), t.data(), t.size() * sizeof(uint32_t));
                               return a;
                             })
      .def_property_readonly("drivers",
                             [](const PyRig& r) {
                               py::list out;
                               const sr::Rig& rig = r.rig();
                               for (const sr::Driver& d : rig.drivers) {
                                 py::dict e;
                                 e["joint"] = d.joint;
                                 e["coordinate"] = sr::DriverCoordinateName(d.coordinate, d.axis);
                                 e["model"] = sr::DriverModelName(d.model);
                                 e["lattice"] = d.lattice;
                                 std::vector<float> keys(rig.driver_keys.begin() + d.key_offset,
                                                         rig.driver_keys.begin() + d.key_offset + d.key_count);
                                 e["keys"] = keys;
                                 out.append(e);
                               }
                               return out;
                             })
      .def_property_readonly("report", [](const PyRig& r) { return JsonToPython(r.file().extras().report_json); },
                             "The fit report embedded in the file, as a dict (None if absent)")
      .def(
          "evaluate",
          [](PyRig& r, const py::object& euler, const py::object& translations, bool normals) {
            return r.Evaluate(AsFloats(euler, "euler"), AsFloats(translations, "translations", true), normals, false);
          },
          py::arg("euler"), py::arg("translations") = py::none(), py::arg("normals") = false,
          "Positions (..., V, 3) for poses (..., J, 3) of Euler angles in radians relative to rest (XYZ: R_rest "
          "Rz Ry Rx); optional local translations (..., J, 3); with normals=True, (positions, normals)")
      .def(
          "evaluate_quaternion",
          [](PyRig& r, const py::object& rotations, const py::object& translations, bool normals) {
            return r.Evaluate(AsFloats(rotations, "rotations"), AsFloats(translations, "translations", true), normals,
                              true);
          },
          py::arg("rotations"), py::arg("translations") = py::none(), py::arg("normals") = false,
          "As evaluate, for absolute local rotations (..., J, 4), unit quaternions x, y, z, w");

  // help(skinffd.fit) lists the options: the command's own help text.
  static const std::string fit_doc = [] {
    CLI::App app{"skinffd"};
    std::function<int()> run;
    const CLI::App* command = skinffd::cli::AddFitCommand(app, &run);
    return std::string(
               "Fit an example set and write the rig file, as `skinffd fit EXAMPLES -o OUTPUT`: each keyword is the "
               "command's option with '-' as '_' (lattice='2x8x2', ffd_model='table', refine=0, "
               "driver=['forearm:y'], compare=True), plus threads=N (0: all cores) and force=True. Paths may be str "
               "or os.PathLike. Returns the report as a dict. Options the command line checks (unknown, misspelt, "
               "malformed values) raise ValueError; what is found once the set is read (a --driver's joint, a "
               "failed fit) raises RuntimeError with the error line's message.\n\nThe command's options:\n") +
           command->help();
  }();
  m.def("fit", &Fit, py::arg("examples"), py::arg("output"), fit_doc.c_str());
}

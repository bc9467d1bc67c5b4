// SPDX-License-Identifier: MIT
// The Python module `skinffd` (pybind11, numpy): load a rig and evaluate
// batches of poses into numpy arrays; fit an example set with the command
// line's options and read the report as a dict. See bindings/README.md.
#include <cstring>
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

namespace py = pybind11;
namespace sr = skinffd::runtime;

namespace {

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

// A pose array as float32: any real dtype (floats, integers) converts; a
// complex, bool or object array is refused rather than silently cast.
FloatArray AsFloats(const py::array& a, const char* what) {
  const char kind = a.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw py::value_error(std::string(what) + ": dtype " + py::str(a.dtype()).cast<std::string>() +
                          " is not a real number type (float or integer)");
  return FloatArray::ensure(a);
}

std::optional<FloatArray> AsFloats(const std::optional<py::array>& a, const char* what) {
  if (!a) return std::nullopt;
  return AsFloats(*a, what);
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
  PyRig(skinffd::formats::RigFile file, bool half_deltas) : file_(std::move(file)) {
    const sr::DeformerOptions options{half_deltas ? sr::DeltaPrecision::kHalf : sr::DeltaPrecision::kFloat};
    if (skinffd::Status s = sr::Deformer::Create(file_.rig(), &deformer_, options); !s.ok())
      throw py::value_error(s.message());
  }

  static std::unique_ptr<PyRig> Load(const std::string& path, bool half_deltas) {
    skinffd::formats::RigFile file;
    if (skinffd::Status s = skinffd::formats::RigFile::Load(path, &file); !s.ok()) throw py::value_error(s.message());
    return std::make_unique<PyRig>(std::move(file), half_deltas);
  }

  // `data`: bytes, or anything bytes() takes (bytearray, memoryview).
  static std::unique_ptr<PyRig> FromBytes(const py::object& data, bool half_deltas) {
    const py::bytes bytes = py::isinstance<py::bytes>(data) ? data.cast<py::bytes>()
                                                             : py::module_::import("builtins").attr("bytes")(data).cast<py::bytes>();
    const std::string_view view = bytes;
    skinffd::formats::RigFile file;
    if (skinffd::Status s = skinffd::formats::RigFile::LoadFromMemory(
            std::span<const std::byte>(reinterpret_cast<const std::byte*>(view.data()), view.size()), &file);
        !s.ok())
      throw py::value_error(s.message());
    return std::make_unique<PyRig>(std::move(file), half_deltas);
  }

  bool half_deltas() const { return deformer_->delta_precision() == sr::DeltaPrecision::kHalf; }

  const sr::Rig& rig() const { return file_.rig(); }
  const skinffd::formats::RigFile& file() const { return file_; }

  // Poses (..., J, width) -> positions (..., V, 3) [and normals].
  py::object Evaluate(const FloatArray& rotations, const std::optional<FloatArray>& translations, bool normals,
                      bool quaternions) {
    const uint32_t J = rig().skeleton.joint_count, V = rig().vertex_count;
    const py::ssize_t width = quaternions ? 4 : 3;
    const char* what = quaternions ? "rotations" : "euler";
    if (rotations.ndim() < 2 || rotations.shape(rotations.ndim() - 1) != width ||
        rotations.shape(rotations.ndim() - 2) != py::ssize_t(J))
      throw py::value_error(std::string(what) + " must have shape (..., " + std::to_string(J) + ", " +
                            std::to_string(width) + ") for this rig's " + std::to_string(J) + " joints");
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
          if ((s = evaluator.Validate(pose, out)).ok()) evaluator.Run(pose, out);
        } else {
          const sr::EulerPose pose{r, t};
          if ((s = evaluator.Validate(pose, out)).ok()) evaluator.Run(pose, out);
        }
        if (!s.ok()) error = "pose " + std::to_string(p) + ": " + s.message();
      }
    }
    if (!error.empty()) throw py::value_error(error);
    if (normals) return py::make_tuple(positions, out_normals);
    return positions;
  }

 private:
  skinffd::formats::RigFile file_;
  std::unique_ptr<sr::Deformer> deformer_;
};

FloatArray CopyRows(std::span<const float> data, py::ssize_t width) {
  FloatArray a({py::ssize_t(data.size()) / width, width});
  std::memcpy(a.mutable_data(), data.data(), data.size() * sizeof(float));
  return a;
}

// A Python value as the command line's text: True -> a bare flag, numbers
// as Python prints them.
std::string FlagValue(const py::handle& value) { return py::str(value).cast<std::string>(); }

py::object Fit(const std::string& examples, const std::string& output, const py::kwargs& options) {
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
    if (name == "threads") {
      threads = value.cast<int>();
      if (threads < 1 || threads > skinffd::cli::kMaxThreads)
        throw py::value_error("threads=" + std::to_string(threads) + ": not in [1, " +
                              std::to_string(skinffd::cli::kMaxThreads) + "]");
      continue;
    }
    if (name == "force") {
      force = value.cast<bool>();
      continue;
    }
    if (name == "help") throw py::value_error("help: not a fit option; see help(skinffd.fit) or `skinffd fit --help`");
    std::string flag = "--" + name;
    for (char& c : flag)
      if (c == '_') c = '-';
    if (py::isinstance<py::bool_>(value)) {
      if (value.cast<bool>()) args.push_back(flag);
    } else if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
      for (const py::handle item : value) args.push_back(flag), args.push_back(FlagValue(item));
    } else {
      args.push_back(flag);
      args.push_back(FlagValue(value));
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
    if (threads > 0) omp_set_num_threads(threads);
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
      .def(py::init(&PyRig::Load), py::arg("path"), py::arg("half_deltas") = false,
           "Load and validate a rig file; half_deltas stores the corrective deltas as binary16 halves (half the "
           "FFD's bytes a frame, each delta within 2^-11 of its float)")
      .def_static("from_bytes", &PyRig::FromBytes, py::arg("data"), py::arg("half_deltas") = false,
                  "Load a rig file's bytes (bytes, bytearray or memoryview)")
      .def_property_readonly("half_deltas", &PyRig::half_deltas)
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
                               const auto& t = r.file().extras().triangles;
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
          [](PyRig& r, const py::array& euler, const std::optional<py::array>& translations, bool normals) {
            return r.Evaluate(AsFloats(euler, "euler"), AsFloats(translations, "translations"), normals, false);
          },
          py::arg("euler"), py::arg("translations") = py::none(), py::arg("normals") = false,
          "Positions (..., V, 3) for poses (..., J, 3) of Euler angles in radians relative to rest (XYZ: R_rest "
          "Rz Ry Rx); optional local translations (..., J, 3); with normals=True, (positions, normals)")
      .def(
          "evaluate_quaternion",
          [](PyRig& r, const py::array& rotations, const std::optional<py::array>& translations, bool normals) {
            return r.Evaluate(AsFloats(rotations, "rotations"), AsFloats(translations, "translations"), normals, true);
          },
          py::arg("rotations"), py::arg("translations") = py::none(), py::arg("normals") = false,
          "As evaluate, for absolute local rotations (..., J, 4), unit quaternions x, y, z, w");

  m.def("fit", &Fit, py::arg("examples"), py::arg("output"),
        "Fit an example set and write the rig file, as `skinffd fit EXAMPLES -o OUTPUT`: each keyword is the "
        "command's option with '-' as '_' (lattice='2x8x2', ffd_model='table', refine=0, driver=['forearm:y'], "
        "compare=True). Returns the report as a dict. Bad options raise ValueError, a failed fit RuntimeError.");
}

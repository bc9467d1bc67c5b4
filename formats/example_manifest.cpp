// SPDX-License-Identifier: MIT
#include "formats/example_manifest.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "formats/file_read.h"
#include "formats/gltf_skin.h"
#include "formats/json_text.h"
#include "formats/obj_mesh.h"
#include "runtime/rig.h"
#include "runtime/rig_math.h"

namespace skinffd::formats {

namespace {

using nlohmann::json;

constexpr std::string_view kFormat = "skinffd-examples";

// A manifest quaternion within this of unit length is normalised; further
// off, it is more likely a mistake (e.g. w first, or Euler angles) than rounding.
constexpr double kUnitQuaternionTolerance = 1e-3;

// Largest "examples" (and, separately, "holdout") list accepted.
constexpr size_t kMaxExamples = 100000;

// What the examples of one manifest share.
struct ManifestContext {
  std::filesystem::path folder;  // paths in the manifest are relative to it
  double radians_per_unit = 1;   // from "angle_unit"
  const RestModel* rest = nullptr;
  std::vector<std::string>* warnings = nullptr;  // the example meshes' (ExampleSet::warnings)
};

std::string Quoted(const std::string& s) { return "\"" + s + "\""; }

std::string Number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", v);
  return text;
}

// `out` gets the n numbers of `value`, which must be an array of n finite numbers.
Status ReadNumbers(const json& value, size_t n, const std::string& what, double* out) {
  const std::string expected =
      what + " must be an array of " + std::to_string(n) + " finite numbers";
  if (!value.is_array() || value.size() != n) return Status::Error(expected);
  for (size_t i = 0; i < n; ++i) {
    if (!value[i].is_number()) return Status::Error(expected);
    out[i] = value[i].get<double>();
    if (!std::isfinite(out[i])) return Status::Error(expected);
  }
  return Status::Ok();
}

// `out` gets object[key], which must be a string; `fallback` (if given) when absent.
Status ReadString(const json& object, const char* key, const char* fallback, std::string* out) {
  const auto it = object.find(key);
  if (it == object.end()) {
    if (fallback == nullptr) return Status::Error(Quoted(key) + " is missing");
    *out = fallback;
    return Status::Ok();
  }
  if (!it->is_string()) return Status::Error(Quoted(key) + " must be a string");
  *out = it->get<std::string>();
  return Status::Ok();
}

std::string LowercaseExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext;
}

// ------------------------------------------------------------------- poses

constexpr double kMaxPoseRadians = 1e6 * 3.14159265358979323846 / 180;

// Quaternion (x, y, z, w) from a manifest array; normalised, must be near unit.
Status ReadUnitQuaternion(const json& value, double* q) {
  SKINFFD_RETURN_IF_ERROR(ReadNumbers(value, 4, "\"rotation\"", q));
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (std::abs(norm - 1) > kUnitQuaternionTolerance)
    return Status::Error("\"rotation\" [x, y, z, w] is not a unit quaternion (length " +
                         std::to_string(norm) + ")");
  for (int i = 0; i < 4; ++i) q[i] /= norm;
  return Status::Ok();
}

// One joint's entry of a pose: {"euler": [...]} relative to rest, or
// {"rotation": [x, y, z, w]} absolute; either with optional "translation".
Status ReadJointPose(const json& spec, const RestJoint& joint, double radians_per_unit,
                     double* euler, double* translation) {
  if (!spec.is_object()) return Status::Error("must be an object");
  // Unknown keys are refused: a misspelt "euler" would silently leave the joint at rest.
  for (const auto& [key, value] : spec.items()) {
    if (key != "euler" && key != "rotation" && key != "translation")
      return Status::Error("unknown key " + Quoted(key) +
                           " (expected \"euler\" or \"rotation\", optional \"translation\")");
  }
  const bool has_euler = spec.contains("euler");
  if (has_euler && spec.contains("rotation"))
    return Status::Error("gives both \"euler\" and \"rotation\"");
  if (has_euler) {
    SKINFFD_RETURN_IF_ERROR(ReadNumbers(spec["euler"], 3, "\"euler\"", euler));
    for (int i = 0; i < 3; ++i) {
      euler[i] *= radians_per_unit;
      // Angles are read as floats by the runtime: beyond this they lose
      // whole degrees (and 1e300 degrees is infinite there).
      if (!(std::abs(euler[i]) <= kMaxPoseRadians))
        return Status::Error("\"euler\" angle " + Number(euler[i] / radians_per_unit) +
                             " is beyond +-1e6 degrees");
      // Each factor Rz(z) Ry(y) Rx(x) is periodic in its own angle, so 410
      // and 50 degrees are one pose: kept in (-180, 180], as the runtime's
      // driver values are, so whatever compares or averages poses' angles
      // (validation poses between examples, "one pose" checks) sees one.
      euler[i] = rigmath::WrapAngle(euler[i]);
    }
  } else if (spec.contains("rotation")) {
    double q[4], rest_inverse[4], relative[4];
    SKINFFD_RETURN_IF_ERROR(ReadUnitQuaternion(spec["rotation"], q));
    rigmath::QuatConjugate(joint.rotation.data(), rest_inverse);
    rigmath::QuatMultiply(rest_inverse, q, relative);  // q = q_rest * q_relative
    rigmath::EulerXyzFromQuat(relative, euler);
  }
  if (spec.contains("translation"))
  {
    SKINFFD_RETURN_IF_ERROR(ReadNumbers(spec["translation"], 3, "\"translation\"", translation));
    for (int i = 0; i < 3; ++i)
      if (!(std::abs(translation[i]) <= runtime::kMaxMagnitude))
        return Status::Error("\"translation\" " + Number(translation[i]) + " is beyond +-1e8");
  }
  return Status::Ok();
}

// A pose object (joint name -> entry); joints it leaves out keep their rest.
Status ReadPose(const json& pose, const ManifestContext& context, Pose* out) {
  const RestModel& rest = *context.rest;
  out->euler_rad.assign(3 * rest.joints.size(), 0.0);
  out->translations.resize(3 * rest.joints.size());
  for (size_t j = 0; j < rest.joints.size(); ++j)
    std::copy_n(rest.joints[j].translation.begin(), 3, out->translations.begin() + 3 * j);
  if (!pose.is_object()) return Status::Error("\"pose\" must be an object");

  std::vector<bool> given(rest.joints.size(), false);
  for (const auto& [name, spec] : pose.items()) {
    uint32_t joint;
    SKINFFD_RETURN_IF_ERROR(ResolveJointName(rest, name, &joint));
    if (given[joint])
      return Status::Error("joint " + Quoted(rest.joints[joint].name) + " is posed twice");
    given[joint] = true;
    SKINFFD_RETURN_IF_ERROR(ReadJointPose(spec, rest.joints[joint], context.radians_per_unit,
                                          &out->euler_rad[3 * joint], &out->translations[3 * joint])
                                .WithContext("joint " + Quoted(name)));
  }
  return Status::Ok();
}

// ------------------------------------------------------------------ meshes

Status ReadMeshPositions(const std::string& path, uint32_t vertex_count,
                         std::vector<double>* positions, std::vector<std::string>* warnings) {
  const std::string ext = LowercaseExtension(path);
  if (ext == ".obj") {
    SKINFFD_RETURN_IF_ERROR(ReadObjPositions(path, positions));
  } else if (ext == ".gltf" || ext == ".glb") {
    SKINFFD_RETURN_IF_ERROR(ReadGltfPositions(path, positions, vertex_count, warnings));
  } else {
    return Status::Error(path + ": unsupported mesh format (expected .obj, .gltf or .glb)");
  }
  if (positions->size() != 3 * static_cast<size_t>(vertex_count))
    return Status::Error(path + ": has " + std::to_string(positions->size() / 3) +
                         " vertices, the rest mesh has " + std::to_string(vertex_count));
  return Status::Ok();
}

// ---------------------------------------------------------------- examples

Status ReadExample(const json& entry, const ManifestContext& context, Example* out) {
  if (!entry.is_object()) return Status::Error("must be an object");
  SKINFFD_RETURN_IF_ERROR(ReadString(entry, "name", nullptr, &out->name));
  if (out->name.empty()) return Status::Error("\"name\" is empty");
  // Names become file names and terminal output: no control characters (a
  // NUL truncated the output path).
  for (unsigned char c : out->name)
    if (c < 0x20 || c == 0x7f)
      return Status::Error("\"name\" holds a control character (byte " + std::to_string(int(c)) + ")");
  const std::string where = "example " + Quoted(out->name);
  static const json kRestPose = json::object();
  const auto pose = entry.find("pose");
  SKINFFD_RETURN_IF_ERROR(
      ReadPose(pose == entry.end() ? kRestPose : *pose, context, &out->pose).WithContext(where));
  std::string mesh;
  SKINFFD_RETURN_IF_ERROR(ReadString(entry, "mesh", nullptr, &mesh).WithContext(where));
  out->mesh_path = (context.folder / mesh).string();
  return ReadMeshPositions(out->mesh_path, context.rest->vertex_count(), &out->positions, context.warnings)
      .WithContext(where);
}

// manifest[key] as examples; absent is allowed unless `required`.
Status ReadExampleList(const json& manifest, const char* key, bool required,
                       const ManifestContext& context, std::vector<Example>* out) {
  const auto list = manifest.find(key);
  if (list == manifest.end()) {
    return required ? Status::Error(Quoted(key) + " is missing") : Status::Ok();
  }
  if (!list->is_array()) return Status::Error(Quoted(key) + " must be an array");
  if (required && list->empty()) return Status::Error(Quoted(key) + " is empty");
  if (list->size() > kMaxExamples)
    return Status::Error(Quoted(key) + " has " + std::to_string(list->size()) +
                         " entries, more than the limit of " + std::to_string(kMaxExamples));
  out->resize(list->size());
  for (size_t i = 0; i < list->size(); ++i) {
    SKINFFD_RETURN_IF_ERROR(ReadExample((*list)[i], context, &(*out)[i])
                                .WithContext(std::string(key) + "[" + std::to_string(i) + "]"));
  }
  return Status::Ok();
}

Status CheckHeader(const json& manifest, double* radians_per_unit) {
  if (!manifest.is_object()) return Status::Error("the manifest must be a JSON object");
  std::string format;
  SKINFFD_RETURN_IF_ERROR(ReadString(manifest, "format", nullptr, &format));
  if (format != kFormat)
    return Status::Error("\"format\" is " + Quoted(format) + ", expected \"skinffd-examples\"");
  const auto version = manifest.find("version");
  if (version == manifest.end() || !version->is_number() || version->get<double>() != 1)
    return Status::Error("\"version\" must be 1 (the only version this reader knows)");
  std::string unit, order;
  SKINFFD_RETURN_IF_ERROR(ReadString(manifest, "angle_unit", "degree", &unit));
  if (unit == "degree") {
    *radians_per_unit = std::numbers::pi / 180;
  } else if (unit == "radian") {
    *radians_per_unit = 1;
  } else {
    return Status::Error("\"angle_unit\" is " + Quoted(unit) +
                         ", expected \"degree\" or \"radian\"");
  }
  SKINFFD_RETURN_IF_ERROR(ReadString(manifest, "rotation_order", "XYZ", &order));
  if (order != "XYZ")
    return Status::Error("\"rotation_order\" " + Quoted(order) +
                         " is not supported (only \"XYZ\")");
  return Status::Ok();
}

Status CheckUniqueNames(const ExampleSet& set) {
  std::set<std::string> names;
  for (const auto* list : {&set.examples, &set.holdout}) {
    for (const Example& example : *list) {
      if (!names.insert(example.name).second)
        return Status::Error("two examples are named " + Quoted(example.name));
    }
  }
  return Status::Ok();
}

// Errors here are not yet prefixed by the manifest path.
Status ParseManifest(const json& manifest, const std::string& manifest_path, ExampleSet* set) {
  ManifestContext context;
  SKINFFD_RETURN_IF_ERROR(CheckHeader(manifest, &context.radians_per_unit));
  context.folder = std::filesystem::path(manifest_path).parent_path();
  std::string rest;
  SKINFFD_RETURN_IF_ERROR(ReadString(manifest, "rest", nullptr, &rest));
  SKINFFD_RETURN_IF_ERROR(ReadSkinnedGltf((context.folder / rest).string(), &set->rest));
  context.rest = &set->rest;
  context.warnings = &set->warnings;
  SKINFFD_RETURN_IF_ERROR(ReadExampleList(manifest, "examples", true, context, &set->examples));
  SKINFFD_RETURN_IF_ERROR(ReadExampleList(manifest, "holdout", false, context, &set->holdout));
  return CheckUniqueNames(*set);
}

}  // namespace

Status ResolveJointName(const RestModel& model, const std::string& name, uint32_t* joint) {
  if (name.size() > 1 && name[0] == '#') {
    uint32_t skin_index = 0;
    const char* end = name.data() + name.size();
    const auto [stop, ec] = std::from_chars(name.data() + 1, end, skin_index);
    if (ec == std::errc() && stop == end) {
      for (uint32_t j = 0; j < model.joint_count(); ++j) {
        if (model.joints[j].skin_index == skin_index) {
          *joint = j;
          return Status::Ok();
        }
      }
      return Status::Error("no joint " + Quoted(name) + ": the skin has " +
                           std::to_string(model.joint_count()) + " joints");
    }
  }
  uint32_t matches = 0;
  for (uint32_t j = 0; j < model.joint_count(); ++j) {
    if (model.joints[j].name != name) continue;
    if (matches++ == 0) *joint = j;
  }
  if (matches == 0) {
    std::vector<std::string> names;
    for (const RestJoint& j : model.joints) names.push_back(j.name);
    const std::string nearest = NearestName(name, names);
    return Status::Error("unknown joint " + Quoted(name) +
                         (nearest.empty() ? " (the rest skeleton has " + std::to_string(model.joint_count()) +
                                                " joints; `skinffd inspect` of a rig, or the glTF, names them)"
                                          : " (did you mean " + Quoted(nearest) + "?)"));
  }
  if (matches > 1)
    return Status::Error("joint name " + Quoted(name) + " is ambiguous (" +
                         std::to_string(matches) + " joints); name it \"#k\" by its skin index");
  return Status::Ok();
}

std::string NearestName(const std::string& word, const std::vector<std::string>& names) {
  std::vector<size_t> row;
  auto distance = [&](const std::string& a, const std::string& b) {  // Levenshtein, one row
    row.resize(b.size() + 1);
    for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
    for (size_t i = 1; i <= a.size(); ++i) {
      size_t diagonal = row[0];
      row[0] = i;
      for (size_t j = 1; j <= b.size(); ++j) {
        const size_t up = row[j];
        row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1])});
        diagonal = up;
      }
    }
    return row[b.size()];
  };
  std::string best;
  size_t best_distance = 3;  // at most 2 edits
  for (const std::string& name : names)
    if (const size_t d = distance(word, name); d < best_distance && d <= word.size() / 3 && name != word)
      best_distance = d, best = name;
  return best;
}

Status ReadExampleSet(const std::string& manifest_path, ExampleSet* set) {
  std::vector<char> bytes;
  SKINFFD_RETURN_IF_ERROR(ReadWholeFile(manifest_path, &bytes));
  ExampleSet result;
  result.manifest_path = manifest_path;
  SKINFFD_RETURN_IF_ERROR(CheckJsonDepth(std::string_view(bytes.data(), bytes.size())).WithContext(manifest_path));
  try {  // nlohmann reports by exception; none may leave this function
    // A key repeated in one object (a joint posed twice, a second
    // "examples") is an error: nlohmann would keep the last silently.
    std::vector<std::set<std::string>> keys;
    std::string duplicate;
    const json::parser_callback_t check_keys = [&](int, json::parse_event_t event, json& parsed) {
      if (event == json::parse_event_t::object_start) keys.emplace_back();
      else if (event == json::parse_event_t::object_end && !keys.empty()) keys.pop_back();
      else if (event == json::parse_event_t::key && !keys.empty() && duplicate.empty() &&
               !keys.back().insert(parsed.get<std::string>()).second)
        duplicate = parsed.get<std::string>();
      return true;
    };
    const json manifest = json::parse(bytes.begin(), bytes.end(), check_keys);
    if (!duplicate.empty())
      return Status::Error(manifest_path + ": the key " + Quoted(duplicate) +
                           " appears twice in one object (each may be given once)");
    SKINFFD_RETURN_IF_ERROR(
        ParseManifest(manifest, manifest_path, &result).WithContext(manifest_path));
  } catch (const json::exception& e) {
    return Status::Error(manifest_path + ": invalid JSON: " + e.what());
  } catch (const std::exception& e) {
    return Status::Error(manifest_path + ": " + e.what());
  }
  *set = std::move(result);
  return Status::Ok();
}

}  // namespace skinffd::formats

// SPDX-License-Identifier: MIT
#include "formats/example_set_writer.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>

#include "formats/atomic_file.h"
#include "formats/file_read.h"
#include "formats/obj_mesh.h"
#include "runtime/rig_math.h"

namespace skinffd::formats {

namespace {

namespace fs = std::filesystem;
using nlohmann::ordered_json;


// True if the two poses are the same within float noise.
bool SamePose(const std::vector<LocalTrs>& a, const std::vector<LocalTrs>& b) {
  for (size_t j = 0; j < a.size(); ++j) {
    for (int c = 0; c < 3; ++c) {
      if (std::abs(a[j].translation[c] - b[j].translation[c]) >
          1e-6 * std::max(1.0, std::abs(a[j].translation[c])))
        return false;
      if (std::abs(a[j].scale[c] - b[j].scale[c]) > 1e-6 * std::max(1.0, std::abs(a[j].scale[c])))
        return false;
    }
    double dot = 0;
    for (int c = 0; c < 4; ++c) dot += a[j].rotation[c] * b[j].rotation[c];
    if (std::abs(dot) < 1 - 1e-10) return false;  // ~1.4e-5 rad
  }
  return true;
}

// The manifest's name of joint j: its node name when that is unambiguous,
// else "#k" (k = skin index), which ResolveJointName always resolves.
std::string ManifestJointName(const RestModel& rest, size_t j) {
  const std::string& name = rest.joints[j].name;
  const bool unique =
      std::count_if(rest.joints.begin(), rest.joints.end(),
                    [&](const RestJoint& other) { return other.name == name; }) == 1;
  if (unique && !name.empty() && name[0] != '#') return name;
  std::string label = "#";
  label += std::to_string(rest.joints[j].skin_index);
  return label;
}

// A relative path that stays inside its folder.
bool IsContainedRelative(const std::string& uri) {
  if (uri.empty() || uri.find(':') != std::string::npos) return false;  // scheme or drive
  const fs::path path(uri);
  if (path.is_absolute()) return false;
  for (const fs::path& part : path)
    if (part == "..") return false;
  return true;
}

// Whether `path`, once links are resolved, is `folder` or lies inside it.
bool IsWithin(const fs::path& folder, const fs::path& path) {
  std::error_code ec;
  // Absolute first: weakly_canonical leaves a relative path whose first part
  // does not exist relative, and it would never match the folder's.
  const fs::path base = fs::weakly_canonical(fs::absolute(folder, ec), ec),
                 resolved = fs::weakly_canonical(fs::absolute(path, ec), ec);
  const auto [end, _] = std::mismatch(base.begin(), base.end(), resolved.begin(), resolved.end());
  return end == base.end();
}

Status CopyFileAtomically(const std::string& from, const std::string& to) {
  std::vector<char> bytes;
  SKINFFD_RETURN_IF_ERROR(ReadWholeFile(from, &bytes));
  std::error_code ec;
  fs::create_directories(fs::path(to).parent_path(), ec);
  if (ec) return Status::Error(fs::path(to).parent_path().string() + ": cannot create directory: " + ec.message());
  return WriteFileAtomically(to, std::string_view(bytes.data(), bytes.size()));
}

// An existing output folder may be replaced only if it is empty or holds an
// example set (its examples.json says "skinffd-examples").
Status CheckReplaceableSet(const fs::path& target) {
  std::error_code ec;
  const fs::file_status status = fs::symlink_status(target, ec);
  if (!fs::exists(status)) return Status::Ok();
  if (!fs::is_directory(status)) return Status::Error(target.string() + ": exists and is not a folder");
  if (fs::is_empty(target, ec)) return Status::Ok();
  std::vector<char> bytes;
  const Status read = ReadWholeFile((target / "examples.json").string(), &bytes);
  const std::string text(bytes.begin(), bytes.end());
  if (!read.ok() || text.find("\"skinffd-examples\"") == std::string::npos)
    return Status::Error(target.string() +
                         ": exists and is not an example set (no skinffd examples.json); not replacing it: "
                         "choose a new or empty folder");
  return Status::Ok();
}

// A folder beside the target that the set is written into; SwapIn puts it
// in the target's place (an atomic exchange where the system has one). The
// destructor removes whatever is left there (a failed write, or the set
// that was replaced).
struct StagingFolder {
  fs::path target, path;
  explicit StagingFolder(const fs::path& t)
      : target(t), path(t.string() + ".skinffd-staging-" + std::to_string(::getpid())) {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  ~StagingFolder() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  Status SwapIn() {
    std::error_code ec;
    if (!fs::exists(fs::symlink_status(target, ec))) {
      if (std::rename(path.c_str(), target.c_str()) != 0)
        return Status::Error(target.string() + ": cannot move the new set into place: " + std::strerror(errno));
      return Status::Ok();
    }
#if defined(__linux__) && defined(RENAME_EXCHANGE)
    if (::renameat2(AT_FDCWD, path.c_str(), AT_FDCWD, target.c_str(), RENAME_EXCHANGE) == 0) return Status::Ok();
#endif
    // No atomic exchange: the old set steps aside first, so the target is
    // briefly absent but never mixed.
    const fs::path old = target.string() + ".skinffd-old-" + std::to_string(::getpid());
    if (std::rename(target.c_str(), old.c_str()) != 0)
      return Status::Error(target.string() + ": cannot move the old set aside: " + std::strerror(errno));
    if (std::rename(path.c_str(), target.c_str()) != 0) {
      const std::string why = std::strerror(errno);
      std::rename(old.c_str(), target.c_str());
      return Status::Error(target.string() + ": cannot move the new set into place: " + why);
    }
    fs::remove_all(old, ec);
    return Status::Ok();
  }
};

}  // namespace

Status PlanFrameTimes(double start, double end, bool looping, uint32_t frames, uint32_t holdout,
                      std::vector<double>* example_times, std::vector<double>* holdout_times) {
  if (frames < 1) return Status::Error("--frames must be at least 1");
  if (!(end >= start) || !std::isfinite(start) || !std::isfinite(end))
    return Status::Error("the animation's time range is invalid");
  const double duration = end - start;
  if (duration == 0 && frames + holdout > 1)
    return Status::Error("the animation has a single instant (" + FormatSeconds(start) +
                         "): only --frames 1 without --holdout is possible");
  const uint32_t gaps = looping ? frames : frames - 1;
  if (holdout > 0 && gaps == 0)
    return Status::Error("--holdout needs at least 2 frames (holdout poses go between examples)");
  const double step = looping ? duration / frames : (frames > 1 ? duration / (frames - 1) : 0.0);
  example_times->clear();
  for (uint32_t i = 0; i < frames; ++i)
    example_times->push_back(i + 1 == frames && !looping && frames > 1 ? end : start + i * step);
  std::vector<uint32_t> gap_of(holdout), per_gap(gaps, 0);
  for (uint32_t k = 0; k < holdout; ++k) {
    gap_of[k] = std::min(gaps - 1, static_cast<uint32_t>((k + 0.5) * gaps / holdout));
    ++per_gap[gap_of[k]];
  }
  holdout_times->clear();
  std::vector<uint32_t> rank(gaps, 0);
  for (uint32_t k = 0; k < holdout; ++k) {
    const uint32_t g = gap_of[k];
    const double fraction = static_cast<double>(++rank[g]) / (per_gap[g] + 1);
    holdout_times->push_back(start + (g + fraction) * step);
  }
  return Status::Ok();
}

Status SkinRestModel(const RestModel& rest, const std::vector<LocalTrs>& locals,
                     std::vector<double>* positions) {
  const size_t J = rest.joints.size(), V = rest.vertex_count(), K = rest.initial_influences;
  if (K == 0 || rest.initial_weights.size() != V * K)
    return Status::Error(rest.source + ": the skinned mesh has no JOINTS_0/WEIGHTS_0");
  if (locals.size() != J) return Status::Error("pose has the wrong joint count");
  std::vector<Affine3d> globals(J), skin(J);
  for (size_t j = 0; j < J; ++j) {
    const RestJoint& joint = rest.joints[j];
    Affine3d local, frame;
    rigmath::AffineFromTrs(locals[j].translation.data(), locals[j].rotation.data(),
                           locals[j].scale.data(), local.data());
    if (joint.parent < 0)
      frame = joint.parent_offset;
    else
      rigmath::AffineMultiply(globals[static_cast<size_t>(joint.parent)].data(),
                              joint.parent_offset.data(), frame.data());
    rigmath::AffineMultiply(frame.data(), local.data(), globals[j].data());
    rigmath::AffineMultiply(globals[j].data(), joint.inverse_bind.data(), skin[j].data());
  }
  positions->assign(3 * V, 0.0);
  for (size_t v = 0; v < V; ++v) {
    double m[12] = {};
    for (size_t k = 0; k < K; ++k) {
      const double w = rest.initial_weights[v * K + k];
      if (w == 0) continue;
      const Affine3d& s = skin[rest.initial_joints[v * K + k]];
      for (int i = 0; i < 12; ++i) m[i] += w * s[static_cast<size_t>(i)];
    }
    rigmath::AffineTransformPoint(m, &rest.positions[3 * v], &(*positions)[3 * v]);
  }
  return Status::Ok();
}

Status WriteExamplesFromGltf(const ExamplesFromGltfOptions& options, ExamplesFromGltfResult* result) {
  SkinAnimation animation;
  SKINFFD_RETURN_IF_ERROR(SkinAnimation::Load(options.gltf_path, options.animation, &animation));
  const RestModel& rest = animation.rest();
  ExamplesFromGltfResult out;
  out.warnings = animation.warnings();
  out.start_time = animation.start_time();
  out.end_time = animation.end_time();
  out.vertex_count = rest.vertex_count();
  out.joint_count = rest.joint_count();
  if (rest.initial_influences == 0)
    return Status::Error(options.gltf_path +
                         ": the skinned mesh has no JOINTS_0/WEIGHTS_0, so it has no skinning to sample");

  std::vector<LocalTrs> first, last;
  animation.Sample(out.start_time, &first);
  animation.Sample(out.end_time, &last);
  out.looping = out.end_time > out.start_time && SamePose(first, last);
  if (out.looping && options.frames > 1)
    out.warnings.push_back(options.gltf_path + ": animation " + std::to_string(options.animation) +
                           " ends in the pose it starts with (a loop); examples spread over [" +
                           FormatSeconds(out.start_time) + ", " + FormatSeconds(out.end_time) +
                           ") so the first pose is not sampled twice");
  SKINFFD_RETURN_IF_ERROR(PlanFrameTimes(out.start_time, out.end_time, out.looping, options.frames,
                                         options.holdout, &out.example_times, &out.holdout_times)
                              .WithContext(options.gltf_path));

  // The set is written into a staging folder beside the output and swapped
  // in whole at the end: a failure midway (disk full) leaves any existing
  // set as it was, never old and new files mixed. What is replaced must be
  // an example set (or an empty folder): never a folder of other files.
  std::error_code ec;
  fs::path target = fs::absolute(options.out_dir, ec).lexically_normal();
  if (target.filename().empty()) target = target.parent_path();  // "set/"
  SKINFFD_RETURN_IF_ERROR(CheckReplaceableSet(target));
  // The new set replaces the folder whole: a source file inside it would be
  // deleted with the old set (and a referenced rest left dangling).
  const fs::path source_dir = fs::path(options.gltf_path).parent_path();
  std::vector<fs::path> sources = {options.gltf_path};
  for (const std::string& uri : animation.external_uris()) sources.push_back(source_dir / uri);
  for (const fs::path& source : sources)
    if (IsWithin(target, source))
      return Status::Error(source.string() + ": is inside the output folder " + options.out_dir +
                           ", which the new example set replaces whole: write the set to another folder");
  if (!target.parent_path().empty()) fs::create_directories(target.parent_path(), ec);
  if (ec) return Status::Error(options.out_dir + ": cannot create directory: " + ec.message());
  StagingFolder staging(target);
  fs::create_directory(staging.path, ec);
  if (ec) return Status::Error(staging.path.string() + ": cannot create directory: " + ec.message());
  const fs::path& dir = staging.path;

  // The rest file: a copy (with its external resources), or a reference.
  const std::string source_ext = fs::path(options.gltf_path).extension().string();
  const bool glb = source_ext == ".glb" || source_ext == ".GLB";
  if (options.reference_rest) {
    out.rest = fs::absolute(options.gltf_path).lexically_normal().string();
  } else {
    out.rest = glb ? "rest.glb" : "rest.gltf";
    for (const std::string& uri : animation.external_uris()) {
      // Contained by name and, once links are resolved, by place: a link
      // inside the folder to a file outside it is not copied either.
      if (!IsContainedRelative(uri) || !IsWithin(source_dir.empty() ? fs::path(".") : source_dir, source_dir / uri))
        return Status::Error(options.gltf_path + ": refers to \"" + uri +
                             "\" outside its folder; cannot copy it beside the rest file "
                             "(use --reference-rest to refer to the source instead)");
    }
  }

  ordered_json manifest;
  manifest["format"] = "skinffd-examples";
  manifest["version"] = 1;
  manifest["rest"] = out.rest;
  manifest["angle_unit"] = "degree";
  manifest["rotation_order"] = "XYZ";
  manifest["source"] = {{"gltf", options.gltf_path},
                        {"animation", options.animation},
                        {"animation_name", animation.name()},
                        {"start_time", out.start_time},
                        {"end_time", out.end_time},
                        {"looping", out.looping}};

  std::vector<LocalTrs> locals;
  std::vector<double> positions;
  auto write_list = [&](const std::vector<double>& times, const char* prefix,
                        ordered_json* list) -> Status {
    *list = ordered_json::array();
    for (size_t i = 0; i < times.size(); ++i) {
      char name[64];
      std::snprintf(name, sizeof name, "%s_%03zu", prefix, i);
      animation.Sample(times[i], &locals);
      SKINFFD_RETURN_IF_ERROR(animation.CheckManifestCompatible(times[i], locals));
      SKINFFD_RETURN_IF_ERROR(SkinRestModel(rest, locals, &positions));
      ordered_json pose = ordered_json::object();
      for (size_t j = 0; j < locals.size(); ++j) {
        const LocalTrs& l = locals[j];
        pose[ManifestJointName(rest, j)] = {
            {"rotation", {l.rotation[0], l.rotation[1], l.rotation[2], l.rotation[3]}},
            {"translation", {l.translation[0], l.translation[1], l.translation[2]}}};
      }
      std::string mesh = name;
      mesh += ".obj";
      std::string comment = "skinffd examples: ";
      comment += options.gltf_path;
      comment += ", animation " + std::to_string(options.animation) + " at t = " +
                 FormatSeconds(times[i]);
      SKINFFD_RETURN_IF_ERROR(WriteObj((dir / mesh).string(), positions, rest.triangles, comment));
      list->push_back({{"name", name}, {"time", times[i]}, {"pose", pose}, {"mesh", mesh}});
    }
    return Status::Ok();
  };
  SKINFFD_RETURN_IF_ERROR(write_list(out.example_times, "example", &manifest["examples"]));
  if (!out.holdout_times.empty())
    SKINFFD_RETURN_IF_ERROR(write_list(out.holdout_times, "holdout", &manifest["holdout"]));

  if (!options.reference_rest) {
    for (const std::string& uri : animation.external_uris())
      SKINFFD_RETURN_IF_ERROR(CopyFileAtomically((source_dir / uri).string(), (dir / uri).string())
                                  .WithContext(options.gltf_path + ": refers to \"" + uri + "\""));
    SKINFFD_RETURN_IF_ERROR(CopyFileAtomically(options.gltf_path, (dir / out.rest).string()));
  }
  SKINFFD_RETURN_IF_ERROR(WriteFileAtomically((dir / "examples.json").string(), manifest.dump(2) + "\n"));
  SKINFFD_RETURN_IF_ERROR(staging.SwapIn());
  out.manifest_path = (target / "examples.json").string();
  *result = std::move(out);
  return Status::Ok();
}

}  // namespace skinffd::formats

// SPDX-License-Identifier: MIT
#include "formats/gltf_animation.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <set>
#include <span>

#include "formats/gltf_document.h"
#include "formats/atomic_file.h"
#include "formats/gltf_skin.h"
#include "runtime/rig_math.h"

namespace skinffd::formats {

namespace {

static_assert(std::endian::native == std::endian::little,
              "glTF buffers are little-endian and are read without byte swapping");

std::string Num(size_t n) { return std::to_string(n); }

// ------------------------------------------------------- accessor decoding

// What a sampler's accessors may be (the glTF 2.0 specification's animation
// table), decoded by the one accessor reader (gltf_document.h), which
// checks each count against its bytes before allocating.
constexpr int kFloatOnly[] = {kFloat};
constexpr int kRotationComponents[] = {kFloat, kByte, kUnsignedByte, kShort, kUnsignedShort};
// Keys per sampler: 2^24 is over a day of 120 Hz keys, per joint.
constexpr size_t kMaxKeyframes = size_t{1} << 24;
constexpr std::string_view kKeyframeLimit = "the keyframe limit";
constexpr AccessorRule kTimeRule{"input", TINYGLTF_TYPE_SCALAR, kFloatOnly, false, kMaxKeyframes, kKeyframeLimit};
constexpr AccessorRule kVectorRule{"output", TINYGLTF_TYPE_VEC3, kFloatOnly, false, 3 * kMaxKeyframes,
                                   kKeyframeLimit};
constexpr AccessorRule kRotationRule{"output", TINYGLTF_TYPE_VEC4, kRotationComponents, true, 3 * kMaxKeyframes,
                                     kKeyframeLimit};

// ------------------------------------------------------------------- nodes

LocalTrs NodeRestTrs(const tinygltf::Node& node) {
  LocalTrs trs;
  if (node.translation.size() == 3) std::copy_n(node.translation.begin(), 3, trs.translation.begin());
  if (node.rotation.size() == 4) std::copy_n(node.rotation.begin(), 4, trs.rotation.begin());
  if (node.scale.size() == 3) std::copy_n(node.scale.begin(), 3, trs.scale.begin());
  return trs;
}

void Normalise4(double* q) {
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (n > 0)
    for (int i = 0; i < 4; ++i) q[i] /= n;
  else
    q[0] = q[1] = q[2] = 0, q[3] = 1;
}

}  // namespace

std::string FormatSeconds(double seconds) {
  char text[40];
  std::snprintf(text, sizeof text, "%.9g s", seconds);
  return text;
}

// ------------------------------------------------------------------ sampling

void SkinAnimation::SampleTrack(const Track& track, double time, double* out) {
  const size_t w = static_cast<size_t>(track.width);
  const size_t keys = track.times.size();
  const bool cubic = track.interpolation == Interpolation::kCubicSpline;
  // Value of key k (the middle element of a CUBICSPLINE triple).
  auto value = [&](size_t k) { return &track.values[(cubic ? 3 * k + 1 : k) * w]; };
  auto finish = [&] {
    if (track.path == Path::kRotation) Normalise4(out);
  };
  if (keys == 1 || time <= track.times.front()) {
    std::copy_n(value(0), w, out);
    return finish();
  }
  if (time >= track.times.back()) {
    std::copy_n(value(keys - 1), w, out);
    return finish();
  }
  const size_t k = static_cast<size_t>(
      std::upper_bound(track.times.begin(), track.times.end(), time) - track.times.begin() - 1);
  const double t0 = track.times[k], td = track.times[k + 1] - t0;
  const double s = (time - t0) / td;
  const double* a = value(k);
  const double* b = value(k + 1);
  switch (track.interpolation) {
    case Interpolation::kStep: std::copy_n(a, w, out); break;
    case Interpolation::kLinear:
      if (track.path == Path::kRotation) {
        // glTF 2.0 Appendix C: slerp along the shorter arc; nlerp when nearly parallel.
        double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
        const double sign = d < 0 ? -1.0 : 1.0;
        d *= sign;
        double wa = 1 - s, wb = s;
        if (d < 0.9995) {
          const double theta = std::acos(std::min(d, 1.0));
          wa = std::sin((1 - s) * theta) / std::sin(theta);
          wb = std::sin(s * theta) / std::sin(theta);
        }
        for (size_t c = 0; c < 4; ++c) out[c] = wa * a[c] + wb * sign * b[c];
      } else {
        for (size_t c = 0; c < w; ++c) out[c] = (1 - s) * a[c] + s * b[c];
      }
      break;
    case Interpolation::kCubicSpline: {
      const double* out_tangent = &track.values[(3 * k + 2) * w];
      const double* in_tangent = &track.values[(3 * (k + 1)) * w];
      const double s2 = s * s, s3 = s2 * s;
      const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s;
      const double h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
      for (size_t c = 0; c < w; ++c)
        out[c] = h00 * a[c] + h10 * td * out_tangent[c] + h01 * b[c] + h11 * td * in_tangent[c];
      break;
    }
  }
  finish();
}

void SkinAnimation::Sample(double time, std::vector<LocalTrs>* locals) const {
  locals->resize(rest_.joints.size());
  for (size_t j = 0; j < rest_.joints.size(); ++j) {
    const RestJoint& joint = rest_.joints[j];
    (*locals)[j] = LocalTrs{joint.translation, joint.rotation, joint.scale};
  }
  for (const Track& track : tracks_) {
    if (track.joint < 0) continue;
    LocalTrs& local = (*locals)[static_cast<size_t>(track.joint)];
    double* out = track.path == Path::kTranslation ? local.translation.data()
                  : track.path == Path::kRotation  ? local.rotation.data()
                                                   : local.scale.data();
    SampleTrack(track, time, out);
  }
}

Status SkinAnimation::CheckManifestCompatible(double time,
                                              const std::vector<LocalTrs>& locals) const {
  for (size_t j = 0; j < locals.size() && j < rest_.joints.size(); ++j) {
    const RestJoint& joint = rest_.joints[j];
    for (int c = 0; c < 3; ++c) {
      const double rest = joint.scale[c], animated = locals[j].scale[c];
      if (std::abs(animated - rest) > kAnimatedScaleTolerance * std::max(std::abs(rest), 1e-12)) {
        char text[96];
        std::snprintf(text, sizeof text, "%c scale %.9g (rest %.9g)", "xyz"[c], animated, rest);
        std::string message = source_;
        message += ": animation " + std::to_string(animation_index_) + " scales joint \"" +
                   joint.name + "\" at " + FormatSeconds(time) + ": ";
        message += text;
        message +=
            "; the example-set manifest has no scale, so such a pose cannot be an example";
        return Status::Error(message);
      }
    }
  }
  for (const AncestorRest& ancestor : ancestors_) {
    LocalTrs sampled = ancestor.rest;
    for (const Track& track : tracks_) {
      if (track.node != ancestor.node) continue;
      double* out = track.path == Path::kTranslation ? sampled.translation.data()
                    : track.path == Path::kRotation  ? sampled.rotation.data()
                                                     : sampled.scale.data();
      SampleTrack(track, time, out);
    }
    double rest_m[12], sampled_m[12];
    rigmath::AffineFromTrs(ancestor.rest.translation.data(), ancestor.rest.rotation.data(),
                           ancestor.rest.scale.data(), rest_m);
    rigmath::AffineFromTrs(sampled.translation.data(), sampled.rotation.data(),
                           sampled.scale.data(), sampled_m);
    for (int i = 0; i < 12; ++i) {
      const double scale = i % 4 == 3 ? std::max(1.0, std::abs(rest_m[i])) : 1.0;
      if (std::abs(rest_m[i] - sampled_m[i]) > 1e-6 * scale) {
        std::string message = source_;
        message += ": animation " + std::to_string(animation_index_) + " moves node " +
                   std::to_string(ancestor.node) + " (an ancestor of the skin's joints that is "
                   "not a joint) at " + FormatSeconds(time) +
                   "; the example-set manifest poses joints only, so such a pose cannot be an "
                   "example (make the node a joint, or bake its motion into the root joint)";
        return Status::Error(message);
      }
    }
  }
  return Status::Ok();
}

// ------------------------------------------------------------------ loading

Status SkinAnimation::Load(const std::string& path, int animation_index, SkinAnimation* out) {
  SkinAnimation result;
  result.source_ = path;
  SKINFFD_RETURN_IF_ERROR(ReadSkinnedGltf(path, &result.rest_));
  result.warnings_ = result.rest_.warnings;
  tinygltf::Model gltf;
  SKINFFD_RETURN_IF_ERROR(LoadGltfDocument(path, &gltf));
  result.animation_count_ = static_cast<int>(gltf.animations.size());
  result.animation_index_ = animation_index;
  const std::string prefix = path + ": ";
  if (gltf.animations.empty()) return Status::Error(prefix + "has no animations");
  if (animation_index < 0 || animation_index >= result.animation_count_)
    return Status::Error(prefix + "has no animation " + std::to_string(animation_index) +
                         " (it has " + std::to_string(result.animation_count_) + ")");

  result.external_uris_ = ExternalUris(gltf);

  // The skinned node ReadSkinnedGltf read (the first the scene shows, which
  // need not be the first in the file): its skin maps the channels' nodes
  // to the rest model's joints.
  const int skinned_node = result.rest_.gltf_node;
  if (skinned_node < 0 || static_cast<size_t>(skinned_node) >= gltf.nodes.size())
    return Status::Error(prefix + "the skinned node read is missing");
  const tinygltf::Node* skinned = &gltf.nodes[static_cast<size_t>(skinned_node)];
  const tinygltf::Skin& skin = gltf.skins[static_cast<size_t>(skinned->skin)];
  std::vector<int> joint_of_node(gltf.nodes.size(), -1);
  for (size_t j = 0; j < result.rest_.joints.size(); ++j) {
    const uint32_t index = result.rest_.joints[j].skin_index;
    if (index >= skin.joints.size() || skin.joints[index] < 0 ||
        static_cast<size_t>(skin.joints[index]) >= gltf.nodes.size())
      return Status::Error(prefix + "joint " + std::to_string(j) + "'s skin index is out of range");
    joint_of_node[static_cast<size_t>(skin.joints[index])] = static_cast<int>(j);
  }
  std::vector<int> parents;
  SKINFFD_RETURN_IF_ERROR(NodeParents(gltf, &parents).WithContext(path));
  std::vector<bool> joint_ancestor(gltf.nodes.size(), false);  // non-joint ancestors of joints
  for (const int node : skin.joints)
    for (int a = parents[static_cast<size_t>(node)]; a != -1; a = parents[static_cast<size_t>(a)])
      if (joint_of_node[static_cast<size_t>(a)] == -1) joint_ancestor[static_cast<size_t>(a)] = true;

  const tinygltf::Animation& animation = gltf.animations[static_cast<size_t>(animation_index)];
  result.name_ = animation.name;
  const std::string where = prefix + "animation " + std::to_string(animation_index);
  size_t ignored_other = 0, ignored_untargeted = 0, ignored_mesh_node = 0;
  std::set<std::pair<int, int>> seen;  // (node, path) pairs
  for (size_t c = 0; c < animation.channels.size(); ++c) {
    const tinygltf::AnimationChannel& channel = animation.channels[c];
    const std::string context = where + " channel " + Num(c);
    if (channel.target_node < 0 || static_cast<size_t>(channel.target_node) >= gltf.nodes.size()) {
      ++ignored_untargeted;
      continue;
    }
    const int node = channel.target_node;
    const std::string& path_name = channel.target_path;
    const int joint = joint_of_node[static_cast<size_t>(node)];
    const bool ancestor = joint_ancestor[static_cast<size_t>(node)];
    if (path_name == "weights") {
      if (node == skinned_node && !gltf.meshes[static_cast<size_t>(skinned->mesh)].primitives.empty() &&
          !gltf.meshes[static_cast<size_t>(skinned->mesh)].primitives[0].targets.empty())
        return Status::Error(context + " animates the morph target weights of the skinned mesh; "
                             "an example set cannot represent morph targets");
      ++ignored_other;
      continue;
    }
    Path p;
    if (path_name == "translation") p = Path::kTranslation;
    else if (path_name == "rotation") p = Path::kRotation;
    else if (path_name == "scale") p = Path::kScale;
    else return Status::Error(context + " has unknown target path \"" + path_name + "\"");
    if (joint < 0 && !ancestor) {
      ++(node == skinned_node ? ignored_mesh_node : ignored_other);
      continue;
    }
    if (!gltf.nodes[static_cast<size_t>(node)].matrix.empty())
      return Status::Error(context + " animates node " + std::to_string(node) +
                           ", which has a matrix (glTF 2.0 forbids animating such nodes)");
    if (!seen.insert({node, static_cast<int>(p)}).second)
      return Status::Error(context + " animates " + path_name + " of node " +
                           std::to_string(node) + " a second time");
    if (channel.sampler < 0 || static_cast<size_t>(channel.sampler) >= animation.samplers.size())
      return Status::Error(context + " refers to missing sampler " + std::to_string(channel.sampler));
    const tinygltf::AnimationSampler& sampler = animation.samplers[static_cast<size_t>(channel.sampler)];

    Track track;
    track.joint = joint;
    track.node = node;
    track.path = p;
    track.width = p == Path::kRotation ? 4 : 3;
    if (sampler.interpolation == "LINEAR" || sampler.interpolation.empty())
      track.interpolation = Interpolation::kLinear;
    else if (sampler.interpolation == "STEP")
      track.interpolation = Interpolation::kStep;
    else if (sampler.interpolation == "CUBICSPLINE")
      track.interpolation = Interpolation::kCubicSpline;
    else
      return Status::Error(context + " has unknown interpolation \"" + sampler.interpolation + "\"");

    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, sampler.input, kTimeRule, &track.times).WithContext(context));
    SKINFFD_RETURN_IF_ERROR(
        DecodeAccessor(gltf, sampler.output, p == Path::kRotation ? kRotationRule : kVectorRule, &track.values)
            .WithContext(context));
    if (track.times.empty()) return Status::Error(context + " has no keyframes");
    for (size_t k = 1; k < track.times.size(); ++k)
      if (!(track.times[k] > track.times[k - 1]))
        return Status::Error(context + " input times are not strictly increasing (key " + Num(k) + ")");
    const size_t per_key = (track.interpolation == Interpolation::kCubicSpline ? 3 : 1) *
                           static_cast<size_t>(track.width);
    if (track.values.size() != per_key * track.times.size())
      return Status::Error(context + " output has " +
                           Num(track.values.size() / static_cast<size_t>(track.width)) +
                           " elements for " + Num(track.times.size()) + " keyframes" +
                           (track.interpolation == Interpolation::kCubicSpline
                                ? " (CUBICSPLINE needs 3 per keyframe)"
                                : ""));
    if (p == Path::kRotation && track.interpolation != Interpolation::kCubicSpline) {
      // Keys must be unit quaternions; quantised (byte/short) ones are off by
      // up to a step, and slerp assumes unit keys: normalise them.
      for (size_t k = 0; k < track.times.size(); ++k) {
        double* q = &track.values[4 * k];
        if (std::abs(std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1) > 1e-2)
          return Status::Error(context + " key " + Num(k) + " is not a unit quaternion");
        Normalise4(q);
      }
    }
    if (joint < 0 &&
        std::none_of(result.ancestors_.begin(), result.ancestors_.end(),
                     [node](const AncestorRest& a) { return a.node == node; }))
      result.ancestors_.push_back({node, NodeRestTrs(gltf.nodes[static_cast<size_t>(node)])});
    result.tracks_.push_back(std::move(track));
  }
  if (result.tracks_.empty())
    return Status::Error(where + " animates none of the skin's joints");
  result.start_ = result.tracks_.front().times.front();
  result.end_ = result.tracks_.front().times.back();
  for (const Track& track : result.tracks_) {
    result.start_ = std::min(result.start_, track.times.front());
    result.end_ = std::max(result.end_, track.times.back());
  }
  if (ignored_other > 0)
    result.warnings_.push_back(where + ": " + Num(ignored_other) +
                               " channels animate nodes or morph weights that do not affect the "
                               "skinned mesh; ignored");
  if (ignored_mesh_node > 0)
    result.warnings_.push_back(where + ": " + Num(ignored_mesh_node) +
                               " channels animate the skinned mesh node's own transform, which "
                               "glTF ignores for skinned meshes; ignored");
  if (ignored_untargeted > 0)
    result.warnings_.push_back(where + ": " + Num(ignored_untargeted) +
                               " channels have no target node (an extension); ignored");
  *out = std::move(result);
  return Status::Ok();
}

}  // namespace skinffd::formats

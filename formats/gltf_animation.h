// SPDX-License-Identifier: MIT
// glTF 2.0 animations of a skinned mesh's joints: the channels of one
// animation, decoded once, sampled at any time into every joint's local TRS.
//
// The skinned mesh is the one ReadSkinnedGltf reads (the first node with both
// a mesh and a skin); joints are indexed as in its RestModel (parents first).
// Interpolation follows the glTF 2.0 specification (Appendix C): STEP,
// LINEAR (translation/scale lerp, rotation slerp along the shorter arc) and
// CUBICSPLINE (Hermite with the keyframes' in/out tangents scaled by the key
// interval; rotations normalised after). Times outside a channel's keys clamp
// to its first/last value.
//
// What the example-set manifest cannot express is detected, not silently
// dropped: animated scales of joints and animated non-joint ancestors of joints
// (CheckManifestCompatible). Channels that cannot affect the skinning (other
// nodes, the skinned mesh node's own transform, which glTF ignores) are
// ignored and listed in warnings().
#pragma once

#include <array>
#include <string>
#include <vector>

#include "formats/example_set.h"
#include "runtime/status.h"

namespace skinffd::formats {

struct LocalTrs {
  std::array<double, 3> translation{0, 0, 0};
  std::array<double, 4> rotation{0, 0, 0, 1};  // unit quaternion x, y, z, w
  std::array<double, 3> scale{1, 1, 1};
};

// A joint's scale may deviate from its rest scale by this much (relative)
// before CheckManifestCompatible refuses the frame: float noise of exporters
// (cesium_man animates scales of 0.9999998) is accepted.
inline constexpr double kAnimatedScaleTolerance = 1e-5;

// An animation time for messages and comments: "%.9g s".
std::string FormatSeconds(double seconds);

class SkinAnimation {
 public:
  SkinAnimation() = default;

  // Reads the rest model of `path` (ReadSkinnedGltf) and animation
  // `animation_index` of the same file. Errors name `path`.
  static Status Load(const std::string& path, int animation_index, SkinAnimation* out);

  const std::string& source() const { return source_; }
  const RestModel& rest() const { return rest_; }
  int animation_index() const { return animation_index_; }
  int animation_count() const { return animation_count_; }
  const std::string& name() const { return name_; }  // may be empty
  // The animation's time range: the earliest and latest key of its channels
  // that animate joints (or ancestors of joints).
  double start_time() const { return start_; }
  double end_time() const { return end_; }
  // Relative paths (percent-decoded) of the external files the glTF refers to
  // (buffers and images), in file order, without duplicates.
  const std::vector<std::string>& external_uris() const { return external_uris_; }
  // Ignored channels and other remarks, each prefixed by the file's path.
  const std::vector<std::string>& warnings() const { return warnings_; }

  // Every joint's local TRS at `time` (seconds): animated components from the
  // channels, the rest values for the others. `locals` gets J entries.
  void Sample(double time, std::vector<LocalTrs>* locals) const;

  // Fails (naming the file, the joint or node, and the time) if the pose at
  // `time` is not expressible as manifest poses (rotation + translation per
  // joint, fixed non-joint ancestors): a joint's sampled scale deviates from
  // its rest scale by more than kAnimatedScaleTolerance, or an animated
  // non-joint ancestor of a joint leaves its rest transform.
  Status CheckManifestCompatible(double time, const std::vector<LocalTrs>& locals) const;

  enum class Path { kTranslation, kRotation, kScale };
  enum class Interpolation { kStep, kLinear, kCubicSpline };
  struct Track {
    int joint = -1;  // index into rest().joints, or -1 for a non-joint ancestor
    int node = -1;   // glTF node
    Path path = Path::kTranslation;
    Interpolation interpolation = Interpolation::kLinear;
    std::vector<double> times;   // strictly increasing
    std::vector<double> values;  // width per key (3 per key for CUBICSPLINE: in, value, out)
    int width = 3;               // 3, or 4 for rotation
  };
  // Samples one track: `out` gets `track.width` numbers (rotations normalised).
  static void SampleTrack(const Track& track, double time, double* out);

 private:
  struct AncestorRest {
    int node = -1;
    LocalTrs rest;
  };
  std::string source_;
  RestModel rest_;
  int animation_index_ = 0;
  int animation_count_ = 0;
  std::string name_;
  double start_ = 0, end_ = 0;
  std::vector<Track> tracks_;
  std::vector<AncestorRest> ancestors_;  // rest TRS of animated non-joint ancestors
  std::vector<std::string> external_uris_;
  std::vector<std::string> warnings_;
};

}  // namespace skinffd::formats

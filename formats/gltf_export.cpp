// SPDX-License-Identifier: MIT
#include "formats/gltf_export.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <limits>
#include <memory>
#include <numbers>
#include <sstream>

#include "formats/atomic_file.h"
#include "formats/gltf_document.h"
#include "runtime/deformer.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"

namespace skinffd::formats {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kSweepStep = 5 * kPi / 180;  // largest angle between sweep keys
constexpr double kSweepKeySeconds = 1.0 / 24;

std::string Num(size_t n) { return std::to_string(n); }

// Accumulates one buffer and its views/accessors in a tinygltf model.
class ModelBuilder {
 public:
  explicit ModelBuilder(tinygltf::Model* model) : m_(*model) { m_.buffers.emplace_back(); }

  int AddView(const void* bytes, size_t size, int target) {
    std::vector<unsigned char>& data = m_.buffers[0].data;
    while (data.size() % 4 != 0) data.push_back(0);
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = data.size();
    view.byteLength = size;
    view.target = target;
    const auto* p = static_cast<const unsigned char*>(bytes);
    data.insert(data.end(), p, p + size);
    m_.bufferViews.push_back(view);
    return static_cast<int>(m_.bufferViews.size() - 1);
  }

  // Float accessor of `type` (components per element `width`); min/max when asked.
  int AddFloats(const std::vector<float>& values, int type, int width, int target, bool bounds) {
    tinygltf::Accessor a;
    a.bufferView = AddView(values.data(), values.size() * sizeof(float), target);
    a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
    a.type = type;
    a.count = values.size() / static_cast<size_t>(width);
    if (bounds) {
      a.minValues.assign(static_cast<size_t>(width), std::numeric_limits<double>::infinity());
      a.maxValues.assign(static_cast<size_t>(width), -std::numeric_limits<double>::infinity());
      for (size_t i = 0; i < values.size(); ++i) {
        const size_t c = i % static_cast<size_t>(width);
        a.minValues[c] = std::min(a.minValues[c], double(values[i]));
        a.maxValues[c] = std::max(a.maxValues[c], double(values[i]));
      }
    }
    m_.accessors.push_back(a);
    return static_cast<int>(m_.accessors.size() - 1);
  }

  // A morph target's VEC3 deltas: a sparse accessor (indices and values of
  // the non-zero vertices over zeros, no base buffer view) when that takes
  // at most 3/4 of the dense bytes, which is the case for a local
  // corrective; else dense. min/max of the values as the target sees them.
  int AddMorphDeltas(const std::vector<float>& values, bool bounds, uint32_t vertex_count) {
    std::vector<uint32_t> moved;
    for (uint32_t v = 0; v < vertex_count; ++v)
      if (values[3 * size_t(v)] != 0 || values[3 * size_t(v) + 1] != 0 || values[3 * size_t(v) + 2] != 0)
        moved.push_back(v);
    const bool short_indices = vertex_count <= 65536;
    const size_t sparse_bytes = moved.size() * ((short_indices ? 2 : 4) + 12), dense_bytes = 12 * size_t(vertex_count);
    if (4 * sparse_bytes > 3 * dense_bytes) return AddFloats(values, TINYGLTF_TYPE_VEC3, 3, TINYGLTF_TARGET_ARRAY_BUFFER, bounds);
    if (moved.empty()) moved.push_back(0);  // a sparse accessor holds at least one element
    std::vector<float> moved_values;
    for (uint32_t v : moved) moved_values.insert(moved_values.end(), &values[3 * size_t(v)], &values[3 * size_t(v)] + 3);
    tinygltf::Accessor a;
    a.bufferView = -1;  // the base: zeros
    a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
    a.type = TINYGLTF_TYPE_VEC3;
    a.count = vertex_count;
    a.sparse.isSparse = true;
    a.sparse.count = static_cast<int>(moved.size());
    if (short_indices) {
      const std::vector<uint16_t> indices(moved.begin(), moved.end());
      a.sparse.indices.bufferView = AddView(indices.data(), indices.size() * 2, 0);
      a.sparse.indices.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT;
    } else {
      a.sparse.indices.bufferView = AddView(moved.data(), moved.size() * 4, 0);
      a.sparse.indices.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
    }
    a.sparse.indices.byteOffset = 0;
    a.sparse.values.bufferView = AddView(moved_values.data(), moved_values.size() * 4, 0);
    a.sparse.values.byteOffset = 0;
    if (bounds) {
      // The zeros of the vertices not listed count too.
      const bool all_listed = moved.size() == vertex_count;
      a.minValues.assign(3, all_listed ? std::numeric_limits<double>::infinity() : 0.0);
      a.maxValues.assign(3, all_listed ? -std::numeric_limits<double>::infinity() : 0.0);
      for (size_t i = 0; i < moved_values.size(); ++i) {
        a.minValues[i % 3] = std::min(a.minValues[i % 3], double(moved_values[i]));
        a.maxValues[i % 3] = std::max(a.maxValues[i % 3], double(moved_values[i]));
      }
    }
    m_.accessors.push_back(a);
    return static_cast<int>(m_.accessors.size() - 1);
  }

  template <typename T>
  int AddIntegers(const std::vector<T>& values, int component_type, int type, int width,
                  bool normalized, int target) {
    tinygltf::Accessor a;
    a.bufferView = AddView(values.data(), values.size() * sizeof(T), target);
    a.componentType = component_type;
    a.type = type;
    a.normalized = normalized;
    a.count = values.size() / static_cast<size_t>(width);
    m_.accessors.push_back(a);
    return static_cast<int>(m_.accessors.size() - 1);
  }

 private:
  tinygltf::Model& m_;
};

bool IsIdentity(const runtime::Affine3f& a) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      if (a.m[r][c] != (r == c ? 1.0f : 0.0f)) return false;
  return true;
}

std::vector<double> ColumnMajor(const runtime::Affine3f& a) {
  std::vector<double> m(16, 0.0);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m[static_cast<size_t>(4 * c + r)] = a.m[r][c];
  m[15] = 1;
  return m;
}

// A node's matrix must decompose into translation, rotation and scale
// (glTF 2.0, nodes), which a parent offset with shear does not (non-joint
// nodes scaled unevenly above rotated ones multiply into one). Its linear
// part A splits as (A V) V^T with V the eigenvectors of A^T A (cyclic
// Jacobi, in double): A V has orthogonal columns (a rotation times a scale,
// possibly mirrored) and V^T is a rotation (det V = +1 is kept), two
// matrices glTF can hold. Returns false when A's columns are orthogonal
// already, or A is singular: one node then.
bool SplitSheared(const runtime::Affine3f& a, std::vector<double>* outer, std::vector<double>* inner) {
  double col[3][3];
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r) col[c][r] = a.m[r][c];
  auto dot = [](const double* x, const double* y) { return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]; };
  bool sheared = false;
  for (int i = 0; i < 3; ++i)
    for (int j = i + 1; j < 3; ++j)
      sheared |= std::abs(dot(col[i], col[j])) > 1e-6 * std::sqrt(dot(col[i], col[i]) * dot(col[j], col[j]));
  if (!sheared) return false;
  double b[3][3], v[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) b[i][j] = dot(col[i], col[j]);
  for (int sweep = 0; sweep < 50; ++sweep) {
    const double off = b[0][1] * b[0][1] + b[0][2] * b[0][2] + b[1][2] * b[1][2];
    const double diagonal = b[0][0] * b[0][0] + b[1][1] * b[1][1] + b[2][2] * b[2][2];
    if (off <= 1e-30 * diagonal) break;
    for (const auto& [p, q] : {std::pair{0, 1}, std::pair{0, 2}, std::pair{1, 2}}) {
      if (b[p][q] == 0) continue;
      const double theta = (b[q][q] - b[p][p]) / (2 * b[p][q]);
      const double t = (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1));
      const double c = 1 / std::sqrt(t * t + 1), s = t * c;
      for (int k = 0; k < 3; ++k) {  // B J, then J^T (B J); V J
        const double bkp = b[k][p], bkq = b[k][q];
        b[k][p] = c * bkp - s * bkq;
        b[k][q] = s * bkp + c * bkq;
      }
      for (int k = 0; k < 3; ++k) {
        const double bpk = b[p][k], bqk = b[q][k];
        b[p][k] = c * bpk - s * bqk;
        b[q][k] = s * bpk + c * bqk;
      }
      for (int k = 0; k < 3; ++k) {
        const double vkp = v[k][p], vkq = v[k][q];
        v[k][p] = c * vkp - s * vkq;
        v[k][q] = s * vkp + c * vkq;
      }
    }
  }
  for (int i = 0; i < 3; ++i)
    if (!(b[i][i] > 1e-24 * (b[0][0] + b[1][1] + b[2][2]))) return false;  // singular
  const double det = v[0][0] * (v[1][1] * v[2][2] - v[1][2] * v[2][1]) -
                     v[0][1] * (v[1][0] * v[2][2] - v[1][2] * v[2][0]) +
                     v[0][2] * (v[1][0] * v[2][1] - v[1][1] * v[2][0]);
  if (det < 0)
    for (int k = 0; k < 3; ++k) v[k][2] = -v[k][2];
  outer->assign(16, 0.0);
  inner->assign(16, 0.0);
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r) {
      double av = 0;
      for (int k = 0; k < 3; ++k) av += a.m[r][k] * v[k][c];
      (*outer)[size_t(4 * c + r)] = av;        // column-major: A V
      (*inner)[size_t(4 * c + r)] = v[c][r];   // V^T
    }
  for (int r = 0; r < 3; ++r) (*outer)[size_t(12 + r)] = a.m[r][3];
  (*outer)[15] = (*inner)[15] = 1;
  return true;
}

void Normalise(double* q, int n) {
  double s = 0;
  for (int i = 0; i < n; ++i) s += q[i] * q[i];
  s = std::sqrt(s);
  for (int i = 0; i < n; ++i) q[i] /= s;
}

// Posed local rotation of joint j: R_rest * Rz * Ry * Rx, normalised in double.
void PosedRotation(const runtime::Rig& rig, uint32_t j, const double* euler, double* q) {
  double rest[4], relative[4];
  for (int c = 0; c < 4; ++c) rest[c] = rig.skeleton.rest_rotations[4 * j + c];
  Normalise(rest, 4);
  rigmath::QuatFromEulerXyz(euler, relative);
  rigmath::QuatMultiply(rest, relative, q);
  Normalise(q, 4);
}

struct PoseKeys {
  std::vector<float> times;
  std::vector<std::vector<float>> rotations, translations;  // per joint: 4 / 3 per key
  std::vector<float> weights;                               // D per key
};

// The driver value at which a linear driver's two morph targets reach weight
// 1: the largest |value| of its range (the examples' span, or the sweep's),
// else pi, the end of every coordinate's range. Weights then stay in [0, 1]
// over the range, where engines that clamp weights (Blender's shape-key
// sliders, three.js) play the file exactly; beyond it a weight exceeds 1.
std::vector<double> LinearTargetScales(const runtime::Rig& rig, const GltfExportOptions& o) {
  std::vector<double> scales(rig.drivers.size(), kPi);
  for (size_t d = 0; d < o.driver_ranges.size(); ++d) {
    const double extent = std::max(std::abs(o.driver_ranges[d].first), std::abs(o.driver_ranges[d].second));
    if (extent > 0) scales[d] = std::min(extent, kPi);
  }
  return scales;
}

void AddPoseKey(const runtime::Rig& rig, const std::vector<double>& linear_scales, double time, const double* euler,
                const double* translations, PoseKeys* keys) {
  const uint32_t J = rig.skeleton.joint_count;
  keys->rotations.resize(J);
  keys->translations.resize(J);
  keys->times.push_back(static_cast<float>(time));
  for (uint32_t j = 0; j < J; ++j) {
    double q[4];
    PosedRotation(rig, j, euler + 3 * j, q);
    for (int c = 0; c < 4; ++c) keys->rotations[j].push_back(static_cast<float>(q[c]));
    for (int c = 0; c < 3; ++c)
      keys->translations[j].push_back(translations != nullptr
                                          ? static_cast<float>(translations[3 * j + c])
                                          : rig.skeleton.rest_translations[3 * j + c]);
  }
  // Morph weights are the basis activations of the value the runtime reads
  // from the pose (its coordinate of the rotation, from float angles): a
  // table's hat functions, or for a linear driver value v and scale s the
  // pair (max(v, 0) / s, max(-v, 0) / s).
  for (size_t di = 0; di < rig.drivers.size(); ++di) {
    const runtime::Driver& d = rig.drivers[di];
    const float angles[3] = {float(euler[3 * d.joint]), float(euler[3 * d.joint + 1]), float(euler[3 * d.joint + 2])};
    const double value = double(runtime::DriverValueFromEuler(d, angles));
    if (d.model != runtime::DriverModel::kTable) {
      keys->weights.push_back(static_cast<float>(std::max(value, 0.0) / linear_scales[di]));
      keys->weights.push_back(static_cast<float>(std::max(-value, 0.0) / linear_scales[di]));
      continue;
    }
    double activations[runtime::kMaxDriverKeys];
    runtime::DriverBasisActivations<double>(d, rig.driver_keys.data(), value, activations);
    for (uint32_t i = 0; i < runtime::DriverBasisCount(d); ++i)
      keys->weights.push_back(static_cast<float>(activations[i]));
  }
}

void AddAnimation(ModelBuilder& b, tinygltf::Model& m, const runtime::Rig& rig, const std::string& name,
                  const std::vector<int>& joint_nodes, int mesh_node, const PoseKeys& keys) {
  tinygltf::Animation animation;
  animation.name = name;
  const int input = b.AddFloats(keys.times, TINYGLTF_TYPE_SCALAR, 1, 0, true);
  auto add = [&](int output, int node, const char* path) {
    tinygltf::AnimationSampler sampler;
    sampler.input = input;
    sampler.output = output;
    sampler.interpolation = "LINEAR";
    animation.samplers.push_back(sampler);
    tinygltf::AnimationChannel channel;
    channel.sampler = static_cast<int>(animation.samplers.size() - 1);
    channel.target_node = node;
    channel.target_path = path;
    animation.channels.push_back(channel);
  };
  for (uint32_t j = 0; j < rig.skeleton.joint_count; ++j) {
    add(b.AddFloats(keys.rotations[j], TINYGLTF_TYPE_VEC4, 4, 0, false), joint_nodes[j], "rotation");
    add(b.AddFloats(keys.translations[j], TINYGLTF_TYPE_VEC3, 3, 0, false), joint_nodes[j], "translation");
  }
  if (!rig.drivers.empty())
    add(b.AddFloats(keys.weights, TINYGLTF_TYPE_SCALAR, 1, 0, false), mesh_node, "weights");
  m.animations.push_back(std::move(animation));
}

Status CheckOptions(const runtime::Rig& rig, const GltfExportOptions& o) {
  const uint32_t J = rig.skeleton.joint_count;
  if (o.triangles.size() % 3 != 0)
    return Status::Error("triangle index count " + Num(o.triangles.size()) + " is not a multiple of 3");
  for (const uint32_t index : o.triangles)
    if (index >= rig.vertex_count)
      return Status::Error("triangle index " + Num(index) + " is out of range (the rig has " +
                           Num(rig.vertex_count) + " vertices)");
  if (!o.joint_names.empty() && o.joint_names.size() != J)
    return Status::Error(Num(o.joint_names.size()) + " joint names for " + Num(J) + " joints");
  for (const GltfExportPose& pose : o.poses) {
    if (pose.euler_rad.size() != 3 * size_t(J) ||
        (!pose.translations.empty() && pose.translations.size() != 3 * size_t(J)))
      return Status::Error("pose \"" + pose.name + "\" does not have 3 angles (and translations) per joint");
    for (double v : pose.euler_rad)
      if (!std::isfinite(v)) return Status::Error("pose \"" + pose.name + "\" is not finite");
    for (double v : pose.translations)
      if (!std::isfinite(v)) return Status::Error("pose \"" + pose.name + "\" is not finite");
  }
  if (!o.driver_ranges.empty() && o.driver_ranges.size() != rig.drivers.size())
    return Status::Error(Num(o.driver_ranges.size()) + " sweep ranges for " + Num(rig.drivers.size()) +
                         " drivers");
  for (const auto& [low, high] : o.driver_ranges)
    if (!std::isfinite(low) || !std::isfinite(high) || low > high)
      return Status::Error("a sweep range is not finite or has low > high");
  if (o.error_values.size() != (o.error_colors.empty() ? 0 : size_t(rig.vertex_count)) ||
      o.error_colors.size() != (o.error_values.empty() ? 0 : 3 * size_t(rig.vertex_count)))
    return Status::Error("an error map needs one value and one colour per vertex");
  for (float c : o.error_colors)
    if (!(c >= 0 && c <= 1)) return Status::Error("an error map colour is outside [0, 1]");
  for (float v : o.error_values)
    if (!std::isfinite(v)) return Status::Error("an error map value is not finite");
  if (!o.error_values.empty() && !(std::isfinite(o.error_map_high) && o.error_map_high > 0))
    return Status::Error("an error map's top value must be positive");
  if (!(std::isfinite(o.sweep_default) && o.sweep_default > 0))
    return Status::Error("the default sweep range must be positive");
  return Status::Ok();
}

// Joint j's node name: its name in the rig file, or "#j" when it has none.
std::string JointName(const GltfExportOptions& o, uint32_t j) {
  return o.joint_names.empty() ? "#" + Num(j) : o.joint_names[j];
}

// The skeleton's nodes: each joint's, and the skin's skeleton root (-1: none).
struct SkeletonNodes {
  std::vector<int> joints;
  int root = -1;
};

// Each joint's node under its parent's (through its parent offset's nodes
// when that is not the identity). A skin's joints must have a common root
// (glTF 2.0, skins): with several root joints (several root bones under an
// armature's node, say) their chains hang under one identity node, the
// skin's skeleton root; with one, there is none.
SkeletonNodes AddSkeleton(tinygltf::Model& m, const runtime::Rig& rig, const GltfExportOptions& o) {
  const uint32_t J = rig.skeleton.joint_count;
  SkeletonNodes out;
  const auto root_joints = std::count_if(rig.skeleton.parents.begin(), rig.skeleton.parents.end(),
                                         [](int32_t parent) { return parent < 0; });
  if (root_joints > 1) {
    tinygltf::Node root;
    root.name = "skeleton";
    m.nodes.push_back(root);
    out.root = static_cast<int>(m.nodes.size() - 1);
    m.scenes[0].nodes.push_back(out.root);
  }
  out.joints.resize(J);
  for (uint32_t j = 0; j < J; ++j) {
    const int32_t parent = rig.skeleton.parents[j];
    int attach = parent < 0 ? out.root : out.joints[static_cast<size_t>(parent)];  // node to hang under
    if (!IsIdentity(rig.skeleton.parent_offsets[j])) {
      std::vector<double> outer, inner;
      const bool split = SplitSheared(rig.skeleton.parent_offsets[j], &outer, &inner);
      std::vector<std::pair<std::string, std::vector<double>>> nodes;
      if (split) nodes = {{".parent_offset", outer}, {".parent_offset.rotation", inner}};
      else nodes = {{".parent_offset", ColumnMajor(rig.skeleton.parent_offsets[j])}};
      for (auto& [suffix, matrix] : nodes) {
        tinygltf::Node offset;
        offset.name = JointName(o, j) + suffix;
        offset.matrix = std::move(matrix);
        m.nodes.push_back(offset);
        const int index = static_cast<int>(m.nodes.size() - 1);
        if (attach < 0) m.scenes[0].nodes.push_back(index);
        else m.nodes[static_cast<size_t>(attach)].children.push_back(index);
        attach = index;
      }
    }
    tinygltf::Node node;
    node.name = JointName(o, j);
    double q[4];
    for (int c = 0; c < 4; ++c) q[c] = rig.skeleton.rest_rotations[4 * j + c];
    Normalise(q, 4);
    node.rotation.assign(q, q + 4);
    for (int c = 0; c < 3; ++c) {
      node.translation.push_back(rig.skeleton.rest_translations[3 * j + c]);
      node.scale.push_back(rig.skeleton.rest_scales[3 * j + c]);
    }
    m.nodes.push_back(node);
    out.joints[j] = static_cast<int>(m.nodes.size() - 1);
    if (attach < 0) m.scenes[0].nodes.push_back(out.joints[j]);
    else m.nodes[static_cast<size_t>(attach)].children.push_back(out.joints[j]);
  }
  return out;
}

void AddSkin(ModelBuilder& b, tinygltf::Model& m, const runtime::Rig& rig, const SkeletonNodes& nodes) {
  std::vector<float> inverse_bind;
  for (uint32_t j = 0; j < rig.skeleton.joint_count; ++j)
    for (double v : ColumnMajor(rig.skeleton.inverse_bind[j])) inverse_bind.push_back(static_cast<float>(v));
  tinygltf::Skin skin;
  skin.name = "skin";
  skin.joints = nodes.joints;
  skin.skeleton = nodes.root;
  skin.inverseBindMatrices = b.AddFloats(inverse_bind, TINYGLTF_TYPE_MAT4, 16, 0, false);
  m.skins.push_back(skin);
}

// POSITION, NORMAL and TANGENT (when the rig has them; directions unit length
// and w = +-1, as the validator checks them), and the error map: COLOR_0,
// which any viewer shows, its values (_ERROR) and what they measure (the
// asset's extras).
void AddVertexAttributes(ModelBuilder& b, tinygltf::Model& m, const runtime::Rig& rig, const GltfExportOptions& o,
                         tinygltf::Primitive* primitive) {
  const uint32_t V = rig.vertex_count;
  std::vector<float> positions(rig.rest_positions.begin(), rig.rest_positions.end());
  primitive->attributes["POSITION"] = b.AddFloats(positions, TINYGLTF_TYPE_VEC3, 3, TINYGLTF_TARGET_ARRAY_BUFFER, true);
  if (!rig.rest_normals.empty()) {
    std::vector<float> n(rig.rest_normals.begin(), rig.rest_normals.end());
    for (size_t v = 0; v < V; ++v) {
      double d[3] = {n[3 * v], n[3 * v + 1], n[3 * v + 2]};
      const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      if (len > 0)
        for (int c = 0; c < 3; ++c) n[3 * v + c] = static_cast<float>(d[c] / len);
    }
    primitive->attributes["NORMAL"] = b.AddFloats(n, TINYGLTF_TYPE_VEC3, 3, TINYGLTF_TARGET_ARRAY_BUFFER, false);
  }
  if (!rig.rest_tangents.empty()) {
    std::vector<float> t(rig.rest_tangents.begin(), rig.rest_tangents.end());
    for (size_t v = 0; v < V; ++v) {
      const double len = std::sqrt(double(t[4 * v]) * t[4 * v] + double(t[4 * v + 1]) * t[4 * v + 1] +
                                   double(t[4 * v + 2]) * t[4 * v + 2]);
      if (len > 0)
        for (int c = 0; c < 3; ++c) t[4 * v + c] = static_cast<float>(t[4 * v + c] / len);
    }
    primitive->attributes["TANGENT"] = b.AddFloats(t, TINYGLTF_TYPE_VEC4, 4, TINYGLTF_TARGET_ARRAY_BUFFER, false);
  }
  if (o.error_values.empty()) return;
  primitive->attributes["COLOR_0"] =
      b.AddFloats(o.error_colors, TINYGLTF_TYPE_VEC3, 3, TINYGLTF_TARGET_ARRAY_BUFFER, false);
  primitive->attributes["_ERROR"] =
      b.AddFloats(o.error_values, TINYGLTF_TYPE_SCALAR, 1, TINYGLTF_TARGET_ARRAY_BUFFER, false);
  tinygltf::Value::Object map;
  map["quantity"] = tinygltf::Value(o.error_map_quantity);
  map["scale"] = tinygltf::Value(o.error_map_scale);
  map["attribute"] = tinygltf::Value(std::string("_ERROR"));
  map["low"] = tinygltf::Value(0.0);
  map["high"] = tinygltf::Value(o.error_map_high);
  tinygltf::Value::Object extras;
  extras["skinffdErrorMap"] = tinygltf::Value(std::move(map));
  m.asset.extras = tinygltf::Value(std::move(extras));
}

// JOINTS_n and WEIGHTS_n, sets of 4 slots: a joint named twice in one vertex
// is merged into its first slot (glTF forbids duplicates; the sum of
// unorm16 weights is unchanged); unused slots are joint 0, weight 0.
void AddSkinAttributes(ModelBuilder& b, const runtime::Rig& rig, tinygltf::Primitive* primitive) {
  const uint32_t J = rig.skeleton.joint_count, V = rig.vertex_count, K = rig.weights.influences;
  const uint32_t sets = (K + 3) / 4, slots = 4 * sets;
  std::vector<uint16_t> all_weights(size_t(V) * slots, 0), all_joints(size_t(V) * slots, 0);
  for (size_t v = 0; v < V; ++v) {
    uint32_t used = 0;
    for (uint32_t k = 0; k < K; ++k) {
      const uint16_t w = rig.weights.weights[v * K + k];
      const auto j = static_cast<uint16_t>(runtime::JointIndex(rig.weights, v * K + k));
      if (w == 0) continue;
      uint32_t s = 0;
      while (s < used && all_joints[v * slots + s] != j) ++s;
      if (s == used) all_joints[v * slots + used++] = j;
      all_weights[v * slots + s] = static_cast<uint16_t>(all_weights[v * slots + s] + w);
    }
  }
  for (uint32_t set = 0; set < sets; ++set) {
    std::vector<uint16_t> weights(4 * size_t(V)), joints16(4 * size_t(V));
    for (size_t v = 0; v < V; ++v)
      for (uint32_t c = 0; c < 4; ++c) {
        weights[4 * v + c] = all_weights[v * slots + 4 * set + c];
        joints16[4 * v + c] = all_joints[v * slots + 4 * set + c];
      }
    const std::string suffix = std::to_string(set);
    if (J <= 256) {
      std::vector<uint8_t> joints8(joints16.begin(), joints16.end());
      primitive->attributes["JOINTS_" + suffix] = b.AddIntegers(
          joints8, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE, TINYGLTF_TYPE_VEC4, 4, false, TINYGLTF_TARGET_ARRAY_BUFFER);
    } else {
      primitive->attributes["JOINTS_" + suffix] = b.AddIntegers(
          joints16, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TYPE_VEC4, 4, false, TINYGLTF_TARGET_ARRAY_BUFFER);
    }
    primitive->attributes["WEIGHTS_" + suffix] = b.AddIntegers(
        weights, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TYPE_VEC4, 4, true, TINYGLTF_TARGET_ARRAY_BUFFER);
  }
}

// Triangles (u16 indices up to 65,535 vertices), or points when the export
// was given none.
void AddIndices(ModelBuilder& b, const runtime::Rig& rig, const GltfExportOptions& o, tinygltf::Primitive* primitive) {
  const uint32_t V = rig.vertex_count;
  if (o.triangles.empty()) {
    primitive->mode = TINYGLTF_MODE_POINTS;
    return;
  }
  primitive->mode = TINYGLTF_MODE_TRIANGLES;
  if (V <= 65535) {
    std::vector<uint16_t> indices(o.triangles.begin(), o.triangles.end());
    primitive->indices = b.AddIntegers(indices, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TYPE_SCALAR, 1, false,
                                       TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
  } else {
    primitive->indices = b.AddIntegers(o.triangles, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, 1,
                                       false, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
  }
}

// The correctives as morph targets: one per table key (weight: its hat
// function), two per linear driver (the delta per radian times +s and -s),
// each named after the driver value at which its weight is 1; the names and
// values go in the mesh's extras.
Status AddMorphTargets(ModelBuilder& b, const runtime::Rig& rig, const runtime::Deformer& deformer,
                       const GltfExportOptions& o, const std::vector<double>& linear_scales,
                       tinygltf::Primitive* primitive, tinygltf::Mesh* mesh) {
  const uint32_t V = rig.vertex_count;
  const bool normals = !rig.rest_normals.empty(), tangents = !rig.rest_tangents.empty();
  const size_t per_basis = 3 * size_t(V);
  std::vector<tinygltf::Value> target_names, target_values;
  std::vector<float> dp(per_basis), dn(normals ? per_basis : 0), dt(tangents ? per_basis : 0);
  auto add_target = [&](size_t basis, double scale, const std::string& name, double value) -> Status {
    std::map<std::string, int> target;
    SKINFFD_RETURN_IF_ERROR(deformer.ComputeBasisDeltas(uint32_t(basis), dp, dn, dt));
    std::vector<float> scaled(dp.size());
    for (size_t i = 0; i < dp.size(); ++i) scaled[i] = static_cast<float>(scale * double(dp[i]));
    target["POSITION"] = b.AddMorphDeltas(scaled, true, V);
    if (normals) {
      for (size_t i = 0; i < dn.size(); ++i) scaled[i] = static_cast<float>(scale * double(dn[i]));
      target["NORMAL"] = b.AddMorphDeltas(scaled, false, V);
    }
    if (tangents) {
      for (size_t i = 0; i < dt.size(); ++i) scaled[i] = static_cast<float>(scale * double(dt[i]));
      target["TANGENT"] = b.AddMorphDeltas(scaled, false, V);
    }
    primitive->targets.push_back(target);
    char degrees[32];
    std::snprintf(degrees, sizeof degrees, "@%.6gdeg", value * 180.0 / kPi);
    target_names.emplace_back(name + degrees);
    target_values.emplace_back(value);
    mesh->weights.push_back(0.0);
    return Status::Ok();
  };
  size_t basis = 0;
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    const runtime::Driver& drv = rig.drivers[d];
    const std::string name = JointName(o, drv.joint) + ':' + runtime::DriverCoordinateName(drv.coordinate, drv.axis);
    if (drv.model == runtime::DriverModel::kTable) {
      for (uint32_t i = 0; i < drv.key_count; ++i, ++basis)
        SKINFFD_RETURN_IF_ERROR(add_target(basis, 1.0, name, double(rig.driver_keys[drv.key_offset + i])));
    } else {
      SKINFFD_RETURN_IF_ERROR(add_target(basis, linear_scales[d], name, linear_scales[d]));
      SKINFFD_RETURN_IF_ERROR(add_target(basis, -linear_scales[d], name, -linear_scales[d]));
      ++basis;
    }
  }
  if (rig.drivers.empty()) return Status::Ok();
  tinygltf::Value::Object extras;
  extras["targetNames"] = tinygltf::Value(std::move(target_names));
  extras["targetDriverValues"] = tinygltf::Value(std::move(target_values));  // radians at weight 1
  mesh->extras = tinygltf::Value(std::move(extras));
  return Status::Ok();
}

// The "sweep" animation's keys: each driver in turn from rest to the low
// end of its range, to the high end and back, the others at rest, keys at
// most kSweepStep apart.
PoseKeys SweepKeys(const runtime::Rig& rig, const GltfExportOptions& o, const std::vector<double>& linear_scales) {
  PoseKeys keys;
  std::vector<double> euler(3 * size_t(rig.skeleton.joint_count), 0.0);
  double time = 0;
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    auto [low, high] = o.driver_ranges.empty() ? std::pair{-o.sweep_default, o.sweep_default} : o.driver_ranges[d];
    // Every coordinate is an angle of one rotation, read in [-pi, pi]
    // (runtime::DriverValueFromEuler): a wider range repeats itself, and
    // clamping bounds the sweep at 3 x 72 keys per driver whatever the
    // input says.
    low = std::max(low, -kPi), high = std::min(high, kPi);
    // The Euler angle whose rotation alone moves this coordinate by as
    // much: a twist's own axis, a swing component's axis.
    const runtime::Driver& drv = rig.drivers[d];
    const uint32_t offset = drv.coordinate == runtime::DriverCoordinate::kSwingA   ? 1
                            : drv.coordinate == runtime::DriverCoordinate::kSwingB ? 2
                                                                                   : 0;
    const size_t slot = 3 * size_t(drv.joint) + (drv.axis + offset) % 3;
    const double legs[4] = {0, low, high, 0};
    if (d == 0) AddPoseKey(rig, linear_scales, time, euler.data(), nullptr, &keys);
    for (int leg = 0; leg < 3; ++leg) {
      const double from = legs[leg], to = legs[leg + 1];
      const int steps = std::max(1, static_cast<int>(std::ceil(std::abs(to - from) / kSweepStep)));
      for (int s = 1; s <= steps; ++s) {
        euler[slot] = from + (to - from) * s / steps;
        time += kSweepKeySeconds;
        AddPoseKey(rig, linear_scales, time, euler.data(), nullptr, &keys);
      }
    }
    euler[slot] = 0;
  }
  return keys;
}

// The whole document: skeleton nodes, skin, mesh (attributes, indices, morph
// targets) and its node, then the animations. Buffer views in that order.
Status BuildModel(const runtime::Rig& rig, const runtime::Deformer& deformer, const GltfExportOptions& o,
                  tinygltf::Model* model) {
  tinygltf::Model& m = *model;
  ModelBuilder b(&m);
  m.asset.version = "2.0";
  m.asset.generator = o.generator;
  m.scenes.emplace_back();
  m.defaultScene = 0;

  const SkeletonNodes skeleton = AddSkeleton(m, rig, o);
  AddSkin(b, m, rig, skeleton);

  tinygltf::Primitive primitive;
  AddVertexAttributes(b, m, rig, o, &primitive);
  AddSkinAttributes(b, rig, &primitive);
  AddIndices(b, rig, o, &primitive);
  tinygltf::Mesh mesh;
  mesh.name = "rig";
  const std::vector<double> linear_scales = LinearTargetScales(rig, o);
  SKINFFD_RETURN_IF_ERROR(AddMorphTargets(b, rig, deformer, o, linear_scales, &primitive, &mesh));
  mesh.primitives.push_back(primitive);
  m.meshes.push_back(mesh);
  tinygltf::Node mesh_node;
  mesh_node.name = "rig";
  mesh_node.mesh = 0;
  mesh_node.skin = 0;
  m.nodes.push_back(mesh_node);
  const int mesh_node_index = static_cast<int>(m.nodes.size() - 1);
  m.scenes[0].nodes.insert(m.scenes[0].nodes.begin(), mesh_node_index);

  if (!o.poses.empty()) {
    PoseKeys keys;
    for (size_t i = 0; i < o.poses.size(); ++i)
      AddPoseKey(rig, linear_scales, double(i), o.poses[i].euler_rad.data(),
                 o.poses[i].translations.empty() ? nullptr : o.poses[i].translations.data(), &keys);
    AddAnimation(b, m, rig, "examples", skeleton.joints, mesh_node_index, keys);
  }
  if (o.sweep && !rig.drivers.empty())
    AddAnimation(b, m, rig, "sweep", skeleton.joints, mesh_node_index, SweepKeys(rig, o, linear_scales));
  return Status::Ok();
}


}  // namespace

Status SerializeRigAsGltf(const runtime::Rig& rig, const GltfExportOptions& options, bool binary,
                          std::string* bytes) {
  std::unique_ptr<runtime::Deformer> deformer;
  SKINFFD_RETURN_IF_ERROR(runtime::Deformer::Create(rig, &deformer));
  SKINFFD_RETURN_IF_ERROR(CheckOptions(rig, options));
  tinygltf::Model model;
  SKINFFD_RETURN_IF_ERROR(BuildModel(rig, *deformer, options, &model));
  std::ostringstream stream;
  try {
    tinygltf::TinyGLTF writer;
    if (!writer.WriteGltfSceneToStream(&model, stream, /*prettyPrint=*/!binary, binary))
      return Status::Error("tinygltf could not serialise the glTF");
  } catch (const std::exception& e) {
    return Status::Error(std::string("cannot serialise the glTF: ") + e.what());
  }
  *bytes = std::move(stream).str();
  return Status::Ok();
}

Status WriteRigAsGltf(const std::string& path, const runtime::Rig& rig, const GltfExportOptions& options) {
  std::string extension = std::filesystem::path(path).extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(), [](unsigned char c) { return std::tolower(c); });
  if (extension != ".gltf" && extension != ".glb")
    return Status::Error(path + ": a glTF output must end in .gltf (JSON, embedded buffer) or .glb (binary)");
  std::string bytes;
  SKINFFD_RETURN_IF_ERROR(SerializeRigAsGltf(rig, options, HasGlbExtension(path), &bytes).WithContext(path));
  return WriteFileAtomically(path, bytes);
}

}  // namespace skinffd::formats

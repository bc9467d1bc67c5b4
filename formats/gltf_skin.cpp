// SPDX-License-Identifier: MIT
#include "formats/gltf_skin.h"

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
#include <functional>
#include <queue>
#include <span>
#include <string_view>

#include "formats/gltf_document.h"
#include "formats/atomic_file.h"
#include "runtime/rig.h"
#include "runtime/rig_math.h"

namespace skinffd::formats {

namespace {

static_assert(std::endian::native == std::endian::little,
              "glTF buffers are little-endian and are read without byte swapping");

constexpr Affine3d kIdentity{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};

// A weight sum within this of 1 is accepted as is (exporters writing float
// weights are typically off by ~1e-7). Normalised integer weights may also be
// off by half a quantisation step per slot; that is added on top.
constexpr double kWeightSumTolerance = 1e-3;

// JOINTS_n/WEIGHTS_n pairs read per primitive (4 influences each).
constexpr uint32_t kMaxInfluenceSets = 8;

constexpr int kFloatOnly[] = {kFloat};
constexpr int kWeightComponents[] = {kFloat, kUnsignedByte, kUnsignedShort};
constexpr int kJointComponents[] = {kUnsignedByte, kUnsignedShort};
constexpr int kIndexComponents[] = {kUnsignedByte, kUnsignedShort, kUnsignedInt};

constexpr std::string_view kVertexLimit = "the vertex limit";
constexpr AccessorRule kPositionRule{"POSITION", TINYGLTF_TYPE_VEC3, kFloatOnly, false,
                                     runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kNormalRule{"NORMAL", TINYGLTF_TYPE_VEC3, kFloatOnly, false,
                                   runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kTangentRule{"TANGENT", TINYGLTF_TYPE_VEC4, kFloatOnly, false,
                                    runtime::kMaxVertices, kVertexLimit};
// A morph target's attributes are displacements, VEC3 each (TANGENT too).
constexpr AccessorRule kTargetPositionRule{"target POSITION", TINYGLTF_TYPE_VEC3, kFloatOnly, false,
                                           runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kTargetNormalRule{"target NORMAL", TINYGLTF_TYPE_VEC3, kFloatOnly, false,
                                         runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kTargetTangentRule{"target TANGENT", TINYGLTF_TYPE_VEC3, kFloatOnly, false,
                                          runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kJointsRule{"JOINTS", TINYGLTF_TYPE_VEC4, kJointComponents, false,
                                   runtime::kMaxVertices, kVertexLimit};
constexpr AccessorRule kWeightsRule{"WEIGHTS", TINYGLTF_TYPE_VEC4, kWeightComponents, true,
                                    runtime::kMaxVertices, kVertexLimit};
// Vertex and joint indices are uint32 throughout skinffd.
constexpr AccessorRule kIndicesRule{"indices", TINYGLTF_TYPE_SCALAR, kIndexComponents, false,
                                    UINT32_MAX, "the uint32 range"};
constexpr AccessorRule kInverseBindRule{"inverseBindMatrices", TINYGLTF_TYPE_MAT4, kFloatOnly,
                                        false, runtime::kMaxJoints, "the joint limit"};


std::string Num(size_t n) { return std::to_string(n); }

std::string FormatNumber(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", value);
  return text;
}

// Quantisation step of a weight accessor's components (0 for float).
double WeightQuantum(const tinygltf::Accessor& accessor) {
  switch (accessor.componentType) {
    case kUnsignedByte: return 1.0 / 255.0;
    case kUnsignedShort: return 1.0 / 65535.0;
    default: return 0.0;
  }
}

// --------------------------------------------------------- node transforms

struct Trs {
  std::array<double, 3> t{0, 0, 0};
  std::array<double, 4> q{0, 0, 0, 1};
  std::array<double, 3> s{1, 1, 1};
};

bool AllFinite(std::span<const double> values) {
  return std::all_of(values.begin(), values.end(), [](double v) { return std::isfinite(v); });
}

// glTF's column-major 4x4 as a row-major 3x4; fails unless the bottom row is 0 0 0 1.
Status AffineFromColumnMajor(std::span<const double> m, Affine3d* out) {
  if (!AllFinite(m)) return Status::Error("matrix is not finite");
  constexpr double kTolerance = 1e-6;
  if (std::abs(m[3]) > kTolerance || std::abs(m[7]) > kTolerance || std::abs(m[11]) > kTolerance ||
      std::abs(m[15] - 1) > kTolerance)
    return Status::Error("matrix is not affine (bottom row is not 0 0 0 1)");
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) (*out)[4 * r + c] = m[4 * c + r];
  return Status::Ok();
}

// Unit quaternion (x, y, z, w) of a row-major rotation matrix (Shepperd's
// method: divide by the largest of the four candidates for stability).
std::array<double, 4> QuatFromRotationMatrix(const double* r) {
  const double trace = r[0] + r[4] + r[8];
  std::array<double, 4> q;
  if (trace >= r[0] && trace >= r[4] && trace >= r[8]) {
    const double w4 = 2 * std::sqrt(1 + trace);
    q = {(r[7] - r[5]) / w4, (r[2] - r[6]) / w4, (r[3] - r[1]) / w4, w4 / 4};
  } else if (r[0] >= r[4] && r[0] >= r[8]) {
    const double x4 = 2 * std::sqrt(1 + r[0] - r[4] - r[8]);
    q = {x4 / 4, (r[1] + r[3]) / x4, (r[2] + r[6]) / x4, (r[7] - r[5]) / x4};
  } else if (r[4] >= r[8]) {
    const double y4 = 2 * std::sqrt(1 - r[0] + r[4] - r[8]);
    q = {(r[1] + r[3]) / y4, y4 / 4, (r[5] + r[7]) / y4, (r[2] - r[6]) / y4};
  } else {
    const double z4 = 2 * std::sqrt(1 - r[0] - r[4] + r[8]);
    q = {(r[2] + r[6]) / z4, (r[5] + r[7]) / z4, z4 / 4, (r[3] - r[1]) / z4};
  }
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (double& v : q) v /= norm;
  return q;
}

// Splits an affine into translation * rotation * scale. A mirroring matrix
// gets a negative x scale. Fails when the matrix has shear (or a zero axis),
// detected by recomposing and comparing.
Status DecomposeAffine(const Affine3d& m, Trs* trs) {
  Trs result;
  double max_scale = 0;
  for (int c = 0; c < 3; ++c) {
    result.t[c] = m[4 * c + 3];
    result.s[c] = std::hypot(m[c], m[4 + c], m[8 + c]);
    max_scale = std::max(max_scale, result.s[c]);
  }
  if (!(std::min({result.s[0], result.s[1], result.s[2]}) > 1e-9 * max_scale))
    return Status::Error("matrix has a zero scale axis; cannot decompose into TRS");
  if (rigmath::AffineDeterminant(m.data()) < 0) result.s[0] = -result.s[0];
  double rotation[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) rotation[3 * r + c] = m[4 * r + c] / result.s[c];
  result.q = QuatFromRotationMatrix(rotation);

  Affine3d back;
  rigmath::AffineFromTrs(result.t.data(), result.q.data(), result.s.data(), back.data());
  for (int i = 0; i < 12; ++i) {
    if (std::abs(back[i] - m[i]) > 1e-5 * std::max(1.0, max_scale))
      return Status::Error("matrix has shear; cannot decompose into translation/rotation/scale");
  }
  *trs = result;
  return Status::Ok();
}

// A node's TRS: its own, or its matrix decomposed.
Status NodeTrs(const tinygltf::Node& node, Trs* trs) {
  if (!node.matrix.empty()) {
    if (node.matrix.size() != 16) return Status::Error("matrix does not have 16 numbers");
    Affine3d m;
    SKINFFD_RETURN_IF_ERROR(AffineFromColumnMajor(node.matrix, &m));
    return DecomposeAffine(m, trs);
  }
  Trs result;
  if (!node.translation.empty()) {
    if (node.translation.size() != 3) return Status::Error("translation does not have 3 numbers");
    std::copy_n(node.translation.begin(), 3, result.t.begin());
  }
  if (!node.rotation.empty()) {
    if (node.rotation.size() != 4) return Status::Error("rotation does not have 4 numbers");
    std::copy_n(node.rotation.begin(), 4, result.q.begin());
  }
  if (!node.scale.empty()) {
    if (node.scale.size() != 3) return Status::Error("scale does not have 3 numbers");
    std::copy_n(node.scale.begin(), 3, result.s.begin());
  }
  if (!AllFinite(result.t) || !AllFinite(result.q) || !AllFinite(result.s))
    return Status::Error("transform is not finite");
  // Exporters write float quaternions; renormalise, but refuse a non-rotation.
  const double norm = std::hypot(result.q[0], result.q[1], std::hypot(result.q[2], result.q[3]));
  if (std::abs(norm - 1) > 1e-3) return Status::Error("rotation is not a unit quaternion");
  for (double& v : result.q) v /= norm;
  *trs = result;
  return Status::Ok();
}

Status NodeLocalMatrix(const tinygltf::Node& node, Affine3d* m) {
  if (!node.matrix.empty()) {
    if (node.matrix.size() != 16) return Status::Error("matrix does not have 16 numbers");
    return AffineFromColumnMajor(node.matrix, m);
  }
  Trs trs;
  SKINFFD_RETURN_IF_ERROR(NodeTrs(node, &trs));
  rigmath::AffineFromTrs(trs.t.data(), trs.q.data(), trs.s.data(), m->data());
  return Status::Ok();
}

// ---------------------------------------------------------------- skeleton

std::string NodeLabel(int node) { return "node " + std::to_string(node); }

// Walks up from a joint's node to its nearest ancestor that is a joint,
// multiplying the local matrices of the non-joint nodes passed on the way.
Status FindParentJoint(const tinygltf::Model& gltf, const std::vector<int>& node_parents,
                       const std::vector<int>& joint_of_node, int node, int* parent_joint,
                       Affine3d* offset) {
  Affine3d product = kIdentity;
  int ancestor = node_parents[static_cast<size_t>(node)];
  while (ancestor != -1 && joint_of_node[static_cast<size_t>(ancestor)] == -1) {
    Affine3d local, above;
    SKINFFD_RETURN_IF_ERROR(NodeLocalMatrix(gltf.nodes[static_cast<size_t>(ancestor)], &local)
                                .WithContext(NodeLabel(ancestor)));
    rigmath::AffineMultiply(local.data(), product.data(), above.data());
    product = above;
    ancestor = node_parents[static_cast<size_t>(ancestor)];
  }
  *parent_joint = ancestor == -1 ? -1 : joint_of_node[static_cast<size_t>(ancestor)];
  *offset = product;
  return Status::Ok();
}

// Parents-first order of joints given each one's parent (-1: root), staying
// as close to the given order as possible: Kahn's algorithm, always taking
// the smallest ready index. Input already parents first comes out unchanged.
std::vector<uint32_t> ParentsFirstOrder(const std::vector<int>& parents) {
  std::vector<std::vector<uint32_t>> children(parents.size());
  std::priority_queue<uint32_t, std::vector<uint32_t>, std::greater<>> ready;
  for (uint32_t j = 0; j < parents.size(); ++j) {
    if (parents[j] == -1)
      ready.push(j);
    else
      children[static_cast<size_t>(parents[j])].push_back(j);
  }
  std::vector<uint32_t> order;
  while (!ready.empty()) {
    const uint32_t j = ready.top();
    ready.pop();
    order.push_back(j);
    for (const uint32_t child : children[j]) ready.push(child);
  }
  return order;
}

Status ReadInverseBinds(const tinygltf::Model& gltf, const tinygltf::Skin& skin,
                        std::vector<Affine3d>* inverse_binds) {
  inverse_binds->assign(skin.joints.size(), kIdentity);
  if (skin.inverseBindMatrices < 0) return Status::Ok();  // glTF: identity when absent
  std::vector<double> values;
  SKINFFD_RETURN_IF_ERROR(
      DecodeAccessor(gltf, skin.inverseBindMatrices, kInverseBindRule, &values));
  if (values.size() < 16 * skin.joints.size())
    return Status::Error("inverseBindMatrices has " + Num(values.size() / 16) + " matrices for " +
                         Num(skin.joints.size()) + " joints");
  for (size_t k = 0; k < skin.joints.size(); ++k) {
    SKINFFD_RETURN_IF_ERROR(
        AffineFromColumnMajor(std::span<const double>(values).subspan(16 * k, 16),
                              &(*inverse_binds)[k])
            .WithContext("inverse bind matrix " + Num(k)));
  }
  return Status::Ok();
}

// The skin's joints, parents first; `new_of_skin[k]` is the new index of skin joint k.
Status ReadSkeleton(const tinygltf::Model& gltf, const tinygltf::Skin& skin,
                    std::vector<RestJoint>* joints, std::vector<uint32_t>* new_of_skin) {
  if (skin.joints.empty()) return Status::Error("skin has no joints");
  if (skin.joints.size() > runtime::kMaxJoints)
    return Status::Error("skin has " + Num(skin.joints.size()) + " joints, more than the limit of " +
                         Num(runtime::kMaxJoints));
  std::vector<int> node_parents;
  SKINFFD_RETURN_IF_ERROR(NodeParents(gltf, &node_parents));
  std::vector<int> joint_of_node(gltf.nodes.size(), -1);
  for (size_t k = 0; k < skin.joints.size(); ++k) {
    const int node = skin.joints[k];
    if (node < 0 || static_cast<size_t>(node) >= gltf.nodes.size())
      return Status::Error("skin joint " + Num(k) + " refers to missing " + NodeLabel(node));
    if (joint_of_node[static_cast<size_t>(node)] != -1)
      return Status::Error("skin lists " + NodeLabel(node) + " twice");
    joint_of_node[static_cast<size_t>(node)] = static_cast<int>(k);
  }

  std::vector<RestJoint> by_skin(skin.joints.size());
  std::vector<int> parent_skin(skin.joints.size());
  std::vector<Affine3d> inverse_binds;
  SKINFFD_RETURN_IF_ERROR(ReadInverseBinds(gltf, skin, &inverse_binds));
  for (size_t k = 0; k < skin.joints.size(); ++k) {
    const int node = skin.joints[k];
    const tinygltf::Node& gltf_node = gltf.nodes[static_cast<size_t>(node)];
    RestJoint& joint = by_skin[k];
    joint.name = gltf_node.name.empty() ? "#" + Num(k) : gltf_node.name;
    joint.skin_index = static_cast<uint32_t>(k);
    Trs trs;
    SKINFFD_RETURN_IF_ERROR(NodeTrs(gltf_node, &trs).WithContext(NodeLabel(node)));
    joint.translation = trs.t;
    joint.rotation = trs.q;
    joint.scale = trs.s;
    joint.inverse_bind = inverse_binds[k];
    SKINFFD_RETURN_IF_ERROR(FindParentJoint(gltf, node_parents, joint_of_node, node,
                                            &parent_skin[k], &joint.parent_offset));
  }

  const std::vector<uint32_t> order = ParentsFirstOrder(parent_skin);
  new_of_skin->assign(order.size(), 0);
  for (uint32_t j = 0; j < order.size(); ++j) (*new_of_skin)[order[j]] = j;
  joints->clear();
  for (const uint32_t k : order) {
    RestJoint joint = by_skin[k];
    joint.parent = parent_skin[k] == -1
                       ? -1
                       : static_cast<int32_t>((*new_of_skin)[static_cast<size_t>(parent_skin[k])]);
    joints->push_back(std::move(joint));
  }
  return Status::Ok();
}

// -------------------------------------------------------------------- mesh

// The mesh's primitives concatenated; weights still as stored (skin indices).
struct MeshData {
  std::vector<double> positions;
  std::vector<double> normals;
  std::vector<double> tangents;  // 4V (xyz, handedness w)
  std::vector<uint32_t> triangles;
  uint32_t influences = 0;      // 4 per JOINTS_n/WEIGHTS_n pair
  std::vector<double> joints;   // V*influences, skin joint indices
  std::vector<double> weights;  // V*influences
  double weight_quantum = 0;    // coarsest quantisation step among the weight accessors
  size_t primitives_without_normals = 0, primitives_without_tangents = 0;
  // The mesh as the file shows it: its default morph weights (the node's,
  // else the mesh's), applied to every primitive's attributes.
  std::vector<double> morph_weights;
  std::vector<std::string> warnings;
};

// Adds sum_i w_i * target_i's `attribute` (3 per vertex) to `values`
// (`stride` per vertex: 3, or 4 for TANGENT, whose w the targets leave).
Status AddMorphTargets(const tinygltf::Model& gltf, const tinygltf::Primitive& primitive,
                       std::span<const double> weights, const std::string& attribute, const AccessorRule& rule,
                       size_t stride, std::vector<double>* values) {
  if (weights.empty()) return Status::Ok();
  if (!primitive.targets.empty() && primitive.targets.size() != weights.size())
    return Status::Error("has " + Num(primitive.targets.size()) + " morph targets for " + Num(weights.size()) +
                         " default morph weights");
  const size_t vertex_count = values->size() / stride;
  for (size_t t = 0; t < primitive.targets.size(); ++t) {
    const auto it = primitive.targets[t].find(attribute);
    if (weights[t] == 0 || it == primitive.targets[t].end()) continue;
    std::vector<double> delta;
    SKINFFD_RETURN_IF_ERROR(
        DecodeAccessor(gltf, it->second, rule, &delta).WithContext("morph target " + Num(t)));
    if (delta.size() != 3 * vertex_count)
      return Status::Error("morph target " + Num(t) + ": " + attribute + " has " + Num(delta.size() / 3) +
                           " elements, the primitive " + Num(vertex_count));
    for (size_t v = 0; v < vertex_count; ++v)
      for (size_t c = 0; c < 3; ++c) (*values)[stride * v + c] += weights[t] * delta[3 * v + c];
  }
  return Status::Ok();
}

// Unit length again after morphing (xyz of `stride` per vertex).
void Renormalise(size_t stride, std::vector<double>* values) {
  for (size_t v = 0; v + stride <= values->size(); v += stride) {
    double* d = values->data() + v;
    const double length = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (length > 0)
      for (int c = 0; c < 3; ++c) d[c] /= length;
  }
}

int FindAttribute(const tinygltf::Primitive& primitive, const std::string& name) {
  const auto it = primitive.attributes.find(name);
  return it == primitive.attributes.end() ? -1 : it->second;
}

// Number of JOINTS_n/WEIGHTS_n pairs: n = 0, 1, ... while either exists
// (one without the other is an error where the sets are read, not a set
// silently left out).
uint32_t InfluenceSets(const tinygltf::Primitive& primitive) {
  uint32_t sets = 0;
  while (sets <= kMaxInfluenceSets && (FindAttribute(primitive, "JOINTS_" + std::to_string(sets)) >= 0 ||
                                       FindAttribute(primitive, "WEIGHTS_" + std::to_string(sets)) >= 0))
    ++sets;
  return sets;
}

Status CheckCount(const std::vector<double>& values, size_t components, size_t vertex_count,
                  const std::string& what) {
  if (values.size() != components * vertex_count)
    return Status::Error(what + " has " + Num(values.size() / components) +
                         " elements, POSITION has " + Num(vertex_count));
  return Status::Ok();
}

// Appends the primitive's JOINTS_n/WEIGHTS_n into `mesh->influences` slots per
// vertex; slots beyond the primitive's own sets get weight 0.
Status AppendInfluences(const tinygltf::Model& gltf, const tinygltf::Primitive& primitive,
                        size_t vertex_count, MeshData* mesh) {
  const size_t slots = mesh->influences;
  const size_t base = mesh->joints.size();
  mesh->joints.resize(base + vertex_count * slots, 0.0);
  mesh->weights.resize(base + vertex_count * slots, 0.0);
  for (uint32_t set = 0; 4 * set < slots; ++set) {
    const std::string joints_name = "JOINTS_" + std::to_string(set);
    const std::string weights_name = "WEIGHTS_" + std::to_string(set);
    const int joints_accessor = FindAttribute(primitive, joints_name);
    const int weights_accessor = FindAttribute(primitive, weights_name);
    if (joints_accessor < 0 && weights_accessor < 0) continue;
    if (joints_accessor < 0 || weights_accessor < 0)
      return Status::Error(joints_name + " and " + weights_name + " must come together");
    std::vector<double> joints, weights;
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, joints_accessor, kJointsRule, &joints));
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, weights_accessor, kWeightsRule, &weights));
    SKINFFD_RETURN_IF_ERROR(CheckCount(joints, 4, vertex_count, joints_name));
    SKINFFD_RETURN_IF_ERROR(CheckCount(weights, 4, vertex_count, weights_name));
    mesh->weight_quantum = std::max(
        mesh->weight_quantum, WeightQuantum(gltf.accessors[static_cast<size_t>(weights_accessor)]));
    for (size_t v = 0; v < vertex_count; ++v) {
      for (size_t c = 0; c < 4; ++c) {
        mesh->joints[base + v * slots + 4 * set + c] = joints[4 * v + c];
        mesh->weights[base + v * slots + 4 * set + c] = weights[4 * v + c];
      }
    }
  }
  return Status::Ok();
}

// Appends the primitive's triangles, offset by `vertex_base`. Primitives that
// are not triangle lists keep their vertices but contribute no faces.
Status AppendTriangles(const tinygltf::Model& gltf, const tinygltf::Primitive& primitive,
                       size_t primitive_index, uint32_t vertex_base, size_t vertex_count,
                       MeshData* mesh) {
  if (primitive.mode != TINYGLTF_MODE_TRIANGLES) {
    mesh->warnings.push_back("primitive " + Num(primitive_index) + " has mode " +
                             std::to_string(primitive.mode) +
                             " (not triangles); its faces were skipped");
    return Status::Ok();
  }
  std::vector<double> indices;
  if (primitive.indices >= 0) {
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, primitive.indices, kIndicesRule, &indices));
  } else {  // non-indexed: consecutive vertices form the triangles
    indices.resize(vertex_count);
    for (size_t i = 0; i < vertex_count; ++i) indices[i] = static_cast<double>(i);
  }
  if (indices.size() % 3 != 0)
    return Status::Error(Num(indices.size()) + " triangle indices is not a multiple of 3");
  for (const double index : indices) {
    if (index >= static_cast<double>(vertex_count))
      return Status::Error("triangle index " + Num(static_cast<size_t>(index)) +
                           " is out of range (" + Num(vertex_count) + " vertices)");
    mesh->triangles.push_back(vertex_base + static_cast<uint32_t>(index));
  }
  return Status::Ok();
}

// Positions beyond the rig file's magnitude limit (runtime::kMaxMagnitude)
// are refused where they are read: the fit would run to its end and then
// fail on them with no file named.
Status CheckPositionMagnitudes(std::span<const double> positions) {
  for (size_t i = 0; i < positions.size(); ++i)
    if (!(std::abs(positions[i]) <= runtime::kMaxMagnitude)) {
      char value[32];
      std::snprintf(value, sizeof value, "%g", positions[i]);
      return Status::Error("POSITION element " + Num(i / 3) + " has a coordinate of " + value +
                           ", beyond +-1e8 (the rig file's limit)");
    }
  return Status::Ok();
}

Status AppendPrimitive(const tinygltf::Model& gltf, const tinygltf::Primitive& primitive,
                       size_t primitive_index, MeshData* mesh) {
  const int position_accessor = FindAttribute(primitive, "POSITION");
  if (position_accessor < 0) return Status::Error("has no POSITION");
  std::vector<double> positions;
  SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, position_accessor, kPositionRule, &positions));
  SKINFFD_RETURN_IF_ERROR(
      AddMorphTargets(gltf, primitive, mesh->morph_weights, "POSITION", kTargetPositionRule, 3, &positions));
  SKINFFD_RETURN_IF_ERROR(CheckPositionMagnitudes(positions));
  const size_t vertex_count = positions.size() / 3;
  const size_t vertex_base = mesh->positions.size() / 3;
  if (vertex_base + vertex_count > runtime::kMaxVertices)
    return Status::Error("more than " + Num(runtime::kMaxVertices) + " vertices (the vertex limit)");

  const int normal_accessor = FindAttribute(primitive, "NORMAL");
  if (normal_accessor >= 0) {
    std::vector<double> normals;
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, normal_accessor, kNormalRule, &normals));
    SKINFFD_RETURN_IF_ERROR(CheckCount(normals, 3, vertex_count, "NORMAL"));
    if (!mesh->morph_weights.empty()) {
      SKINFFD_RETURN_IF_ERROR(
          AddMorphTargets(gltf, primitive, mesh->morph_weights, "NORMAL", kTargetNormalRule, 3, &normals));
      Renormalise(3, &normals);
    }
    // glTF's normals are unit vectors; a zero one has no direction to skin
    // (it stays zero, and an exported copy fails validation): said.
    size_t zero = 0;
    for (size_t v = 0; v < vertex_count; ++v)
      zero += normals[3 * v] == 0 && normals[3 * v + 1] == 0 && normals[3 * v + 2] == 0;
    if (zero > 0)
      mesh->warnings.push_back("primitive " + Num(primitive_index) + ": " + Num(zero) +
                               " vertices have a zero NORMAL (kept: their skinned normals are zero)");
    mesh->normals.insert(mesh->normals.end(), normals.begin(), normals.end());
  } else {
    ++mesh->primitives_without_normals;
  }
  const int tangent_accessor = FindAttribute(primitive, "TANGENT");
  if (tangent_accessor >= 0) {
    std::vector<double> tangents;
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, tangent_accessor, kTangentRule, &tangents));
    SKINFFD_RETURN_IF_ERROR(CheckCount(tangents, 4, vertex_count, "TANGENT"));
    if (!mesh->morph_weights.empty()) {
      SKINFFD_RETURN_IF_ERROR(
          AddMorphTargets(gltf, primitive, mesh->morph_weights, "TANGENT", kTargetTangentRule, 4, &tangents));
      Renormalise(4, &tangents);
    }
    // glTF: w is +1 or -1; a writer's float noise (0.9999999) is snapped,
    // anything else is an error.
    for (size_t v = 0; v < vertex_count; ++v) {
      double& w = tangents[4 * v + 3];
      if (std::abs(std::abs(w) - 1) > 1e-3)
        return Status::Error("TANGENT " + Num(v) + " has handedness " + std::to_string(w) + ", not +1 or -1");
      w = w < 0 ? -1.0 : 1.0;
    }
    mesh->tangents.insert(mesh->tangents.end(), tangents.begin(), tangents.end());
  } else {
    ++mesh->primitives_without_tangents;
  }
  if (mesh->positions.empty())
    mesh->positions = std::move(positions);
  else
    mesh->positions.insert(mesh->positions.end(), positions.begin(), positions.end());
  SKINFFD_RETURN_IF_ERROR(AppendInfluences(gltf, primitive, vertex_count, mesh));
  return AppendTriangles(gltf, primitive, primitive_index, static_cast<uint32_t>(vertex_base),
                         vertex_count, mesh);
}

Status ReadMesh(const tinygltf::Model& gltf, const tinygltf::Mesh& gltf_mesh, MeshData* mesh) {
  if (gltf_mesh.primitives.empty()) return Status::Error("mesh has no primitives");
  // Every count is checked before anything is decoded: the primitives'
  // vertices together within the vertex limit (they may share accessors).
  size_t total_vertices = 0;
  for (size_t p = 0; p < gltf_mesh.primitives.size(); ++p) {
    const tinygltf::Primitive& primitive = gltf_mesh.primitives[p];
    const uint32_t sets = InfluenceSets(primitive);
    if (sets > kMaxInfluenceSets)
      return Status::Error("primitive " + Num(p) + " has more than " + Num(kMaxInfluenceSets) +
                           " JOINTS_n sets (the limit)");
    mesh->influences = std::max(mesh->influences, 4 * sets);
    const int position = FindAttribute(primitive, "POSITION");
    const size_t count = position >= 0 && static_cast<size_t>(position) < gltf.accessors.size()
                             ? gltf.accessors[static_cast<size_t>(position)].count
                             : 0;
    if (count > runtime::kMaxVertices - total_vertices)
      return Status::Error("the mesh's primitives have more than " + Num(runtime::kMaxVertices) +
                           " vertices (the vertex limit)");
    total_vertices += count;
  }
  for (size_t p = 0; p < gltf_mesh.primitives.size(); ++p) {
    SKINFFD_RETURN_IF_ERROR(
        AppendPrimitive(gltf, gltf_mesh.primitives[p], p, mesh).WithContext("primitive " + Num(p)));
  }
  if (mesh->primitives_without_normals > 0 && !mesh->normals.empty()) {
    mesh->normals.clear();
    mesh->warnings.push_back(Num(mesh->primitives_without_normals) +
                             " primitives have no NORMAL; normals dropped for the whole mesh");
  }
  if ((mesh->primitives_without_tangents > 0 || mesh->normals.empty()) && !mesh->tangents.empty()) {
    mesh->tangents.clear();
    mesh->warnings.push_back(mesh->normals.empty()
                                 ? std::string("the mesh has TANGENT but no normals; tangents dropped")
                                 : Num(mesh->primitives_without_tangents) +
                                       " primitives have no TANGENT; tangents dropped for the whole mesh");
  }
  return Status::Ok();
}

// ----------------------------------------------------------------- weights

// Merges duplicate joints within each vertex, remaps skin indices to the
// parents-first order, and normalises each vertex's weights to sum to 1.
// Vertices with no weight at all are bound to their first slot's joint.
Status NormaliseWeights(const MeshData& mesh, const std::vector<uint32_t>& new_of_skin,
                        RestModel* model) {
  const size_t slots = mesh.influences;
  if (slots == 0) return Status::Ok();
  const size_t vertex_count = mesh.positions.size() / 3;
  const double tolerance =
      kWeightSumTolerance + 0.5 * mesh.weight_quantum * static_cast<double>(slots);
  model->initial_influences = static_cast<uint32_t>(slots);
  model->initial_joints.assign(vertex_count * slots, 0);
  model->initial_weights.assign(vertex_count * slots, 0.0);
  size_t off_sum = 0, all_zero = 0;
  for (size_t v = 0; v < vertex_count; ++v) {
    uint32_t* joints = &model->initial_joints[v * slots];
    double* weights = &model->initial_weights[v * slots];
    size_t used = 0;
    double sum = 0;
    for (size_t s = 0; s < slots; ++s) {
      const double skin_joint = mesh.joints[v * slots + s];
      const double weight = mesh.weights[v * slots + s];
      if (skin_joint >= static_cast<double>(new_of_skin.size()))
        return Status::Error("vertex " + Num(v) + " refers to joint " +
                             Num(static_cast<size_t>(skin_joint)) + " of a skin with " +
                             Num(new_of_skin.size()) + " joints");
      if (weight < 0) return Status::Error("vertex " + Num(v) + " has a negative weight");
      const uint32_t joint = new_of_skin[static_cast<size_t>(skin_joint)];
      const size_t existing = static_cast<size_t>(std::find(joints, joints + used, joint) - joints);
      if (existing == used) joints[used++] = joint;
      weights[existing] += weight;
      sum += weight;
    }
    if (sum == 0) {
      ++all_zero;
      weights[0] = 1;  // joints[0] is the first slot's joint
      continue;
    }
    if (std::abs(sum - 1) > tolerance) ++off_sum;
    for (size_t s = 0; s < used; ++s) weights[s] /= sum;
  }
  if (off_sum > 0)
    model->warnings.push_back(Num(off_sum) +
                              " vertices had WEIGHTS_0 not summing to 1 (tolerance " +
                              FormatNumber(tolerance) + "); normalised");
  if (all_zero > 0)
    model->warnings.push_back(
        Num(all_zero) +
        " vertices had all-zero weights; bound rigidly to their first JOINTS_0 joint");
  return Status::Ok();
}

// ------------------------------------------------------------------ driver

// The node whose mesh is read: the first node with a mesh (and a skin, when
// `skinned`) that the default scene shows (scene 0 when none is named), else
// the first in the file; -1 when there is none. What is left out is said.
Status FindMeshNode(const tinygltf::Model& gltf, bool skinned, int* found, std::vector<std::string>* warnings) {
  auto candidate = [&](const tinygltf::Node& n) { return n.mesh >= 0 && (!skinned || n.skin >= 0); };
  std::vector<int> parents;
  SKINFFD_RETURN_IF_ERROR(NodeParents(gltf, &parents));
  std::vector<uint8_t> shown(gltf.nodes.size(), 0);
  const int scene = gltf.defaultScene >= 0 ? gltf.defaultScene : 0;
  if (gltf.scenes.empty()) std::fill(shown.begin(), shown.end(), 1);  // a file without scenes shows no preference
  else if (static_cast<size_t>(scene) < gltf.scenes.size())
    for (int root : gltf.scenes[static_cast<size_t>(scene)].nodes)
      if (root >= 0 && static_cast<size_t>(root) < shown.size()) shown[static_cast<size_t>(root)] = 1;
  for (size_t n = 0; n < gltf.nodes.size(); ++n) {  // shown if its root is (parents form a forest)
    int root = static_cast<int>(n);
    while (parents[static_cast<size_t>(root)] >= 0) root = parents[static_cast<size_t>(root)];
    shown[n] = shown[static_cast<size_t>(root)];
  }
  *found = -1;
  for (int pass = 0; pass < 2 && *found < 0; ++pass)
    for (size_t n = 0; n < gltf.nodes.size() && *found < 0; ++n)
      if (candidate(gltf.nodes[n]) && (pass == 1 || shown[n])) *found = static_cast<int>(n);
  if (*found < 0) return Status::Ok();
  auto name = [&](size_t n) {
    return "node " + Num(n) + (gltf.nodes[n].name.empty() ? "" : " \"" + gltf.nodes[n].name + "\"");
  };
  const size_t chosen = static_cast<size_t>(*found);
  if (!shown[chosen]) warnings->push_back(name(chosen) + " is read, though no scene shows it");
  for (size_t n = 0; n < gltf.nodes.size(); ++n)
    if (n != chosen && candidate(gltf.nodes[n]))
      warnings->push_back(name(n) + " also has a " + (skinned ? "skinned " : "") + "mesh; only " + name(chosen) +
                          " is read");
  const tinygltf::Node& node = gltf.nodes[chosen];
  if (static_cast<size_t>(node.mesh) >= gltf.meshes.size() ||
      (skinned && static_cast<size_t>(node.skin) >= gltf.skins.size()))
    return Status::Error(name(chosen) + " refers to a missing mesh or skin");
  return Status::Ok();
}

// The node's default morph weights (its own, else its mesh's), or none when
// every weight is 0; said in `warnings` when applied.
std::vector<double> DefaultMorphWeights(const tinygltf::Model& gltf, const tinygltf::Node& node,
                                        std::vector<std::string>* warnings) {
  const std::vector<double>& weights =
      !node.weights.empty() ? node.weights : gltf.meshes[static_cast<size_t>(node.mesh)].weights;
  if (std::all_of(weights.begin(), weights.end(), [](double w) { return w == 0; })) return {};
  warnings->push_back("the mesh's default morph weights (" + Num(weights.size()) +
                      " targets) are applied to it, as the file shows it");
  return weights;
}

Status BuildRestModel(const tinygltf::Model& gltf, RestModel* model) {
  std::vector<std::string> warnings;
  int found = -1;
  SKINFFD_RETURN_IF_ERROR(FindMeshNode(gltf, true, &found, &warnings));
  if (found < 0) return Status::Error("no node has both a mesh and a skin");
  const tinygltf::Node* node = &gltf.nodes[static_cast<size_t>(found)];
  model->gltf_node = found;

  std::vector<uint32_t> new_of_skin;
  SKINFFD_RETURN_IF_ERROR(
      ReadSkeleton(gltf, gltf.skins[static_cast<size_t>(node->skin)], &model->joints, &new_of_skin)
          .WithContext("skin " + std::to_string(node->skin)));
  MeshData mesh;
  mesh.morph_weights = DefaultMorphWeights(gltf, *node, &warnings);
  SKINFFD_RETURN_IF_ERROR(ReadMesh(gltf, gltf.meshes[static_cast<size_t>(node->mesh)], &mesh)
                              .WithContext("mesh " + std::to_string(node->mesh)));
  model->warnings = warnings;
  model->warnings.insert(model->warnings.end(), mesh.warnings.begin(), mesh.warnings.end());
  SKINFFD_RETURN_IF_ERROR(NormaliseWeights(mesh, new_of_skin, model));
  model->positions = std::move(mesh.positions);
  model->normals = std::move(mesh.normals);
  model->tangents = std::move(mesh.tangents);
  model->triangles = std::move(mesh.triangles);
  return Status::Ok();
}

}  // namespace

Status ReadSkinnedGltf(const std::string& path, RestModel* model) {
  tinygltf::Model gltf;
  SKINFFD_RETURN_IF_ERROR(LoadGltfDocument(path, &gltf));
  RestModel result;
  SKINFFD_RETURN_IF_ERROR(BuildRestModel(gltf, &result).WithContext(path));
  result.source = path;
  for (const std::string& uri : ExternalUris(gltf))
    result.resources.push_back((std::filesystem::path(path).parent_path() / uri).string());
  for (std::string& warning : result.warnings) warning = path + ": " + warning;
  *model = std::move(result);
  return Status::Ok();
}

Status ReadGltfPositions(const std::string& path, std::vector<double>* positions, size_t expected_vertices,
                         std::vector<std::string>* warnings_out) {
  tinygltf::Model gltf;
  SKINFFD_RETURN_IF_ERROR(LoadGltfDocument(path, &gltf));
  auto decode = [&](const tinygltf::Primitive& primitive, std::span<const double> morph_weights,
                    const std::string& where, std::vector<double>* out) {
    const int accessor = FindAttribute(primitive, "POSITION");
    if (accessor < 0) return Status::Error(where + ": has no POSITION");
    SKINFFD_RETURN_IF_ERROR(DecodeAccessor(gltf, accessor, kPositionRule, out).WithContext(where));
    return AddMorphTargets(gltf, primitive, morph_weights, "POSITION", kTargetPositionRule, 3, out)
        .WithContext(where);
  };
  // The mesh a rest file's is read as: the skinned node's (else the first
  // node with a mesh), every primitive in order, as the file shows it.
  std::vector<std::string> warnings;
  int found = -1;
  SKINFFD_RETURN_IF_ERROR(FindMeshNode(gltf, true, &found, &warnings).WithContext(path));
  if (found < 0) SKINFFD_RETURN_IF_ERROR(FindMeshNode(gltf, false, &found, &warnings).WithContext(path));
  std::vector<double> result;
  if (found >= 0) {
    const tinygltf::Node& node = gltf.nodes[static_cast<size_t>(found)];
    const std::vector<double> morph_weights = DefaultMorphWeights(gltf, node, &warnings);
    const tinygltf::Mesh& mesh = gltf.meshes[static_cast<size_t>(node.mesh)];
    if (mesh.primitives.empty()) return Status::Error(path + ": mesh " + Num(size_t(node.mesh)) + " has no primitives");
    for (size_t p = 0; p < mesh.primitives.size(); ++p) {
      std::vector<double> primitive;
      SKINFFD_RETURN_IF_ERROR(decode(mesh.primitives[p], morph_weights,
                                     path + ": mesh " + Num(size_t(node.mesh)) + ": primitive " + Num(p), &primitive));
      if (primitive.size() > 3 * size_t(runtime::kMaxVertices) - result.size())
        return Status::Error(path + ": more than " + Num(runtime::kMaxVertices) + " vertices (the vertex limit)");
      result.insert(result.end(), primitive.begin(), primitive.end());
    }
  }
  // The example-set format's own reading, POSITION of the first primitive
  // of the first mesh: a file without nodes, or one whose node's mesh has
  // other vertices than expected (a helper primitive beside the mesh).
  if ((found < 0 || (expected_vertices > 0 && result.size() != 3 * expected_vertices)) && !gltf.meshes.empty() &&
      !gltf.meshes[0].primitives.empty()) {
    std::vector<double> first;
    SKINFFD_RETURN_IF_ERROR(decode(gltf.meshes[0].primitives[0], {}, path + ": mesh 0: primitive 0", &first));
    if (found >= 0 && first.size() == 3 * expected_vertices) {
      warnings.clear();  // they were about the node's mesh, which is not read
      warnings.push_back("node " + Num(size_t(found)) + "'s mesh has " + Num(result.size() / 3) + " vertices, not " +
                         Num(expected_vertices) + "; POSITION of mesh 0, primitive 0 (" + Num(expected_vertices) +
                         " vertices) is read instead");
    }
    if (found < 0 || first.size() == 3 * expected_vertices) result = std::move(first);
  }
  if (found < 0 && gltf.meshes.empty()) return Status::Error(path + ": has no mesh");
  SKINFFD_RETURN_IF_ERROR(CheckPositionMagnitudes(result).WithContext(path));
  *positions = std::move(result);
  if (warnings_out != nullptr)
    for (const std::string& warning : warnings) warnings_out->push_back(path + ": " + warning);
  return Status::Ok();
}

}  // namespace skinffd::formats

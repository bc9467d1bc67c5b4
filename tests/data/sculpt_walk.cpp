// SPDX-License-Identifier: MIT
// skinffd_sculpt_walk: sculpts a whole character's example set so that its
// targets are beyond linear blend skinning.
//
// The Cesium Man walk set (16 examples and 8 holdout poses of the file's own
// walk; 3273 vertices, 19 joints), from the project root:
//
//     skinffd examples --from-gltf ../shared/data/khronos/cesium_man.gltf
//         --frames 16 --holdout 8 -o DIR && build/tests/skinffd_sculpt_walk DIR
//
// (one command line; tests/data/make_cesium_walk.sh DIR runs both).
// `skinffd examples` writes the file's own skinning as targets; this program
// rewrites every example and holdout OBJ of SET_DIR in place (each
// atomically, all of them computed before the first is written) and leaves
// examples.json, the rest file and the poses as they are. It prints, per
// sculpted joint, its bones, its largest angle over the set and the largest
// offset of each term, then the size of the sculpt.
//
// Each target becomes
//
//     target_v = LBS_pose(x_v + o_v(pose))
//
// with LBS the file's own skinning (its JOINTS_0/WEIGHTS_0, SkinRestModel),
// x_v the rest position and o_v a bind-space offset that depends on the
// pose's joint rotations non-linearly, so no skinning weights reproduce it:
// a fit with weights only keeps an error that per-joint FFD correctives,
// driven by the joint angles, can remove.
//
// Notation, all in bind space (the rest mesh's space):
// - p_j: joint j's bind position, the translation of inverse(IBM_j);
// - a "middle" joint has a parent and at least one child: knees, hips,
//   ankles, elbows, shoulders, spine, chest, neck (Cesium Man: 13 of 19; the
//   root and the five end joints are not sculpted). c_j is its child's bind
//   position (the mean of its children's: the chest's neck and shoulders),
//   L_j = |c_j - p_j| its bone, P_j = |p_j - p_parent| its parent's bone;
// - theta_j in [0, pi]: the angle of j's rotation relative to rest, from the
//   pose's Euler angles: q = quaternion of Rz(z) Ry(y) Rx(x), theta_j =
//   2 acos(|q_w|). A joint at rest has theta_j = 0 exactly, and then both of
//   its terms are exactly 0;
// - n_v: the unit rest normal (the file's NORMAL, or area-weighted triangle
//   normals when it has none);
// - f(d, R) = (1 - d^2/R^2)^3 for d < R, else exactly 0: a Gaussian-like
//   falloff (near 0 it is exp(-3 d^2/R^2)) with compact support, so flesh far
//   from a flexed joint keeps the file's own skinning bit for bit. R =
//   kSupport x the bone, kSupport = 0.6: the width of a Gaussian of radius
//   0.35 x the bone;
// - limb_j(v): the sum of v's file weights on parent(j), j and j's children.
//   It keeps each term on its own limb: Cesium Man's knees are 0.14 apart,
//   within a knee's falloff, and without it a flexed knee would swell the
//   other leg too. (The weights are smooth, so the sculpt stays smooth.)
//
// o_v = sum over middle joints j of (joint bulge + parent muscle), both
// along n_v:
//
// 1. Joint bulge: the flesh squashed at a bent joint bulges out all round it:
//        kBulge * L_j * (1 - cos theta_j) / 2 * f(|x_v - p_j|, kSupport L_j)
//          * limb_j(v) * n_v
//    kBulge = 0.16 (quadratic in theta_j for small angles, like the elbow
//    thickening of tests/data/flex-bulge-arm).
// 2. Parent muscle: a muscle on the parent bone swells as j flexes, on the
//    side the child bone swings towards:
//        kMuscle * P_j * smoothstep(theta_j / 90 degrees)
//          * f(|x_v - (p_parent + p_j)/2|, kSupport P_j) * max(0, n_v . m_j)
//          * limb_j(v) * n_v
//    kMuscle = 0.2, smoothstep(t) = 3t^2 - 2t^3 on [0, 1] (saturating: full
//    from 90 degrees on, like flex-bulge-arm's biceps). m_j is the unit swing
//    direction: d = c_j - p_j the rest child bone, d' = B_j S^-1 R(q) S B_j^-1 d
//    the same bone rotated by j's pose rotation in j's own bind frame (B_j the
//    linear part of inverse(IBM_j), S j's rest scale, inside of which the
//    pose rotation acts), and m_j the part of d' - d perpendicular to the
//    parent bone, normalised. When that part is shorter than 1e-9 L_j (a pure
//    twist about the bone) there is no muscle term.
//
// The bind frames serve as the rest frames: Cesium Man's node rest pose is
// its bind pose (the rest skinning is the bind mesh up to the scene's
// Z-up-to-Y-up rotation, within 3e-7).
//
// Amplitudes: twice 0.08 and 0.1, the first proposal. The walk bends knees up
// to 94 degrees, hips and ankles up to 55, shoulders 67, elbows 23, the spine
// 16; on the 16 + 8 poses this gives (bind-space rest bounding-box diagonal
// 1.914):
//     offsets: max 0.0241 (1.26% of the diagonal), RMS 0.00140 (0.073%);
//     targets - the file's own skinning: max 0.0227 (1.19%), RMS 0.00130 (0.068%).
// The largest terms are the shin's muscle swelling as the ankle flexes (up to 0.024,
// 9% of the shin bone) and the knee bulge (0.020 at 94 degrees): clearly
// visible, still plausible flesh. The RMS is over the whole body, most of
// which (head, torso, hands) is far from any bending joint and unchanged; an
// RMS of 0.3% of the diagonal would take peaks above 5% of it (0.1, over a
// third of a leg bone).
//
// Pose to skinning: joint j's local transform is its manifest translation,
// rotation q_rest * q and its rest scale, as the fitter reads a manifest.
// Deterministic: one thread, a fixed order of operations, and the OBJs name
// no path, so two runs on copies of one set give identical bytes.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "formats/example_manifest.h"
#include "formats/example_set.h"
#include "formats/example_set_writer.h"
#include "formats/obj_mesh.h"
#include "runtime/rig_math.h"
#include "runtime/status.h"

namespace skinffd {
namespace {

namespace fs = std::filesystem;
using formats::Affine3d;
using Vec3 = std::array<double, 3>;

// The constants of the header comment.
constexpr double kBulge = 0.16;
constexpr double kMuscle = 0.2;
constexpr double kSupport = 0.6;
constexpr double kMuscleFullAngle = std::numbers::pi / 2;  // the muscle is full from 90 degrees on

Vec3 Sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double Dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double Norm(const Vec3& a) { return std::sqrt(Dot(a, a)); }
Vec3 At(const std::vector<double>& v, size_t i) { return {v[3 * i], v[3 * i + 1], v[3 * i + 2]}; }

double Smoothstep(double t) {
  t = std::clamp(t, 0.0, 1.0);
  return t * t * (3 - 2 * t);
}

// f(d, R): compact support, so that far vertices get exactly 0.
double Falloff(double d, double support) {
  if (!(d < support)) return 0;
  const double s = 1 - (d * d) / (support * support);
  return s * s * s;
}

Vec3 LinearTimes(const Affine3d& m, const Vec3& v) {
  Vec3 out;
  rigmath::AffineTransformVector(m.data(), v.data(), out.data());
  return out;
}

// Unit rest normals: the file's, or area-weighted triangle normals (the
// cross product's length is twice the area). A degenerate vertex gets 0, so
// it is not pushed.
std::vector<double> RestNormals(const formats::RestModel& rest) {
  const size_t V = rest.vertex_count();
  std::vector<double> n = rest.normals;
  if (n.size() != 3 * V) {
    n.assign(3 * V, 0.0);
    for (size_t t = 0; t + 2 < rest.triangles.size(); t += 3) {
      const uint32_t a = rest.triangles[t], b = rest.triangles[t + 1], c = rest.triangles[t + 2];
      const Vec3 e1 = Sub(At(rest.positions, b), At(rest.positions, a));
      const Vec3 e2 = Sub(At(rest.positions, c), At(rest.positions, a));
      const Vec3 cross = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                          e1[0] * e2[1] - e1[1] * e2[0]};
      for (uint32_t v : {a, b, c})
        for (int i = 0; i < 3; ++i) n[3 * v + i] += cross[i];
    }
  }
  for (size_t v = 0; v < V; ++v) {
    const double len = Norm(At(n, v));
    for (int i = 0; i < 3; ++i) n[3 * v + i] = len > 0 ? n[3 * v + i] / len : 0.0;
  }
  return n;
}

struct MiddleJoint {
  uint32_t joint = 0;
  Vec3 position{}, child{}, parent{};
  double bone = 0, parent_bone = 0;  // L_j, P_j
  std::vector<double> limb;          // V: the file's weights on parent(j), j and j's children
  Affine3d bind{}, inverse_bind{};   // B_j (inverse(IBM_j)) and IBM_j
  // Over the set, for the report.
  double max_theta = 0, max_bulge = 0, max_muscle = 0;
};

Status FindMiddleJoints(const formats::RestModel& rest, std::vector<MiddleJoint>* out) {
  const size_t J = rest.joint_count();
  std::vector<Vec3> position(J);
  std::vector<Affine3d> bind(J);
  for (size_t j = 0; j < J; ++j) {
    if (!rigmath::AffineInverse(rest.joints[j].inverse_bind.data(), bind[j].data()))
      return Status::Error("joint " + rest.joints[j].name + ": its inverse bind matrix is singular");
    position[j] = {bind[j][3], bind[j][7], bind[j][11]};
  }
  out->clear();
  for (size_t j = 0; j < J; ++j) {
    const int32_t parent = rest.joints[j].parent;
    Vec3 sum{0, 0, 0};
    int children = 0;
    std::vector<bool> in_limb(J, false);
    for (size_t c = 0; c < J; ++c) {
      if (rest.joints[c].parent != static_cast<int32_t>(j)) continue;
      for (int i = 0; i < 3; ++i) sum[i] += position[c][i];
      ++children;
      in_limb[c] = true;
    }
    if (parent < 0 || children == 0) continue;
    MiddleJoint m;
    m.joint = static_cast<uint32_t>(j);
    m.position = position[j];
    m.child = {sum[0] / children, sum[1] / children, sum[2] / children};
    m.parent = position[static_cast<size_t>(parent)];
    m.bone = Norm(Sub(m.child, m.position));
    m.parent_bone = Norm(Sub(m.position, m.parent));
    // A zero-length bone has no size to scale the sculpt by.
    if (!(m.bone > 0) || !(m.parent_bone > 0))
      return Status::Error("joint " + rest.joints[j].name + ": a bone of zero length");
    m.bind = bind[j];
    m.inverse_bind = rest.joints[j].inverse_bind;
    in_limb[j] = in_limb[static_cast<size_t>(parent)] = true;
    const size_t K = rest.initial_influences;
    m.limb.assign(rest.vertex_count(), 0.0);
    for (size_t v = 0; v < m.limb.size(); ++v)
      for (size_t k = 0; k < K; ++k)
        if (in_limb[rest.initial_joints[v * K + k]]) m.limb[v] += rest.initial_weights[v * K + k];
    out->push_back(std::move(m));
  }
  return Status::Ok();
}

// The pose as local TRS, as the fitter reads a manifest pose.
std::vector<formats::LocalTrs> PoseLocals(const formats::RestModel& rest, const formats::Pose& pose) {
  std::vector<formats::LocalTrs> locals(rest.joint_count());
  for (size_t j = 0; j < locals.size(); ++j) {
    double relative[4];
    rigmath::QuatFromEulerXyz(&pose.euler_rad[3 * j], relative);
    rigmath::QuatMultiply(rest.joints[j].rotation.data(), relative, locals[j].rotation.data());
    std::copy_n(&pose.translations[3 * j], 3, locals[j].translation.begin());
    locals[j].scale = rest.joints[j].scale;
  }
  return locals;
}

// Adds joint m's two terms at `pose` to `offsets` (3V).
void AddJointSculpt(const formats::RestModel& rest, const std::vector<double>& normals,
                    const formats::Pose& pose, MiddleJoint* m, std::vector<double>* offsets) {
  double q[4];
  rigmath::QuatFromEulerXyz(&pose.euler_rad[3 * m->joint], q);
  const double theta = 2 * std::acos(std::min(1.0, std::abs(q[3])));
  if (theta == 0) return;  // exactly at rest: both terms are 0
  const double bulge = kBulge * m->bone * (1 - std::cos(theta)) / 2;
  const double muscle = kMuscle * m->parent_bone * Smoothstep(theta / kMuscleFullAngle);

  // The swing direction m_j: the child bone rotated in j's bind frame
  // (through its rest scale, which the local rotation acts inside of).
  const Vec3 d = Sub(m->child, m->position);
  Vec3 local = LinearTimes(m->inverse_bind, d);
  const std::array<double, 3>& s = rest.joints[m->joint].scale;
  for (int i = 0; i < 3; ++i) local[i] *= s[i];
  double r[9];
  rigmath::QuatToMatrix(q, r);
  Vec3 rotated{};
  for (int i = 0; i < 3; ++i)
    rotated[i] = (r[3 * i] * local[0] + r[3 * i + 1] * local[1] + r[3 * i + 2] * local[2]) / s[i];
  const Vec3 swung = LinearTimes(m->bind, rotated);
  const Vec3 along = Sub(m->position, m->parent);
  const Vec3 u = {along[0] / m->parent_bone, along[1] / m->parent_bone, along[2] / m->parent_bone};
  Vec3 dir = Sub(swung, d);
  const double a = Dot(dir, u);
  for (int i = 0; i < 3; ++i) dir[i] -= a * u[i];
  const double dir_length = Norm(dir);
  const bool has_muscle = dir_length > 1e-9 * m->bone;
  if (has_muscle)
    for (double& c : dir) c /= dir_length;
  const Vec3 belly = {(m->parent[0] + m->position[0]) / 2, (m->parent[1] + m->position[1]) / 2,
                      (m->parent[2] + m->position[2]) / 2};

  double max_bulge = 0, max_muscle = 0;
  for (size_t v = 0; v < rest.vertex_count(); ++v) {
    if (m->limb[v] == 0) continue;
    const Vec3 x = At(rest.positions, v), n = At(normals, v);
    const double b = bulge * Falloff(Norm(Sub(x, m->position)), kSupport * m->bone) * m->limb[v];
    const double mu = has_muscle ? muscle * Falloff(Norm(Sub(x, belly)), kSupport * m->parent_bone) *
                                       std::max(0.0, Dot(n, dir)) * m->limb[v]
                                 : 0.0;
    for (int i = 0; i < 3; ++i) (*offsets)[3 * v + i] += (b + mu) * n[i];
    max_bulge = std::max(max_bulge, b);
    max_muscle = std::max(max_muscle, mu);
  }
  m->max_theta = std::max(m->max_theta, theta);
  m->max_bulge = std::max(m->max_bulge, max_bulge);
  m->max_muscle = std::max(m->max_muscle, max_muscle);
}

double BoundingBoxDiagonal(const std::vector<double>& p) {
  Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i < p.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], p[i]);
    hi[i % 3] = std::max(hi[i % 3], p[i]);
  }
  return Norm(Sub(hi, lo));
}

struct Rewrite {
  std::string path, comment;
  std::vector<double> positions;
};

Status SculptSet(const std::string& set_dir) {
  formats::ExampleSet set;
  SKINFFD_RETURN_IF_ERROR(formats::ReadExampleSet((fs::path(set_dir) / "examples.json").string(), &set));
  const formats::RestModel& rest = set.rest;
  const size_t V = rest.vertex_count();
  if (rest.initial_influences == 0)
    return Status::Error(rest.source +
                         ": the skinned mesh has no JOINTS_0/WEIGHTS_0, so it has no skinning to sculpt on");
  const std::vector<double> normals = RestNormals(rest);
  std::vector<MiddleJoint> joints;
  SKINFFD_RETURN_IF_ERROR(FindMiddleJoints(rest, &joints).WithContext(rest.source));
  const double diagonal = BoundingBoxDiagonal(rest.positions);

  std::vector<formats::Example*> poses;
  for (formats::Example& ex : set.examples) poses.push_back(&ex);
  for (formats::Example& ex : set.holdout) poses.push_back(&ex);
  std::vector<Rewrite> rewrites;
  double max_offset = 0, offset_square = 0, change_square = 0, max_change = 0;
  formats::RestModel sculpted = rest;
  for (const formats::Example* ex : poses) {
    // Only OBJ meshes are rewritten: `skinffd examples` writes nothing else.
    if (fs::path(ex->mesh_path).extension() != ".obj")
      return Status::Error(ex->mesh_path + ": not an OBJ file (expected a set written by skinffd examples)");
    std::vector<double> offsets(3 * V, 0.0);
    for (MiddleJoint& m : joints) AddJointSculpt(rest, normals, ex->pose, &m, &offsets);
    for (size_t i = 0; i < 3 * V; ++i) sculpted.positions[i] = rest.positions[i] + offsets[i];
    const std::vector<formats::LocalTrs> locals = PoseLocals(rest, ex->pose);
    std::vector<double> own;
    Rewrite w;
    SKINFFD_RETURN_IF_ERROR(formats::SkinRestModel(rest, locals, &own));
    SKINFFD_RETURN_IF_ERROR(formats::SkinRestModel(sculpted, locals, &w.positions));
    for (size_t v = 0; v < V; ++v) {
      const double o = Norm(At(offsets, v));
      const double c = Norm(Sub(At(w.positions, v), At(own, v)));
      max_offset = std::max(max_offset, o);
      max_change = std::max(max_change, c);
      offset_square += o * o;
      change_square += c * c;
    }
    w.path = ex->mesh_path;
    w.comment = "skinffd_sculpt_walk: " + ex->name +
                ", the file's own skinning of the rest mesh plus a pose-dependent sculpt\n"
                "(joint bulges and parent-bone muscles; see tests/data/sculpt_walk.cpp)";
    rewrites.push_back(std::move(w));
  }

  std::printf("%s: %zu vertices, %u joints, %zu poses (%zu examples, %zu holdout); rest diagonal %.6g\n",
              rest.source.c_str(), V, rest.joint_count(), poses.size(), set.examples.size(),
              set.holdout.size(), diagonal);
  std::printf("%-6s %-6s %8s %8s %10s %10s %10s\n", "joint", "parent", "bone", "parent", "max angle",
              "max bulge", "max muscle");
  for (const MiddleJoint& m : joints) {
    const formats::RestJoint& joint = rest.joints[m.joint];
    std::printf("%-6s %-6s %8.4f %8.4f %8.1f deg %10.5f %10.5f\n", joint.name.c_str(),
                rest.joints[static_cast<size_t>(joint.parent)].name.c_str(), m.bone, m.parent_bone,
                m.max_theta * 180 / std::numbers::pi, m.max_bulge, m.max_muscle);
  }
  const double count = static_cast<double>(poses.size() * V);
  const double rms_offset = std::sqrt(offset_square / count), rms_change = std::sqrt(change_square / count);
  std::printf("offset (bind space): max %.6g (%.3f%% of the diagonal), RMS %.6g (%.3f%%)\n", max_offset,
              100 * max_offset / diagonal, rms_offset, 100 * rms_offset / diagonal);
  std::printf("targets - own skinning: max %.6g (%.3f%%), RMS %.6g (%.3f%%)\n", max_change,
              100 * max_change / diagonal, rms_change, 100 * rms_change / diagonal);

  // Everything is computed before the first file changes: a failure above
  // leaves the set as it was.
  for (const Rewrite& w : rewrites)
    SKINFFD_RETURN_IF_ERROR(formats::WriteObj(w.path, w.positions, rest.triangles, w.comment));
  std::printf("rewrote %zu OBJ files in %s\n", rewrites.size(), set_dir.c_str());
  return Status::Ok();
}

}  // namespace
}  // namespace skinffd

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr,
                 "usage: skinffd_sculpt_walk SET_DIR\n"
                 "  SET_DIR: a folder written by `skinffd examples`; its example and holdout OBJs\n"
                 "  are rewritten in place with sculpted targets (see tests/data/sculpt_walk.cpp)\n");
    return 2;
  }
  const skinffd::Status status = skinffd::SculptSet(argv[1]);
  if (!status.ok()) {
    std::fprintf(stderr, "skinffd_sculpt_walk: %s\n", status.message().c_str());
    return 1;
  }
  return 0;
}

// SPDX-License-Identifier: MIT
// The C API (skinffd.h) over runtime/deformer.h and formats/rig_file.h.
// Every entry point catches what the C++ side can throw (allocation failure)
// and turns it into a status: no exception crosses into C.
#include "skinffd/skinffd.h"

#include <cmath>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include "formats/rig_file.h"
#include "runtime/crowd.h"
#include "runtime/deformer.h"
#include "runtime/vertex_order.h"

// A rig's data, shared by its handle and its evaluators: freeing the handle
// first leaves the evaluators working (skinffd.h).
struct RigData {
  skinffd::formats::RigFile file;
  // With skinffd_rig_options.order_vertices: the file's rig with its vertices
  // in `order` (runtime/vertex_order.h) and its triangles remapped; what the
  // deformer and every accessor use.
  std::vector<uint32_t> order;
  skinffd::runtime::RigArrays ordered;
  std::vector<uint32_t> ordered_triangles;
  std::unique_ptr<skinffd::runtime::Deformer> deformer;

  // The rig as loaded: the file's, or its vertices ordered.
  const skinffd::runtime::Rig& rig() const { return deformer->rig(); }
  const std::vector<uint32_t>& triangles() const { return order.empty() ? file.extras().triangles : ordered_triangles; }
};

struct skinffd_rig {
  std::shared_ptr<const RigData> data;
};

struct skinffd_evaluator {
  explicit skinffd_evaluator(std::shared_ptr<const RigData> rig, skinffd::runtime::EvaluatorOptions options)
      : rig(std::move(rig)), evaluator(*this->rig->deformer, options) {}
  std::shared_ptr<const RigData> rig;  // declared first: outlives `evaluator`
  skinffd::runtime::Evaluator evaluator;
  bool evaluated = false;  // some evaluation succeeded (skin matrices exist)
};

struct skinffd_crowd {
  skinffd_crowd(std::vector<std::shared_ptr<const RigData>> rigs, std::span<const skinffd::runtime::Deformer* const> deformers,
                skinffd::runtime::CrowdOptions options)
      : rigs(std::move(rigs)),
        crowd(deformers, options),
        outputs(deformers.size()),
        euler(deformers.size()),
        quaternion(deformers.size()),
        skinned(deformers.size()) {}
  std::vector<std::shared_ptr<const RigData>> rigs;  // declared first: outlive `crowd`
  skinffd::runtime::CrowdEvaluator crowd;
  // Per-frame scratch, sized at creation: the poses and outputs as the C++
  // crowd takes them (no allocation per frame).
  std::vector<skinffd::runtime::MeshOutput> outputs;
  std::vector<skinffd::runtime::EulerPose> euler;
  std::vector<skinffd::runtime::QuaternionPose> quaternion;
  std::vector<skinffd::runtime::SkinnedPose> skinned;
};

namespace {

thread_local std::string last_error;

skinffd_status Fail(skinffd_status status, const std::string& message) {
  try {
    last_error = message;
  } catch (...) {
    last_error.clear();  // no memory for the message: the code still says what happened
  }
  return status;
}

// Runs `body` (returning a status), turning an allocation failure or any
// other exception into an error code.
template <typename Body>
skinffd_status Guarded(Body body) {
  try {
    return body();
  } catch (const std::bad_alloc&) {
    return Fail(SKINFFD_ERROR_OUT_OF_MEMORY, "out of memory");
  } catch (const std::exception& e) {
    return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, e.what());
  } catch (...) {
    return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "unknown error");
  }
}

skinffd_status MakeRig(skinffd::formats::RigFile file, const skinffd_rig_options* options, skinffd_rig** out_rig) {
  auto data = std::make_shared<RigData>();
  data->file = std::move(file);
  skinffd::runtime::DeformerOptions deformer_options;
  if (options != nullptr && options->half_deltas != 0) deformer_options.deltas = skinffd::runtime::DeltaPrecision::kHalf;
  if (options != nullptr && options->max_delta_bytes != 0) deformer_options.max_delta_bytes = options->max_delta_bytes;
  skinffd::runtime::Rig rig_view = data->file.rig();
  if (options != nullptr && options->order_vertices != 0) {
    data->ordered_triangles = data->file.extras().triangles;
    skinffd::Status ordered = skinffd::runtime::ReorderVerticesByDrivers(rig_view, &data->order, &data->ordered,
                                                                         deformer_options.max_delta_bytes);
    if (ordered.ok()) ordered = skinffd::runtime::RemapIndices(data->order, data->ordered_triangles);
    if (!ordered.ok()) return Fail(SKINFFD_ERROR_INVALID_FILE, ordered.message());
    rig_view = data->ordered.view();
  }
  const skinffd::Status created = skinffd::runtime::Deformer::Create(rig_view, &data->deformer, deformer_options);
  if (!created.ok()) return Fail(SKINFFD_ERROR_INVALID_FILE, created.message());
  auto rig = std::make_unique<skinffd_rig>();
  rig->data = std::move(data);
  *out_rig = rig.release();
  return SKINFFD_OK;
}

// A span's first element, or null when it is empty.
template <typename T>
const T* DataOrNull(std::span<const T> span) {
  return span.empty() ? nullptr : span.data();
}

// Null pointers with a non-zero count, and the output struct itself.
// `out` is set from scratch: the crowd keeps its outputs between frames, and
// a field left from the last frame would be written to.
bool ValidOutput(const skinffd_output* output, skinffd::runtime::MeshOutput* out, std::string* why) {
  *out = skinffd::runtime::MeshOutput{};
  if (output == nullptr) return *why = "output is null", false;
  if (output->positions == nullptr) return *why = "output positions are null", false;
  if (output->normals == nullptr && output->normal_floats != 0) return *why = "output normals are null", false;
  if (output->tangents == nullptr && output->tangent_floats != 0) return *why = "output tangents are null", false;
  // An array given with no room is an error, not a request left out.
  if (output->normals != nullptr && output->normal_floats == 0) return *why = "output normals hold 0 floats", false;
  if (output->tangents != nullptr && output->tangent_floats == 0) return *why = "output tangents hold 0 floats", false;
  out->positions = {output->positions, output->position_floats};
  out->position_stride = output->position_stride;
  if (output->normals != nullptr) out->normals = {output->normals, output->normal_floats};
  out->normal_stride = output->normal_stride;
  if (output->tangents != nullptr) out->tangents = {output->tangents, output->tangent_floats};
  out->tangent_stride = output->tangent_stride;
  // Packed streams; the encoding's range is checked by Evaluator::Validate.
  auto packed = [why](void* bytes, size_t size, size_t stride, uint32_t encoding, const char* what,
                      skinffd::runtime::PackedOutput* p) {
    if (encoding == SKINFFD_DIRECTION_FLOAT) {
      // A packed array given under the float encoding (a zeroed struct's)
      // would be written to never: an error, as any array given for nothing.
      if (bytes != nullptr || size != 0)
        return *why = std::string("packed ") + what + " are given but the " + what +
                      " encoding is SKINFFD_DIRECTION_FLOAT (set it to SNORM16 or SNORM10)", false;
      return true;
    }
    if (bytes == nullptr) return *why = std::string("packed ") + what + " are null", false;
    p->bytes = {static_cast<std::byte*>(bytes), size};
    p->stride = stride;
    p->encoding = skinffd::runtime::DirectionEncoding(encoding);  // its range checked by Validate
    return true;
  };
  return packed(output->packed_normals, output->packed_normal_bytes, output->packed_normal_stride,
                output->normal_encoding, "normals", &out->packed_normals) &&
         packed(output->packed_tangents, output->packed_tangent_bytes, output->packed_tangent_stride,
                output->tangent_encoding, "tangents", &out->packed_tangents);
}

// The header describes this build.
static_assert(SKINFFD_VERSION_MAJOR == SKINFFD_PROJECT_VERSION_MAJOR &&
                  SKINFFD_VERSION_MINOR == SKINFFD_PROJECT_VERSION_MINOR &&
                  SKINFFD_VERSION_PATCH == SKINFFD_PROJECT_VERSION_PATCH,
              "skinffd.h's SKINFFD_VERSION_* differ from the project's version (CMakeLists.txt)");

// The C enum's values are the runtime's.
static_assert(uint32_t(SKINFFD_DIRECTION_SNORM16) == uint32_t(skinffd::runtime::DirectionEncoding::kSnorm16));
static_assert(uint32_t(SKINFFD_DIRECTION_SNORM10) == uint32_t(skinffd::runtime::DirectionEncoding::kSnorm10));

std::span<const float> Span(const float* data, size_t count) {
  return data == nullptr ? std::span<const float>() : std::span<const float>(data, count);
}

// Runs inside its entry's Guarded (the messages allocate), as the other
// helpers below do: each extern "C" entry guards its whole body once.
template <typename Pose>
skinffd_status Evaluate(skinffd_evaluator* evaluator, const Pose& pose, const skinffd_output* output) {
  skinffd::runtime::MeshOutput out;
  std::string why;
  if (!ValidOutput(output, &out, &why)) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, why);
  const skinffd::Status ran = evaluator->evaluator.Run(pose, out);
  if (!ran.ok()) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, ran.message());
  evaluator->evaluated = true;
  return SKINFFD_OK;
}

// One FK pose (Euler angles or quaternions, and optional translations) from
// the C arrays, or why not: what both the evaluator's and the crowd's
// entries take. The counts themselves are checked by Validate.
template <typename Pose>
bool FkPose(const float* rotations, size_t rotation_floats, const char* rotations_name, const float* translations,
            size_t translation_floats, Pose* pose, std::string* why) {
  if (rotations == nullptr) return *why = std::string(rotations_name) + " is null", false;
  if (translations == nullptr && translation_floats != 0) return *why = "translations are null", false;
  // An array given with no count would be ignored (the rest translations
  // used): an error, as for the outputs.
  if (translations != nullptr && translation_floats == 0)
    return *why = "translations are given but translation_floats is 0", false;
  *pose = Pose{Span(rotations, rotation_floats), Span(translations, translation_floats)};
  return true;
}

// One skinned pose from the C arrays, or why not (both entries).
bool SkinnedPoseFrom(const float* skin_matrices, size_t skin_matrix_floats, const float* driver_values,
                     size_t driver_value_count, skinffd::runtime::SkinnedPose* pose, std::string* why) {
  if (skin_matrices == nullptr) return *why = "skin_matrices are null", false;
  if (driver_values == nullptr && driver_value_count != 0) return *why = "driver_values are null", false;
  if (skin_matrix_floats % 12 != 0)
    return *why = "skin_matrix_floats is " + std::to_string(skin_matrix_floats) + ", not 12 per joint", false;
  // Affine3f is 12 floats with float alignment, so the caller's array is
  // read in place.
  *pose = skinffd::runtime::SkinnedPose{
      std::span<const skinffd::runtime::Affine3f>(reinterpret_cast<const skinffd::runtime::Affine3f*>(skin_matrices),
                                                  skin_matrix_floats / 12),
      Span(driver_values, driver_value_count)};
  return true;
}

// The two FK entries of an evaluator.
template <typename Pose>
skinffd_status EvaluateFk(skinffd_evaluator* evaluator, const float* rotations, size_t rotation_floats,
                          const char* rotations_name, const float* translations, size_t translation_floats,
                          const skinffd_output* output) {
  return Guarded([&] {
    if (evaluator == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "evaluator is null");
    Pose pose;
    std::string why;
    if (!FkPose(rotations, rotation_floats, rotations_name, translations, translation_floats, &pose, &why))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, why);
    return Evaluate(evaluator, pose, output);
  });
}

// The crowd entries' per-instance arrays into the C++ crowd's poses (the
// crowd's scratch, sized at creation) and outputs, then one Run (inside the
// entry's Guarded).
template <typename Pose, typename MakePose>
skinffd_status EvaluateCrowd(skinffd_crowd* crowd, std::vector<Pose>* poses, const skinffd_output* outputs,
                             MakePose&& make_pose) {
  if (crowd == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "crowd is null");
  const size_t n = crowd->outputs.size();
  if (n > 0 && outputs == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "outputs are null");
  std::string why;
  for (size_t i = 0; i < n; ++i) {
    if (!ValidOutput(&outputs[i], &crowd->outputs[i], &why))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "instance " + std::to_string(i) + ": " + why);
    if (!make_pose(i, &(*poses)[i], &why))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "instance " + std::to_string(i) + ": " + why);
  }
  const skinffd::Status ran = crowd->crowd.Run(std::span<const Pose>(*poses), crowd->outputs);
  if (!ran.ok()) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, ran.message());
  return SKINFFD_OK;
}

// Instance i's rotations and translations (the two FK crowd entries).
template <typename Pose>
skinffd_status EvaluateCrowdFk(skinffd_crowd* crowd, std::vector<Pose>* poses, const float* const* rotations,
                               const size_t* rotation_floats, const char* rotations_name,
                               const float* const* translations, const size_t* translation_floats,
                               const skinffd_output* outputs) {
  if (crowd != nullptr && !crowd->outputs.empty() && (rotations == nullptr || rotation_floats == nullptr))
    return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, std::string(rotations_name) + " or their counts are null");
  if ((translations == nullptr) != (translation_floats == nullptr))
    return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "translations and translation_floats must both be given or both NULL");
  return EvaluateCrowd(crowd, poses, outputs, [&](size_t i, Pose* pose, std::string* why) {
    return FkPose(rotations[i], rotation_floats[i], rotations_name, translations != nullptr ? translations[i] : nullptr,
                  translation_floats != nullptr ? translation_floats[i] : 0, pose, why);
  });
}

}  // namespace

extern "C" {

const char* skinffd_last_error(void) { return last_error.c_str(); }

uint32_t skinffd_version(void) { return SKINFFD_VERSION; }

skinffd_status skinffd_rig_load(const char* path, skinffd_rig** out_rig) {
  return skinffd_rig_load_with_options(path, nullptr, out_rig);
}

skinffd_status skinffd_rig_load_memory(const void* bytes, size_t size, skinffd_rig** out_rig) {
  return skinffd_rig_load_memory_with_options(bytes, size, nullptr, out_rig);
}

skinffd_status skinffd_rig_load_with_options(const char* path, const skinffd_rig_options* options,
                                             skinffd_rig** out_rig) {
  if (out_rig == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "out_rig is null");
  *out_rig = nullptr;
  if (path == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "path is null");
  return Guarded([&] {
    skinffd::formats::RigFile file;
    const skinffd::Status loaded = skinffd::formats::RigFile::Load(path, &file);
    if (!loaded.ok()) return Fail(SKINFFD_ERROR_INVALID_FILE, loaded.message());
    return MakeRig(std::move(file), options, out_rig);
  });
}

skinffd_status skinffd_rig_load_memory_with_options(const void* bytes, size_t size, const skinffd_rig_options* options,
                                                    skinffd_rig** out_rig) {
  if (out_rig == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "out_rig is null");
  *out_rig = nullptr;
  if (bytes == nullptr && size != 0) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "bytes are null");
  return Guarded([&] {
    skinffd::formats::RigFile file;
    const skinffd::Status loaded = skinffd::formats::RigFile::LoadFromMemory(
        std::span<const std::byte>(static_cast<const std::byte*>(bytes), size), &file);
    if (!loaded.ok()) return Fail(SKINFFD_ERROR_INVALID_FILE, loaded.message());
    return MakeRig(std::move(file), options, out_rig);
  });
}

void skinffd_rig_free(skinffd_rig* rig) { delete rig; }

int skinffd_rig_half_deltas(const skinffd_rig* rig) {
  return rig != nullptr && rig->data->deformer->delta_precision() == skinffd::runtime::DeltaPrecision::kHalf ? 1 : 0;
}

const uint32_t* skinffd_rig_vertex_order(const skinffd_rig* rig) {
  return rig == nullptr || rig->data->order.empty() ? nullptr : rig->data->order.data();
}

uint32_t skinffd_rig_vertex_count(const skinffd_rig* rig) { return rig ? rig->data->rig().vertex_count : 0; }
uint32_t skinffd_rig_joint_count(const skinffd_rig* rig) { return rig ? rig->data->rig().skeleton.joint_count : 0; }
uint32_t skinffd_rig_driver_count(const skinffd_rig* rig) {
  return rig ? uint32_t(rig->data->rig().drivers.size()) : 0;
}
int skinffd_rig_has_normals(const skinffd_rig* rig) { return rig && rig->data->deformer->has_normals() ? 1 : 0; }
int skinffd_rig_has_tangents(const skinffd_rig* rig) { return rig && rig->data->deformer->has_tangents() ? 1 : 0; }

const char* skinffd_rig_joint_name(const skinffd_rig* rig, uint32_t joint) {
  if (rig == nullptr || joint >= rig->data->rig().skeleton.joint_count) return nullptr;
  const auto& names = rig->data->file.extras().joint_names;
  return joint < names.size() ? names[joint].c_str() : "";
}

int32_t skinffd_rig_joint_parent(const skinffd_rig* rig, uint32_t joint) {
  if (rig == nullptr || joint >= rig->data->rig().skeleton.joint_count) return -1;
  return rig->data->rig().skeleton.parents[joint];
}

// Affine3f is 12 floats (row-major 3x4) with float alignment: its arrays are
// the C API's float arrays.
static_assert(sizeof(skinffd::runtime::Affine3f) == 12 * sizeof(float));

const float* skinffd_rig_rest_positions(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().rest_positions) : nullptr;
}
const float* skinffd_rig_rest_normals(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().rest_normals) : nullptr;
}
const float* skinffd_rig_rest_tangents(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().rest_tangents) : nullptr;
}
const float* skinffd_rig_rest_rotations(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().skeleton.rest_rotations) : nullptr;
}
const float* skinffd_rig_rest_translations(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().skeleton.rest_translations) : nullptr;
}
const float* skinffd_rig_rest_scales(const skinffd_rig* rig) {
  return rig ? DataOrNull(rig->data->rig().skeleton.rest_scales) : nullptr;
}
const float* skinffd_rig_parent_offsets(const skinffd_rig* rig) {
  if (rig == nullptr || rig->data->rig().skeleton.parent_offsets.empty()) return nullptr;
  return &rig->data->rig().skeleton.parent_offsets.data()->m[0][0];
}
const float* skinffd_rig_inverse_bind(const skinffd_rig* rig) {
  if (rig == nullptr || rig->data->rig().skeleton.inverse_bind.empty()) return nullptr;
  return &rig->data->rig().skeleton.inverse_bind.data()->m[0][0];
}
uint32_t skinffd_rig_triangle_count(const skinffd_rig* rig) {
  return rig ? uint32_t(rig->data->triangles().size() / 3) : 0;
}
const uint32_t* skinffd_rig_triangles(const skinffd_rig* rig) {
  if (rig == nullptr || rig->data->triangles().empty()) return nullptr;
  return rig->data->triangles().data();
}

uint32_t skinffd_rig_driver_joint(const skinffd_rig* rig, uint32_t driver) {
  if (rig == nullptr || driver >= rig->data->rig().drivers.size()) return UINT32_MAX;
  return rig->data->rig().drivers[driver].joint;
}

skinffd_status skinffd_evaluator_create(const skinffd_rig* rig, int max_threads, skinffd_evaluator** out_evaluator) {
  if (out_evaluator == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "out_evaluator is null");
  *out_evaluator = nullptr;
  if (rig == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rig is null");
  if (max_threads < 0) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "max_threads is negative");
  return Guarded([&] {
    skinffd::runtime::EvaluatorOptions options;
    options.max_threads = max_threads;
    auto evaluator = std::make_unique<skinffd_evaluator>(rig->data, options);
    *out_evaluator = evaluator.release();
    return SKINFFD_OK;
  });
}

void skinffd_evaluator_free(skinffd_evaluator* evaluator) { delete evaluator; }

const float* skinffd_evaluator_skin_matrices(const skinffd_evaluator* evaluator) {
  if (evaluator == nullptr || !evaluator->evaluated) return nullptr;
  return &evaluator->evaluator.skin_matrices().data()->m[0][0];
}

skinffd_status skinffd_evaluate_euler(skinffd_evaluator* evaluator, const float* euler_rad, size_t euler_floats,
                                      const float* translations, size_t translation_floats,
                                      const skinffd_output* output) {
  return EvaluateFk<skinffd::runtime::EulerPose>(evaluator, euler_rad, euler_floats, "euler_rad", translations,
                                                 translation_floats, output);
}

skinffd_status skinffd_evaluate_quaternion(skinffd_evaluator* evaluator, const float* rotations,
                                           size_t rotation_floats, const float* translations,
                                           size_t translation_floats, const skinffd_output* output) {
  return EvaluateFk<skinffd::runtime::QuaternionPose>(evaluator, rotations, rotation_floats, "rotations",
                                                      translations, translation_floats, output);
}

skinffd_status skinffd_evaluate_skinned(skinffd_evaluator* evaluator, const float* skin_matrices,
                                        size_t skin_matrix_floats, const float* driver_values,
                                        size_t driver_value_count, const skinffd_output* output) {
  return Guarded([&] {
    if (evaluator == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "evaluator is null");
    skinffd::runtime::SkinnedPose pose;
    std::string why;
    if (!SkinnedPoseFrom(skin_matrices, skin_matrix_floats, driver_values, driver_value_count, &pose, &why))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, why);
    return Evaluate(evaluator, pose, output);
  });
}

skinffd_status skinffd_compute_driver_values(const skinffd_rig* rig, const float* rotations, size_t rotation_floats,
                                             float* values, size_t value_count) {
  return Guarded([&] {
    if (rig == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rig is null");
    const skinffd::runtime::Rig& r = rig->data->rig();
    // A rig without drivers takes (NULL, 0) values, as skinffd_evaluate_skinned does.
    if (rotations == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rotations are null");
    if (values == nullptr && value_count != 0) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "values are null");
    if (rotation_floats != 4 * size_t(r.skeleton.joint_count))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rotations hold " + std::to_string(rotation_floats) + " floats, " +
                                                      std::to_string(4 * size_t(r.skeleton.joint_count)) + " needed");
    if (value_count != r.drivers.size())
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "values hold " + std::to_string(value_count) + " floats, the rig has " +
                                                      std::to_string(r.drivers.size()) + " drivers");
    // As skinffd_evaluate_quaternion takes them: finite unit quaternions.
    const skinffd::Status valid =
        skinffd::runtime::ValidatePose(r.skeleton, skinffd::runtime::QuaternionPose{{rotations, rotation_floats}, {}});
    if (!valid.ok()) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, valid.message());
    if (value_count > 0) skinffd::runtime::ComputeDriverValues(r, {rotations, rotation_floats}, {values, value_count});
    return SKINFFD_OK;
  });
}

skinffd_status skinffd_crowd_create(const skinffd_rig* const* rigs, uint32_t instance_count, int max_threads,
                                    skinffd_crowd** out_crowd) {
  if (out_crowd == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "out_crowd is null");
  *out_crowd = nullptr;
  if (rigs == nullptr && instance_count != 0) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rigs are null");
  if (max_threads < 0) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "max_threads is negative");
  return Guarded([&] {
    std::vector<std::shared_ptr<const RigData>> shared;
    std::vector<const skinffd::runtime::Deformer*> deformers;
    for (uint32_t i = 0; i < instance_count; ++i) {
      if (rigs[i] == nullptr) return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "rig of instance " + std::to_string(i) + " is null");
      shared.push_back(rigs[i]->data);
      deformers.push_back(rigs[i]->data->deformer.get());
    }
    skinffd::runtime::CrowdOptions options;
    options.max_threads = max_threads;
    *out_crowd = new skinffd_crowd(std::move(shared), deformers, options);
    return SKINFFD_OK;
  });
}

void skinffd_crowd_free(skinffd_crowd* crowd) { delete crowd; }

uint32_t skinffd_crowd_instance_count(const skinffd_crowd* crowd) {
  return crowd ? crowd->crowd.instance_count() : 0;
}

skinffd_status skinffd_crowd_evaluate_euler(skinffd_crowd* crowd, const float* const* euler_rad,
                                            const size_t* euler_floats, const float* const* translations,
                                            const size_t* translation_floats, const skinffd_output* outputs) {
  return Guarded([&] {
    return EvaluateCrowdFk(crowd, crowd != nullptr ? &crowd->euler : nullptr, euler_rad, euler_floats, "euler_rad",
                           translations, translation_floats, outputs);
  });
}

skinffd_status skinffd_crowd_evaluate_quaternion(skinffd_crowd* crowd, const float* const* rotations,
                                                 const size_t* rotation_floats, const float* const* translations,
                                                 const size_t* translation_floats, const skinffd_output* outputs) {
  return Guarded([&] {
    return EvaluateCrowdFk(crowd, crowd != nullptr ? &crowd->quaternion : nullptr, rotations, rotation_floats,
                           "rotations", translations, translation_floats, outputs);
  });
}

skinffd_status skinffd_crowd_evaluate_skinned(skinffd_crowd* crowd, const float* const* skin_matrices,
                                              const size_t* skin_matrix_floats, const float* const* driver_values,
                                              const size_t* driver_value_counts, const skinffd_output* outputs) {
  return Guarded([&] {
    if (crowd != nullptr && !crowd->outputs.empty() && (skin_matrices == nullptr || skin_matrix_floats == nullptr))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT, "skin_matrices or their counts are null");
    if ((driver_values == nullptr) != (driver_value_counts == nullptr))
      return Fail(SKINFFD_ERROR_INVALID_ARGUMENT,
                  "driver_values and driver_value_counts must both be given or both NULL");
    return EvaluateCrowd(crowd, crowd != nullptr ? &crowd->skinned : nullptr, outputs,
                         [&](size_t i, skinffd::runtime::SkinnedPose* pose, std::string* why) {
                           return SkinnedPoseFrom(skin_matrices[i], skin_matrix_floats[i],
                                                  driver_values != nullptr ? driver_values[i] : nullptr,
                                                  driver_value_counts != nullptr ? driver_value_counts[i] : 0, pose,
                                                  why);
                         });
  });
}

}  // extern "C"

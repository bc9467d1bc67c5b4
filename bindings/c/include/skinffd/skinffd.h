/* SPDX-License-Identifier: MIT */
/* skinffd.h: the runtime's C API, for engines written in C, C#, Rust or Lua.
 *
 * Load a rig file, create one evaluator per character instance (or one crowd
 * for many), and evaluate LBS + FFD each frame into caller-owned arrays. Opaque handles, plain
 * arrays, error codes; no C++ exception crosses this boundary. The C++ API it
 * wraps is runtime/deformer.h (the job contract is the same: create once,
 * evaluate per frame with no allocation).
 *
 * Errors: every call that can fail returns a skinffd_status; on failure
 * skinffd_last_error() returns its message (naming the file, where there is
 * one) until the next failing call on the same thread.
 *
 * Threads: a rig is immutable after loading; any number of evaluators on any
 * threads may share it. An evaluator is used by one thread at a time.
 *
 * A refused call writes nothing to its outputs; a refused load or create
 * sets its handle to NULL.
 *
 * Conventions: lengths in the rig file's units (the glTF's: metres for
 * glTF 2.0), angles in radians, right-handed. The rest mesh (positions,
 * normals, tangents) is in bind space, where the inverse bind matrices map
 * from; the outputs are in the skeleton's model space, the space its root
 * joints' parent offsets are given in (the glTF scene's). The two differ
 * when the mesh was bound under a transform: Cesium Man's rest mesh is
 * Z-up, its output Y-up. Matrices are row-major 3x4, 12 floats, the
 * translation at indices 3, 7 and 11 (an engine with column-major 4x4
 * matrices transposes them).
 */
#ifndef SKINFFD_H_
#define SKINFFD_H_

#include <stddef.h>
#include <stdint.h>

/* The shared library exports exactly the functions marked SKINFFD_API.
 * (The Windows branch follows the usual DLL convention; only the GCC/Clang
 * build is tested.) */
#if defined(_WIN32)
#if defined(SKINFFD_BUILDING_C_API)
#define SKINFFD_API __declspec(dllexport)
#else
#define SKINFFD_API __declspec(dllimport)
#endif
#elif defined(SKINFFD_BUILDING_C_API) && defined(__GNUC__)
#define SKINFFD_API __attribute__((visibility("default")))
#else
#define SKINFFD_API
#endif

/* The version this header describes. Before 1.0 every minor version may
 * change the ABI (the soname carries it: libskinffd.so.0.4); a binding that
 * loads the library by another name (dlopen, P/Invoke, an FFI) compares
 * skinffd_version() with SKINFFD_VERSION before its first call. */
#define SKINFFD_VERSION_MAJOR 0
#define SKINFFD_VERSION_MINOR 4
#define SKINFFD_VERSION_PATCH 0
#define SKINFFD_VERSION (SKINFFD_VERSION_MAJOR * 10000 + SKINFFD_VERSION_MINOR * 100 + SKINFFD_VERSION_PATCH)

#ifdef __cplusplus
extern "C" {
#endif

typedef enum skinffd_status {
  SKINFFD_OK = 0,
  SKINFFD_ERROR_INVALID_ARGUMENT = 1, /* a null handle, a span of the wrong size, a non-finite value */
  SKINFFD_ERROR_INVALID_FILE = 2,     /* the rig file is missing, unreadable or invalid */
  SKINFFD_ERROR_OUT_OF_MEMORY = 3
} skinffd_status;

/* The message of the last failed call on this thread ("" if none). Valid
 * until the next failing call on this thread. */
SKINFFD_API const char* skinffd_last_error(void);

/* The library's version, as SKINFFD_VERSION (major * 10000 + minor * 100 +
 * patch). Added in 0.3.0. */
SKINFFD_API uint32_t skinffd_version(void);

/* A loaded rig: the rig file's data and the pose-independent precomputation
 * (the Deformer). Cost O(file size + V x control points), once. Its
 * evaluators and crowds share its data: skinffd_rig_free may come before
 * theirs (the data goes with the last of them). Since 0.3.0; before, the rig
 * had to outlive them. */
typedef struct skinffd_rig skinffd_rig;

SKINFFD_API skinffd_status skinffd_rig_load(const char* path, skinffd_rig** out_rig);
/* The same from bytes in memory (copied once; `bytes` may be freed after). */
SKINFFD_API skinffd_status skinffd_rig_load_memory(const void* bytes, size_t size, skinffd_rig** out_rig);
SKINFFD_API void skinffd_rig_free(skinffd_rig* rig); /* null is allowed */

/* How a rig is prepared at load; zero it (= {0}) for the defaults. */
typedef struct skinffd_rig_options {
  /* 1: the corrective deltas stored as binary16 halves, half the FFD's
   * bytes a frame (on a character with many local drivers about a quarter
   * less time a frame with AVX-512; README, Character rows), each delta
   * within 2^-11 of its float, relative. 0: floats, the results the fitter
   * and `skinffd eval` give. */
  int half_deltas;
  /* Refuse a rig whose stored corrective deltas need more bytes than this
   * (0: the default, 4 GiB, or SIZE_MAX where size_t is 32 bits): a memory
   * budget for loading. Added in 0.3.0. */
  size_t max_delta_bytes;
  /* 1: the vertices reordered at load so that each block of 16 shares the
   * drivers that move it (runtime/vertex_order.h): a rig with many local
   * correctives reads fewer corrective bytes a frame (README, Runtime
   * speed). The load computes the corrective deltas twice and keeps the
   * file's vertex arrays beside the reordered copy; max_delta_bytes also
   * bounds the (vertex, driver) pairs the order holds, 8 bytes each. Every
   * vertex array the rig gives (rest positions, normals, tangents,
   * triangles) and every evaluation's output is then in the new order;
   * skinffd_rig_vertex_order gives each vertex's index in the file, to remap
   * the engine's own index buffer and attributes once. Each vertex's result
   * is the same bits as without. 0: the file's order. Added in 0.4.0. */
  int order_vertices;
} skinffd_rig_options;

/* skinffd_rig_load and skinffd_rig_load_memory with options (null: the
 * defaults). Added in 0.2.0. */
SKINFFD_API skinffd_status skinffd_rig_load_with_options(const char* path, const skinffd_rig_options* options,
                                                         skinffd_rig** out_rig);
SKINFFD_API skinffd_status skinffd_rig_load_memory_with_options(const void* bytes, size_t size,
                                                                const skinffd_rig_options* options,
                                                                skinffd_rig** out_rig);
/* 1 if the rig's deltas are halves (skinffd_rig_options.half_deltas), else 0. */
SKINFFD_API int skinffd_rig_half_deltas(const skinffd_rig* rig);
/* With skinffd_rig_options.order_vertices: vertex_count entries, entry i the
 * file's index of the rig's vertex i (the engine's vertex order[i] moves to
 * i: remap[order[i]] = i; a rig without drivers keeps its order, given as
 * the identity). NULL for a null rig or one loaded without order_vertices.
 * Valid while the rig or one of its evaluators lives, as the rest data.
 * Added in 0.4.0. */
SKINFFD_API const uint32_t* skinffd_rig_vertex_order(const skinffd_rig* rig);

SKINFFD_API uint32_t skinffd_rig_vertex_count(const skinffd_rig* rig);
SKINFFD_API uint32_t skinffd_rig_joint_count(const skinffd_rig* rig);
SKINFFD_API uint32_t skinffd_rig_driver_count(const skinffd_rig* rig);
SKINFFD_API int skinffd_rig_has_normals(const skinffd_rig* rig); /* 1 or 0 */
SKINFFD_API int skinffd_rig_has_tangents(const skinffd_rig* rig); /* 1 or 0 */
/* The joint's name as the rig file stores it (UTF-8), "" if the file has no
 * names; NULL if `joint` is out of range. Owned by the rig. */
SKINFFD_API const char* skinffd_rig_joint_name(const skinffd_rig* rig, uint32_t joint);
/* The joint's parent (parents come first), -1 for a root or out of range. */
SKINFFD_API int32_t skinffd_rig_joint_parent(const skinffd_rig* rig, uint32_t joint);
/* The joint a driver reads (its index), UINT32_MAX if out of range. */
SKINFFD_API uint32_t skinffd_rig_driver_joint(const skinffd_rig* rig, uint32_t driver);

/* The rig's rest data, owned by the rig (valid while it or one of its
 * evaluators lives), NULL for a null rig or what it does not have. Added in
 * 0.3.0.
 *  rest positions: 3 floats per vertex; normals 3, tangents 4 (xyz, w the
 *    handedness) per vertex.
 *  rest local rotations: 4 floats per joint, unit quaternions x, y, z, w
 *    (relative to the parent): skinffd_evaluate_quaternion at these is
 *    skinffd_evaluate_euler at zero; rest local translations and scales: 3
 *    per joint; parent offsets: 12 floats per joint (row-major 3x4), the
 *    fixed transform between the parent's frame (model space for a root)
 *    and the joint's local TRS. Forward kinematics is
 *      G_j = G_parent(j) * offset_j * T(t_j) * R(q_j) * S(s_j)
 *    (G_parent = identity for a root), and joint j's skin matrix is
 *    G_j * inverse_bind_j.
 *  inverse bind matrices: 12 floats per joint (row-major 3x4, bind space
 *    to the joint's frame at bind).
 *  triangles: 3 vertex indices each, skinffd_rig_triangle_count of them
 *    (0 and NULL when the file holds none). */
SKINFFD_API const float* skinffd_rig_rest_positions(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_rest_normals(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_rest_tangents(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_rest_rotations(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_rest_translations(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_rest_scales(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_parent_offsets(const skinffd_rig* rig);
SKINFFD_API const float* skinffd_rig_inverse_bind(const skinffd_rig* rig);
SKINFFD_API uint32_t skinffd_rig_triangle_count(const skinffd_rig* rig);
SKINFFD_API const uint32_t* skinffd_rig_triangles(const skinffd_rig* rig);

/* One character instance's workspace. `max_threads`: OpenMP threads for the
 * vertex loop (0: OpenMP's default, or the calling thread alone when called
 * inside an OpenMP region; small meshes run on the calling thread).
 * An engine calling from its own job threads passes 1: with 0, OpenMP keeps
 * a team of every core per calling thread. The evaluator keeps the rig's
 * data alive (skinffd_rig; since 0.3.0). */
typedef struct skinffd_evaluator skinffd_evaluator;

SKINFFD_API skinffd_status skinffd_evaluator_create(const skinffd_rig* rig, int max_threads, skinffd_evaluator** out_evaluator);
SKINFFD_API void skinffd_evaluator_free(skinffd_evaluator* evaluator); /* null is allowed */
/* The skin matrices of the evaluator's last successful evaluation (12 floats
 * per joint, as skinffd_evaluate_skinned takes them: what a GPU skinning
 * path would upload), NULL before the first. Owned by the evaluator, valid
 * until its next evaluation. Added in 0.3.0. */
SKINFFD_API const float* skinffd_evaluator_skin_matrices(const skinffd_evaluator* evaluator);

/* Normals and tangents packed as GPU vertex formats take them (decoded as
 * max(q / 32767, -1), or / 511: each component within half a step of the
 * float result). */
typedef enum skinffd_direction_encoding {
  SKINFFD_DIRECTION_FLOAT = 0,   /* not packed: the float arrays */
  SKINFFD_DIRECTION_SNORM16 = 1, /* 8 bytes: x, y, z, w as int16 (c * 32767; a normal's w 0, a tangent's +-32767) */
  SKINFFD_DIRECTION_SNORM10 = 2  /* 4 bytes: signed 10:10:10:2, x in bits 0-9 ... (c * 511), w in bits 30-31 */
} skinffd_direction_encoding;

/* Caller-owned outputs; zero the struct first (memset, or = {0}), then set
 * what you want. Vertex v is written at [stride * v + 0..2]; stride in
 * floats, at least 3 (3: packed xyz; 8: an interleaved vertex with the
 * normal at +4, say). `*_floats` is the array's length in floats, checked
 * against stride * (V - 1) + 3. Normals are optional (null, 0). Tangents
 * too (null, 0; they need normals): x, y, z and the handedness w, stride at
 * least 4, checked against stride * (V - 1) + 4.
 * Normals or tangents may instead be packed (leave their float array null):
 * element v at bytes [stride * v, + 8 or 4), `*_bytes` the array's length in
 * bytes. A stream of its own (stride 8 for snorm16, 4 for 10:10:10:2) is
 * written in whole vectors, about as fast as float output; interleaved
 * strides (the element inside a vertex struct) one element at a time. The packed
 * fields were added in 0.2.0, after the float ones. */
typedef struct skinffd_output {
  float* positions;
  size_t position_floats;
  size_t position_stride;
  float* normals;
  size_t normal_floats;
  size_t normal_stride;
  float* tangents;
  size_t tangent_floats;
  size_t tangent_stride;
  void* packed_normals;
  size_t packed_normal_bytes;
  size_t packed_normal_stride;
  uint32_t normal_encoding; /* a skinffd_direction_encoding; SKINFFD_DIRECTION_FLOAT (0): not packed (then
                               packed_normals must be NULL and its bytes 0) */
  void* packed_tangents;
  size_t packed_tangent_bytes;
  size_t packed_tangent_stride;
  uint32_t tangent_encoding; /* (uint32_t, not the enum: a fixed size for FFI) */
} skinffd_output;

/* A pose as Euler angles relative to rest, radians, 3 per joint (posed local
 * rotation = R_rest * Rz * Ry * Rx), and optionally local translations, 3 per
 * joint (null and 0: the rest translations; a non-null array needs its
 * count). Counts are in floats. A driver reads its joint's rotation, not the
 * angles' encoding: angles 2 pi apart give one shape. */
SKINFFD_API skinffd_status skinffd_evaluate_euler(skinffd_evaluator* evaluator, const float* euler_rad, size_t euler_floats,
                                      const float* translations, size_t translation_floats,
                                      const skinffd_output* output);

/* A pose as absolute local rotations, unit quaternions x, y, z, w, 4 per
 * joint (each |q|^2 within 1e-3 of 1, normalised before use; else the frame
 * is refused), and optional local translations as above. */
SKINFFD_API skinffd_status skinffd_evaluate_quaternion(skinffd_evaluator* evaluator, const float* rotations,
                                           size_t rotation_floats, const float* translations,
                                           size_t translation_floats, const skinffd_output* output);

/* For an engine that runs its own forward kinematics: the skin matrices it
 * would upload for GPU skinning (model-space joint matrix x inverse bind,
 * skinffd_rig_inverse_bind; row-major 3x4, 12 floats per joint, any
 * alignment), and one value per driver (skinffd_compute_driver_values). No
 * forward kinematics is done. */
SKINFFD_API skinffd_status skinffd_evaluate_skinned(skinffd_evaluator* evaluator, const float* skin_matrices,
                                        size_t skin_matrix_floats, const float* driver_values,
                                        size_t driver_value_count, const skinffd_output* output);

/* The drivers' values from absolute local rotations (4 floats per joint, as
 * skinffd_evaluate_quaternion takes them), one per driver into `values`
 * (NULL and 0 for a rig without drivers). */
SKINFFD_API skinffd_status skinffd_compute_driver_values(const skinffd_rig* rig, const float* rotations, size_t rotation_floats,
                                             float* values, size_t value_count);

/* A crowd: many character instances of one or more rigs, evaluated per
 * frame as one job (runtime/crowd.h): one OpenMP region, per instance its
 * forward kinematics, then the vertices of all instances in chunks spread
 * over the threads, so small and large instances balance. Each instance's
 * result is bit for bit what its own evaluator gives. The crowd shares its
 * rigs' data (they may be freed first); it is used by one thread at a time,
 * and each evaluation takes its outputs afresh (a layout may change between
 * frames). `max_threads` as for an evaluator
 * (0: OpenMP's default; an engine's job thread passes 1 or its own count).
 * Added in 0.3.0. */
typedef struct skinffd_crowd skinffd_crowd;

/* One instance per entry of `rigs` (a rig may appear any number of times).
 * Cost: one evaluator's workspace per instance. */
SKINFFD_API skinffd_status skinffd_crowd_create(const skinffd_rig* const* rigs, uint32_t instance_count,
                                                int max_threads, skinffd_crowd** out_crowd);
SKINFFD_API void skinffd_crowd_free(skinffd_crowd* crowd); /* null is allowed */
SKINFFD_API uint32_t skinffd_crowd_instance_count(const skinffd_crowd* crowd);

/* Every instance's pose and output, arrays of `instance_count` entries in
 * instance order: instance i's pose is euler_rad[i] or rotations[i]
 * (euler_floats[i] or rotation_floats[i] floats, as skinffd_evaluate_euler
 * and skinffd_evaluate_quaternion take them) with translations[i]
 * (translation_floats[i]; `translations` and `translation_floats` both NULL
 * for none at all, one alone is refused), written to outputs[i]. If any
 * instance is refused, the error names it and no instance is written. No
 * allocation per frame. */
SKINFFD_API skinffd_status skinffd_crowd_evaluate_euler(skinffd_crowd* crowd, const float* const* euler_rad,
                                                        const size_t* euler_floats, const float* const* translations,
                                                        const size_t* translation_floats,
                                                        const skinffd_output* outputs);
SKINFFD_API skinffd_status skinffd_crowd_evaluate_quaternion(skinffd_crowd* crowd, const float* const* rotations,
                                                             const size_t* rotation_floats,
                                                             const float* const* translations,
                                                             const size_t* translation_floats,
                                                             const skinffd_output* outputs);
/* Instance i's skin matrices and driver values as skinffd_evaluate_skinned
 * takes them (`driver_values` and `driver_value_counts` both NULL when no
 * rig has drivers; one alone is refused). */
SKINFFD_API skinffd_status skinffd_crowd_evaluate_skinned(skinffd_crowd* crowd, const float* const* skin_matrices,
                                                          const size_t* skin_matrix_floats,
                                                          const float* const* driver_values,
                                                          const size_t* driver_value_counts,
                                                          const skinffd_output* outputs);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* SKINFFD_H_ */

/* SPDX-License-Identifier: MIT */
/* `pose_paths_c RIG`: checks, through skinffd.h only, what the header says
 * about poses, on a rig whose rest rotations are not the identity (Cesium
 * Man's sculpted walk, with correctives):
 *  1. skinffd_version() is the header's SKINFFD_VERSION;
 *  2. skinffd_evaluate_quaternion at skinffd_rig_rest_rotations gives
 *     skinffd_evaluate_euler at zero;
 *  3. Euler angles give what quaternions built here by hand from them give,
 *     q_rest * q_z * q_y * q_x (the header's R_rest * Rz * Ry * Rx);
 *  4. the evaluator's skin matrices are forward kinematics done here by
 *     hand from the rest data (G_parent * offset * T * R * S, times the
 *     inverse bind matrix); skinffd_evaluate_skinned with them and
 *     skinffd_compute_driver_values of the same rotations gives the
 *     quaternion path's mesh, and without the driver values a different one;
 *  5. the rest data's getters;
 *  6. an evaluator outlives its freed rig handle and evaluates as before;
 *  7. translations given with a count of 0, and a delta budget the rig
 *     exceeds, are refused with a message;
 *  8. a crowd of three instances of the rig gives each instance, bit for
 *     bit, what an evaluator gives its pose (Euler, quaternion and skinned
 *     entries), writes no output a frame dropped (normals given one frame,
 *     not the next), keeps working after the rig handle is freed, and
 *     refuses a bad instance by its index without writing any instance;
 *  9. with skinffd_rig_options.order_vertices the rig's vertex order is a
 *     permutation of the file's, its rest positions, normals and triangles
 *     are the file's in that order, and a pose gives each vertex, bit for
 *     bit, the position and normal the file's order gives it; without the
 *     option skinffd_rig_vertex_order is NULL.
 * Outputs are filled with NaN before each evaluation, so one never written
 * fails its comparison.
 * Positions compare within 1e-5 of the rest mesh's bounding-box diagonal
 * (float evaluation of two different paths; a wrong convention shows at
 * 1e-2 or more). */
#include <inttypes.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <skinffd/skinffd.h>

static int failures = 0;

static void expect(int condition, const char* what) {
  if (!condition) {
    fprintf(stderr, "pose_paths_c: FAILED: %s (last error: %s)\n", what, skinffd_last_error());
    ++failures;
  }
}

static float* floats(size_t n) {
  float* p = calloc(n == 0 ? 1 : n, sizeof(float));
  if (p == NULL) exit(1);
  return p;
}

/* Positions and normals of one evaluation, packed xyz. */
static skinffd_output Output(float* positions, float* normals, uint32_t vertices) {
  skinffd_output output;
  memset(&output, 0, sizeof output);
  output.positions = positions;
  output.position_floats = 3 * (size_t)vertices;
  output.position_stride = 3;
  if (normals != NULL) {
    output.normals = normals;
    output.normal_floats = 3 * (size_t)vertices;
    output.normal_stride = 3;
  }
  return output;
}

/* The largest |a - b|; infinite if either holds a NaN (an output never
 * written: the arrays are filled with NaN before each evaluation). */
static double max_difference(const float* a, const float* b, size_t n) {
  double worst = 0;
  size_t i;
  for (i = 0; i < n; ++i) {
    const double d = fabs((double)a[i] - (double)b[i]);
    if (d != d) return INFINITY;
    if (d > worst) worst = d;
  }
  return worst;
}

static void fill_nan(float* a, size_t n) { memset(a, 0xff, n * sizeof(float)); }

/* Each of `count` instances' outputs (n floats) is its own evaluator's, bit
 * for bit. */
static void expect_instances(float* const* single, float* const* crowd, int count, size_t n, const char* what) {
  int k;
  for (k = 0; k < count; ++k) expect(max_difference(single[k], crowd[k], n) == 0, what);
}

/* out = a * b for row-major 3x4 affines (double). */
static void affine_multiply(const double* a, const double* b, double* out) {
  double r[12];
  int i, k;
  for (i = 0; i < 3; ++i)
    for (k = 0; k < 4; ++k)
      r[4 * i + k] = a[4 * i] * b[k] + a[4 * i + 1] * b[4 + k] + a[4 * i + 2] * b[8 + k] + (k == 3 ? a[4 * i + 3] : 0);
  memcpy(out, r, sizeof r);
}

/* Skin matrices by hand from the rig's rest data and local rotations (the
 * header's G_j = G_parent * offset_j * T(t_j) * R(q_j) * S(s_j), skin_j =
 * G_j * inverse_bind_j), in double. */
static void hand_skin_matrices(const skinffd_rig* rig, const float* rotations, uint32_t joints, double* skin) {
  const float* t = skinffd_rig_rest_translations(rig);
  const float* s = skinffd_rig_rest_scales(rig);
  const float* offsets = skinffd_rig_parent_offsets(rig);
  const float* inverse_bind = skinffd_rig_inverse_bind(rig);
  double* global = malloc(12 * (size_t)joints * sizeof(double));
  uint32_t j;
  int i, k;
  if (global == NULL) exit(1);
  for (j = 0; j < joints; ++j) {
    const double* q;
    double qq[4], local[12], offset[12], frame[12], bind[12], n;
    const int32_t parent = skinffd_rig_joint_parent(rig, j);
    for (i = 0; i < 4; ++i) qq[i] = rotations[4 * j + i];
    n = sqrt(qq[0] * qq[0] + qq[1] * qq[1] + qq[2] * qq[2] + qq[3] * qq[3]);
    for (i = 0; i < 4; ++i) qq[i] /= n;
    q = qq;
    {
      const double x = q[0], y = q[1], z = q[2], w = q[3];
      const double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                           2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                           2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
      for (i = 0; i < 3; ++i) {
        for (k = 0; k < 3; ++k) local[4 * i + k] = r[3 * i + k] * s[3 * j + k];
        local[4 * i + 3] = t[3 * j + i];
      }
    }
    for (i = 0; i < 12; ++i) offset[i] = offsets[12 * j + i], bind[i] = inverse_bind[12 * j + i];
    if (parent < 0) memcpy(frame, offset, sizeof frame);
    else affine_multiply(&global[12 * (size_t)parent], offset, frame);
    affine_multiply(frame, local, &global[12 * (size_t)j]);
    affine_multiply(&global[12 * (size_t)j], bind, &skin[12 * (size_t)j]);
  }
  free(global);
}

/* Hamilton product a * b of quaternions x, y, z, w. */
static void multiply(const double* a, const double* b, double* out) {
  double r[4];
  r[0] = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1];
  r[1] = a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0];
  r[2] = a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3];
  r[3] = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2];
  memcpy(out, r, sizeof r);
}

/* The rotation by `angle` about axis 0, 1 or 2. */
static void axis_rotation(int axis, double angle, double* q) {
  q[0] = q[1] = q[2] = 0;
  q[axis] = sin(angle / 2);
  q[3] = cos(angle / 2);
}

/* Absolute local rotations for Euler angles relative to rest, built by
 * hand: q_rest * q_z(c) * q_y(b) * q_x(a) per joint. */
static void quaternions_from_euler(const float* rest, const float* euler, uint32_t joints, float* out) {
  uint32_t j;
  int i;
  for (j = 0; j < joints; ++j) {
    double q[4], r[4];
    for (i = 0; i < 4; ++i) q[i] = rest[4 * j + i];
    axis_rotation(2, euler[3 * j + 2], r);
    multiply(q, r, q);
    axis_rotation(1, euler[3 * j + 1], r);
    multiply(q, r, q);
    axis_rotation(0, euler[3 * j + 0], r);
    multiply(q, r, q);
    for (i = 0; i < 4; ++i) out[4 * j + i] = (float)q[i];
  }
}

/* The Euler pose and the quaternion pose give one mesh: positions within
 * `tolerance`, normals within `normal_tolerance`. The Euler pose's output
 * stays in `positions` and `normals` (the quaternion pose's in the others). */
static void expect_euler_is_quaternion(skinffd_evaluator* evaluator, const float* euler, const float* rotations,
                                       uint32_t joints, uint32_t vertices, float* positions, float* normals,
                                       float* q_positions, float* q_normals, double tolerance,
                                       double normal_tolerance, const char* what) {
  const size_t n = 3 * (size_t)vertices;
  skinffd_output a = Output(positions, normals, vertices), b = Output(q_positions, q_normals, vertices);
  char message[160];
  fill_nan(positions, n), fill_nan(q_positions, n), fill_nan(normals, n), fill_nan(q_normals, n);
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &a) == SKINFFD_OK, "euler pose");
  expect(skinffd_evaluate_quaternion(evaluator, rotations, 4 * (size_t)joints, NULL, 0, &b) == SKINFFD_OK,
         "quaternion pose");
  snprintf(message, sizeof message, "%s (positions)", what);
  expect(max_difference(positions, q_positions, n) <= tolerance, message);
  snprintf(message, sizeof message, "%s (normals)", what);
  expect(max_difference(normals, q_normals, n) <= normal_tolerance, message);
}

int main(int argc, char** argv) {
  skinffd_rig* rig = NULL;
  skinffd_evaluator* evaluator = NULL;
  skinffd_rig_options options;
  uint32_t V, J, D, j, v;
  size_t i;
  double lo[3], hi[3], diagonal, tolerance;
  float *euler, *rest_rotations, *rotations, *values, *skin, *expected, *got, *normals, *got_normals;
  const float* rest_positions;
  unsigned seed = 12345u;

  if (argc != 2) {
    fprintf(stderr, "usage: pose_paths_c RIG\n");
    return 2;
  }
  expect(skinffd_version() == SKINFFD_VERSION, "skinffd_version() is the header's SKINFFD_VERSION");
  if (skinffd_rig_load(argv[1], &rig) != SKINFFD_OK) {
    fprintf(stderr, "pose_paths_c: %s\n", skinffd_last_error());
    return 1;
  }
  V = skinffd_rig_vertex_count(rig);
  J = skinffd_rig_joint_count(rig);
  D = skinffd_rig_driver_count(rig);
  expect(D > 0, "the rig has drivers (the skinned path's driver values are checked)");
  expect(skinffd_rig_has_normals(rig) == 1, "the rig has normals");

  /* 5. Rest data: present, finite, in range; absent data is NULL. */
  rest_positions = skinffd_rig_rest_positions(rig);
  expect(rest_positions != NULL && skinffd_rig_rest_normals(rig) != NULL, "rest positions and normals");
  expect((skinffd_rig_rest_tangents(rig) != NULL) == (skinffd_rig_has_tangents(rig) == 1),
         "rest tangents exactly when the rig has tangents");
  expect(skinffd_rig_rest_rotations(rig) != NULL && skinffd_rig_rest_translations(rig) != NULL &&
             skinffd_rig_inverse_bind(rig) != NULL,
         "rest rotations, translations and inverse bind matrices");
  expect(skinffd_rig_rest_positions(NULL) == NULL && skinffd_rig_inverse_bind(NULL) == NULL &&
             skinffd_rig_triangle_count(NULL) == 0 && skinffd_evaluator_skin_matrices(NULL) == NULL,
         "null handles give NULL and 0");
  expect(skinffd_rig_triangle_count(rig) > 0 && skinffd_rig_triangles(rig) != NULL, "the rig's triangles");
  for (i = 0; i < 3 * (size_t)skinffd_rig_triangle_count(rig); ++i)
    if (skinffd_rig_triangles(rig)[i] >= V) {
      expect(0, "triangle indices are vertices");
      break;
    }
  for (i = 0; i < 3; ++i) lo[i] = hi[i] = rest_positions[i];
  for (v = 0; v < V; ++v)
    for (i = 0; i < 3; ++i) {
      const double x = rest_positions[3 * (size_t)v + i];
      if (x < lo[i]) lo[i] = x;
      if (x > hi[i]) hi[i] = x;
    }
  diagonal = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                  (hi[2] - lo[2]) * (hi[2] - lo[2]));
  tolerance = 1e-5 * diagonal;
  rest_rotations = floats(4 * (size_t)J);
  memcpy(rest_rotations, skinffd_rig_rest_rotations(rig), 4 * (size_t)J * sizeof(float));
  {
    int identity = 1;
    for (j = 0; j < J; ++j)
      identity = identity && fabs(rest_rotations[4 * j + 3]) > 0.999999f;
    expect(!identity, "some rest rotation is not the identity (else checks 2 and 3 prove little)");
  }

  expect(skinffd_evaluator_create(rig, 1, &evaluator) == SKINFFD_OK, "evaluator_create");
  expect(skinffd_evaluator_skin_matrices(evaluator) == NULL, "no skin matrices before the first evaluation");
  euler = floats(3 * (size_t)J);
  rotations = floats(4 * (size_t)J);
  values = floats(D);
  skin = floats(12 * (size_t)J);
  expected = floats(3 * (size_t)V);
  got = floats(3 * (size_t)V);
  normals = floats(3 * (size_t)V);
  got_normals = floats(3 * (size_t)V);

  /* 2. The rest rotations as quaternions are Euler zero. */
  expect_euler_is_quaternion(evaluator, euler, rest_rotations, J, V, expected, normals, got, got_normals, tolerance,
                             1e-5, "quaternions at rest = Euler zero");

  /* 3. Euler angles up to 0.6 rad on every joint against quaternions built
   * by hand: q_rest * q_z(c) * q_y(b) * q_x(a). */
  for (i = 0; i < 3 * (size_t)J; ++i) {
    seed = seed * 1103515245u + 12345u;
    euler[i] = (float)(((seed >> 8) & 0xffff) / 65535.0 * 1.2 - 0.6);
  }
  quaternions_from_euler(rest_rotations, euler, J, rotations);
  expect_euler_is_quaternion(evaluator, euler, rotations, J, V, expected, normals, got, got_normals, tolerance, 1e-4,
                             "Euler angles = q_rest * q_z * q_y * q_x");

  /* 4a. The quaternion pose's skin matrices (the last evaluation was it)
   * against forward kinematics by hand from the rest data. */
  {
    const float* matrices = skinffd_evaluator_skin_matrices(evaluator);
    double* hand = malloc(12 * (size_t)J * sizeof(double));
    double worst = 0, scale = 1 > diagonal ? 1 : diagonal;
    if (hand == NULL) exit(1);
    expect(skinffd_rig_rest_scales(rig) != NULL && skinffd_rig_parent_offsets(rig) != NULL,
           "rest scales and parent offsets");
    hand_skin_matrices(rig, rotations, J, hand);
    for (i = 0; matrices != NULL && i < 12 * (size_t)J; ++i) {
      const double d = fabs(hand[i] - matrices[i]);
      if (!(d <= worst)) worst = d;
    }
    expect(matrices != NULL && worst <= 1e-5 * scale,
           "skin matrices = G_parent * offset * T * R * S * inverse_bind, by hand from the rest data");
    free(hand);
  }

  /* 4b. The engine's path: the quaternion pose's skin matrices and its
   * driver values give its mesh. */
  {
    skinffd_output b = Output(got, got_normals, V);
    const float* matrices = skinffd_evaluator_skin_matrices(evaluator);
    expect(matrices != NULL, "skin matrices after an evaluation");
    if (matrices != NULL) memcpy(skin, matrices, 12 * (size_t)J * sizeof(float));
    expect(skinffd_compute_driver_values(rig, rotations, 4 * (size_t)J, values, D) == SKINFFD_OK, "driver values");
    fill_nan(got, 3 * (size_t)V);
    expect(skinffd_evaluate_skinned(evaluator, skin, 12 * (size_t)J, values, D, &b) == SKINFFD_OK, "skinned pose");
    expect(max_difference(expected, got, 3 * (size_t)V) <= tolerance, "skinned path = quaternion path (positions)");
    /* Without the driver values the correctives are gone: they mattered. */
    memset(values, 0, D * sizeof(float));
    expect(skinffd_evaluate_skinned(evaluator, skin, 12 * (size_t)J, values, D, &b) == SKINFFD_OK,
           "skinned pose, drivers at zero");
    expect(max_difference(expected, got, 3 * (size_t)V) > 10 * tolerance,
           "the correctives move the mesh (so check 4 saw the driver values)");
  }

  /* 6. The evaluator outlives its rig's handle. */
  {
    skinffd_output b = Output(got, got_normals, V);
    skinffd_rig_free(rig);
    rig = NULL;
    fill_nan(got, 3 * (size_t)V);
    expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)J, NULL, 0, &b) == SKINFFD_OK,
           "evaluate after skinffd_rig_free");
    expect(max_difference(expected, got, 3 * (size_t)V) == 0, "the same result after skinffd_rig_free");
  }

  /* 7. Refusals. */
  {
    skinffd_output b = Output(got, NULL, V);
    float* translations = floats(3 * (size_t)J);
    expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)J, translations, 0, &b) ==
                   SKINFFD_ERROR_INVALID_ARGUMENT &&
               strstr(skinffd_last_error(), "translation_floats") != NULL,
           "translations given with a count of 0 are refused");
    free(translations);
  }
  memset(&options, 0, sizeof options);
  options.max_delta_bytes = 1024;
  expect(skinffd_rig_load_with_options(argv[1], &options, &rig) == SKINFFD_ERROR_INVALID_FILE && rig == NULL &&
             strstr(skinffd_last_error(), "max_delta_bytes") != NULL,
         "a delta budget the rig exceeds refuses the load");
  options.max_delta_bytes = 0;
  expect(skinffd_rig_load_with_options(argv[1], &options, &rig) == SKINFFD_OK, "max_delta_bytes 0: the default");

  /* 8. A crowd: instance k posed by scale[k] x the Euler pose. */
  {
    enum { kInstances = 3 };
    const float scale[kInstances] = {0.0f, 1.0f, -0.5f};
    const skinffd_rig* rigs[kInstances];
    const float *poses[kInstances], *quaternions[kInstances], *matrices[kInstances], *driver_values[kInstances];
    size_t pose_floats[kInstances], quaternion_floats[kInstances], matrix_floats[kInstances],
        value_counts[kInstances];
    float *scaled[kInstances], *q[kInstances], *single[kInstances], *crowd_out[kInstances];
    float *crowd_matrices[kInstances], *crowd_values[kInstances];
    float *single_quaternion[kInstances], *single_skinned[kInstances], *single_normals;
    skinffd_output outputs[kInstances];
    skinffd_crowd* crowd = NULL;
    int k;
    for (k = 0; k < kInstances; ++k) {
      skinffd_output one;
      rigs[k] = rig;
      scaled[k] = floats(3 * (size_t)J);
      q[k] = floats(4 * (size_t)J);
      single[k] = floats(3 * (size_t)V);
      crowd_out[k] = floats(3 * (size_t)V);
      crowd_matrices[k] = floats(12 * (size_t)J);
      crowd_values[k] = floats(D);
      for (i = 0; i < 3 * (size_t)J; ++i) scaled[k][i] = scale[k] * euler[i];
      quaternions_from_euler(rest_rotations, scaled[k], J, q[k]);
      single_quaternion[k] = floats(3 * (size_t)V);
      single_skinned[k] = floats(3 * (size_t)V);
      one = Output(single[k], NULL, V);
      expect(skinffd_evaluate_euler(evaluator, scaled[k], 3 * (size_t)J, NULL, 0, &one) == SKINFFD_OK,
             "an instance's pose alone");
      memcpy(crowd_matrices[k], skinffd_evaluator_skin_matrices(evaluator), 12 * (size_t)J * sizeof(float));
      expect(skinffd_compute_driver_values(rig, q[k], 4 * (size_t)J, crowd_values[k], D) == SKINFFD_OK,
             "an instance's driver values");
      /* Its quaternion and skinned poses alone, what the crowd's must give
       * bit for bit. */
      one = Output(single_quaternion[k], NULL, V);
      expect(skinffd_evaluate_quaternion(evaluator, q[k], 4 * (size_t)J, NULL, 0, &one) == SKINFFD_OK,
             "an instance's quaternion pose alone");
      one = Output(single_skinned[k], NULL, V);
      expect(skinffd_evaluate_skinned(evaluator, crowd_matrices[k], 12 * (size_t)J, crowd_values[k], D, &one) ==
                 SKINFFD_OK,
             "an instance's skinned pose alone");
      poses[k] = scaled[k];
      pose_floats[k] = 3 * (size_t)J;
      quaternions[k] = q[k];
      quaternion_floats[k] = 4 * (size_t)J;
      matrices[k] = crowd_matrices[k];
      matrix_floats[k] = 12 * (size_t)J;
      driver_values[k] = crowd_values[k];
      value_counts[k] = D;
      outputs[k] = Output(crowd_out[k], NULL, V);
    }
    expect(skinffd_crowd_create(rigs, kInstances, 2, &crowd) == SKINFFD_OK, "crowd_create");
    expect(skinffd_crowd_instance_count(crowd) == kInstances, "crowd_instance_count");
    /* A frame with instance 0's normals, then frames without: each frame's
     * outputs are its own (the normals' buffer, kept here, stays as the
     * first frame left it). */
    {
      float* crowd_normals = floats(3 * (size_t)V);
      float* before = floats(3 * (size_t)V);
      skinffd_output one;
      single_normals = floats(3 * (size_t)V);
      one = Output(single[0], single_normals, V);
      expect(skinffd_evaluate_euler(evaluator, scaled[0], 3 * (size_t)J, NULL, 0, &one) == SKINFFD_OK,
             "instance 0's normals alone");
      outputs[0].normals = crowd_normals;
      outputs[0].normal_floats = 3 * (size_t)V;
      outputs[0].normal_stride = 3;
      fill_nan(crowd_normals, 3 * (size_t)V);
      for (k = 0; k < kInstances; ++k) fill_nan(crowd_out[k], 3 * (size_t)V);
      expect(skinffd_crowd_evaluate_euler(crowd, poses, pose_floats, NULL, NULL, outputs) == SKINFFD_OK,
             "crowd frame with normals");
      expect(max_difference(single_normals, crowd_normals, 3 * (size_t)V) == 0,
             "the crowd writes the normals it is given (instance 0's evaluator's bits)");
      memcpy(before, crowd_normals, 3 * (size_t)V * sizeof(float));
      outputs[0] = Output(crowd_out[0], NULL, V);
      poses[0] = scaled[1]; /* another pose: the normals would change if written */
      expect(skinffd_crowd_evaluate_euler(crowd, poses, pose_floats, NULL, NULL, outputs) == SKINFFD_OK,
             "crowd frame without normals");
      expect(memcmp(before, crowd_normals, 3 * (size_t)V * sizeof(float)) == 0,
             "a frame's outputs are its own: the last frame's normals are not written");
      poses[0] = scaled[0];
      free(crowd_normals);
      free(before);
      free(single_normals);
    }
    skinffd_rig_free(rig); /* the crowd (and the evaluator) keep its data */
    rig = NULL;
    for (k = 0; k < kInstances; ++k) fill_nan(crowd_out[k], 3 * (size_t)V);
    expect(skinffd_crowd_evaluate_euler(crowd, poses, pose_floats, NULL, NULL, outputs) == SKINFFD_OK,
           "crowd_evaluate_euler");
    expect_instances(single, crowd_out, kInstances, 3 * (size_t)V, "crowd instance = its evaluator (Euler)");
    for (k = 0; k < kInstances; ++k) fill_nan(crowd_out[k], 3 * (size_t)V);
    expect(skinffd_crowd_evaluate_quaternion(crowd, quaternions, quaternion_floats, NULL, NULL, outputs) ==
               SKINFFD_OK,
           "crowd_evaluate_quaternion");
    expect_instances(single_quaternion, crowd_out, kInstances, 3 * (size_t)V,
                     "crowd instance = its evaluator (quaternions)");
    for (k = 0; k < kInstances; ++k) fill_nan(crowd_out[k], 3 * (size_t)V);
    expect(skinffd_crowd_evaluate_skinned(crowd, matrices, matrix_floats, driver_values, value_counts, outputs) ==
               SKINFFD_OK,
           "crowd_evaluate_skinned");
    expect_instances(single_skinned, crowd_out, kInstances, 3 * (size_t)V, "crowd instance = its evaluator (skinned)");
    /* A refused instance: named, and no instance written. */
    for (k = 0; k < kInstances; ++k) memset(crowd_out[k], 0xff, 3 * (size_t)V * sizeof(float));
    pose_floats[1] = 3;
    expect(skinffd_crowd_evaluate_euler(crowd, poses, pose_floats, NULL, NULL, outputs) ==
                   SKINFFD_ERROR_INVALID_ARGUMENT &&
               strstr(skinffd_last_error(), "instance 1") != NULL,
           "a bad instance is refused by its index");
    for (k = 0; k < kInstances; ++k) {
      const unsigned char* bytes = (const unsigned char*)crowd_out[k];
      for (i = 0; i < 3 * (size_t)V * sizeof(float); ++i)
        if (bytes[i] != 0xff) {
          expect(0, "a refused crowd frame writes no instance");
          break;
        }
    }
    skinffd_crowd_free(crowd);
    for (k = 0; k < kInstances; ++k) {
      free(scaled[k]);
      free(q[k]);
      free(single[k]);
      free(crowd_out[k]);
      free(crowd_matrices[k]);
      free(crowd_values[k]);
      free(single_quaternion[k]);
      free(single_skinned[k]);
    }
  }

  /* 9. The vertex order (rig, freed by 8, loaded again in the file's order). */
  expect(skinffd_rig_load(argv[1], &rig) == SKINFFD_OK, "load again");
  expect(skinffd_rig_vertex_order(rig) == NULL && skinffd_rig_vertex_order(NULL) == NULL,
         "no vertex order without order_vertices");
  if (rig != NULL) {
    skinffd_rig* ordered = NULL;
    skinffd_evaluator* file_order = NULL;
    skinffd_evaluator* new_order = NULL;
    const uint32_t* order;
    const float *positions, *rest_normals, *ordered_positions, *ordered_rest_normals;
    float* got_positions = floats(3 * (size_t)V);
    float* got_normals_ordered = floats(3 * (size_t)V);
    unsigned char* seen = calloc(V, 1);
    uint32_t moved = 0, rest_mismatches = 0, output_mismatches = 0, triangle_mismatches = 0;
    skinffd_output a = Output(expected, normals, V), b = Output(got_positions, got_normals_ordered, V);
    memset(&options, 0, sizeof options);
    options.order_vertices = 1;
    expect(skinffd_rig_load_with_options(argv[1], &options, &ordered) == SKINFFD_OK, "load with order_vertices");
    order = skinffd_rig_vertex_order(ordered);
    positions = skinffd_rig_rest_positions(rig);
    rest_normals = skinffd_rig_rest_normals(rig);
    ordered_positions = skinffd_rig_rest_positions(ordered);
    ordered_rest_normals = skinffd_rig_rest_normals(ordered);
    expect(order != NULL && seen != NULL && skinffd_rig_vertex_count(ordered) == V && positions != NULL &&
               rest_normals != NULL && ordered_positions != NULL && ordered_rest_normals != NULL,
           "the vertex order and the rest data");
    if (order != NULL && seen != NULL && positions != NULL && rest_normals != NULL && ordered_positions != NULL &&
        ordered_rest_normals != NULL) {
      for (v = 0; v < V; ++v) {
        if (order[v] >= V || seen[order[v]]) break;
        seen[order[v]] = 1;
        moved += order[v] != v;
      }
      expect(v == V, "the vertex order is a permutation");
      expect(moved > 0, "the vertex order moves vertices (a lattice per joint region)");
      /* Bit for bit (memcmp: -0.0 and +0.0 differ). */
      for (v = 0; v < V; ++v) {
        const size_t at = 3 * (size_t)v, from = 3 * (size_t)order[v];
        rest_mismatches += memcmp(ordered_positions + at, positions + from, 3 * sizeof(float)) != 0 ||
                           memcmp(ordered_rest_normals + at, rest_normals + from, 3 * sizeof(float)) != 0;
      }
      expect(rest_mismatches == 0, "rest positions and normals in the vertex order");
      expect(skinffd_rig_triangle_count(ordered) == skinffd_rig_triangle_count(rig), "the triangle count");
      for (i = 0; i < 3 * (size_t)skinffd_rig_triangle_count(rig); ++i)
        triangle_mismatches += order[skinffd_rig_triangles(ordered)[i]] != skinffd_rig_triangles(rig)[i];
      expect(triangle_mismatches == 0, "triangles name the same vertices in the vertex order");
      for (j = 0; j < 3 * J; ++j) euler[j] = 0.5f * (float)sin(0.7 * j + 0.3);
      expect(skinffd_evaluator_create(rig, 1, &file_order) == SKINFFD_OK &&
                 skinffd_evaluate_euler(file_order, euler, 3 * (size_t)J, NULL, 0, &a) == SKINFFD_OK,
             "evaluate in the file's order");
      fill_nan(got_positions, 3 * (size_t)V);
      fill_nan(got_normals_ordered, 3 * (size_t)V);
      expect(skinffd_evaluator_create(ordered, 1, &new_order) == SKINFFD_OK &&
                 skinffd_evaluate_euler(new_order, euler, 3 * (size_t)J, NULL, 0, &b) == SKINFFD_OK,
             "evaluate in the vertex order");
      for (v = 0; v < V; ++v) {
        const size_t at = 3 * (size_t)v, from = 3 * (size_t)order[v];
        output_mismatches += memcmp(got_positions + at, expected + from, 3 * sizeof(float)) != 0 ||
                             memcmp(got_normals_ordered + at, normals + from, 3 * sizeof(float)) != 0;
      }
      expect(output_mismatches == 0, "each vertex's position and normal, bit for bit, in the vertex order");
    }
    skinffd_evaluator_free(file_order);
    skinffd_evaluator_free(new_order);
    skinffd_rig_free(ordered);
    free(seen);
    free(got_positions);
    free(got_normals_ordered);
  }

  skinffd_rig_free(rig);
  skinffd_evaluator_free(evaluator);
  free(euler);
  free(rest_rotations);
  free(rotations);
  free(values);
  free(skin);
  free(expected);
  free(got);
  free(normals);
  free(got_normals);
  if (failures > 0) return 1;
  printf("pose_paths_c: %" PRIu32 " vertices, %" PRIu32 " joints, %" PRIu32 " drivers: every check passed\n", V, J,
         D);
  return 0;
}

/* SPDX-License-Identifier: MIT */
/* Poses an installed skinffd rig from C, through skinffd.h only:
 * `pose_rig_c RIG JOINT X Y Z OUT.obj`, as pose_rig.cpp (one joint's Euler
 * angles in degrees, the others at rest; OBJ vertex lines out). Before that
 * it checks the API's error contract: a missing file, null and mis-sized
 * arguments each return their code and a message, and change no output. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <skinffd/skinffd.h>

static int failures = 0;

static void expect(int condition, const char* what) {
  if (!condition) {
    fprintf(stderr, "pose_rig_c: FAILED: %s (last error: %s)\n", what, skinffd_last_error());
    ++failures;
  }
}

/* An output of packed xyz positions only, the rest zero. */
static skinffd_output PositionsOutput(float* positions, uint32_t vertices) {
  skinffd_output output;
  memset(&output, 0, sizeof output);
  output.positions = positions;
  output.position_floats = 3 * (size_t)vertices;
  output.position_stride = 3;
  return output;
}

/* Packed normals (snorm16 x 4 in a stream of its own, 10:10:10:2 inside a
 * 12-byte vertex struct) decode, by hand here, to the float normals within
 * half a quantisation step; bytes around an element stay; an unknown
 * encoding and a normal asked both ways are refused. */
static void check_packed_normals(skinffd_evaluator* evaluator, const float* euler, uint32_t joints,
                                 uint32_t vertices) {
  float* positions = calloc(3 * (size_t)vertices, sizeof(float));
  float* normals = calloc(3 * (size_t)vertices, sizeof(float));
  unsigned char* snorm16 = malloc(8 * (size_t)vertices);
  unsigned char* snorm10 = malloc(12 * (size_t)vertices);
  skinffd_output output;
  uint32_t v;
  int c, bad16 = 0, bad10 = 0, guard = 0;
  if (positions == NULL || normals == NULL || snorm16 == NULL || snorm10 == NULL) exit(1);
  memset(snorm10, 0xab, 12 * (size_t)vertices);
  output = PositionsOutput(positions, vertices);
  output.normals = normals;
  output.normal_floats = 3 * (size_t)vertices;
  output.normal_stride = 3;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) == SKINFFD_OK, "float normals");
  output.normals = NULL;
  output.normal_floats = 0;
  output.packed_normals = snorm16;
  output.packed_normal_bytes = 8 * (size_t)vertices;
  output.packed_normal_stride = 8;
  output.normal_encoding = SKINFFD_DIRECTION_SNORM16;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) == SKINFFD_OK, "snorm16 normals");
  output.packed_normals = snorm10;
  output.packed_normal_bytes = 12 * (size_t)vertices - 8;
  output.packed_normal_stride = 12;
  output.normal_encoding = SKINFFD_DIRECTION_SNORM10;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) == SKINFFD_OK,
         "10:10:10:2 normals");
  for (v = 0; v < vertices; ++v) {
    const unsigned char* e16 = snorm16 + 8 * (size_t)v;
    const unsigned char* e10 = snorm10 + 12 * (size_t)v;
    const uint32_t word = (uint32_t)e10[0] | (uint32_t)e10[1] << 8 | (uint32_t)e10[2] << 16 | (uint32_t)e10[3] << 24;
    for (c = 0; c < 4; ++c) {
      int q16 = (int)((uint32_t)e16[2 * c] | (uint32_t)e16[2 * c + 1] << 8);
      int q10 = (int)(word >> (10 * c) & (c < 3 ? 0x3ffu : 0x3u));
      if (q16 >= 32768) q16 -= 65536;
      if (c < 3 && q10 >= 512) q10 -= 1024;
      if (c == 3 && q10 >= 2) q10 -= 4;
      if (c == 3) {
        bad16 += q16 != 0;
        bad10 += q10 != 0;
        continue;
      }
      bad16 += fabs(fmax(q16 / 32767.0, -1.0) - normals[3 * v + c]) > 0.5 / 32767 + 1e-6;
      bad10 += fabs(fmax(q10 / 511.0, -1.0) - normals[3 * v + c]) > 0.5 / 511 + 1e-6;
    }
    for (c = 4; c < 12 && v + 1 < vertices; ++c) guard += e10[c] != 0xab;
  }
  expect(bad16 == 0, "snorm16 normals decode to the float ones");
  expect(bad10 == 0, "10:10:10:2 normals decode to the float ones");
  expect(guard == 0, "an interleaved stride leaves the bytes between elements alone");
  output.normal_encoding = 7;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "unknown encoding");
  expect(strstr(skinffd_last_error(), "encoding 7 is unknown") != NULL, "the message names the encoding");
  /* A packed stream given under the float encoding (a zeroed struct's) would
     never be written: refused, not skipped. */
  output.normal_encoding = SKINFFD_DIRECTION_FLOAT;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "packed normals under the float encoding");
  expect(strstr(skinffd_last_error(), "encoding is SKINFFD_DIRECTION_FLOAT") != NULL, "the message says why");
  output.normal_encoding = SKINFFD_DIRECTION_SNORM16;
  output.normals = normals;
  output.normal_floats = 3 * (size_t)vertices;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "normals both as floats and packed");
  free(positions);
  free(normals);
  free(snorm16);
  free(snorm10);
}

/* The same rig loaded with half deltas: the option is applied, and the
 * positions stay within 1e-4 of the float ones. The bound: each delta is
 * within 2^-11 of its float (relative), and twist-arm's corrections are
 * below 0.1 units (the arm is 2 long), so a vertex moves by less than
 * 2^-11 x 0.1 x 2 (two table entries) = 1e-4. */
static void check_half_deltas(const char* path, const float* euler, uint32_t joints, uint32_t vertices,
                              const float* float_positions) {
  skinffd_rig* rig = NULL;
  skinffd_evaluator* evaluator = NULL;
  skinffd_rig_options options;
  skinffd_output output;
  float* positions = calloc(3 * (size_t)vertices, sizeof(float));
  double worst = 0;
  size_t i;
  if (positions == NULL) exit(1);
  memset(&options, 0, sizeof options);
  options.half_deltas = 1;
  expect(skinffd_rig_load_with_options(path, &options, &rig) == SKINFFD_OK, "load with half deltas");
  if (rig == NULL) return;
  expect(skinffd_rig_half_deltas(rig) == 1, "the option is applied");
  expect(skinffd_evaluator_create(rig, 0, &evaluator) == SKINFFD_OK, "evaluator on half deltas");
  output = PositionsOutput(positions, vertices);
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) == SKINFFD_OK,
         "evaluate with half deltas");
  /* A plain comparison, not fmax: GCC 12 for aarch64 at -O3 fails on an
   * fmax reduction (internal compiler error in vect_transform_reduction). */
  for (i = 0; i < 3 * (size_t)vertices; ++i) {
    const double d = fabs((double)positions[i] - float_positions[i]);
    if (d > worst) worst = d;
  }
  expect(worst <= 1e-4, "half deltas stay within 1e-4 of the float ones");
  fprintf(stderr, "pose_rig_c: half deltas move a vertex by at most %.3g\n", worst);
  skinffd_evaluator_free(evaluator);
  skinffd_rig_free(rig);
  free(positions);
}

/* The rest of the entry points, on the same rig and pose as main's
 * `positions`: loading from memory gives the same mesh; the driver's joint is
 * the one the rig names; driver values take unit quaternions only; an
 * output array given with no room, and a stride whose size wraps around,
 * are refused without a write. */
static void check_other_entries(const char* path, skinffd_rig* rig, skinffd_evaluator* evaluator, const float* euler,
                                uint32_t joints, uint32_t vertices, uint32_t twist_joint,
                                const float* file_positions) {
  FILE* in = fopen(path, "rb");
  long size;
  unsigned char* bytes;
  skinffd_rig* from_memory = NULL;
  skinffd_evaluator* memory_evaluator = NULL;
  skinffd_output output;
  float* positions = calloc(3 * (size_t)vertices, sizeof(float));
  float* rotations = calloc(4 * (size_t)joints, sizeof(float));
  float value = 12345.0f, normals[3] = {7.0f, 7.0f, 7.0f};
  float first[3];
  size_t i;
  int same = 1;
  if (in == NULL || positions == NULL || rotations == NULL || fseek(in, 0, SEEK_END) != 0 || (size = ftell(in)) <= 0)
    exit(1);
  bytes = malloc((size_t)size);
  if (bytes == NULL || fseek(in, 0, SEEK_SET) != 0 || fread(bytes, 1, (size_t)size, in) != (size_t)size) exit(1);
  fclose(in);
  expect(skinffd_rig_load_memory(bytes, (size_t)size, &from_memory) == SKINFFD_OK, "load from memory");
  free(bytes); /* the rig keeps its own copy */
  if (from_memory != NULL && skinffd_evaluator_create(from_memory, 0, &memory_evaluator) == SKINFFD_OK) {
    output = PositionsOutput(positions, vertices);
    expect(skinffd_evaluate_euler(memory_evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) == SKINFFD_OK,
           "evaluate the rig loaded from memory");
    for (i = 0; i < 3 * (size_t)vertices; ++i) same &= positions[i] == file_positions[i];
    expect(same, "the rig loaded from memory gives the file's mesh");
  }
  skinffd_evaluator_free(memory_evaluator);
  skinffd_rig_free(from_memory);

  expect(skinffd_rig_driver_count(rig) == 1 && skinffd_rig_driver_joint(rig, 0) == twist_joint,
         "twist-arm's one driver is on the forearm");
  expect(skinffd_rig_driver_joint(rig, 1) == UINT32_MAX, "driver out of range");
  expect(skinffd_compute_driver_values(rig, rotations, 4 * (size_t)joints, &value, 1) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "zero quaternions are not rotations");
  expect(value == 12345.0f, "a refused call writes no value");
  expect(skinffd_compute_driver_values(rig, rotations, 4 * (size_t)joints, NULL, 0) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "no room for the rig's driver");
  expect(strstr(skinffd_last_error(), "values hold 0 floats, the rig has 1 drivers") != NULL,
         "the message gives the count, not a null pointer");
  for (i = 0; i < joints; ++i) rotations[4 * i + 3] = 1.0f; /* identity: each joint's own rest differs */
  expect(skinffd_compute_driver_values(rig, rotations, 4 * (size_t)joints, &value, 1) == SKINFFD_OK &&
             isfinite(value), "unit quaternions give a driver value");

  output = PositionsOutput(positions, vertices);
  memcpy(first, positions, sizeof first); /* the memory rig's mesh, or zeros */
  output.normals = normals;
  output.normal_floats = 0;
  output.normal_stride = 3;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "normals given with 0 floats");
  expect(strstr(skinffd_last_error(), "normals hold 0 floats") != NULL, "the message says why");
  output.normals = NULL;
  output.position_stride = SIZE_MAX / (vertices - 1) + 1; /* stride * (V - 1) + 3 wraps to below V + 2 */
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "a stride whose extent wraps around");
  expect(strstr(skinffd_last_error(), "too large") != NULL, "the message says why");
  expect(normals[0] == 7.0f && memcmp(first, positions, sizeof first) == 0, "refused calls write nothing");
  free(positions);
  free(rotations);
}

int main(int argc, char** argv) {
  skinffd_rig* rig = NULL;
  skinffd_evaluator* evaluator = NULL;
  uint32_t joint, joints, vertices, v;
  float* euler;
  float* positions;
  float sentinel[3] = {7.0f, 7.0f, 7.0f};
  float thirteen[13] = {0};
  skinffd_output output, small;
  FILE* out;
  int c;

  if (argc != 7) {
    fprintf(stderr, "usage: pose_rig_c RIG JOINT X Y Z OUT.obj\n");
    return 2;
  }

  /* The error contract. */
  expect(skinffd_rig_load("/nonexistent/arm.rig", &rig) == SKINFFD_ERROR_INVALID_FILE, "missing file's code");
  expect(strstr(skinffd_last_error(), "/nonexistent/arm.rig") != NULL, "missing file's message names it");
  expect(rig == NULL, "no rig on failure");
  expect(skinffd_rig_load(NULL, &rig) == SKINFFD_ERROR_INVALID_ARGUMENT, "null path");
  expect(skinffd_rig_load_memory("SKFD", 4, &rig) == SKINFFD_ERROR_INVALID_FILE, "4 bytes are not a rig");
  expect(skinffd_evaluator_create(NULL, 0, &evaluator) == SKINFFD_ERROR_INVALID_ARGUMENT, "null rig");

  if (skinffd_rig_load(argv[1], &rig) != SKINFFD_OK) {
    fprintf(stderr, "pose_rig_c: %s\n", skinffd_last_error());
    return 1;
  }
  joints = skinffd_rig_joint_count(rig);
  vertices = skinffd_rig_vertex_count(rig);
  expect(skinffd_rig_joint_name(rig, joints) == NULL, "joint name out of range");
  expect(skinffd_rig_joint_parent(rig, 0) == -1, "joint 0 is a root");
  expect(skinffd_rig_has_tangents(rig) == 0, "twist-arm's rest model has no TANGENT");
  for (joint = 0; joint < joints; ++joint)
    if (strcmp(skinffd_rig_joint_name(rig, joint), argv[2]) == 0) break;
  if (joint == joints) {
    fprintf(stderr, "pose_rig_c: %s: no joint named %s\n", argv[1], argv[2]);
    return 1;
  }
  if (skinffd_evaluator_create(rig, 0, &evaluator) != SKINFFD_OK) {
    fprintf(stderr, "pose_rig_c: %s\n", skinffd_last_error());
    return 1;
  }

  euler = calloc(3 * (size_t)joints, sizeof(float));
  positions = calloc(3 * (size_t)vertices, sizeof(float));
  if (euler == NULL || positions == NULL) return 1;
  for (c = 0; c < 3; ++c) euler[3 * joint + c] = (float)(atof(argv[3 + c]) * 3.14159265358979323846 / 180.0);

  memset(&small, 0, sizeof small);
  small.positions = sentinel;
  small.position_floats = 3;
  small.position_stride = 3;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &small) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "too small an output");
  expect(strstr(skinffd_last_error(), "position output holds 3 floats") != NULL, "the message says why");
  expect(sentinel[0] == 7.0f, "a refused call writes nothing");
  output = PositionsOutput(positions, vertices);
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints - 1, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "short angles");
  expect(skinffd_evaluate_skinned(evaluator, thirteen, 13, NULL, 0, &output) == SKINFFD_ERROR_INVALID_ARGUMENT,
         "skin matrices not 12 floats each");

  if (skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) != SKINFFD_OK) {
    fprintf(stderr, "pose_rig_c: %s\n", skinffd_last_error());
    return 1;
  }
  expect(skinffd_rig_has_normals(rig) == 1, "twist-arm's rest model has normals");
  if (skinffd_rig_has_normals(rig)) check_packed_normals(evaluator, euler, joints, vertices);
  check_half_deltas(argv[1], euler, joints, vertices, positions);
  check_other_entries(argv[1], rig, evaluator, euler, joints, vertices, joint, positions);
  expect(skinffd_rig_half_deltas(rig) == 0, "deltas are floats by default");
  out = fopen(argv[6], "w");
  if (out == NULL) return 1;
  for (v = 0; v < vertices; ++v)
    fprintf(out, "v %.9g %.9g %.9g\n", positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]);
  if (fclose(out) != 0) return 1;

  skinffd_evaluator_free(evaluator);
  skinffd_rig_free(rig);
  skinffd_rig_free(NULL);
  free(euler);
  free(positions);
  return failures == 0 ? 0 : 1;
}

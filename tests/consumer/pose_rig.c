/* SPDX-License-Identifier: MIT */
/* Poses an installed skinffd rig from C, through skinffd.h only:
 * `pose_rig_c RIG JOINT X Y Z OUT.obj`, as pose_rig.cpp (one joint's Euler
 * angles in degrees, the others at rest; OBJ vertex lines out). Before that
 * it checks the API's error contract: a missing file, null and mis-sized
 * arguments each return their code and a message, and change no output. */
#include <math.h>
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
  memset(&output, 0, sizeof output);
  output.positions = positions;
  output.position_floats = 3 * (size_t)vertices;
  output.position_stride = 3;
  expect(skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints - 1, NULL, 0, &output) ==
             SKINFFD_ERROR_INVALID_ARGUMENT, "short angles");
  expect(skinffd_evaluate_skinned(evaluator, thirteen, 13, NULL, 0, &output) == SKINFFD_ERROR_INVALID_ARGUMENT,
         "skin matrices not 12 floats each");

  if (skinffd_evaluate_euler(evaluator, euler, 3 * (size_t)joints, NULL, 0, &output) != SKINFFD_OK) {
    fprintf(stderr, "pose_rig_c: %s\n", skinffd_last_error());
    return 1;
  }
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

# SPDX-License-Identifier: MIT
# Runs inside Blender (blender -b --factory-startup --python THIS -- ...):
# imports a `skinffd export --examples` file with Blender's own glTF
# importer, plays its "examples" animation, and compares Blender's deformed
# mesh at each key with the OBJ `skinffd eval` wrote for that pose.
#
#   -- EXPORT.glb EVAL_DIR NAME [NAME ...]
#
# Key i of the animation is pose NAME_i (t = i seconds). Prints one line per
# pose and exits 1 if any vertex is farther than 1e-5 of the bounding-box
# diagonal from skinffd's, or if a morph weight leaves a shape key's slider
# range (Blender would clamp it).
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy_aliases  # noqa: E402,F401  (before the importer loads)
import numpy  # noqa: E402

import bpy  # noqa: E402  (after the aliases)

TOLERANCE = 1e-5  # of the bounding-box diagonal


def read_obj(path):
    positions = []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                positions.append([float(x) for x in line.split()[1:4]])
    return numpy.array(positions)


def main():
    args = sys.argv[sys.argv.index("--") + 1:]
    export, eval_dir, names = args[0], args[1], args[2:]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=export)
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    if len(meshes) != 1:
        print(f"{export}: expected one mesh object, Blender made {len(meshes)}")
        return 1
    obj = meshes[0]
    failures = 0
    keys = obj.data.shape_keys
    if keys is not None:  # the examples' weights must sit inside every slider's range
        action = keys.animation_data.action if keys.animation_data else None
        for curve in action.fcurves if action else []:
            block = keys.path_resolve(curve.data_path.rsplit(".", 1)[0])
            for point in curve.keyframe_points:
                w = point.co[1]
                if not block.slider_min - 1e-6 <= w <= block.slider_max + 1e-6:
                    print(f"{export}: shape key {block.name} weight {w:.6g} outside its slider "
                          f"[{block.slider_min}, {block.slider_max}]")
                    failures += 1
    fps = bpy.context.scene.render.fps
    for i, name in enumerate(names):
        bpy.context.scene.frame_set(round(i * fps))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        world = evaluated.matrix_world
        got = numpy.array([tuple(world @ v.co) for v in mesh.vertices])
        evaluated.to_mesh_clear()
        got = got[:, [0, 2, 1]] * numpy.array([1, 1, -1])  # Blender's Z-up back to glTF's Y-up
        want = read_obj(os.path.join(eval_dir, name + ".obj"))
        if got.shape != want.shape:
            print(f"{export}: pose {name}: Blender has {got.shape[0]} vertices, skinffd eval {want.shape[0]}")
            failures += 1
            continue
        diagonal = numpy.linalg.norm(want.max(axis=0) - want.min(axis=0))
        error = numpy.linalg.norm(got - want, axis=1).max() / diagonal
        verdict = "ok" if error <= TOLERANCE else "FAIL"
        print(f"{os.path.basename(export)}: pose {name}: max vertex distance {error:.3e} of the diagonal ({verdict})")
        failures += error > TOLERANCE
    return 1 if failures else 0


sys.exit(main())
